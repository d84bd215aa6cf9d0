"""Importing externally generated video plans and exporting what a generator needs.

Import (`read_video`, `load_video_plan`): a video file that OpenCV's FFmpeg backend reads (.mp4, .avi, .mov, .mkv,
.webm), an .npz or .npy holding one frame array (N, H, W, 3) (uint8, or float on the 0..255 scale), or a folder of
PNG frames taken in natural sort order (frame2.png before frame10.png). Frames are RGB. `load_video_plan` crops each
frame to its centre square and resizes it to the model's resolution (`align.crop_from_aspect`), then aligns it in
time (`align.temporal_align`); by default the video is taken to span the task from start to goal, whatever its frame
count, so its stride is T * frameskip / (N - 1) env steps.

Export: `write_video` writes frames as .mp4 (H.264), .avi (MJPG) or a folder of PNGs, for viewing or for
video-to-video tools; `export_generator_inputs` writes the start and goal observations padded to the generator's
aspect ratio (`align.pad_to_aspect`), the two images a first-last-frame generator (Wan2.1-FLF2V) is conditioned on.
An .mp4 is H.264 (libx264, High profile, yuv420p, tagged BT.601 limited range, the index at the front:
`+faststart`), written through PyAV, whose wheel carries FFmpeg with x264: browsers and code-hosting pages play it.
4:2:0 chroma needs even sides, so an odd height or width is padded by repeating the last row or column.
`video_info` reads back a file's codec, pixel format, size, frame count and rate. Both video codecs are lossy:
re-imported pixels differ by a few levels.
"""

from __future__ import annotations

import re
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from gvpwm_ros.video.align import WHITE, Color, check_frames, crop_from_aspect, pad_to_aspect, stride_for, \
    temporal_align
from gvpwm_ros.video.sources import VideoPlan

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
ARRAY_SUFFIXES = (".npz", ".npy")
FOURCC = {".avi": "MJPG"}  # written by OpenCV; .mp4 goes through PyAV as H.264
WRITE_SUFFIXES = (".mp4", ".avi")
H264_CRF = 18  # x264 constant-rate factor: visually lossless for these flat renders, small files
BT601 = 6  # AVCOL_SPC/PRI/TRC_SMPTE170M: the matrix swscale converts RGB with, written into the stream's VUI
TV_RANGE = 1  # AVCOL_RANGE_MPEG (16..235)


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
    """Write RGB frames as .mp4 (H.264, yuv420p, even sides, +faststart), .avi (MJPG), or PNGs
    frame_00000.png... into a folder (no suffix)."""
    frames = check_frames(frames)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == "":
        path.mkdir(parents=True, exist_ok=True)
        for i, frame in enumerate(frames):
            if not cv2.imwrite(str(path / f"frame_{i:05d}.png"), frame[..., ::-1]):
                raise ValueError(f"{path}: could not write PNG frame {i}")
        return path
    if suffix not in WRITE_SUFFIXES:
        raise ValueError(f"{path}: write .mp4, .avi or a folder (no suffix) of PNGs, not {suffix!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{path}: fps must be a positive number, got {fps}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".mp4":
        return _write_h264(frames, path, fps)
    h, w = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*FOURCC[suffix]), float(fps), (w, h))
    if not writer.isOpened():
        raise ValueError(f"{path}: this OpenCV build cannot encode {FOURCC[suffix]} {suffix}; "
                         "write .mp4 or a folder of PNGs instead")
    try:
        for frame in frames:
            writer.write(np.ascontiguousarray(frame[..., ::-1]))
    finally:
        writer.release()
    return path


def even_sides(frames: np.ndarray) -> np.ndarray:
    """(N, H, W, 3) frames padded to even H and W by repeating the last row / column (4:2:0 chroma needs them)."""
    h, w = frames.shape[1:3]
    if h % 2 == 0 and w % 2 == 0:
        return frames
    return np.pad(frames, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def _write_h264(frames: np.ndarray, path: Path, fps: float) -> Path:
    import av

    frames = even_sides(np.ascontiguousarray(frames, dtype=np.uint8))
    h, w = frames.shape[1:3]
    try:
        with av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"}) as container:
            stream = container.add_stream("libx264", rate=Fraction(float(fps)).limit_denominator(1001))
            stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
            stream.options = {"crf": str(H264_CRF)}
            context = stream.codec_context
            context.colorspace = context.color_primaries = context.color_trc = BT601
            context.color_range = TV_RANGE
            for frame in frames:
                container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
            container.mux(stream.encode())  # flush the encoder's delayed frames
    except av.error.FFmpegError as exc:
        path.unlink(missing_ok=True)
        raise ValueError(f"{path}: could not encode H.264 ({exc})") from exc
    return path


def video_info(path: str | Path) -> dict:
    """What a video file holds, read with PyAV: its first video stream's codec, pixel format, width, height,
    frames (decoded, counted) and frame rate (frames per second)."""
    import av

    path = Path(path)
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise ValueError(f"{path}: the file holds no video stream")
            stream = container.streams.video[0]
            context = stream.codec_context
            info = {"codec": context.name, "pix_fmt": context.pix_fmt, "width": context.width,
                    "height": context.height, "fps": float(stream.average_rate or 0), "format": container.format.name}
            info["frames"] = sum(1 for _ in container.decode(stream))
    except av.error.FFmpegError as exc:
        raise ValueError(f"{path}: not a readable video ({exc})") from exc
    return info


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
