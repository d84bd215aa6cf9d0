"""What the nodes accept on their input topics: limits checked before any allocation.

A message's own bytes are allocated by the middleware when it arrives; these limits bound everything a node does
with it beyond that (decoding, aligning a plan, building a planner, re-making a task from its seed) and everything it
keeps. An input beyond a limit is a rejection: logged with the reason and counted (planner_status and episode_status
rejected_messages, video_node's log line), and the node goes on with the next message. Rates are bounded by the
subscriptions' queue depths (gvpwm_ros.ros.qos: a burst beyond a depth is dropped by the middleware, never queued
without bound), and what a node keeps per input (stamp pairs, answered stamps, pending plans) is bounded in count.

| Limit | Value | Where |
|---|---|---|
| task horizon T | 1 .. `max_horizon` (parameter, 1000) | video_node, planner_node |
| task frameskip | 1 .. 50 (``MAX_FRAMESKIP``) | video_node, planner_node |
| image side | the node's `resolution` (else 1 .. 4096, ``MAX_IMAGE_SIDE``); data = height x step bytes | all |
| video plan | 2 .. T x k + 1 frames, stride 1 .. T x k, (frames - 1) x stride = T x k (k: frameskip) | planner |
| proprioception | the env's dimension (``PROPRIO_DIM``), finite, abs <= `max_proprio_abs` (parameter, 1e4) | planner |
| action command | num_actions 1 .. 50, action_dim 1 .. 8, num_actions x action_dim values, finite | sim_node |
| start_state, layout | at most 64 values each, finite | video_node, planner_node |
| task_id, env, source | at most 256 characters | all |
"""

from __future__ import annotations

import numpy as np

MAX_HORIZON = 1000
"""Default of the max_horizon parameter: the largest task horizon T (model steps) a node serves. A seed task of
T = 1000 takes video_node about 10 s to re-make on a loaded core; the shipped task sets have T <= 80."""
MAX_FRAMESKIP = 50
"""The largest task frameskip (env steps per model step); the shipped tasks use 5."""
MAX_IMAGE_SIDE = 4096
"""The largest image height or width, pixels, where a node has no expected resolution."""
MAX_PROPRIO_ABS = 1e4
"""Default of planner_node's max_proprio_abs: the largest absolute proprioceptive value, env units (Push-T: agent
position 0..512 arena units and velocity within +-5e3 units/s; Wall: dot position 0..65 pixels)."""
PROPRIO_DIM = {"pusht": 4, "wall": 2}
"""The length of each env's proprioception (its observation space's proprio Box)."""
MAX_PROPRIO_VALUES = 16
"""The most proprioceptive values any message may have, before the env is known."""
MAX_ACTION_DIM = 8
MAX_STATE_VALUES = 64
MAX_TEXT_CHARS = 256
MAX_REASON_CHARS = 300
"""Rejection reasons are cut to this length in the log and in the status messages."""
UINT32_MAX = 2**32 - 1


def clip_text(text: str, limit: int = MAX_REASON_CHARS) -> str:
    """``text`` cut to ``limit`` characters (with a note of how much was cut)."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text) - limit} more characters)"


def check_text(value: str, name: str) -> None:
    if len(value) > MAX_TEXT_CHARS:
        raise ValueError(f"{name} has {len(value)} characters, at most {MAX_TEXT_CHARS} are accepted")


def check_task_size(horizon: int, frameskip: int, max_horizon: int = MAX_HORIZON) -> None:
    """ValueError unless 1 <= horizon <= max_horizon and 1 <= frameskip <= MAX_FRAMESKIP."""
    if not 1 <= horizon <= max_horizon:
        raise ValueError(f"horizon {horizon} is outside 1..{max_horizon} (parameter max_horizon)")
    if not 1 <= frameskip <= MAX_FRAMESKIP:
        raise ValueError(f"frameskip {frameskip} is outside 1..{MAX_FRAMESKIP}")


def check_plan_size(num_frames: int, stride: int, horizon: int, frameskip: int) -> None:
    """A video plan's frame count and stride against its task, before its frames are decoded: it must span the task
    start to goal exactly, (num_frames - 1) x stride = T x frameskip, with 2 <= num_frames <= T x frameskip + 1
    (stride >= 1) and stride <= T x frameskip (so nothing beyond the task's own size is ever allocated)."""
    need = horizon * frameskip
    if not 2 <= num_frames <= need + 1:
        raise ValueError(f"video plan has {num_frames} frames; a plan for T={horizon} x frameskip {frameskip} has "
                         f"2..{need + 1} (start and goal at least, one per env step at most)")
    if not 1 <= stride <= need:
        raise ValueError(f"video plan frame_stride {stride} is outside 1..T x frameskip = {need} env steps")
    if (num_frames - 1) * stride != need:
        raise ValueError(f"{num_frames} frames {stride} env steps apart span {(num_frames - 1) * stride} env steps; "
                         f"the task needs exactly T x frameskip = {need}")


def check_proprio(values: np.ndarray, env: str | None = None, max_abs: float = MAX_PROPRIO_ABS) -> None:
    """ValueError unless ``values`` has the env's proprio dimension (any 1..MAX_PROPRIO_VALUES when env is None),
    is finite and within +-max_abs."""
    n = len(values)
    if env is not None and n != PROPRIO_DIM[env]:
        raise ValueError(f"proprioception has {n} values, {env} has {PROPRIO_DIM[env]}")
    if not 1 <= n <= MAX_PROPRIO_VALUES:
        raise ValueError(f"proprioception has {n} values, expected 1..{MAX_PROPRIO_VALUES}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"proprioception contains NaN or inf: {clip_text(values, 120)}")
    if np.max(np.abs(values)) > max_abs:
        raise ValueError(f"proprioception value {float(np.max(np.abs(values))):.6g} exceeds max_proprio_abs "
                         f"{max_abs:g} in absolute value")
