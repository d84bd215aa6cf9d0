"""Temporal alignment to the frame skip, spatial alignment to the generator's aspect ratio, and motion blur MB-k."""

import numpy as np
import pytest

from gvpwm_ros.video.align import crop_from_aspect, pad_to_aspect, stride_for, temporal_align
from gvpwm_ros.video.blur import motion_blur


def ramp(n: int, step: int = 10, size: int = 4) -> np.ndarray:
    """Frames of constants 0, step, 2 * step, ... (uint8)."""
    return (np.arange(n)[:, None, None, None] * step * np.ones((1, size, size, 3))).astype(np.uint8)


def values(frames: np.ndarray) -> list[int]:
    assert (frames == frames[:, :1, :1, :1]).all()  # constant frames
    return frames[:, 0, 0, 0].tolist()


def test_subsample_when_the_stride_divides_the_frameskip():
    frames = ramp(21)
    assert values(temporal_align(frames, 1, 5, 4)) == [0, 50, 100, 150, 200]
    assert values(temporal_align(frames[::5], 5, 5, 4)) == [0, 50, 100, 150, 200]
    assert values(temporal_align(frames, 1, 5, 2)) == [0, 50, 100]  # frames past the horizon are not used


def test_interpolate_linearly_otherwise():
    # Frame i at env step 3i has value 10i; model frame j sits at env step 5j: 10 * 5j / 3, rounded half up.
    assert values(temporal_align(ramp(11), 3, 5, 6)) == [0, 17, 33, 50, 67, 83, 100]
    # A coarser plan than the model (stride 10): blends halfway between its frames.
    assert values(temporal_align(ramp(3, step=100), 10, 5, 4)) == [0, 50, 100, 150, 200]
    # A generated video of 81 frames spanning T = 25 (stride 125 / 80 env steps) gives T + 1 frames ending on its last.
    video = ramp(81, step=3)
    out = temporal_align(video, stride_for(81, 25, 5), 5, 25)
    assert out.shape == (26, 4, 4, 3) and values(out)[0] == 0 and values(out)[-1] == 240


def test_float_plans_are_accepted_and_rounded():
    frames = ramp(6).astype(np.float32) + 0.5
    assert values(temporal_align(frames, 1, 5, 1)) == [1, 51]


@pytest.mark.parametrize("frames, match", [
    (np.zeros((0, 4, 4, 3), np.uint8), "empty"),
    (np.full((6, 4, 4, 3), np.nan, np.float32), "NaN"),
    (np.zeros((6, 4, 4, 3), np.int64), "dtype"),
    (np.zeros((6, 4, 4), np.uint8), "shape"),
    (np.full((6, 4, 4, 3), 300.0), r"\[0, 255\]"),
    (np.zeros((5, 4, 4, 3), np.uint8), "too few frames"),
])
def test_bad_plans_raise(frames, match):
    with pytest.raises(ValueError, match=match):
        temporal_align(frames, 1, 5, 1)


def test_bad_stride_raises():
    with pytest.raises(ValueError, match="frame_stride"):
        temporal_align(ramp(6), 0, 5, 1)


def test_pad_and_crop_round_trip():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    padded = pad_to_aspect(frame, 16 / 9, color=(255, 255, 255))
    assert padded.shape == (64, 114, 3)  # 64 * 16 / 9 = 113.8 -> 114: 25 columns each side
    assert (padded[:, :25] == 255).all() and (padded[:, -25:] == 255).all()
    assert np.array_equal(crop_from_aspect(padded, 64), frame)
    assert pad_to_aspect(np.zeros((720, 720, 3), np.uint8)).shape == (720, 1280, 3)  # Wan2.1 720p exactly
    # Stacks of frames go through as well.
    stack = np.stack([frame, frame[::-1]])
    assert np.array_equal(crop_from_aspect(pad_to_aspect(stack), 64), stack)


def test_pad_resize_crop_round_trip_is_close():
    frame = np.zeros((64, 64, 3), np.uint8)
    frame[16:48, 16:48] = (200, 100, 50)  # a smooth-edged square: resizing blurs only its edges
    gen = pad_to_aspect(frame, size=(1280, 720))
    assert gen.shape == (720, 1280, 3)
    back = crop_from_aspect(gen, 64)
    assert np.abs(back.astype(int) - frame).mean() < 3.0


def test_pad_needs_a_square_uint8_frame():
    with pytest.raises(ValueError, match="square"):
        pad_to_aspect(np.zeros((64, 80, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        crop_from_aspect(np.zeros((64, 80, 3), np.float32), 64)


def test_motion_blur_averages_a_centred_window():
    frames = ramp(12)  # 0, 10, ..., 110
    # k = 3 averages i-1..i+1: a ramp is unchanged in the interior; the ends are kept sharp.
    assert values(motion_blur(frames, 3)) == list(range(0, 120, 10))
    # Without kept ends, frame 0 averages frames 0..1 and the last frame 10..11.
    assert values(motion_blur(frames, 3, keep_endpoints=False))[:2] == [5, 10]
    assert values(motion_blur(frames, 3, keep_endpoints=False))[-1] == 105
    # k = 10 averages i-4..i+5: 10 i + 5 where the window fits (i = 4, 5, 6), cut at the ends
    # (frame 1: frames 0..6 -> 30; frame 10: frames 6..11 -> 85).
    assert values(motion_blur(frames, 10)) == [0, 30, 35, 40, 45, 55, 65, 70, 75, 80, 85, 110]
    # An impulse spreads over the window: 30 / 3 and 30 / 5.
    impulse = np.zeros((11, 2, 2, 3), np.uint8)
    impulse[5] = 30
    assert values(motion_blur(impulse, 3)) == [0, 0, 0, 0, 10, 10, 10, 0, 0, 0, 0]
    assert values(motion_blur(impulse, 5)) == [0, 0, 0, 6, 6, 6, 6, 6, 0, 0, 0]
    assert np.array_equal(motion_blur(frames, 1), frames)
    with pytest.raises(ValueError, match="at least 1"):
        motion_blur(frames, 0)
