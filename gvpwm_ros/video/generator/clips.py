"""Training clips cut from expert episodes: F frames from a start to a goal T x frameskip env steps later.

A clip draws its horizon T uniformly from the trained range (capped by what its episode holds), its start uniformly
within the episode, and takes the F frames at env steps round(i x T x frameskip / (F - 1)), i = 0..F - 1: the first
is the clip's o_0, the last its o_g, as a task's. Frame times are rounded to the nearest env step (at most half an
env step off), so the frames are the simulator's own, never blends.
"""

from __future__ import annotations

import numpy as np

from gvpwm_ros.data.dataset import Dataset


class Clips:
    """The clips of a dataset's episodes (all of them: select the expert ones first)."""

    def __init__(self, data: Dataset, frames: int, frameskip: int, horizons: tuple[int, int]) -> None:
        if data.obs is None:
            raise ValueError("clips need the frames in memory: load the dataset with with_obs=True")
        lo, hi = int(horizons[0]), int(horizons[1])
        if not 1 <= lo <= hi or frameskip < 1:
            raise ValueError(f"horizons must be 1 <= min <= max and frameskip >= 1, got {horizons}, {frameskip}")
        self.data, self.frames, self.frameskip = data, frames, frameskip
        longest = np.minimum((data.episode_length - 1) // frameskip, hi)  # the longest T each episode holds
        self.episodes = np.flatnonzero(longest >= lo)
        if len(self.episodes) == 0:
            raise ValueError(f"no episode holds a horizon of {lo} model steps ({lo * frameskip + 1} frames); the "
                             f"longest has {int(data.episode_length.max(initial=0))}")
        self.longest, self.lo = longest[self.episodes], lo

    def __len__(self) -> int:
        return len(self.episodes)

    def draw(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n clips: (frame indices (n, F) into data.obs, spans (n,) env steps)."""
        pick = rng.integers(0, len(self.episodes), n)
        horizon = rng.integers(self.lo, self.longest[pick] + 1)
        span = horizon * self.frameskip
        ep = self.episodes[pick]
        start = rng.integers(0, self.data.episode_length[ep] - span)  # the last frame lies inside the episode
        offsets = np.floor(np.arange(self.frames)[None] * span[:, None] / (self.frames - 1) + 0.5).astype(np.int64)
        return self.data.episode_start[ep][:, None] + start[:, None] + offsets, span

    def batch(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n clips: (frames (n, F, R, R, 3) uint8, spans (n,) env steps)."""
        index, span = self.draw(rng, n)
        return self.data.obs[index], span
