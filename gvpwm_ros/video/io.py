"""Importing externally generated video plans and exporting what a generator needs.

Import (`read_video`, `load_video_plan`): a video file that OpenCV's FFmpeg backend reads (.mp4, .avi, .mov, .mkv,
.webm), an .npz or .npy holding one frame array (N, H, W, 3) (uint8, or float on the 0..255 scale), or a folder of
PNG frames taken in natural sort order (frame2.png before frame10.png). Frames are RGB. `load_video_plan` crops each
frame to its centre square and resizes it to the model's resolution (`align.crop_from_aspect`), then aligns it in
time (`align.temporal_align`); by default the video is taken to span the task from start to goal, whatever its frame
count, so its stride is T * frameskip / (N - 1) env steps.

Export: `write_video` writes frames as .mp4 (fourcc mp4v), .avi (MJPG) or a folder of PNGs, for viewing or for
video-to-video tools; `export_generator_inputs` writes the start and goal observations padded to the generator's
aspect ratio (`align.pad_to_aspect`), the two images a first-last-frame generator (Wan2.1-FLF2V) is conditioned on.
The pip wheel opencv-python-headless 5.1 here writes mp4v (MPEG-4 Part 2) but not H.264 (avc1); where a build lacks
mp4v too, write .avi (MJPG) or PNGs instead. Both video codecs are lossy: re-imported pixels differ by a few levels.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from gvpwm_ros.video.align import WHITE, Color, check_frames, crop_from_aspect, pad_to_aspect, stride_for, \
    temporal_align
from gvpwm_ros.video.sources import VideoPlan

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
ARRAY_SUFFIXES = (".npz", ".npy")
FOURCC = {".mp4": "mp4v", ".avi": "MJPG"}


def _natural_key(path: Path) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _read_capture(path: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: OpenCV cannot open this video (unreadable file or unsupported codec)")
    frames = []
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            frames.append(bgr[..., ::-1])
    finally:
        cap.release()
    if not frames:
        raise ValueError(f"{path}: the video has zero readable frames")
    return np.ascontiguousarray(np.stack(frames))


def _read_array(path: Path) -> np.ndarray:
    try:
        loaded = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises several types for a damaged archive
        raise ValueError(f"{path}: not a readable numpy file ({exc})") from exc
    if isinstance(loaded, np.ndarray):
        return loaded
    with loaded as z:
        if len(z.files) == 1:
            return z[z.files[0]]
        if "frames" in z.files:
            return z["frames"]
        raise ValueError(f"{path}: holds arrays {z.files}; expected one array or one named 'frames'")


def _read_pngs(folder: Path) -> np.ndarray:
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() == ".png"), key=_natural_key)
    if not files:
        raise ValueError(f"{folder}: the folder holds no .png frames")
    frames = []
    for f in files:
        bgr = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"{f}: not a readable PNG image")
        frames.append(bgr[..., ::-1])
    if len({fr.shape for fr in frames}) != 1:
        raise ValueError(f"{folder}: the PNG frames differ in size")
    return np.ascontiguousarray(np.stack(frames))


def read_video(path: str | Path) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB frames from a video file, an .npz/.npy array or a folder of PNGs."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"video plan {path} not found")
    if path.is_dir():
        frames = _read_pngs(path)
    elif path.suffix.lower() in ARRAY_SUFFIXES:
        frames = _read_array(path)
    elif path.suffix.lower() in VIDEO_SUFFIXES:
        frames = _read_capture(path)
    else:
        raise ValueError(f"{path}: unknown video plan format {path.suffix!r}; expected a folder of PNGs or one of "
                         f"{', '.join(VIDEO_SUFFIXES + ARRAY_SUFFIXES)}")
    return check_frames(frames, what=str(path))


def load_video_plan(path: str | Path, horizon: int, frameskip: int = 5, resolution: int = 64,
                    frame_stride: float | None = None, task_id: str = "") -> VideoPlan:
    """Import a generated video as a plan: crop to the square, resize, align to the frame skip.

    `frame_stride` (env steps between the video's frames) defaults to the stride at which the video spans the
    whole horizon, start to goal, as a first-last-frame generator makes it."""
    path = Path(path)
    frames = read_video(path)
    if len(frames) < 2:
        raise ValueError(f"{path}: a video plan needs at least 2 frames (start and goal), got {len(frames)}")
    square = crop_from_aspect(frames, resolution)
    stride = stride_for(len(frames), horizon, frameskip) if frame_stride is None else float(frame_stride)
    aligned = temporal_align(square, stride, frameskip, horizon)
    return VideoPlan(aligned, square, stride, frameskip, f"file:{path.name}", None, 0, task_id)


def write_video(frames: np.ndarray, path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames as .mp4 (mp4v), .avi (MJPG), or PNGs frame_00000.png... into a folder (no suffix)."""
    frames = check_frames(frames)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == "":
        path.mkdir(parents=True, exist_ok=True)
        for i, frame in enumerate(frames):
            if not cv2.imwrite(str(path / f"frame_{i:05d}.png"), frame[..., ::-1]):
                raise ValueError(f"{path}: could not write PNG frame {i}")
        return path
    if suffix not in FOURCC:
        raise ValueError(f"{path}: write .mp4, .avi or a folder (no suffix) of PNGs, not {suffix!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*FOURCC[suffix]), float(fps), (w, h))
    if not writer.isOpened():
        raise ValueError(f"{path}: this OpenCV build cannot encode {FOURCC[suffix]} {suffix}; "
                         "write .avi (MJPG) or a folder of PNGs instead")
    try:
        for frame in frames:
            writer.write(np.ascontiguousarray(frame[..., ::-1]))
    finally:
        writer.release()
    return path


def export_generator_inputs(start: np.ndarray, goal: np.ndarray, out_dir: str | Path, aspect: float = 16 / 9,
                            size: tuple[int, int] | None = (1280, 720), color: Color = WHITE) -> dict[str, Path]:
    """Write first_frame.png and last_frame.png: the start and goal observations padded to the generator's aspect."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, frame in (("first_frame", start), ("last_frame", goal)):
        padded = pad_to_aspect(np.asarray(frame), aspect, color, size)
        paths[name] = out_dir / f"{name}.png"
        if not cv2.imwrite(str(paths[name]), padded[..., ::-1]):
            raise ValueError(f"{paths[name]}: could not write the PNG")
    return paths


CONTROL_HZ = 10.0  # env steps per second in both simulators: raw frames play back in real time


def export_plan(plan: VideoPlan, out_dir: str | Path, video: str = "plan.mp4", aspect: float = 16 / 9,
                size: tuple[int, int] | None = (1280, 720), color: Color = WHITE) -> dict[str, Path]:
    """Write a plan for a generator user: its raw frames as a video in real time, and the padded start and goal."""
    out_dir = Path(out_dir)
    paths = export_generator_inputs(plan.raw_frames[0], plan.raw_frames[-1], out_dir, aspect, size, color)
    paths["video"] = write_video(plan.raw_frames, out_dir / video, fps=CONTROL_HZ / plan.frame_stride)
    return paths
