"""Roll out the scripted policies in the simulators and write datasets in the on-disk format of `dataset.py`.

An episode is fully determined by (env, split, index): its seed is the split's base seed plus the index, and the
seed also decides the episode's kind (expert or exploration), so collection is reproducible shard by shard.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gvpwm_ros.data.dataset import FORMAT, FORMAT_VERSION, load_dataset, shard_name
from gvpwm_ros.envs import make

SPLIT_SEED_BASE = {"train": 0, "val": 1_000_000, "test": 2_000_000}
"""Episode seeds by split: split s, episode i has seed SPLIT_SEED_BASE[s] + i (i < 1,000,000). Task sets use the
test split's seeds from 2,500,000 on, so they never coincide with a collected episode."""
EPISODE_KINDS = {"pusht": ("expert", "explore"), "wall": ("expert", "random")}


@dataclass
class CollectConfig:
    """What `gvpwm data collect` writes."""

    env: str = "pusht"
    """pusht or wall."""
    split: str = "train"
    """train, val or test: picks the seed range."""
    episodes: int = 100
    """Number of episodes."""
    first_episode: int = 0
    """Index of the first episode in the split's seed range: a later folder extends a dataset without repeating its
    episodes (train on both with `gvpwm train --data A B`)."""
    steps: int = 0
    """Env steps per episode (0: 400 for Push-T, 120 for Wall)."""
    expert_fraction: float = 0.5
    """Share of expert episodes; the rest explore (Push-T) or move randomly (Wall)."""
    resolution: int = 64
    """Observation side, pixels."""
    shard_size: int = 50
    """Episodes per shard file."""
    workers: int = 2
    """Processes (2 single-thread workers suit these 2-core machines)."""

    def __post_init__(self) -> None:
        if self.env not in EPISODE_KINDS:
            raise ValueError(f"unknown env {self.env!r}: expected pusht or wall")
        if self.split not in SPLIT_SEED_BASE:
            raise ValueError(f"unknown split {self.split!r}: expected one of {', '.join(SPLIT_SEED_BASE)}")
        if not 0 < self.episodes <= 500_000:
            raise ValueError(f"episodes must be in [1, 500000], got {self.episodes}")
        if not (isinstance(self.first_episode, int) and 0 <= self.first_episode
                and self.first_episode + self.episodes <= 1_000_000):
            raise ValueError(f"first_episode must be an int >= 0 with first_episode + episodes <= 1000000 (the "
                             f"split's seed range), got {self.first_episode!r}")
        if not 0.0 <= self.expert_fraction <= 1.0:
            raise ValueError(f"expert_fraction must be in [0, 1], got {self.expert_fraction}")
        if self.steps == 0:
            self.steps = 400 if self.env == "pusht" else 120
        if self.steps < 20:
            raise ValueError(f"steps must be at least 20, got {self.steps}")


def episode_seed(split: str, index: int) -> int:
    return SPLIT_SEED_BASE[split] + index


def make_policy(env_name: str, kind: str, env, rng: np.random.Generator):
    """The scripted policy for an episode of `kind` (reads the env's true state: data collection only)."""
    if env_name == "pusht":
        from gvpwm_ros.data.pusht_policies import PushTExplorer, PushTExpert

        return PushTExpert(rng) if kind == "expert" else PushTExplorer(rng)
    from gvpwm_ros.data.wall_policies import WallExpert, WallRandomWalk

    if kind == "expert":
        return WallExpert(rng, env.layout, env.goal_state)
    return WallRandomWalk(rng)


def rollout_episode(env_name: str, seed: int, steps: int, expert_fraction: float, resolution: int) -> dict:
    """One episode: steps + 1 frames and states, steps actions (the last frame's action is NaN)."""
    rng = np.random.default_rng(seed)
    kind = EPISODE_KINDS[env_name][0 if rng.random() < expert_fraction else 1]
    env = make(env_name, resolution=resolution, **({"reward": False} if env_name == "pusht" else {}))
    obs, info = env.reset(seed=seed)
    policy = make_policy(env_name, kind, env, rng)
    state = env.get_state()
    policy.reset(state)
    frames, proprio, states, actions = [obs["pixels"]], [obs["proprio"]], [state], []
    for _ in range(steps):
        action = policy.act(state)
        obs, _, _, _, info = env.step(action)
        state = info["state"]
        frames.append(obs["pixels"])
        proprio.append(obs["proprio"])
        states.append(state)
        actions.append(action)
    actions.append(np.full(2, np.nan))
    layout = getattr(env, "layout", np.zeros(0))
    return {
        "obs": np.stack(frames).astype(np.uint8),
        "proprio": np.stack(proprio).astype(np.float32),
        "state": np.stack(states).astype(np.float64),
        "action": np.stack(actions).astype(np.float32),
        "seed": seed, "kind": kind, "layout": np.asarray(layout, dtype=np.float64),
    }


def _write_shard(args: tuple) -> tuple[int, int]:
    """Worker: roll out one shard's episodes and write it atomically. Returns (shard index, env steps)."""
    out, cfg_dict, shard, indices = args
    cfg = CollectConfig(**cfg_dict)
    path = Path(out) / shard_name(shard)
    if path.exists():
        return shard, 0
    eps = [rollout_episode(cfg.env, episode_seed(cfg.split, i), cfg.steps, cfg.expert_fraction, cfg.resolution)
           for i in indices]
    write_shard(path, eps)
    return shard, sum(len(e["obs"]) - 1 for e in eps)


def write_shard(path: Path, eps: list[dict]) -> None:
    """Episodes (rollout_episode's dicts) into one shard file, atomically: a shard either exists whole or not at all,
    which is what makes collection resumable."""
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp,
        obs=np.concatenate([e["obs"] for e in eps]),
        proprio=np.concatenate([e["proprio"] for e in eps]),
        state=np.concatenate([e["state"] for e in eps]),
        action=np.concatenate([e["action"] for e in eps]),
        lengths=np.array([len(e["obs"]) for e in eps], dtype=np.int64),
        seeds=np.array([e["seed"] for e in eps], dtype=np.int64),
        kinds=np.array([e["kind"] for e in eps]),
        layouts=np.stack([e["layout"] for e in eps]),
    )
    os.replace(tmp, path)


def claim_folder(out: Path, settings: dict) -> None:
    """Create `out` for a collection with `settings`, or check that the one already there used the same settings (an
    interrupted run can only be resumed as it started)."""
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "meta.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        old_settings = old.get("collect") or {}
        if "first_episode" in settings:  # folders from before the field started at episode 0
            old_settings = {"first_episode": 0, **old_settings}
        if old_settings != settings:
            raise ValueError(f"{out} already holds a dataset made with other settings ({old.get('collect')}); "
                             "choose another --out or delete it")
    else:
        meta_path.write_text(json.dumps({"format": FORMAT, "version": FORMAT_VERSION, "collect": settings}))


def collect(cfg: CollectConfig, out: str | Path, progress: bool = True) -> dict:
    """Write `cfg.episodes` episodes to `out` (resumable: finished shards are kept), then its meta.json."""
    out = Path(out)
    claim_folder(out, asdict(cfg))
    jobs = []
    first, end = cfg.first_episode, cfg.first_episode + cfg.episodes
    for shard, start in enumerate(range(first, end, cfg.shard_size)):
        jobs.append((str(out), asdict(cfg), shard, list(range(start, min(start + cfg.shard_size, end)))))
    t0 = time.time()
    steps = 0
    bar = tqdm(total=cfg.episodes, desc=f"collect {cfg.env}/{cfg.split}", unit="ep", disable=not progress)
    if cfg.workers > 1:
        with get_context("spawn").Pool(cfg.workers, initializer=_single_thread) as pool:
            for shard, n in pool.imap_unordered(_write_shard, jobs):
                steps += n
                bar.update(len(jobs[shard][3]))
    else:
        for job in jobs:
            _, n = _write_shard(job)
            steps += n
            bar.update(len(job[3]))
    bar.close()
    elapsed = time.time() - t0
    meta = summarise(out, cfg, elapsed, steps)
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return meta


def _single_thread() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"


def summarise(out: Path, cfg, elapsed: float, new_steps: int) -> dict:
    """meta.json: settings, per-episode table and the statistics the world model normalises with. `cfg` is the
    collection's dataclass (CollectConfig, or planner_rollouts.PlannerCollectConfig): env, resolution, episodes,
    shard_size, workers."""
    env = make(cfg.env, resolution=cfg.resolution)
    meta = {
        "format": FORMAT, "version": FORMAT_VERSION, "env": cfg.env,
        "env_config": asdict(env.config), "resolution": cfg.resolution, "collect": asdict(cfg),
        "shards": [shard_name(i) for i in range((cfg.episodes + cfg.shard_size - 1) // cfg.shard_size)],
    }
    (out / "meta.json").write_text(json.dumps(meta))  # lets load_dataset read the shards
    data = load_dataset(out, with_stats=False, with_obs=False)  # 22 GB of frames for 4,500 Push-T episodes
    valid = np.isfinite(data.action[:, 0])
    act, prop = data.action[valid].astype(np.float64), data.proprio.astype(np.float64)
    meta["stats"] = {
        "action_mean": act.mean(0).tolist(), "action_std": act.std(0).tolist(),
        "action_min": act.min(0).tolist(), "action_max": act.max(0).tolist(),
        "action_p01": np.percentile(act, 1, axis=0).tolist(), "action_p99": np.percentile(act, 99, axis=0).tolist(),
        "proprio_mean": prop.mean(0).tolist(), "proprio_std": prop.std(0).tolist(),
    }
    meta["episodes"] = {
        "count": int(len(data.seeds)), "frames": data.num_frames,
        "kinds": {str(k): int((data.kinds == k).sum()) for k in np.unique(data.kinds)},
    }
    meta["size_bytes"] = int(sum(f.stat().st_size for f in out.glob("*.npz")))
    if new_steps:
        meta["collection"] = {"env_steps": new_steps, "seconds": round(elapsed, 2),
                              "env_steps_per_s": round(new_steps / max(elapsed, 1e-9), 1), "workers": cfg.workers}
    return meta
