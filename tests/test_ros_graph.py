"""The node graph end to end: sim_node, video_node, planner_node and the recorder as separate processes.

Each test runs its own processes with LOCALHOST discovery and a fresh ROS_DOMAIN_ID (the ros_env fixture); the test
itself joins the graph through an in-process ``Probe`` (its own rclpy context on the same domain, no signal
handlers). The task is a 3-step Push-T task made for the test and the world model a small random one (the
shipped checkpoint is not needed): what is checked is the plumbing, not the planner's skill.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from gvpwm_ros.ros.graph import TOPICS
from gvpwm_ros.ros.harness import (HORIZON, OVERRIDES, REPO, Participant, graph_params, make_assets,  # noqa: F401
                                   start_node, stop_node)  # REPO, start_node: for the other test modules

from test_video_generator import tiny_ckpt  # noqa: F401 (a fixture: a tiny random video generator)

GVPWM = [sys.executable, "-c", "import sys; from gvpwm_ros.cli import main; sys.exit(main())"]  # the gvpwm command


# --- fixtures: a task set and a world model of the test's own (gvpwm_ros.ros.harness) ---------------------------
@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    """(taskset folder, world-model checkpoint): one 3-step Push-T task and a small random world model."""
    return make_assets(tmp_path_factory.mktemp("ros_assets"), HORIZON)


def node_params(assets, **changes) -> dict:
    return graph_params(assets, HORIZON, **changes)


# --- processes ---------------------------------------------------------------------------------------------------
def stop(process: subprocess.Popen, timeout: float = 10.0) -> int:
    try:
        return stop_node(process, timeout)
    except TimeoutError as exc:
        pytest.fail(str(exc))


class Probe(Participant):
    """The test's own participant in the graph (gvpwm_ros.ros.harness.Participant), its environment variables
    set for the test only."""

    def __init__(self, env: dict, monkeypatch) -> None:
        for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
            monkeypatch.setenv(key, env[key])
        monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
        super().__init__(env)


@pytest.fixture
def probe(ros_env, monkeypatch):
    p = Probe(ros_env, monkeypatch)
    yield p
    p.close()


def reference_episode(assets):
    """run_episode of the test's task with the same planner configuration, in this process (1 torch thread, as
    planner_node runs by default: float results of a solve depend on the thread count)."""
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.eval.episode import run_episode
    from gvpwm_ros.planning.factory import make_planner

    folder, checkpoint = assets
    task = load_taskset("pusht", HORIZON, folder)[0][0]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        planner = make_planner("gvpwm", "pusht", HORIZON, world_model=str(checkpoint), overrides=OVERRIDES)
        return task, run_episode(task, planner, source="oracle", resolution=64)
    finally:
        torch.set_num_threads(threads)


# --- the tests -----------------------------------------------------------------------------------------------------
def test_lockstep_episode_matches_the_in_process_evaluation(assets, ros_env, tmp_path):
    """gvpwm launch (three nodes + recorder) runs one lockstep episode; the bag has every topic, decodes with both
    readers, an action answers every observation, and the executed actions and the success are run_episode's."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from gvpwm_ros.ros.analyze import analyze, episodes, read_bag

    params = node_params(assets, sim_node={"exit_when_done": True}, planner_node={"publish_imagined": True})
    config = tmp_path / "graph.yaml"
    config.write_text(yaml.safe_dump({"launch": {"domain_id": int(ros_env["ROS_DOMAIN_ID"])}, "nodes": params}))
    bag = tmp_path / "bag"
    t0 = time.monotonic()
    run = subprocess.run([*GVPWM, "launch", str(config), "--record", str(bag)],
                         env=ros_env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    for name in ("recorder", "sim_node", "video_node", "planner_node"):
        assert f"[{name}] " in run.stdout, f"no prefixed output of {name}:\n{run.stdout}"
    launch_s = time.monotonic() - t0

    topics = read_bag(bag)
    names = [name.rsplit("/", 1)[-1] for name in TOPICS]  # read_bag names a topic by its last part
    assert set(names) <= set(topics), f"bag lacks topics {set(names) - set(topics)}"
    assert all(topics[name] for name in names if name != "reset"), {k: len(v) for k, v in topics.items()}
    with open(next(bag.glob("*.mcap")), "rb") as f:  # the standard MCAP reader with its ROS 2 decoder
        decoded = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert decoded == sum(len(v) for v in topics.values())

    stamps = {}
    for _, m in topics["proprio"]:
        stamps.setdefault(m.step_index, (m.header.stamp.sec, m.header.stamp.nanosec))
    answered = {(m.observation_stamp.sec, m.observation_stamp.nanosec) for _, m in topics["action"]}
    assert sorted(stamps) == list(range(HORIZON + 1))
    assert all(stamps[i] in answered for i in range(HORIZON)), "an observation went unanswered"

    record = episodes(topics)[0]
    task, reference = reference_episode(assets)
    expected = np.asarray(reference["actions"], dtype=np.float32)  # the planner's own float32 output
    assert np.abs(expected).max() > 0.01  # a test of something: the actions are not all zero
    np.testing.assert_array_equal(record.actions, expected)
    assert record.status.done and record.status.success == reference["success"]
    assert record.status.position_error == pytest.approx(reference["position_error"], rel=1e-6)

    result = analyze(bag, tmp_path / "analysis")
    assert result["recording"]["lost"] == 0, result["recording_summary"]  # sequence numbers without a gap
    assert "; lost 0 messages" in run.stdout
    summary = result["episodes"][0]
    assert summary["success"] == reference["success"] and summary["steps_executed"] == HORIZON
    assert Path(summary["plot"]).stat().st_size > 0 and Path(summary["video"]).stat().st_size > 0
    import cv2

    strip = cv2.imread(summary["strip"])  # the still: plan above execution at 6 steps, then the goal outlined
    assert strip is not None and strip.shape[0] == 2 * 2 * 64 and strip.shape[1] > 7 * 2 * 64
    assert tuple(strip[-1, -1]) == (30, 30, 220)  # the goal's red outline (BGR) in the bottom-right corner
    import av

    from gvpwm_ros.video.io import video_info

    info = video_info(summary["video"])  # browser-playable H.264; one frame per model step; 4x: two labelled rows
    width, height = 4 * 64 + 8 + 4 * 64, 2 * (32 + 4 * 64)  # (plan, execution) | goal; a 32-pixel label band each
    assert (info["codec"], info["pix_fmt"], info["frames"]) == ("h264", "yuv420p", HORIZON + 1)
    assert (info["width"], info["height"]) == (width, height) and info["fps"] == pytest.approx(2.0)
    with av.open(summary["video"]) as container:
        decoded = [f.to_ndarray(format="rgb24").astype(int) for f in container.decode(video=0)]
    first, last = decoded[0], decoded[-1]
    r, g, b = last[-2, -2]  # the goal, outlined in red, beside the execution row (bottom right)
    assert r > 180 and g < 80 and b < 80, last[-2, -2]
    assert last[:32, :120].min() < 100 and last[288:320, :120].min() < 100  # the "plan" and "execution" labels
    assert last[:32, -120:].min() < 100 and np.abs(last[:32, -120:] - first[:32, -120:]).max() > 100  # step counter
    print(f"lockstep episode via gvpwm launch: {launch_s:.1f} s; latency p50 {summary['latency_s'].get('p50')}")


def _task_msg(task, probe):
    from gvpwm_ros.ros import convert

    data = convert.TaskData(task.task_id, task.env, task.horizon, task.frameskip, task.goal_image(64), task.start_state)
    return convert.task_to_msg(data, probe.now())


def _wait_matched(probe, name: str, count: int, processes) -> None:
    probe.spin_until(lambda: probe.publishers[name].get_subscription_count() >= count, 30,
                     f"{count} subscriber(s) of {name}", processes)


def test_a_camera_publisher_without_sim_node_drives_the_planner(assets, ros_env, tmp_path, probe):
    """The swap for a real camera: the test publishes the task, a replay of its frames and the proprioception;
    video_node makes the plan (after refusing a task for an unknown env), planner_node answers every frame."""
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.ros import convert

    params = node_params(assets)
    processes = [start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in ("planner_node", "video_node")]
    try:
        task = load_taskset("pusht", HORIZON, assets[0])[0][0]
        frames, states = task.replay(64)
        probe.listen("action", "video_plan")
        bad = _task_msg(task, probe)
        bad.task_id, bad.env = "maze_T3_1", "maze"
        probe.advertise("task", type(bad))
        _wait_matched(probe, "task", 2, processes)
        probe.publish("task", bad)  # both nodes must refuse it and go on
        logs = [tmp_path / "video_node.log", tmp_path / "planner_node.log"]
        probe.spin_until(lambda: all("rejected task 'maze_T3_1'" in log.read_text() for log in logs), 30,
                         "both nodes to reject the task (the latched topic keeps only the latest: wait)", processes)
        probe.publish("task", _task_msg(task, probe))
        k = task.frameskip
        for step in range(HORIZON):
            stamp, state = probe.now(), states[step * k]
            proprio = np.array([state[0], state[1], state[5], state[6]], dtype=np.float32)  # Push-T observe()
            probe.publish("observation", convert.image_to_msg(frames[step * k], stamp))
            probe.publish("proprio", convert.proprio_to_msg(proprio, task.task_id, step, stamp))
            probe.spin_until(lambda: any(m.observation_stamp == stamp for m in probe.received["action"]), 60,
                             f"the action answering frame {step}", processes)
        steps = [m.step_index for m in probe.received["action"]]
        assert steps == list(range(HORIZON)), steps
        assert all(m.task_id == task.task_id and m.num_actions == k for m in probe.received["action"])
        assert [m.task_id for m in probe.received["video_plan"]][-1] == task.task_id
    finally:
        codes = [stop(p) for p in processes]
    assert codes == [0, 0]


def test_a_camera_task_gets_a_generated_plan_from_its_first_frame(assets, ros_env, tmp_path, probe, tiny_ckpt):
    """A camera's own task: an id in no task set and no start_state. video_node (source generated) waits for the
    task's first frame, generates the plan from it and the goal image, and planner_node answers every frame."""
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.ros import convert

    params = node_params(assets, video_node={"source": "generated", "generator": tiny_ckpt, "taskset_dir": ""})
    processes = [start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in ("planner_node", "video_node")]
    try:
        task = load_taskset("pusht", HORIZON, assets[0])[0][0]
        frames, states = task.replay(64)
        camera = frames[0].copy()
        camera[:4] = 200  # a frame the project's renderer would not draw from any state
        probe.listen("action", "video_plan")
        data = convert.TaskData("camera_7", "pusht", HORIZON, task.frameskip, task.goal_image(64))
        probe.advertise("task", type(convert.task_to_msg(data)))
        probe.advertise("observation", type(convert.image_to_msg(camera)))
        _wait_matched(probe, "task", 2, processes)
        _wait_matched(probe, "observation", 2, processes)  # the planner's and video_node's subscriptions
        probe.publish("task", convert.task_to_msg(data, probe.now()))
        k = task.frameskip
        for step in range(HORIZON):
            stamp, state = probe.now(), states[step * k]
            proprio = np.array([state[0], state[1], state[5], state[6]], dtype=np.float32)  # Push-T observe()
            image = camera if step == 0 else frames[step * k]
            answered = lambda: any(m.observation_stamp == stamp for m in probe.received["action"])  # noqa: E731
            for _ in range(20):  # like lockstep sim_node: the frame again until answered (the plan takes a while)
                probe.publish("observation", convert.image_to_msg(image, stamp))
                probe.publish("proprio", convert.proprio_to_msg(proprio, "camera_7", step, stamp))
                with contextlib.suppress(TimeoutError):
                    probe.spin_until(answered, 3, f"the action answering frame {step}", processes)
                if answered():
                    break
            assert answered(), f"frame {step} went unanswered"
        plans = [convert.msg_to_video_plan(m, expected_size=64) for m in probe.received["video_plan"]]
        assert len(plans) == 1 and plans[0][2:] == ("generated", "camera_7")
        assert np.array_equal(plans[0][0][0], camera) and np.array_equal(plans[0][0][-1], task.goal_image(64))
        assert [m.step_index for m in probe.received["action"]] == list(range(HORIZON))
    finally:
        codes = [stop(p) for p in processes]
    assert codes == [0, 0]


def test_bad_messages_are_rejected_counted_and_the_nodes_go_on(assets, ros_env, tmp_path, probe):
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.ros import convert
    from gvpwm_ros.video import make_video_plan
    from gvpwm_ros.ros.graph import message_class

    params = node_params(assets, sim_node={"wait_for_subscribers": 0, "start_delay_s": 0.0})
    processes = [start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in ("sim_node", "planner_node")]
    try:
        probe.listen("task", "proprio", "episode_status", "planner_status", "executed_action")
        probe.spin_until(lambda: probe.received["task"] and probe.received["proprio"], 30, "the first observation",
                         processes)
        task_id, obs = probe.received["task"][0].task_id, probe.received["proprio"][0]
        good = convert.action_to_msg(np.zeros((5, 2)), 0, task_id, obs.header.stamp, probe.now())
        frames = np.zeros((HORIZON * 5 + 1, 64, 64, 3), np.uint8)
        Image, VideoPlan = message_class("sensor_msgs/msg/Image"), message_class("gvpwm_msgs/msg/VideoPlan")
        # to sim_node: NaN, wrong chunk size, another task, a length that does not match -> rejected; a step
        # that is not the latest observation's -> stale
        nan = convert.action_to_msg(np.zeros((5, 2)), 0, task_id, obs.header.stamp)
        nan.actions[3] = float("nan")
        short = convert.action_to_msg(np.zeros((3, 2)), 0, task_id, obs.header.stamp)
        other = convert.action_to_msg(np.zeros((5, 2)), 0, "pusht_T3_1", obs.header.stamp)
        mismatch = convert.action_to_msg(np.zeros((5, 2)), 0, task_id, obs.header.stamp)
        mismatch.num_actions = 4
        stale = convert.action_to_msg(np.zeros((5, 2)), 1, task_id, obs.header.stamp)
        # to planner_node: wrong size, wrong encoding, NaN proprioception, an empty plan, a plan of the wrong
        # length, a task for an unknown env
        small = convert.image_to_msg(np.zeros((32, 32, 3), np.uint8), probe.now())
        mono = Image(header=small.header, height=64, width=64, encoding="mono8", step=64, data=bytes(64 * 64))
        nan_proprio = convert.proprio_to_msg(np.zeros(4), task_id, 0, probe.now())
        nan_proprio.values[1] = float("nan")
        empty = VideoPlan(task_id=task_id, source="oracle", frame_stride=1, frames=[])
        wrong_length = convert.video_plan_to_msg(frames[:-5], 1, "oracle", task_id)
        unknown_env = convert.task_to_msg(convert.TaskData("maze_T3_1", "pusht", HORIZON, 5, frames[0]))
        unknown_env.env = "maze"
        to_sim = [nan, short, other, mismatch]
        to_planner = [("observation", small), ("observation", mono), ("proprio", nan_proprio), ("video_plan", empty),
                      ("video_plan", wrong_length), ("task", unknown_env)]
        for name, msg in [("action", good), *to_planner]:
            probe.advertise(name, type(msg))
        for name, count in (("action", 1), ("observation", 1), ("proprio", 2), ("video_plan", 1), ("task", 2)):
            _wait_matched(probe, name, count, processes)

        def last(topic, field):
            return getattr(probe.received[topic][-1], field) if probe.received[topic] else 0

        for n, msg in enumerate(to_sim, 1):
            probe.publish("action", msg)
            probe.spin_until(lambda: last("episode_status", "rejected_messages") == n, 30,
                             f"sim_node to reject command {n}", processes)
        probe.publish("action", stale)
        probe.spin_until(lambda: last("episode_status", "stale_commands") == 1, 30, "a stale command", processes)
        for n, (name, msg) in enumerate(to_planner, 1):  # one at a time: latched topics keep only the latest
            probe.publish(name, msg)
            probe.spin_until(lambda: last("planner_status", "rejected_messages") == n, 30,
                             f"planner_node to reject {name} message {n}", processes)
        reasons = probe.received["planner_status"][-1].last_rejection
        assert "task 'maze_T3_1'" in reasons and "env must be one of" in reasons

        probe.publish("action", good)  # sim_node goes on: it executes step 0
        probe.spin_until(lambda: [m.step_index for m in probe.received["executed_action"]] == [0], 30,
                         "step 0 executed", processes)
        task = load_taskset("pusht", HORIZON, assets[0])[0][0]
        plan = make_video_plan(task, "oracle", 64, 5)
        probe.publish("video_plan", convert.video_plan_to_msg(plan.raw_frames, 1, "oracle", task_id, probe.now()))
        probe.spin_until(lambda: len(probe.received["executed_action"]) >= 2, 60,  # and planner_node plans again
                         "planner_node to drive step 1", processes)
    finally:
        codes = [stop(p) for p in processes]
    assert codes == [0, 0]


@pytest.mark.parametrize("killed_after", [1, HORIZON - 1])  # an early and a late step
def test_a_planner_killed_mid_episode_is_replaced_and_the_episode_is_the_uninterrupted_one(assets, ros_env, tmp_path,
                                                                                           probe, killed_after):
    """SIGKILL after `killed_after` executed steps; the new planner asks sim_node for the episode so far, replays the
    solves it missed and plans on: every executed action and the outcome are run_episode's."""
    params = node_params(assets, sim_node={"step_period_s": 1.0, "exit_when_done": True, "wait_for_subscribers": 2})
    processes = {n: start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in ("sim_node", "video_node",
                                                                                       "planner_node")}
    try:
        probe.listen("executed_action", "episode_status", "observation")  # the 2nd observation subscriber
        probe.spin_until(lambda: len(probe.received["executed_action"]) >= killed_after, 60,
                         f"{killed_after} step(s) executed", processes.values())
        processes["planner_node"].kill()  # SIGKILL: no goodbye
        processes["planner_node"].wait()
        assert [m.step_index for m in probe.received["executed_action"]] == list(range(killed_after))
        processes["planner_node"] = start_node("planner_node", params["planner_node"], ros_env,
                                               tmp_path / "planner_node_2.log")
        probe.spin_until(lambda: any(m.done for m in probe.received["episode_status"]), 90, "the episode's end",
                         [processes["video_node"], processes["planner_node"]])
        assert [m.step_index for m in probe.received["executed_action"]] == list(range(HORIZON))
        assert processes["sim_node"].wait(timeout=15) == 0  # exit_when_done
    finally:
        codes = {n: stop(p) for n, p in processes.items()}
    assert codes == {"sim_node": 0, "video_node": 0, "planner_node": 0}
    log = (tmp_path / "planner_node_2.log").read_text()
    assert f"resuming {probe.received['executed_action'][0].task_id} at step {killed_after}" in log, log
    _, reference = reference_episode(assets)
    executed = np.stack([np.asarray(m.actions).reshape(-1, 2) for m in probe.received["executed_action"]])
    np.testing.assert_array_equal(executed.reshape(len(reference["actions"]), 2),
                                  np.asarray(reference["actions"], dtype=np.float32))
    status = [m for m in probe.received["episode_status"] if m.done][-1]
    assert status.success == reference["success"]
    assert status.position_error == pytest.approx(reference["position_error"], rel=1e-6)


def test_realtime_mode_runs_on_the_simulator_clock(assets, ros_env, tmp_path, probe):
    """Real time: physics at 10 env steps per second whatever the planner does; every model step's executed
    actions are published; the episode ends on time."""
    params = node_params(assets, sim_node={"mode": "realtime", "exit_when_done": True, "wait_for_subscribers": 2})
    processes = [start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in ("sim_node", "video_node",
                                                                                     "planner_node")]
    try:
        probe.listen("executed_action", "episode_status", "proprio", "observation")  # the 2nd observation subscriber
        probe.spin_until(lambda: any(m.done for m in probe.received["episode_status"])
                         and len(probe.received["proprio"]) > HORIZON, 90, "the episode's end", processes[1:])
        executed = probe.received["executed_action"]
        assert [m.step_index for m in executed] == list(range(HORIZON))
        proprio = probe.received["proprio"]
        assert [m.step_index for m in proprio] == list(range(HORIZON + 1))  # one observation per model step
        first, last = proprio[0].header.stamp, proprio[-1].header.stamp
        wall = (last.sec - first.sec) + (last.nanosec - first.nanosec) / 1e9  # T model steps of 0.5 s
        assert 0.7 < HORIZON * 5 / 10 / wall < 1.3, f"real-time factor {HORIZON * 0.5 / wall:.2f}"
        assert processes[0].wait(timeout=15) == 0
    finally:
        codes = [stop(p) for p in processes]
    assert codes == [0, 0, 0]
