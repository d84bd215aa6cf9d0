"""Importing generated videos (MP4, NPZ, PNG folders) as plans, exporting the generator's inputs, and writing
browser-playable MP4 (H.264, yuv420p, +faststart)."""

import cv2
import numpy as np
import pytest

from gvpwm_ros.video.align import crop_from_aspect, pad_to_aspect
from gvpwm_ros.video.io import export_generator_inputs, export_plan, load_video_plan, read_video, video_info, \
    write_video
from gvpwm_ros.video.sources import VideoPlan


def moving_square(n: int = 11, size: int = 64) -> np.ndarray:
    """n frames of a coloured square sliding right on white: smooth enough for lossy codecs."""
    frames = np.full((n, size, size, 3), 255, np.uint8)
    for i in range(n):
        x = 8 + 3 * i
        frames[i, 20:44, x:x + 16] = (200, 60, 40)
    return frames


def test_npz_import_subsamples_to_the_frameskip(tmp_path):
    frames = moving_square(11)
    np.savez(tmp_path / "plan.npz", frames=frames)
    plan = load_video_plan(tmp_path / "plan.npz", horizon=2, frameskip=5, resolution=64)
    assert isinstance(plan, VideoPlan) and plan.frame_stride == 1.0 and plan.source == "file:plan.npz"
    assert np.array_equal(plan.frames, frames[::5])
    # A 16:9 generated video is cropped back to the observation exactly (no resize at the same side).
    np.save(tmp_path / "wide.npy", pad_to_aspect(frames))
    assert np.array_equal(load_video_plan(tmp_path / "wide.npy", horizon=2).frames, frames[::5])


def test_generated_video_is_stretched_over_the_horizon(tmp_path):
    np.savez(tmp_path / "gen.npz", moving_square(9))  # 9 frames over T = 4: stride 20 / 8 = 2.5 env steps
    plan = load_video_plan(tmp_path / "gen.npz", horizon=4, frameskip=5, resolution=32)
    assert plan.frames.shape == (5, 32, 32, 3) and plan.frame_stride == 2.5
    assert np.array_equal(plan.frames[-1], crop_from_aspect(moving_square(9)[-1], 32))


def test_png_folder_round_trip_in_natural_order(tmp_path):
    frames = moving_square(11)
    write_video(frames, tmp_path / "pngs")
    assert np.array_equal(read_video(tmp_path / "pngs"), frames)
    odd = tmp_path / "odd"
    odd.mkdir()
    for i in (2, 10, 1):  # natural order 1, 2, 10 (lexical would be 1, 10, 2)
        cv2.imwrite(str(odd / f"f{i}.png"), np.full((8, 8, 3), i, np.uint8))
    assert read_video(odd)[:, 0, 0, 0].tolist() == [1, 2, 10]


def test_video_file_round_trip(tmp_path):
    frames = moving_square(11)
    path = write_video(frames, tmp_path / "plan.mp4", fps=10)
    info = video_info(path)  # browser-playable: H.264 in yuv420p, the index before the data (+faststart)
    assert (info["codec"], info["pix_fmt"], info["width"], info["height"], info["frames"]) == ("h264", "yuv420p", 64,
                                                                                              64, 11)
    assert info["fps"] == pytest.approx(10.0)
    data = path.read_bytes()
    assert data[4:8] == b"ftyp" and 0 < data.index(b"moov") < data.index(b"mdat")
    back = read_video(path)
    assert back.shape == frames.shape
    assert np.abs(back.astype(int) - frames).mean() < 8.0  # lossy codec: a few levels off
    plan = load_video_plan(path, horizon=2, frameskip=5)
    assert np.abs(plan.frames.astype(int) - frames[::5]).mean() < 8.0
    avi = write_video(frames, tmp_path / "plan.avi", fps=10)  # MJPG through OpenCV, still readable
    assert np.abs(read_video(avi).astype(int) - frames).mean() < 8.0


def test_mp4_pads_odd_sides_and_keeps_fractional_rates(tmp_path):
    frames = moving_square(7)[:, :63, :61]  # 4:2:0 chroma needs even sides: padded by the last row and column
    path = write_video(frames, tmp_path / "odd.mp4", fps=10 / 3)
    info = video_info(path)
    assert (info["codec"], info["pix_fmt"], info["width"], info["height"], info["frames"]) == ("h264", "yuv420p", 62,
                                                                                              64, 7)
    assert info["fps"] == pytest.approx(10 / 3)
    back = read_video(path)
    assert back.shape == (7, 64, 62, 3) and np.abs(back[:, :63, :61].astype(int) - frames).mean() < 8.0
    assert np.abs(back[:, 63].astype(int) - back[:, 62]).mean() < 8.0  # the repeated last row
    with pytest.raises(ValueError, match="fps must be a positive number"):
        write_video(frames, tmp_path / "zero.mp4", fps=0)


def test_export_generator_inputs_and_plan(tmp_path):
    start, goal = moving_square(2)
    paths = export_generator_inputs(start, goal, tmp_path / "gen")
    first = cv2.imread(str(paths["first_frame"]))[..., ::-1]
    assert first.shape == (720, 1280, 3)
    assert np.abs(crop_from_aspect(first, 64).astype(int) - start).mean() < 3.0
    plan = VideoPlan(moving_square(11)[::5], moving_square(11), 1.0, 5, "oracle")
    out = export_plan(plan, tmp_path / "export")
    assert set(out) == {"first_frame", "last_frame", "video"} and len(read_video(out["video"])) == 11
    assert out["video"].name == "plan.mp4" and video_info(out["video"])["codec"] == "h264"


def test_bad_inputs_raise_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.mp4"):
        read_video(tmp_path / "nope.mp4")
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 10)
    with pytest.raises(ValueError, match="junk.mp4"):
        read_video(tmp_path / "junk.mp4")
    (tmp_path / "junk.npz").write_bytes(b"PK garbage")
    with pytest.raises(ValueError, match="junk.npz: not a readable numpy file"):
        read_video(tmp_path / "junk.npz")
    np.savez(tmp_path / "empty.npz", frames=np.zeros((0, 8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="empty"):
        read_video(tmp_path / "empty.npz")
    np.savez(tmp_path / "two.npz", a=np.zeros(1), b=np.zeros(1))
    with pytest.raises(ValueError, match="'frames'"):
        read_video(tmp_path / "two.npz")
    (tmp_path / "none").mkdir()
    with pytest.raises(ValueError, match="no .png frames"):
        read_video(tmp_path / "none")
    (tmp_path / "plan.gif").write_bytes(b"GIF")
    with pytest.raises(ValueError, match="unknown video plan format"):
        read_video(tmp_path / "plan.gif")
    np.savez(tmp_path / "one.npz", frames=moving_square(1))
    with pytest.raises(ValueError, match="at least 2 frames"):
        load_video_plan(tmp_path / "one.npz", horizon=2)
    with pytest.raises(ValueError, match="write .mp4, .avi"):
        write_video(moving_square(2), tmp_path / "x.gif")
    with pytest.raises(ValueError, match="junk.mp4: not a readable video"):
        video_info(tmp_path / "junk.mp4")
