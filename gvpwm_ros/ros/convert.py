"""numpy <-> message conversion for the gvpwm_ros node graph, with validation.

Every ``msg_to_*`` function checks what arrived and raises ``ValueError`` with a message
saying what is wrong and what was expected; nodes count and report those rejections
(PlannerStatus.rejected_messages). Sizes are checked against gvpwm_ros.ros.limits before anything is
allocated (a frame count before the frames are decoded, a length before the values are read). Images are rgb8
``(H, W, 3) uint8`` arrays; message arrays are filled from buffers (never Python lists) and read back zero-copy
where possible.
"""

from __future__ import annotations

import array
import dataclasses
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from gvpwm_msgs.msg import ActionCommand, EpisodeStatus, PlannerStatus, Proprioception, Task, VideoPlan
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from gvpwm_ros.ros import limits

ENVS = ("pusht", "wall")


# --- helpers -------------------------------------------------------------------


def _header(stamp: Time | None, frame_id: str = "") -> Header:
    return Header(stamp=stamp if stamp is not None else Time(), frame_id=frame_id)


def _array(typecode: str, values: np.ndarray) -> array.array:
    """An ``array.array`` filled from a contiguous numpy buffer (one copy, no Python loop)."""
    values = np.ascontiguousarray(values)
    out = array.array(typecode)
    assert values.dtype.itemsize == out.itemsize, (values.dtype, typecode)
    out.frombytes(values.view(np.uint8).data)  # frombytes takes only a byte-format buffer
    return out


def _finite_vector(values, name: str) -> np.ndarray:
    vector = np.asarray(values, dtype=np.float64)
    if vector.ndim != 1:
        raise ValueError(f"{name} must be a 1-D vector, got shape {vector.shape}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} contains NaN or inf: {vector}")
    return vector


def _check_rgb(rgb: np.ndarray, name: str = "image") -> None:
    if not isinstance(rgb, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(rgb).__name__}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{name} must be uint8 (0..255), got {rgb.dtype}; convert with (x * 255).astype(np.uint8)")
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ValueError(f"{name} must have shape (H, W, 3) with H, W > 0, got {rgb.shape}")


def time_to_ns(stamp: Time) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_time(nanoseconds: int) -> Time:
    """A ``builtin_interfaces/Time`` from nanoseconds (e.g. ``time.time_ns()``)."""
    sec, nanosec = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


# --- images --------------------------------------------------------------------


def image_to_msg(rgb: np.ndarray, stamp: Time | None = None, frame_id: str = "camera") -> Image:
    """An rgb8 ``sensor_msgs/Image`` from an ``(H, W, 3) uint8`` array."""
    _check_rgb(rgb)
    height, width, _ = rgb.shape
    return Image(
        header=_header(stamp, frame_id),
        height=height,
        width=width,
        encoding="rgb8",
        is_bigendian=0,
        step=width * 3,
        data=_array("B", rgb),
    )


def msg_to_image(msg: Image, expected_size: int | None = None) -> np.ndarray:
    """The ``(H, W, 3) uint8`` RGB array of an rgb8 or bgr8 image.

    Zero-copy for rgb8 without row padding (the array views the message's buffer).
    ``expected_size``: if given, the image must be ``expected_size`` x ``expected_size``.
    """
    if msg.encoding not in ("rgb8", "bgr8"):
        raise ValueError(f"image encoding must be rgb8 or bgr8, got {msg.encoding!r}")
    height, width, step = msg.height, msg.width, msg.step
    if height == 0 or width == 0:
        raise ValueError(f"image is empty ({height}x{width})")
    if expected_size is not None and (height, width) != (expected_size, expected_size):
        raise ValueError(f"image must be {expected_size}x{expected_size}, got {height}x{width} (HxW)")
    if height > limits.MAX_IMAGE_SIDE or width > limits.MAX_IMAGE_SIDE:
        raise ValueError(f"image is {height}x{width} (HxW); at most {limits.MAX_IMAGE_SIDE} pixels a side are accepted")
    if step < width * 3:
        raise ValueError(f"image step {step} is less than width*3 = {width * 3} bytes")
    if len(msg.data) != step * height:
        raise ValueError(f"image data has {len(msg.data)} bytes, expected step*height = {step * height}")
    rows = np.frombuffer(msg.data, dtype=np.uint8).reshape(height, step)
    rgb = rows[:, : width * 3].reshape(height, width, 3)
    return rgb[..., ::-1] if msg.encoding == "bgr8" else rgb


# --- proprioception ------------------------------------------------------------------


def proprio_to_msg(values: np.ndarray, task_id: str, step_index: int, stamp: Time | None = None,
                   frame_id: str = "world") -> Proprioception:
    """A Proprioception message; ``stamp`` must be the stamp of the observation image it belongs to."""
    vector = _finite_vector(values, "proprioception")
    if len(vector) == 0:
        raise ValueError("proprioception must have at least one value")
    if step_index < 0:
        raise ValueError(f"step_index must be >= 0, got {step_index}")
    return Proprioception(header=_header(stamp, frame_id), task_id=task_id, step_index=int(step_index),
                          values=_array("d", vector))


def msg_to_proprio(msg: Proprioception, expected_dim: int | None = None, env: str | None = None,
                   max_abs: float = limits.MAX_PROPRIO_ABS) -> np.ndarray:
    """The ``(P,) float64`` proprioceptive vector of a Proprioception message, checked finite and within
    ``max_abs``; ``env``: it must have that env's dimension (limits.PROPRIO_DIM)."""
    n = len(msg.values)
    if n == 0:
        raise ValueError(f"proprioception for step {msg.step_index} has no values")
    if expected_dim is not None and n != expected_dim:
        raise ValueError(f"proprioception must have {expected_dim} values, got {n}")
    if n > limits.MAX_PROPRIO_VALUES:  # before reading them
        raise ValueError(f"proprioception for step {msg.step_index} has {n} values, expected "
                         f"1..{limits.MAX_PROPRIO_VALUES}")
    values = np.frombuffer(msg.values, dtype=np.float64)
    try:
        limits.check_proprio(values, env, max_abs)
    except ValueError as exc:
        raise ValueError(f"step {msg.step_index}: {exc}") from None
    return values


# --- video plans -----------------------------------------------------------------


def video_plan_to_msg(
    frames: np.ndarray, frame_stride: int, source: str, task_id: str, stamp: Time | None = None
) -> VideoPlan:
    """A VideoPlan from ``(N, H, W, 3) uint8`` frames (start first, goal last)."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or len(frames) == 0:
        raise ValueError(f"video plan frames must have shape (N, H, W, 3) with N >= 1, got {frames.shape}")
    if frame_stride < 1:
        raise ValueError(f"frame_stride must be >= 1 env step, got {frame_stride}")
    _check_rgb(frames[0], "video plan frame")
    return VideoPlan(
        header=_header(stamp, "camera"),
        task_id=task_id,
        source=source,
        frame_stride=int(frame_stride),
        frames=[image_to_msg(frame, stamp) for frame in frames],
    )


def msg_to_video_plan(msg: VideoPlan, expected_size: int | None = None, horizon: int | None = None,
                      frameskip: int | None = None) -> tuple[np.ndarray, int, str, str]:
    """``(frames (N, H, W, 3) uint8, frame_stride, source, task_id)`` of a VideoPlan. With ``horizon`` and
    ``frameskip`` (its task's) the frame count and stride are checked against them (limits.check_plan_size) before
    any frame is decoded."""
    limits.check_text(msg.task_id, "video plan task_id")
    limits.check_text(msg.source, "video plan source")
    if len(msg.frames) == 0:
        raise ValueError(f"video plan for task {msg.task_id!r} has no frames")
    if msg.frame_stride < 1:
        raise ValueError(f"video plan frame_stride must be >= 1 env step, got {msg.frame_stride}")
    if horizon is not None and frameskip is not None:
        limits.check_plan_size(len(msg.frames), msg.frame_stride, horizon, frameskip)
    frames = []
    for index, frame_msg in enumerate(msg.frames):
        try:
            frame = msg_to_image(frame_msg, expected_size)
        except ValueError as exc:
            raise ValueError(f"video plan frame {index}: {exc}") from None
        if frames and frame.shape != frames[0].shape:
            raise ValueError(f"video plan frames differ in size: frame 0 is {frames[0].shape}, frame {index} is {frame.shape}")
        frames.append(frame)
    return np.stack(frames), msg.frame_stride, msg.source, msg.task_id


# --- actions ---------------------------------------------------------------------


def action_to_msg(
    actions: np.ndarray, step_index: int, task_id: str, observation_stamp: Time, stamp: Time | None = None
) -> ActionCommand:
    """An ActionCommand from an ``(n, d)`` chunk of raw env actions."""
    with np.errstate(over="ignore"):  # overflow to inf is reported below
        chunk = np.asarray(actions, dtype=np.float32)
    if chunk.ndim != 2 or chunk.shape[0] == 0 or chunk.shape[1] == 0:
        raise ValueError(f"actions must have shape (num_actions, action_dim) with both > 0, got {chunk.shape}")
    if not np.all(np.isfinite(chunk)):
        raise ValueError(f"actions contain NaN or inf (or overflow float32) at step {step_index}")
    if step_index < 0:
        raise ValueError(f"step_index must be >= 0, got {step_index}")
    return ActionCommand(
        header=_header(stamp),
        observation_stamp=observation_stamp,
        task_id=task_id,
        step_index=int(step_index),
        action_dim=chunk.shape[1],
        num_actions=chunk.shape[0],
        actions=_array("f", chunk),
    )


def msg_to_action(msg: ActionCommand) -> np.ndarray:
    """The ``(num_actions, action_dim) float32`` actions of an ActionCommand."""
    n, d = msg.num_actions, msg.action_dim
    if n == 0 or d == 0:
        raise ValueError(f"action command has num_actions={n}, action_dim={d}; both must be > 0")
    if n > limits.MAX_FRAMESKIP or d > limits.MAX_ACTION_DIM:
        raise ValueError(f"action command has num_actions={n}, action_dim={d}; at most {limits.MAX_FRAMESKIP} and "
                         f"{limits.MAX_ACTION_DIM} are accepted")
    limits.check_text(msg.task_id, "action command task_id")
    if len(msg.actions) != n * d:
        raise ValueError(f"action command has {len(msg.actions)} values, expected num_actions*action_dim = {n}*{d}")
    chunk = np.frombuffer(msg.actions, dtype=np.float32).reshape(n, d)
    if not np.all(np.isfinite(chunk)):
        raise ValueError(f"action command for step {msg.step_index} contains NaN or inf")
    return chunk


# --- tasks -----------------------------------------------------------------------


@dataclass
class TaskData:
    """The content of a gvpwm_msgs/Task as numpy values (see msg_defs/msg/Task.msg)."""

    task_id: str
    env: str  # "pusht" | "wall"
    horizon: int  # T, world-model steps
    frameskip: int  # env steps per world-model step
    goal_image: np.ndarray  # (H, W, 3) uint8
    start_state: np.ndarray | None = None  # the env's full state vector, if given
    layout: np.ndarray | None = None  # Wall's wall/door layout, if given


def task_to_msg(task: TaskData, stamp: Time | None = None) -> Task:
    _check_task(task.task_id, task.env, task.horizon, task.frameskip)
    return Task(
        header=_header(stamp),
        task_id=task.task_id,
        env=task.env,
        horizon=int(task.horizon),
        frameskip=int(task.frameskip),
        goal_image=image_to_msg(task.goal_image, stamp),
        start_state=_array("d", _finite_vector([] if task.start_state is None else task.start_state, "start_state")),
        layout=_array("d", _finite_vector([] if task.layout is None else task.layout, "layout")),
    )


def msg_to_task(msg: Task, expected_size: int | None = None, max_horizon: int = limits.MAX_HORIZON) -> TaskData:
    """The TaskData of a Task message; its sizes are checked (limits) before anything else is read."""
    limits.check_text(msg.task_id, "task_id")
    limits.check_text(msg.env, "env")
    _check_task(msg.task_id, msg.env, msg.horizon, msg.frameskip)
    try:
        limits.check_task_size(msg.horizon, msg.frameskip, max_horizon)
    except ValueError as exc:
        raise ValueError(f"task {msg.task_id!r}: {exc}") from None
    for name in ("start_state", "layout"):
        if len(getattr(msg, name)) > limits.MAX_STATE_VALUES:
            raise ValueError(f"task {msg.task_id!r}: {name} has {len(getattr(msg, name))} values, at most "
                             f"{limits.MAX_STATE_VALUES} are accepted")
    try:
        goal = msg_to_image(msg.goal_image, expected_size)
    except ValueError as exc:
        raise ValueError(f"task {msg.task_id!r} goal_image: {exc}") from None
    start_state = _finite_vector(msg.start_state, "start_state")
    layout = _finite_vector(msg.layout, "layout")
    return TaskData(
        task_id=msg.task_id,
        env=msg.env,
        horizon=msg.horizon,
        frameskip=msg.frameskip,
        goal_image=goal,
        start_state=start_state if len(start_state) else None,
        layout=layout if len(layout) else None,
    )


def _check_task(task_id: str, env: str, horizon: int, frameskip: int) -> None:
    if not task_id:
        raise ValueError("task_id must not be empty")
    if env not in ENVS:
        raise ValueError(f"task {task_id!r}: env must be one of {ENVS}, got {env!r}")
    if horizon < 1 or frameskip < 1:
        raise ValueError(f"task {task_id!r}: horizon and frameskip must be >= 1, got {horizon} and {frameskip}")


# --- status ----------------------------------------------------------------------


@dataclass
class PlannerStatusData:
    """The content of a gvpwm_msgs/PlannerStatus (see msg_defs/msg/PlannerStatus.msg)."""

    task_id: str
    step_index: int
    method: str
    cost_total: float = 0.0
    cost_video: float = 0.0
    cost_goal: float = 0.0
    cost_action: float = 0.0
    dynamics_violation: float = 0.0
    solve_time_s: float = 0.0
    iterations: int = 0
    rejected_messages: int = 0
    last_rejection: str = ""
    solved: bool = True  # False: a counters-only status (an input was rejected), no solve


@dataclass
class EpisodeStatusData:
    """The content of a gvpwm_msgs/EpisodeStatus (see msg_defs/msg/EpisodeStatus.msg)."""

    task_id: str
    step_index: int
    done: bool = False
    success: bool = False
    position_error: float = 0.0
    angle_error_rad: float = 0.0
    coverage: float = 0.0
    rejected_messages: int = 0
    last_rejection: str = ""
    stale_commands: int = 0
    held_actions: int = 0


def planner_status_to_msg(status: PlannerStatusData, stamp: Time | None = None) -> PlannerStatus:
    return PlannerStatus(header=_header(stamp), **_plain_fields(status))


def msg_to_planner_status(msg: PlannerStatus) -> PlannerStatusData:
    return _read_fields(msg, PlannerStatusData)


def episode_status_to_msg(status: EpisodeStatusData, stamp: Time | None = None) -> EpisodeStatus:
    return EpisodeStatus(header=_header(stamp), **_plain_fields(status))


def msg_to_episode_status(msg: EpisodeStatus) -> EpisodeStatusData:
    return _read_fields(msg, EpisodeStatusData)


_COERCE = {"str": str, "int": int, "float": float, "bool": bool}


def _plain_fields(status) -> dict:
    """The dataclass's fields as plain Python values (numpy scalars converted), checked finite."""
    values = {}
    for f in dataclasses.fields(status):
        value = _COERCE[f.type](getattr(status, f.name))
        if isinstance(value, float) and not np.isfinite(value):
            raise ValueError(f"{type(status).__name__}.{f.name} is {value}; status values must be finite")
        values[f.name] = value
    return values


def _read_fields(msg, cls):
    return cls(**{f.name: getattr(msg, f.name) for f in dataclasses.fields(cls)})
