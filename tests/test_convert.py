"""numpy <-> message conversion: round trips and every rejection (gvpwm_ros.ros.convert)."""

from __future__ import annotations

import array
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time

from gvpwm_ros.ros import convert


def _rgb(h=8, w=6, seed=0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


# --- images ---------------------------------------------------------------------


def test_image_round_trip_is_zero_copy():
    rgb = _rgb()
    msg = convert.image_to_msg(rgb, stamp=Time(sec=3, nanosec=4), frame_id="cam")
    assert (msg.height, msg.width, msg.step, msg.encoding) == (8, 6, 18, "rgb8")
    assert isinstance(msg.data, array.array) and msg.header.frame_id == "cam" and msg.header.stamp.sec == 3
    back = convert.msg_to_image(msg, expected_size=None)
    np.testing.assert_array_equal(back, rgb)
    assert np.shares_memory(back, np.frombuffer(msg.data, np.uint8))


def test_bgr8_and_padded_rows_are_converted():
    rgb = _rgb(4, 4)
    msg = convert.image_to_msg(rgb)
    padded = np.zeros((4, 4 * 3 + 4), np.uint8)
    padded[:, :12] = rgb[..., ::-1].reshape(4, 12)
    msg.encoding, msg.step, msg.data = "bgr8", 16, array.array("B", padded.tobytes())
    np.testing.assert_array_equal(convert.msg_to_image(msg, expected_size=4), rgb)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((4, 4, 3), np.float32), "must be uint8"),
        (np.zeros((4, 4), np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((4, 4, 4), np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((0, 4, 3), np.uint8), r"shape \(H, W, 3\)"),
        ([[[0, 0, 0]]], "numpy array"),
    ],
)
def test_image_to_msg_rejects(bad, match):
    with pytest.raises(ValueError, match=match):
        convert.image_to_msg(bad)


def _broken(**changes):
    msg = convert.image_to_msg(_rgb(4, 4))
    for name, value in changes.items():
        setattr(msg, name, value)
    return msg


@pytest.mark.parametrize(
    "msg, expected_size, match",
    [
        (_broken(encoding="mono8"), None, "rgb8 or bgr8"),
        (_broken(step=11), None, "less than width"),
        (_broken(data=array.array("B", bytes(47))), None, "47 bytes"),
        (_broken(height=0), None, "empty"),
        (convert.image_to_msg(_rgb(4, 4)), 8, "must be 8x8"),
    ],
)
def test_msg_to_image_rejects(msg, expected_size, match):
    with pytest.raises(ValueError, match=match):
        convert.msg_to_image(msg, expected_size)


# --- video plans ----------------------------------------------------------------


def test_video_plan_round_trip():
    frames = np.stack([_rgb(seed=i) for i in range(5)])
    msg = convert.video_plan_to_msg(frames, frame_stride=5, source="oracle", task_id="t1", stamp=Time(sec=1))
    assert len(msg.frames) == 5 and msg.header.stamp.sec == 1
    back, stride, source, task_id = convert.msg_to_video_plan(msg)
    np.testing.assert_array_equal(back, frames)
    assert (stride, source, task_id) == (5, "oracle", "t1")


def test_video_plan_rejects_bad_input():
    frames = np.stack([_rgb(seed=i) for i in range(2)])
    with pytest.raises(ValueError, match="N >= 1"):
        convert.video_plan_to_msg(frames[:0], 1, "file", "t")
    with pytest.raises(ValueError, match=r"\(N, H, W, 3\)"):
        convert.video_plan_to_msg(frames[0], 1, "file", "t")
    with pytest.raises(ValueError, match="frame_stride"):
        convert.video_plan_to_msg(frames, 0, "file", "t")

    msg = convert.video_plan_to_msg(frames, 1, "file", "t")
    msg.frames = []
    with pytest.raises(ValueError, match="no frames"):
        convert.msg_to_video_plan(msg)

    msg = convert.video_plan_to_msg(frames, 1, "file", "t")
    msg.frames = [msg.frames[0], convert.image_to_msg(_rgb(4, 4))]
    with pytest.raises(ValueError, match="differ in size"):
        convert.msg_to_video_plan(msg)

    msg = convert.video_plan_to_msg(frames, 1, "file", "t")
    with pytest.raises(ValueError, match="frame 0: image must be 4x4"):
        convert.msg_to_video_plan(msg, expected_size=4)
    msg.frame_stride = 0
    with pytest.raises(ValueError, match="frame_stride"):
        convert.msg_to_video_plan(msg)


# --- actions --------------------------------------------------------------------


def test_action_round_trip():
    actions = np.array([[0.5, -1.0], [2.0, 3.25], [0.0, 1.0]])
    msg = convert.action_to_msg(actions, step_index=np.int64(2), task_id="t", observation_stamp=Time(sec=9))
    assert (msg.num_actions, msg.action_dim, msg.step_index, msg.observation_stamp.sec) == (3, 2, 2, 9)
    back = convert.msg_to_action(msg)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, actions)


@pytest.mark.parametrize(
    "actions, match",
    [
        (np.array([[0.0, math.nan]]), "NaN or inf"),
        (np.array([[1e39, 0.0]]), "overflow float32"),
        (np.zeros(4), r"\(num_actions, action_dim\)"),
        (np.zeros((0, 2)), r"\(num_actions, action_dim\)"),
    ],
)
def test_action_to_msg_rejects(actions, match):
    with pytest.raises(ValueError, match=match):
        convert.action_to_msg(actions, 0, "t", Time())


def test_msg_to_action_rejects():
    msg = convert.action_to_msg(np.zeros((2, 2)), 0, "t", Time())
    msg.actions = array.array("f", [0.0, 1.0, math.inf, 2.0])
    with pytest.raises(ValueError, match="NaN or inf"):
        convert.msg_to_action(msg)
    msg.actions = array.array("f", [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="3 values, expected"):
        convert.msg_to_action(msg)
    msg.num_actions = 0
    with pytest.raises(ValueError, match="both must be > 0"):
        convert.msg_to_action(msg)


# --- tasks and status -----------------------------------------------------------


def test_task_round_trip_with_and_without_optional_fields():
    full = convert.TaskData("t", "wall", 5, 5, _rgb(4, 4), start_state=np.array([1.0, 2.0]), layout=np.array([0.5]))
    back = convert.msg_to_task(convert.task_to_msg(full), expected_size=4)
    np.testing.assert_array_equal(back.goal_image, full.goal_image)
    np.testing.assert_array_equal(back.start_state, [1.0, 2.0])
    np.testing.assert_array_equal(back.layout, [0.5])
    assert (back.task_id, back.env, back.horizon, back.frameskip) == ("t", "wall", 5, 5)

    bare = convert.msg_to_task(convert.task_to_msg(convert.TaskData("u", "pusht", 5, 5, _rgb(4, 4))))
    assert bare.start_state is None and bare.layout is None


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"env": "maze"}, "env must be one of"),
        ({"horizon": 0}, "horizon and frameskip"),
        ({"task_id": ""}, "task_id must not be empty"),
        ({"start_state": np.array([math.nan])}, "start_state contains NaN"),
        ({"layout": np.zeros((2, 2))}, "layout must be a 1-D vector"),
    ],
)
def test_task_rejects(changes, match):
    fields = dict(task_id="t", env="pusht", horizon=5, frameskip=5, goal_image=_rgb(4, 4)) | changes
    with pytest.raises(ValueError, match=match):
        convert.task_to_msg(convert.TaskData(**fields))


def test_msg_to_task_rejects_a_bad_goal_image():
    msg = convert.task_to_msg(convert.TaskData("t", "pusht", 5, 5, _rgb(4, 4)))
    with pytest.raises(ValueError, match="goal_image: image must be 8x8"):
        convert.msg_to_task(msg, expected_size=8)
    msg.env = "maze"
    with pytest.raises(ValueError, match="env must be one of"):
        convert.msg_to_task(msg)


def test_status_round_trips_and_rejects_nan():
    planner = convert.PlannerStatusData("t", 3, "gvpwm", cost_total=np.float32(1.5), iterations=np.int64(7))
    assert convert.msg_to_planner_status(convert.planner_status_to_msg(planner)) == convert.PlannerStatusData(
        "t", 3, "gvpwm", cost_total=1.5, iterations=7
    )
    episode = convert.EpisodeStatusData("t", 4, done=True, success=False, coverage=0.5)
    assert convert.msg_to_episode_status(convert.episode_status_to_msg(episode)) == episode
    with pytest.raises(ValueError, match="cost_video is nan"):
        convert.planner_status_to_msg(convert.PlannerStatusData("t", 0, "cem", cost_video=math.nan))


def test_time_helpers():
    stamp = convert.ns_to_time(12_000_000_345)
    assert (stamp.sec, stamp.nanosec) == (12, 345)
    assert convert.time_to_ns(stamp) == 12_000_000_345
