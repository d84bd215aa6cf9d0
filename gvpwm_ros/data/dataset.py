"""The on-disk dataset format and its loader, which cuts frame-skip windows for the world model.

A dataset is a folder:

    meta.json          format "gvpwm-dataset" version 1: env, env_config, resolution, the collect settings, the
                       shard list, and `stats` (action mean/std/min/max/p01/p99, proprio mean/std, over the folder)
    shard-00000.npz    a block of whole episodes, concatenated along the first axis (uncompressed npz):
        obs      uint8   (F, R, R, 3)  RGB frames, one per env step (an episode of L actions has L + 1 frames)
        proprio  float32 (F, P)        Push-T: agent x, y, vx, vy; Wall: dot x, y
        state    float64 (F, S)        the simulator's full state (Push-T 7-D, Wall 2-D): for evaluation, and for the
                                       encoder's optional pose target in pre-training (world_model/pose_head.py);
                                       never a planner input
        action   float32 (F, 2)        raw env action taken at that frame; NaN on each episode's last frame
        lengths  int64   (E,)          frames per episode
        seeds    int64   (E,)          episode seeds (split base + index: see collect.SPLIT_SEED_BASE)
        kinds    str     (E,)          expert | explore (Push-T) | random (Wall)
        layouts  float64 (E, 2 or 0)   Wall: wall_x, door_y per episode

A world-model window of n frames at frame skip k starts at frame t and holds frames t, t+k, ..., t+(n-1)k and the
n-1 action chunks between them, each the k raw actions a[t+ik : t+(i+1)k] concatenated (2k-D).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

FORMAT = "gvpwm-dataset"
FORMAT_VERSION = 1


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"


@dataclass
class Dataset:
    """A whole dataset in memory (frames are uint8: 12 KB each at 64 x 64), or everything but the frames
    (`load_dataset(..., with_obs=False)`: obs is None and `iter_obs()` reads them shard by shard)."""

    meta: dict
    obs: np.ndarray | None
    proprio: np.ndarray
    state: np.ndarray
    action: np.ndarray
    episode_start: np.ndarray  # (E,) first frame of each episode
    episode_length: np.ndarray  # (E,) frames per episode
    seeds: np.ndarray
    kinds: np.ndarray
    layouts: np.ndarray
    path: Path | None = None
    """The folder it was loaded from (None for a selection, which holds its frames in memory)."""
    parts: tuple["Dataset", ...] = ()
    """The datasets a concatenation (concat_datasets) is made of, whose frames iter_obs reads in turn."""

    @property
    def stats(self) -> dict:
        return self.meta["stats"]

    def select(self, kinds: tuple[str, ...]) -> "Dataset":
        """The episodes of the given kinds only."""
        keep = np.isin(self.kinds, kinds)
        frames = np.concatenate([np.arange(s, s + n) for s, n in zip(self.episode_start[keep], self.episode_length[keep])])
        lengths = self.episode_length[keep]
        if self.obs is None:
            raise ValueError("select() needs the frames in memory: load the dataset with with_obs=True")
        return Dataset(self.meta, self.obs[frames], self.proprio[frames], self.state[frames], self.action[frames],
                       np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths, self.seeds[keep], self.kinds[keep],
                       self.layouts[keep])

    @property
    def num_frames(self) -> int:
        return len(self.proprio)

    def iter_obs(self) -> Iterator[np.ndarray]:
        """The frames in order, one shard's (F_shard, R, R, 3) block at a time: what a dataset too large for memory
        (4,500 Push-T episodes are 22 GB of frames) is encoded with."""
        if self.obs is not None:
            yield self.obs
            return
        if self.parts:
            for part in self.parts:
                yield from part.iter_obs()
            return
        for name in self.meta["shards"]:
            with np.load(self.path / name) as z:
                yield z["obs"]

    def obs_at(self, frames: np.ndarray) -> np.ndarray:
        """The frames at global indices `frames`, in that order; without the frames in memory they are read shard by
        shard, so a sample (a probe's 60,000 frames) of a dataset larger than memory costs one shard at a time."""
        frames = np.asarray(frames, dtype=np.int64)
        if self.obs is not None:
            return self.obs[frames]
        if len(frames) and (frames.min() < 0 or frames.max() >= self.num_frames):
            raise IndexError(f"frame indices must be in [0, {self.num_frames}), got {frames.min()}..{frames.max()}")
        order = np.argsort(frames, kind="stable")
        sorted_frames, blocks, offset = frames[order], [], 0
        for block in self.iter_obs():
            lo, hi = np.searchsorted(sorted_frames, [offset, offset + len(block)])
            blocks.append(block[sorted_frames[lo:hi] - offset])
            offset += len(block)
        out = np.empty((len(frames), *blocks[0].shape[1:]), dtype=blocks[0].dtype)
        out[order] = np.concatenate(blocks)
        return out

    def episode_of(self, frames: np.ndarray) -> np.ndarray:
        """Index of the episode each frame belongs to."""
        return np.searchsorted(self.episode_start, frames, side="right") - 1

    def window_starts(self, num_frames: int, frameskip: int = 5, stride: int = 1) -> np.ndarray:
        """First frames of every window of `num_frames` frames at `frameskip` that fits inside one episode."""
        span = (num_frames - 1) * frameskip  # env steps from the first to the last frame of the window
        starts = [s + np.arange(0, n - span, stride) for s, n in zip(self.episode_start, self.episode_length) if n > span]
        return np.concatenate(starts) if starts else np.zeros(0, dtype=np.int64)

    def windows(self, starts: np.ndarray, num_frames: int, frameskip: int = 5) -> dict[str, np.ndarray]:
        """Batch of windows: obs (B, n, R, R, 3) uint8, proprio (B, n, P), state (B, n, S), action (B, n-1, 2k) raw."""
        starts = np.asarray(starts)
        frames = starts[:, None] + frameskip * np.arange(num_frames)[None]  # (B, n)
        steps = starts[:, None] + np.arange((num_frames - 1) * frameskip)[None]  # (B, (n-1)k)
        action = self.action[steps].reshape(len(starts), num_frames - 1, frameskip * self.action.shape[1])
        return {"obs": self.obs[frames], "proprio": self.proprio[frames], "state": self.state[frames],
                "action": action}


def load_dataset(path: str | Path, with_stats: bool = True, with_obs: bool = True) -> Dataset:
    """Load a dataset folder written by `gvpwm data collect`, checking its format. with_obs=False skips the frames
    (obs is None; Dataset.iter_obs reads them shard by shard)."""
    path = Path(path)
    meta_path = path / "meta.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{meta_path} not found: is {path} a dataset made by `gvpwm data collect`?")
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != FORMAT or meta.get("version") != FORMAT_VERSION:
        raise ValueError(f"{meta_path}: not a {FORMAT} v{FORMAT_VERSION} dataset")
    if with_stats and "stats" not in meta:
        raise ValueError(f"{meta_path} has no stats: the collection did not finish; run the same collect again")
    parts = []
    for name in meta["shards"]:
        shard = path / name
        if not shard.exists():
            raise FileNotFoundError(f"{shard} missing: the collection did not finish; run the same collect again")
        with np.load(shard) as z:  # uncompressed npz: a key not asked for is never read
            parts.append({k: z[k] for k in z.files if with_obs or k != "obs"})
    return _from_arrays(meta, {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, path)


def load_shard(folder: str | Path, meta: dict, name: str) -> Dataset:
    """One shard file of a dataset folder (its meta.json as `meta`) as a Dataset of its own, frames included."""
    with np.load(Path(folder) / name) as z:
        return _from_arrays(meta, {k: z[k] for k in z.files}, None)


def _from_arrays(meta: dict, arrays: dict[str, np.ndarray], path: Path | None) -> Dataset:
    """A Dataset from a shard's arrays (or several shards' concatenated); obs may be absent."""
    lengths = arrays["lengths"]
    return Dataset(meta, arrays.get("obs"), arrays["proprio"], arrays["state"], arrays["action"],
                   np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths, arrays["seeds"],
                   arrays["kinds"], arrays["layouts"], path)


def concat_datasets(parts: list[Dataset]) -> Dataset:
    """Datasets of one env and resolution as one, episodes in order (e.g. several rounds of planner rollouts). Frames
    are concatenated only if every part holds them; otherwise iter_obs reads each part's shards in turn."""
    if not parts:
        raise ValueError("concat_datasets needs at least one dataset")
    first = parts[0].meta
    for d in parts[1:]:
        if (d.meta["env"], d.meta["resolution"]) != (first["env"], first["resolution"]):
            raise ValueError(f"cannot concatenate {d.meta['env']} data at {d.meta['resolution']} px with "
                             f"{first['env']} data at {first['resolution']} px")
    if len(parts) == 1:
        return parts[0]
    lengths = np.concatenate([d.episode_length for d in parts])
    obs = np.concatenate([d.obs for d in parts]) if all(d.obs is not None for d in parts) else None
    meta = {**first, "parts": [str(d.path) for d in parts]}
    return Dataset(meta, obs, *(np.concatenate([getattr(d, k) for d in parts]) for k in ("proprio", "state", "action")),
                   np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths,
                   *(np.concatenate([getattr(d, k) for d in parts]) for k in ("seeds", "kinds", "layouts")),
                   None, tuple(parts) if obs is None else ())


def load_training_data(folders: str | list[str], with_obs: bool) -> Dataset:
    """One training folder, or several concatenated; the same episode twice (overlapping seed ranges) would weigh it
    double without anyone asking, so it is an error."""
    if isinstance(folders, str):
        return load_dataset(folders, with_obs=with_obs)
    parts = [load_dataset(f, with_obs=with_obs) for f in folders]
    seeds = np.concatenate([d.seeds for d in parts])
    if len(np.unique(seeds)) < len(seeds):
        raise ValueError(f"training folders {folders} share episodes (the same seeds): collect the later ones with "
                         "gvpwm data collect --first-episode")
    return concat_datasets(parts)
