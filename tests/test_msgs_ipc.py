"""Each gvpwm_msgs message crosses from one OS process to another over ROS 2.

Publisher and receiver are separate ``sys.executable`` processes (tests/ros_helpers/)
with LOCALHOST discovery and a fresh ROS_DOMAIN_ID (the ``ros_env`` fixture); the
receiver prints what arrived and the test compares it, field by field, with the sample.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from ros_helpers.messages import SAMPLES, sample, to_plain

HELPERS = Path(__file__).parent / "ros_helpers"
RECEIVE_TIMEOUT_S = 20.0


def _topic(kind: str) -> str:
    return f"/gvpwm_test_{uuid.uuid4().hex[:8]}/{kind.lower()}"


def _start_publisher(kind: str, topic: str, env: dict, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(HELPERS / "publish.py"), kind, topic, *extra],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _receive(kind: str, topic: str, env: dict) -> dict:
    result = subprocess.run(
        [sys.executable, str(HELPERS / "receive.py"), kind, topic, "--timeout", str(RECEIVE_TIMEOUT_S)],
        env=env, capture_output=True, text=True, timeout=RECEIVE_TIMEOUT_S + 20,
    )
    assert result.returncode == 0, f"receiver exited {result.returncode}:\n{result.stderr}"
    return json.loads(result.stdout.strip().splitlines()[-1])


def _stop(publisher: subprocess.Popen) -> int:
    """SIGINT, as a user's Ctrl-C; the publisher must exit 0 on it."""
    publisher.send_signal(signal.SIGINT)
    try:
        publisher.wait(timeout=10)
    except subprocess.TimeoutExpired:
        publisher.kill()
        publisher.wait()
        pytest.fail("publisher did not exit within 10 s of SIGINT")
    return publisher.returncode


@pytest.mark.parametrize("kind", list(SAMPLES))
def test_message_arrives_in_another_process(kind, ros_env):
    topic = _topic(kind)
    publisher = _start_publisher(kind, topic, ros_env)
    try:
        received = _receive(kind, topic, ros_env)
    finally:
        returncode = _stop(publisher)
    assert returncode == 0, publisher.stderr.read()

    assert received["task_id"] == f"task-{kind}"
    assert received["header"]["stamp"] == {"sec": 12, "nanosec": 345}
    assert received == to_plain(sample(kind))


def test_latched_task_reaches_a_late_subscriber(ros_env):
    """A Task published once, before the subscriber exists, still arrives (LATCHED QoS)."""
    topic = _topic("Task")
    publisher = _start_publisher("Task", topic, ros_env, "--once")
    try:
        assert publisher.stdout.readline().strip() == "published", publisher.stderr.read()
        received = _receive("Task", topic, ros_env)
    finally:
        _stop(publisher)
    assert received == to_plain(sample("Task"))


RACE = """
import sys
import rclpy
from rclpy.context import Context
from gvpwm_ros.ros.node import try_shutdown


def racing(self):  # try_shutdown's ok() check passes, then rclpy's SIGINT thread shuts the context down first
    handle = self._Context__context
    assert handle.ok()
    handle.shutdown()
    handle.shutdown()  # try_shutdown's own shutdown, as rclpy makes it: rcl says it was already called


Context.try_shutdown = racing
rclpy.init()
(try_shutdown if sys.argv[1] == "ours" else rclpy.try_shutdown)()
print("clean", rclpy.ok())
"""


def test_shutdown_tolerates_the_sigint_handler_winning_the_race(ros_env):
    """Seen once: a node stopped by SIGINT exited 1 with "rcl_shutdown already called". The race, replayed with
    rclpy's real context, fails plain rclpy.try_shutdown and leaves gvpwm_ros.ros.node.try_shutdown clean."""
    run = [subprocess.run([sys.executable, "-c", RACE, who], env=ros_env, capture_output=True, text=True, timeout=60)
           for who in ("rclpy", "ours")]
    assert run[0].returncode != 0 and "rcl_shutdown already called" in run[0].stderr
    assert run[1].returncode == 0 and run[1].stdout.strip() == "clean False", run[1].stderr
