"""The ROS environment helpers (gvpwm_ros.ros.environment); no ROS process is started."""

from __future__ import annotations

import os

import pytest

from gvpwm_ros.ros import environment


def test_ros_environment_sets_localhost_domain_and_log_dir(tmp_path):
    base = {"PATH": "/bin", "ROS_LOCALHOST_ONLY": "1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "ROS_LOG_DIR": str(tmp_path / "logs")}
    env = environment.ros_environment(42, base=base)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] == "42"
    assert env["ROS_LOG_DIR"] == str(tmp_path / "logs") and (tmp_path / "logs").is_dir()
    assert "ROS_LOCALHOST_ONLY" not in env and env["PATH"] == "/bin"
    assert base["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"  # the base is not modified


def test_ros_environment_picks_a_fresh_domain_and_a_default_log_dir():
    env = environment.ros_environment(base={"ROS_DOMAIN_ID": "0"})
    assert int(env["ROS_DOMAIN_ID"]) in environment.DOMAIN_ID_RANGE
    assert env["ROS_LOG_DIR"] == str(environment.default_log_dir())
    with pytest.raises(ValueError, match="0..101"):
        environment.ros_environment(150)


def test_free_domain_ids_do_not_repeat_within_a_process():
    ids = [environment.free_domain_id() for _ in range(len(environment.DOMAIN_ID_RANGE))]
    assert sorted(ids) == list(environment.DOMAIN_ID_RANGE)


def test_apply_to_current_process_keeps_a_launcher_domain(monkeypatch, tmp_path):
    monkeypatch.setenv("ROS_DOMAIN_ID", "17")
    monkeypatch.setenv("ROS_LOCALHOST_ONLY", "1")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path))
    assert environment.apply_to_current_process() == 17
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_LOCALHOST_ONLY" not in os.environ
    assert environment.apply_to_current_process(23) == 23 and os.environ["ROS_DOMAIN_ID"] == "23"
