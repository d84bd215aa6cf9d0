"""D_demo: the expert episodes of collected datasets, the only data the generator learns from (the paper fine-tunes
its generator on 100 expert demonstrations). Only the expert episodes' frames are read, shard by shard, so a folder
that also holds exploration episodes costs the experts' memory alone."""

from __future__ import annotations

import numpy as np

from gvpwm_ros.data.dataset import Dataset, load_training_data

EXPERT = "expert"


def subset(data: Dataset, episodes: np.ndarray) -> Dataset:
    """The given episodes (indices, in order) of `data` as a Dataset with its frames in memory."""
    episodes = np.asarray(episodes, dtype=np.int64)
    lengths = data.episode_length[episodes]
    frames = (np.concatenate([np.arange(s, s + n) for s, n in zip(data.episode_start[episodes], lengths)])
              if len(episodes) else np.zeros(0, dtype=np.int64))
    return Dataset(data.meta, data.obs_at(frames), data.proprio[frames], data.state[frames], data.action[frames],
                   np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths, data.seeds[episodes],
                   data.kinds[episodes], data.layouts[episodes])


def load_demos(folders: str | list[str], env: str, resolution: int | None = None) -> Dataset:
    """The expert episodes of one dataset folder (or several with disjoint episodes), frames in memory."""
    index = load_training_data(folders, with_obs=False)
    if index.meta["env"] != env:
        raise ValueError(f"{folders} holds {index.meta['env']} data, not {env}")
    if resolution is not None and index.meta["resolution"] != resolution:
        raise ValueError(f"{folders} holds {index.meta['resolution']} px frames, the generator's are {resolution} px")
    experts = np.flatnonzero(index.kinds == EXPERT)
    if len(experts) == 0:
        raise ValueError(f"{folders} holds no expert episodes: collect D_demo with `gvpwm data collect --env {env} "
                         "--expert-fraction 1`")
    return subset(index, experts)


def hold_out(data: Dataset, fraction: float = 0.1) -> tuple[Dataset, Dataset]:
    """(train, val): the last `fraction` of the episodes (at least one) held out for the validation loss."""
    n = len(data.episode_length)
    if n < 2:
        raise ValueError(f"holding out validation episodes needs at least 2 expert episodes, got {n}: give a "
                         "validation folder")
    held = min(n - 1, max(1, int(round(fraction * n))))
    return subset(data, np.arange(n - held)), subset(data, np.arange(n - held, n))
