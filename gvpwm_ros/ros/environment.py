"""Environment variables for ROS 2 processes of this project.

Every ROS process here runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (traffic
off loopback is not allowed), its own ``ROS_DOMAIN_ID`` (runs must not hear each other)
and a ``ROS_LOG_DIR`` (rcl logging needs one, or ``HOME``). This module imports no ROS
code, so launchers and tests can use it freely.
"""

from __future__ import annotations

import itertools
import os
import random
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

# Domain ids 0..101 are safe with Fast DDS's port mapping on Linux; 0 is everyone's
# default, so runs here use 1..100.
DOMAIN_ID_RANGE = range(1, 101)

# A per-process random permutation of the range (seeded from os.urandom, redrawn in
# forked children): ids do not repeat within a process until all 100 are used, and
# two processes start from unrelated points.
def _new_cycle() -> itertools.cycle:
    return itertools.cycle(random.Random().sample(DOMAIN_ID_RANGE, len(DOMAIN_ID_RANGE)))


_domain_ids = _new_cycle()


def _reseed_after_fork() -> None:
    global _domain_ids
    _domain_ids = _new_cycle()


os.register_at_fork(after_in_child=_reseed_after_fork)


def free_domain_id() -> int:
    """A ROS domain id in 1..100 unlikely to be in use by another run on this machine."""
    return next(_domain_ids)


def default_log_dir() -> Path:
    """Where ROS logs go when ROS_LOG_DIR is unset: a per-user folder under the temp dir."""
    return Path(tempfile.gettempdir()) / f"gvpwm_ros-logs-{os.getuid()}"


DISCOVERY_RANGES = ("LOCALHOST", "SUBNET")


def ros_environment(domain_id: int | None = None, base: Mapping[str, str] | None = None, discovery: str = "LOCALHOST",
                    static_peers: str = "") -> dict[str, str]:
    """An environment for a child ROS process: a copy of ``base`` (default ``os.environ``) with

    - ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (``ROS_LOCALHOST_ONLY``, deprecated, removed), or ``SUBNET`` for a
      graph across hosts, with ``ROS_STATIC_PEERS`` (the other hosts' addresses, ``;``-separated: unicast
      discovery where multicast does not reach them; empty: none);
    - ``ROS_DOMAIN_ID`` set to ``domain_id``, or to a fresh ``free_domain_id()`` when None
      (never inherited: pass the parent's id explicitly to share a graph with it);
    - ``ROS_LOG_DIR`` kept when ``base`` has it, else ``default_log_dir()``.
    """
    if domain_id is None:
        domain_id = free_domain_id()
    if not 0 <= domain_id <= 101:
        raise ValueError(f"ROS domain id must be in 0..101 (Fast DDS on Linux), got {domain_id}")
    if discovery not in DISCOVERY_RANGES:
        raise ValueError(f"discovery must be one of {', '.join(DISCOVERY_RANGES)}, got {discovery!r}")
    env = dict(os.environ if base is None else base)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    if static_peers:
        env["ROS_STATIC_PEERS"] = static_peers
    else:
        env.pop("ROS_STATIC_PEERS", None)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    if not env.get("ROS_LOG_DIR"):
        env["ROS_LOG_DIR"] = str(default_log_dir())
    Path(env["ROS_LOG_DIR"]).mkdir(parents=True, exist_ok=True)
    return env


def apply_to_current_process(domain_id: int | None = None) -> int:
    """Set this process's ``os.environ`` as ``ros_environment`` would; returns the domain id.

    Call it before ``rclpy.init()``: rcl reads these variables when the context is made.
    With ``domain_id=None`` a ``ROS_DOMAIN_ID`` already in the environment is kept (a
    launcher chose it for this process), else a fresh one is picked.
    """
    rclpy = sys.modules.get("rclpy")
    if rclpy is not None and rclpy.ok():
        raise RuntimeError("apply_to_current_process() must run before rclpy.init()")
    if domain_id is None and os.environ.get("ROS_DOMAIN_ID", "").strip().isdigit():
        domain_id = int(os.environ["ROS_DOMAIN_ID"])
    os.environ.update(ros_environment(domain_id, base=os.environ))
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    return int(os.environ["ROS_DOMAIN_ID"])
