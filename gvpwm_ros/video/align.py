"""Spatial and temporal alignment of a video plan to the world model (paper, Appendix C).

Temporal: a plan's frames are `frame_stride` env steps apart (1 for the oracle's env-step frames; a generator's
stride is whatever its frame count makes it), the world model's frames `frameskip` env steps apart. Model frame j
sits at env step j * frameskip. When the stride divides the frame skip, frame j is the plan frame at that env step
(pure subsampling: the pixels are the plan's own). Otherwise the plan is interpolated linearly in time: frame j is
the pixel blend (1 - w) * f[i] + w * f[i + 1] of the two plan frames around env step j * frameskip, with
i = floor(j * frameskip / stride) and w its fractional part, rounded half up to uint8. A blend of two frames is a
blurred frame, not a moved one (there is no optical flow here); the paper interpolates the generator's latents.

Spatial: the generator wants 16:9 frames (Wan2.1 at 1280 x 720) and the world model square ones. The square start
and goal observations are padded symmetrically to the generator's aspect ratio before generation, and generated
frames are cropped back to their centre square and resized to the model's resolution before encoding.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

Color = tuple[int, int, int]
WHITE: Color = (255, 255, 255)  # both simulators draw on a white background


def check_frames(frames: np.ndarray, what: str = "video plan") -> np.ndarray:
    """Validate frames (N, H, W, 3), uint8 or float on the 0..255 scale; return them as uint8.

    Float input is accepted because generators and blends produce it; NaN, inf or values outside [0, 255] are
    refused rather than clipped, since they mean the producer went wrong, not that the plan is dim or bright."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"{what} must be frames (N, H, W, 3), got shape {frames.shape}")
    if len(frames) == 0:
        raise ValueError(f"{what} is empty: it has no frames")
    if frames.dtype == np.uint8:
        return frames
    if not np.issubdtype(frames.dtype, np.floating):
        raise ValueError(f"{what} must be uint8 or float (0..255) frames, got dtype {frames.dtype}")
    if not np.all(np.isfinite(frames)):
        raise ValueError(f"{what} holds NaN or inf pixel values")
    if frames.min() < 0.0 or frames.max() > 255.0:
        raise ValueError(f"{what} float pixels must lie in [0, 255], got [{frames.min():.3g}, {frames.max():.3g}] "
                         "(scale [0, 1] frames by 255 first)")
    return np.floor(frames.astype(np.float64) + 0.5).astype(np.uint8)


def stride_for(num_frames: int, horizon: int, frameskip: int = 5) -> float:
    """Env steps between frames for a plan of `num_frames` that spans the horizon start to goal (a generated video)."""
    if num_frames < 2:
        raise ValueError(f"a video plan needs at least 2 frames (start and goal), got {num_frames}")
    if horizon < 1 or frameskip < 1:
        raise ValueError(f"horizon and frameskip must be positive, got {horizon} and {frameskip}")
    return horizon * frameskip / (num_frames - 1)


def temporal_align(frames: np.ndarray, frame_stride: float, frameskip: int, horizon: int) -> np.ndarray:
    """(N, H, W, 3) plan frames `frame_stride` env steps apart -> (horizon + 1, H, W, 3) uint8 at the frame skip.

    The plan must reach env step horizon * frameskip; frames beyond it are not used (a plan that ends at the goal
    with a different frame count should be given `stride_for(N, horizon, frameskip)`)."""
    frames = check_frames(frames)
    if not (np.isfinite(frame_stride) and frame_stride > 0):
        raise ValueError(f"frame_stride must be a positive number of env steps, got {frame_stride}")
    if frameskip < 1 or horizon < 1:
        raise ValueError(f"frameskip and horizon must be positive, got {frameskip} and {horizon}")
    span = (len(frames) - 1) * frame_stride  # env steps the plan covers
    need = horizon * frameskip
    if span < need - 1e-9:
        raise ValueError(f"too few frames: {len(frames)} frames {frame_stride:g} env steps apart span {span:g} env "
                         f"steps, the horizon needs {need} (T={horizon} x frameskip {frameskip})")
    ratio = frameskip / frame_stride  # plan frames per model step
    if abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1:
        return frames[:: int(round(ratio))][: horizon + 1].copy()
    out = np.empty((horizon + 1, *frames.shape[1:]), dtype=np.uint8)
    for j in range(horizon + 1):
        pos = j * ratio
        i = min(int(math.floor(pos + 1e-9)), len(frames) - 1)
        w = pos - i
        if w < 1e-9 or i + 1 >= len(frames):  # on a plan frame: its own pixels
            out[j] = frames[i]
        else:
            blend = (1.0 - w) * frames[i].astype(np.float64) + w * frames[i + 1].astype(np.float64)
            out[j] = np.floor(blend + 0.5).astype(np.uint8)
    return out


def _check_image(frame: np.ndarray) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.ndim not in (3, 4) or frame.shape[-1] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected a uint8 frame (H, W, 3) or frames (N, H, W, 3), got {frame.shape} {frame.dtype}")
    if frame.shape[-3] == 0 or frame.shape[-2] == 0:
        raise ValueError(f"frame has no pixels: shape {frame.shape}")
    return frame


def _resize(frame: np.ndarray, width: int, height: int) -> np.ndarray:
    """One frame or a stack; area averaging to shrink (no aliasing), bilinear to grow."""
    if frame.shape[-2] == width and frame.shape[-3] == height:
        return frame.copy()
    shrink = width < frame.shape[-2] or height < frame.shape[-3]
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    if frame.ndim == 3:
        return cv2.resize(frame, (width, height), interpolation=interp)
    return np.stack([cv2.resize(f, (width, height), interpolation=interp) for f in frame])


def pad_to_aspect(frame: np.ndarray, aspect: float = 16 / 9, color: Color = WHITE,
                  size: tuple[int, int] | None = None) -> np.ndarray:
    """Pad a square observation symmetrically to `aspect` (width / height), then optionally resize to `size`.

    `size` is (width, height), e.g. (1280, 720) for Wan2.1-FLF2V 720p. A 720 x 720 frame padded to 16:9 is
    1280 x 720 already; a 224 x 224 one becomes 398 x 224 (the padded width is rounded to whole pixels). The colour
    is the simulators' white background by default, so the padding reads as more empty floor to the generator."""
    frame = _check_image(frame)
    if not (np.isfinite(aspect) and aspect > 0):
        raise ValueError(f"aspect must be a positive width / height ratio, got {aspect}")
    h, w = frame.shape[-3], frame.shape[-2]
    if h != w:
        raise ValueError(f"pad_to_aspect expects a square observation, got {w} x {h}")
    width, height = (max(w, int(round(h * aspect))), h) if aspect >= 1 else (w, max(h, int(round(w / aspect))))
    left, top = (width - w) // 2, (height - h) // 2
    out = np.empty((*frame.shape[:-3], height, width, 3), dtype=np.uint8)
    out[...] = np.asarray(color, dtype=np.uint8)
    out[..., top:top + h, left:left + w, :] = frame
    if size is not None:
        out = _resize(out, int(size[0]), int(size[1]))
    return out


def crop_from_aspect(frame: np.ndarray, out_size: int) -> np.ndarray:
    """Crop a generated frame (or stack) to its centre square and resize it to out_size x out_size.

    The centre square is where `pad_to_aspect` put the observation (same offsets), so cropping a padded frame
    without a resize in between gives the observation back exactly."""
    frame = _check_image(frame)
    if out_size < 1:
        raise ValueError(f"out_size must be a positive number of pixels, got {out_size}")
    h, w = frame.shape[-3], frame.shape[-2]
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    square = frame[..., top:top + side, left:left + side, :]
    return _resize(np.ascontiguousarray(square), out_size, out_size)
