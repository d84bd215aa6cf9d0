"""gvpwm launch and gvpwm record as a user runs them: clear errors before anything starts, a clean stop on SIGTERM
that leaves no process behind, and a recorder that loses nothing it received when it is stopped."""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import time

import yaml

from test_ros_graph import GVPWM, REPO, Probe, assets, node_params  # noqa: F401 (assets: a fixture)


def test_unknown_parameter_in_a_config_is_an_error_and_starts_nothing(tmp_path, ros_env):
    config = tmp_path / "typo.yaml"
    config.write_text(yaml.safe_dump({"nodes": {"sim_node": {"env": "pusht", "horizn": 25}}}))
    run = subprocess.run([*GVPWM, "launch", str(config)], env=ros_env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "unknown parameter(s) horizn; sim_node has:" in run.stderr and "horizon" in run.stderr
    assert "[launch]" not in run.stdout


def test_a_node_started_by_hand_refuses_an_unknown_parameter(ros_env):
    run = subprocess.run([sys.executable, str(REPO / "video_node" / "video_node.py"), "--ros-args", "-p",
                          "sourse:=mb5"], env=ros_env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stdout + run.stderr
    assert "video_node: unknown parameter(s) sourse" in run.stderr


def test_planner_node_refuses_a_bad_prepare_before_it_subscribes(ros_env):
    run = subprocess.run([sys.executable, str(REPO / "planner_node" / "planner_node.py"), "--ros-args", "-p",
                          "prepare:=pusht"], env=ros_env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stdout + run.stderr
    assert "prepare must be env:horizon" in run.stderr


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is gone in all but name
        return f.read().split(")")[-1].split()[0] != "Z"


def test_sigterm_stops_the_graph_cleanly_and_the_bag_is_complete(assets, tmp_path, ros_env):
    """sim_node waits for a planner that never comes (re-sending its first observation); SIGTERM to the launcher
    stops it and the recorder, leaves no process behind, and the bag is closed with what was recorded."""
    from gvpwm_ros.ros.analyze import read_bag

    params = node_params(assets, sim_node={"republish_s": 0.2})  # waits for the recorder (gvpwm launch sets it)
    config = tmp_path / "sim_only.yaml"
    config.write_text(yaml.safe_dump({"nodes": {"sim_node": params["sim_node"]}}))
    bag = tmp_path / "bag"
    launcher = subprocess.Popen([*GVPWM, "launch", str(config), "--record", str(bag)], env=ros_env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, deadline = [], time.monotonic() + 60
    try:
        while not any("episode 1: task" in line for line in lines):
            assert time.monotonic() < deadline and launcher.poll() is None, "".join(lines)
            lines.append(launcher.stdout.readline())
        time.sleep(1.0)  # a few re-sent observations
        launcher.send_signal(signal.SIGTERM)
        out, _ = launcher.communicate(timeout=30)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    output = "".join(lines) + out
    assert launcher.returncode == 0, output
    pids = [int(p) for p in re.findall(r"\(pid (\d+)\)", output)]
    assert len(pids) == 2 and not any(_alive(p) for p in pids), output
    assert "stopped: recorder exit 0, sim_node exit 0" in output
    topics = read_bag(bag)
    assert len(topics["task"]) == 1 and len(topics["observation"]) >= 3
    assert len(topics["observation"]) == len(topics["proprio"])


def test_gvpwm_record_keeps_every_message_when_stopped(tmp_path, ros_env, monkeypatch):
    """200 status messages at about 200 Hz, SIGTERM right after the last: all of them are in the bag. (Faster bursts
    than the topic's QoS depth of 10 can overflow the middleware's queues, with or without a recorder.)"""
    from gvpwm_ros.ros import convert
    from gvpwm_ros.ros.analyze import read_bag

    bag = tmp_path / "bag"
    recorder = subprocess.Popen([*GVPWM, "record", "--bag", str(bag), "--domain-id", ros_env["ROS_DOMAIN_ID"]],
                                env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Probe(ros_env, monkeypatch)
    try:
        probe.advertise("episode_status", type(convert.episode_status_to_msg(convert.EpisodeStatusData("t", 0))))
        probe.spin_until(lambda: probe.publishers["episode_status"].get_subscription_count() >= 1, 60,
                         "the recorder to subscribe", [recorder])
        # The publisher has matched the recorder's reader; the reader may not have matched the writer yet, and
        # DDS drops samples from a writer its reader does not know. Give discovery a moment to finish both ways.
        time.sleep(1.0)
        for i in range(200):
            probe.publish("episode_status", convert.episode_status_to_msg(convert.EpisodeStatusData("t", i)))
            time.sleep(0.005)
        recorder.send_signal(signal.SIGTERM)
        out, _ = recorder.communicate(timeout=30)
    finally:
        probe.close()
        if recorder.poll() is None:
            recorder.kill()
    assert recorder.returncode == 0, out
    steps = [m.step_index for _, m in read_bag(bag)["episode_status"]]
    assert steps == list(range(200)), f"{len(steps)} of 200 recorded\n{out}"
    assert (bag / "metadata.yaml").exists() and list(bag.glob("*.mcap"))


def test_a_planner_without_its_checkpoint_stops_the_graph_with_the_reason(assets, tmp_path, ros_env):
    params = node_params(assets, planner_node={"world_model": str(tmp_path / "missing_wm.pt")})
    config = tmp_path / "no_model.yaml"
    config.write_text(yaml.safe_dump({"nodes": params}))
    run = subprocess.run([*GVPWM, "launch", str(config)], env=ros_env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1, run.stdout
    assert "planner_node exited with code 2: stopping" in run.stdout
    assert "missing_wm.pt not found" in run.stdout


STUCK = [sys.executable, str(REPO / "tests" / "ros_helpers" / "stuck_node.py")]


def test_a_node_whose_teardown_hangs_says_where_and_exits(ros_env):
    """Destroying the node hangs (as a middleware teardown can): past node.TEARDOWN_S every thread's stack goes to
    stderr and the process exits 1, instead of outliving the launcher's SIGINT and SIGTERM."""
    t0 = time.monotonic()
    run = subprocess.run([*STUCK, "teardown"], env=ros_env, capture_output=True, text=True, timeout=30)
    assert run.returncode == 1, run.stdout + run.stderr
    assert time.monotonic() - t0 < 20
    assert "Timeout (0:00:03)!" in run.stderr and "in destroy_node" in run.stderr


def test_the_launcher_asks_a_hung_node_for_its_stacks_before_sigterm(ros_env):
    """A node that outlives SIGINT (as one stuck inside the middleware does, where rclpy's handlers cannot run):
    the launcher first sends SIGUSR1, on which every node writes its threads' stacks, then SIGTERM and SIGKILL,
    and says so."""
    from gvpwm_ros.ros.launch import Child, Launch, LaunchConfig

    process = subprocess.Popen([*STUCK, "deaf"], env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, start_new_session=True)
    assert process.stdout.readline().strip() == "spinning"
    out = io.StringIO()
    launch = Launch(LaunchConfig(nodes={}, stop_grace_s=1.0), out=out)
    launch.children.append(Child("stuck_node", process))
    assert launch.stop() == 1  # killed: not a clean exit
    assert process.returncode == -signal.SIGKILL
    said = out.getvalue()
    assert "stuck_node still running: their stacks (SIGUSR1)" in said and "still running: SIGKILL" in said
    stacks = process.stdout.read()
    assert "Current thread" in stacks and 'stuck_node.py", line' in stacks
