"""Shared fixtures. The project is pip-installed (-e) in .venv, so no sys.path edits."""

from __future__ import annotations

import os

import pytest

from gvpwm_ros.ros.environment import free_domain_id, ros_environment


@pytest.fixture
def ros_env(tmp_path) -> dict[str, str]:
    """Environment for the ROS child processes of one test.

    A copy of os.environ with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a ROS_DOMAIN_ID
    of its own (tests never share a graph) and ROS_LOG_DIR under the test's tmp_path.
    Pass it as ``env=`` to subprocess; the test process itself does not init rclpy.
    """
    base = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "ros_logs"))
    return ros_environment(free_domain_id(), base=base)
