"""Deterministic sample messages of each gvpwm_msgs type, and a plain (JSON-able) view of messages.

Imported by the publisher/receiver helper scripts and by the tests (which compare what
arrived with ``to_plain(sample(kind))``). Float values are exactly representable in
float32 so that they survive the wire unchanged.
"""

from __future__ import annotations

import array
import hashlib

import numpy as np
from builtin_interfaces.msg import Time

from gvpwm_ros.ros import convert

STAMP = Time(sec=12, nanosec=345)


def _image(seed: int, size: int = 64) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)


def _task():
    task = convert.TaskData(
        task_id="task-Task", env="wall", horizon=5, frameskip=5, goal_image=_image(1),
        start_state=np.array([1.5, -2.25, 0.0, 3.0]), layout=np.array([0.25, 0.75]),
    )
    return convert.task_to_msg(task, STAMP)


def _video_plan():
    frames = np.stack([_image(10 + i, size=96) for i in range(6)])
    return convert.video_plan_to_msg(frames, frame_stride=5, source="oracle", task_id="task-VideoPlan", stamp=STAMP)


def _action_command():
    actions = np.array([[0.5, -1.25], [2.0, 3.5], [-0.125, 8.0]])
    return convert.action_to_msg(actions, step_index=3, task_id="task-ActionCommand",
                                 observation_stamp=Time(sec=11, nanosec=999), stamp=STAMP)


def _proprioception():
    return convert.proprio_to_msg(np.array([256.5, 100.25, -3.0, 0.125]), task_id="task-Proprioception",
                                  step_index=2, stamp=STAMP)


def _planner_status():
    status = convert.PlannerStatusData(
        task_id="task-PlannerStatus", step_index=4, method="gvpwm", cost_total=1.5, cost_video=0.75,
        cost_goal=0.5, cost_action=0.25, dynamics_violation=0.0625, solve_time_s=2.5, iterations=300,
        rejected_messages=2, last_rejection="task_id 'other' is not the current task",
    )
    return convert.planner_status_to_msg(status, STAMP)


def _episode_status():
    status = convert.EpisodeStatusData(
        task_id="task-EpisodeStatus", step_index=7, done=True, success=True,
        position_error=3.25, angle_error_rad=0.125, coverage=0.96875,
    )
    return convert.episode_status_to_msg(status, STAMP)


# kind -> (builder, name of the QoS profile in gvpwm_ros.ros.qos the node graph uses for it)
SAMPLES = {
    "Task": (_task, "LATCHED"),
    "VideoPlan": (_video_plan, "LATCHED"),
    "ActionCommand": (_action_command, "COMMAND"),
    "Proprioception": (_proprioception, "OBSERVATION"),
    "PlannerStatus": (_planner_status, "STATUS"),
    "EpisodeStatus": (_episode_status, "STATUS"),
}


def sample(kind: str):
    return SAMPLES[kind][0]()


def qos_name(kind: str) -> str:
    return SAMPLES[kind][1]


def to_plain(value):
    """Messages as dicts, arrays as lists; byte arrays longer than 64 as {len, sha256}."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, bytes) or (isinstance(value, array.array) and value.typecode == "B"):
        raw = bytes(value)
        if len(raw) > 64:
            return {"len": len(raw), "sha256": hashlib.sha256(raw).hexdigest()}
        return list(raw)
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        return [to_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
