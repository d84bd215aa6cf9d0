"""Frame windows from datasets larger than memory: a pool of resident shards, swapped one at a time.

The world model's predictor trains on latents, which are encoded shard by shard and are small; the UniPi baseline's
inverse-dynamics model trains on frames, and 6,000 Push-T episodes are 30 GB of them, more than these machines'
memory. `ShardPool` keeps `resident` shards (blocks of whole episodes) in memory, draws each batch from them in
proportion to the windows each holds, and every `swap_every` batches replaces one resident shard, chosen at random,
by one that is not. Over a run every shard takes its turns; at a budget that visits each window about once, SGD on
this draw behaves as on a uniform one, at the cost of one shard read (about 0.3 s for 250 MB) per swap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gvpwm_ros.data.dataset import Dataset, load_shard


def shard_files(index: Dataset) -> list[tuple[Path, dict, str]]:
    """(folder, its meta, shard name) of every shard of a dataset loaded without frames (one folder or several)."""
    return [(Path(p.path), p.meta, name) for p in (index.parts or (index,)) for name in p.meta["shards"]]


def frame_bytes(data: Dataset) -> int:
    """Memory the frames of `data` (loaded without them) would take."""
    r = int(data.meta["resolution"])
    return int(data.num_frames) * r * r * 3


class ShardPool:
    """Windows of `num_frames` frames at `frameskip`, drawn from a rotating subset of the shards of `index`.

    `index` is the training data loaded without frames (`load_training_data(folders, with_obs=False)`: the
    episodes, stats and meta of every folder, what the caller normalises with and checks); `sample` returns the
    same dict as Dataset.windows."""

    def __init__(self, index: Dataset, resident: int, num_frames: int = 2, frameskip: int = 5,
                 swap_every: int = 20, seed: int = 0) -> None:
        if resident < 1 or swap_every < 1:
            raise ValueError(f"resident shards and swap_every must be positive, got {resident}, {swap_every}")
        self.index = index
        self.files = shard_files(index)
        self.num_frames, self.frameskip, self.swap_every = num_frames, frameskip, swap_every
        self.rng = np.random.default_rng(seed)
        self.resident = min(resident, len(self.files))
        order = self.rng.permutation(len(self.files))
        self.loaded = [int(i) for i in order[:self.resident]]
        self.waiting = [int(i) for i in order[self.resident:]]
        self.shards = [self._load(i) for i in self.loaded]
        self.batches = 0
        self.swaps = 0

    def _load(self, i: int) -> tuple[Dataset, np.ndarray]:
        shard = load_shard(*self.files[i])
        return shard, shard.window_starts(self.num_frames, self.frameskip)

    @property
    def meta(self) -> dict:
        return self.index.meta

    @property
    def stats(self) -> dict:
        return self.index.stats

    def swap(self) -> None:
        """Replace one resident shard, chosen at random, by the longest-waiting one."""
        if not self.waiting:
            return
        slot = int(self.rng.integers(self.resident))
        incoming = self.waiting.pop(0)
        self.waiting.append(self.loaded[slot])
        self.shards[slot] = (None, None)  # let the old frames go before the new ones arrive
        self.loaded[slot], self.shards[slot] = incoming, self._load(incoming)
        self.swaps += 1

    def sample(self, batch_size: int) -> dict[str, np.ndarray]:
        """A batch of windows from the resident shards, each shard drawn in proportion to its windows."""
        if self.batches and self.batches % self.swap_every == 0:
            self.swap()
        self.batches += 1
        counts = np.array([len(starts) for _, starts in self.shards], dtype=np.float64)
        if counts.sum() == 0:
            raise ValueError(f"no windows of {self.num_frames} frames at frame skip {self.frameskip} in the resident "
                             "shards: episodes are too short")
        which = self.rng.choice(len(self.shards), batch_size, p=counts / counts.sum())
        out: dict[str, list[np.ndarray]] = {}
        for s in np.unique(which):
            shard, starts = self.shards[s]
            w = shard.windows(self.rng.choice(starts, int((which == s).sum())), self.num_frames, self.frameskip)
            for k, v in w.items():
                out.setdefault(k, []).append(v)
        return {k: np.concatenate(v) for k, v in out.items()}
