"""The recorder counts what it missed: per topic and publisher, from the publication sequence numbers.

The loss ledger on made-up sequences (gaps, two interleaved publishers, a restarted one, numbers the middleware does
not support); then the recorder as a process with a deliberately shallow queue (depth 1) that is frozen (SIGSTOP)
while a burst is published: the bag's loss count, its exit line and gvpwm analyze's report equal what is missing.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import yaml

from gvpwm_ros.ros.losses import KEY, UNKNOWN, LossLedger, read_losses
from test_ros_graph import Probe


def test_ledger_counts_gaps_per_publisher_and_nothing_else():
    ledger = LossLedger()
    for seq in (1, 2, 5, 6, 10):  # 3, 4, 7, 8, 9 lost
        ledger.add("/action", "aa", seq, "/planner_node")
    for seq in (4, 5, 6, 8):  # another publisher, interleaved in time: its own numbers; joined late (1..3 unseen)
        ledger.add("/action", "bb", seq, lambda: "/other")
    ledger.add("/action", "aa", 10)  # a duplicate: late, not lost
    for seq in (1, 2, 3):  # a restarted planner: a new gid, numbers from 1 again
        ledger.add("/action", "cc", seq, "")
    ledger.add("/reset", None, 2**64 - 1)  # RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED
    ledger.add_topic("/task")
    a, b, c = (ledger.topics["/action"][g] for g in ("aa", "bb", "cc"))
    assert (a.received, a.lost, a.late, a.first_sequence, a.last_sequence) == (6, 5, 1, 1, 10)
    assert (b.node, b.lost, b.first_sequence) == ("/other", 1, 4) and c.lost == 0
    assert ledger.lost == 6 and ledger.lost_by_topic() == {"/action": 6, "/reset": 0, "/task": 0}
    assert ledger.topics["/reset"][UNKNOWN].unnumbered == 1
    assert ledger.summary() == ("lost 6 messages: /action 5 of 11 (/planner_node), /action 1 of 5 (/other) "
                                "(1 without a sequence number, not checked)")
    again = LossLedger.from_dict(json.loads(json.dumps(ledger.to_dict())))
    assert again.to_dict() == ledger.to_dict() and LossLedger().summary() == "lost 0 messages"


def test_a_shallow_recorder_queue_loses_a_burst_and_counts_exactly_what_is_missing(tmp_path, ros_env, monkeypatch):
    from gvpwm_ros.ros import convert
    from gvpwm_ros.ros.analyze import analyze, read_bag

    bag = tmp_path / "bag"
    recorder = subprocess.Popen([sys.executable, "-m", "gvpwm_ros.ros.record", "--ros-args", "-p", f"bag:={bag}",
                                 "-p", "depth:=1", "-p", "topics:=episode_status"],
                                env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = Probe(ros_env, monkeypatch)
    probe_name, sent = probe.node.get_fully_qualified_name(), 0

    def publish(n: int, pause: float) -> None:
        nonlocal sent
        for _ in range(n):
            probe.publish("episode_status", convert.episode_status_to_msg(convert.EpisodeStatusData("t", sent)))
            sent += 1
            time.sleep(pause)

    try:
        probe.advertise("episode_status", type(convert.episode_status_to_msg(convert.EpisodeStatusData("t", 0))))
        probe.spin_until(lambda: probe.publishers["episode_status"].get_subscription_count() >= 1, 60,
                         "the recorder to subscribe", [recorder])
        time.sleep(1.0)  # discovery both ways
        publish(10, 0.02)  # received: the first numbers are known
        time.sleep(0.3)
        recorder.send_signal(signal.SIGSTOP)  # the recorder takes nothing: its queue of 1 (and the writer's 10) overflow
        try:
            publish(500, 0.0)
            time.sleep(0.2)
        finally:
            recorder.send_signal(signal.SIGCONT)
        time.sleep(0.5)
        publish(10, 0.02)  # received again after the gap
        time.sleep(2.5)  # a loss warning is logged (every 2 s)
        recorder.send_signal(signal.SIGINT)
        out, _ = recorder.communicate(timeout=30)
    finally:
        probe.close()
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
    assert recorder.returncode == 0, out
    steps = [m.step_index for _, m in read_bag(bag)["episode_status"]]
    missing = sent - len(steps)
    assert steps == sorted(set(steps)) and steps[:10] == list(range(10)) and steps[-1] == sent - 1, steps
    assert missing > 400, f"the burst should overflow a queue of 1: {len(steps)} of {sent} recorded\n{out}"
    ledger = read_losses(bag)
    (gid, count), = ledger.topics["/episode_status"].items()
    assert count.lost == missing and count.received == len(steps) and (count.first_sequence, count.last_sequence) \
        == (1, sent), (count, missing)
    assert count.node == probe_name and len(gid) == 32
    assert f"lost {missing} messages: /episode_status {missing} of {sent} ({count.node})" in out, out
    assert "more message(s) lost" in out, out  # said while recording, too
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert json.loads(custom[KEY])["lost"] == missing
    print(f"recorded {len(steps)} of {sent}, lost {missing}: {out.splitlines()[-1]}")
    report = analyze(bag, tmp_path / "analysis", video=False, plots=False)
    assert report["recording"]["topics"]["/episode_status"]["lost"] == missing
    assert report["recording_summary"].startswith(f"recorder lost {missing} messages")


def test_under_rclpy_s_own_executor_the_recorder_counts_by_topic(tmp_path, ros_env, monkeypatch):
    """Without the draining executor (the subscriptions' callbacks, rclpy's message info): no gid, same counts."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from gvpwm_ros.ros import convert
    from gvpwm_ros.ros.record import Recorder

    probe = Probe(ros_env, monkeypatch)
    rclpy.init(args=["x", "--ros-args", "-p", f"bag:={tmp_path / 'bag'}", "-p", "topics:=episode_status"],
               domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        recorder = Recorder()
        executor = SingleThreadedExecutor()
        executor.add_node(recorder.node)
        publisher = probe.node.create_publisher(
            type(convert.episode_status_to_msg(convert.EpisodeStatusData("t", 0))), "episode_status", 10)
        deadline = time.monotonic() + 30
        while publisher.get_subscription_count() < 1 or recorder.node.count_publishers("/episode_status") < 1:
            assert time.monotonic() < deadline
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        for i in range(20):
            publisher.publish(convert.episode_status_to_msg(convert.EpisodeStatusData("t", i)))
        deadline = time.monotonic() + 10
        while recorder.ledger.topics["/episode_status"].get(UNKNOWN) is None or \
                recorder.ledger.topics["/episode_status"][UNKNOWN].received < 20:
            assert time.monotonic() < deadline
            executor.spin_once(timeout_sec=0.05)
        recorder.close()
        recorder.node.destroy_node()
    finally:
        rclpy.try_shutdown()
        probe.close()
    count = read_losses(tmp_path / "bag").topics["/episode_status"][UNKNOWN]
    assert (count.received, count.lost, count.first_sequence, count.last_sequence) == (20, 0, 1, 20)
