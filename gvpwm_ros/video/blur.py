"""Motion blur MB-k (paper, Section 4.3): temporal averaging of k consecutive env-step frames.

The paper blurs expert videos "by temporally averaging consecutive frames over sliding windows of size 3, 5, and
10". Here the window is centred and slides over the env-step frames (stride 1), before the plan is subsampled to
the model's frame skip, so a model frame mixes what happened around its own time step, with no lag:

    blurred[i] = mean(frames[max(0, i - (k - 1) // 2) : min(N, i + k // 2 + 1)])

k = 3 averages i-1..i+1, k = 5 averages i-2..i+2, k = 10 averages i-4..i+5 (an even window has one more frame
after i than before). Near the ends the window is cut to the frames that exist. The mean is taken in float64 and
rounded half up to uint8. The first and last frames are kept sharp by default: they are the start and goal
observations, which a first-last-frame conditioned generator (and the planner's goal image) fix exactly.
"""

from __future__ import annotations

import numpy as np

from gvpwm_ros.video.align import check_frames


def blur_window(i: int, k: int, n: int) -> tuple[int, int]:
    """[lo, hi) of the env-step frames averaged into blurred frame i (of n frames) at window size k."""
    return max(0, i - (k - 1) // 2), min(n, i + k // 2 + 1)


def motion_blur(frames: np.ndarray, k: int, keep_endpoints: bool = True) -> np.ndarray:
    """(N, H, W, 3) env-step frames -> (N, H, W, 3) uint8 blurred with a centred window of k frames (MB-k)."""
    frames = check_frames(frames)
    if k < 1:
        raise ValueError(f"motion blur window k must be at least 1 frame, got {k}")
    n = len(frames)
    # A running int64 sum over the window (both ends only move forward): exact, and one frame of memory.
    acc = np.zeros(frames.shape[1:], np.int64)
    lo = hi = 0
    out = np.empty_like(frames)
    for i in range(n):
        new_lo, new_hi = blur_window(i, k, n)
        for j in range(hi, new_hi):
            acc += frames[j]
        for j in range(lo, new_lo):
            acc -= frames[j]
        lo, hi = new_lo, new_hi
        out[i] = np.floor(acc / float(hi - lo) + 0.5).astype(np.uint8)
    if keep_endpoints:
        out[0], out[-1] = frames[0], frames[-1]
    return out
