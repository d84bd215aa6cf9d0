"""On-policy data: the trajectories a planner drives, as a dataset for the world model (one DAgger iteration).

A planner exploits its world model, so it steers into states the scripted expert and explorer rarely visit, and there
the model errs most (bench/model_error_on_runs.py measured twice the block error along GVP-WM's own trajectories as
along the expert's). Rolling the planner out on *training* tasks and adding those episodes to the predictor's data
(`gvpwm train --extra-data`) puts the training distribution where planning happens.

Tasks are expert segments cut exactly like the evaluation task sets (data/tasks.py), from a seed range of their own
(PLANNER_SEED_BASE), so no training episode ever shares a start with an evaluation task. Each episode executes the
planner for T model steps with the task's video plan, then its actions are replayed in a fresh simulator to keep
every env step's frame, proprio and state (the simulator is deterministic, the eval episode only keeps model steps).
The folder is an ordinary dataset (data/dataset.py) whose episodes have kind "planner".
"""

from __future__ import annotations

import json
import math
import os
import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from gvpwm_ros.data.collect import claim_folder, summarise, write_shard
from gvpwm_ros.data.dataset import shard_name
from gvpwm_ros.data.tasks import Task, expert_segment

PLANNER_SEED_BASE = 3_000_000
"""Seeds of the tasks planner rollouts start from: above every split and task-set range (collect.SPLIT_SEED_BASE,
tasks.TASK_SEED_BASE)."""


@dataclass
class PlannerCollectConfig:
    """What `gvpwm data collect-planner` writes."""

    env: str = "pusht"
    horizon: int = 25
    """T of the training tasks, in model steps (an episode has T * frameskip + 1 frames)."""
    episodes: int = 200
    """Number of planner episodes."""
    first_task: int = 0
    """Index of the first training task: a later DAgger round can start from new tasks (e.g. first_task = the
    episodes of the rounds before) instead of replanning the same ones."""
    method: str = "gvpwm"
    """Which planner drives (gvpwm, mpc_cem, mpc_gd, unipi)."""
    preset: str = "tuned"
    """GVP-WM configuration (paper or tuned); ignored by the other methods."""
    source: str = "oracle"
    """Video source of each task (eval/episode.make_problem)."""
    world_model: str = ""
    """Checkpoint the planner plans with (empty: the shipped one)."""
    frameskip: int = 5
    resolution: int = 64
    shard_size: int = 10
    """Episodes per shard file (small: one shard is minutes of planning)."""
    workers: int = 2
    """Processes, one thread each."""

    def __post_init__(self) -> None:
        if self.env not in ("pusht", "wall"):
            raise ValueError(f"unknown env {self.env!r}: expected pusht or wall")
        if not 0 < self.episodes <= 100_000:
            raise ValueError(f"episodes must be in [1, 100000], got {self.episodes}")
        if self.first_task < 0:
            raise ValueError(f"first_task must be >= 0, got {self.first_task}")
        if self.horizon < 4:
            raise ValueError(f"horizon must be at least 4 model steps, got {self.horizon}")
        from gvpwm_ros.planning.factory import METHODS

        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}: expected one of {', '.join(METHODS)}")
        if self.shard_size < 1 or self.workers < 1:
            raise ValueError("shard_size and workers must be positive")


def _segment(args: tuple) -> Task | None:
    return expert_segment(*args)


def training_tasks(cfg: PlannerCollectConfig, map_fn: Callable = map, batch: int = 32) -> list[Task]:
    """Suitable expert segments first_task .. first_task + episodes - 1, counted from PLANNER_SEED_BASE + 1000 T on
    (deterministic). `map_fn` (a process pool's map) checks `batch` seeds at a time in parallel; the list is the same
    either way, the first suitable segments in seed order. A later round (first_task 400) checks every seed of the
    rounds before it too, minutes of expert rollouts that two processes halve."""
    need = cfg.first_task + cfg.episodes
    tasks: list[Task] = []
    seed = PLANNER_SEED_BASE + 1000 * cfg.horizon
    while len(tasks) < need:
        candidates = [(cfg.env, cfg.horizon, cfg.frameskip, s) for s in range(seed, seed + batch)]
        seed += batch
        tasks.extend(task for task in map_fn(_segment, candidates) if task is not None)
    return tasks[cfg.first_task: need]


def replay_episode(task: Task, actions: np.ndarray, resolution: int) -> dict:
    """Every env step of executing `actions` from the task's start, in the dataset's episode layout. The actions are
    stepped as given (the planner's float64, as the episode ran them) and stored as the dataset's float32."""
    env = task.make_env(resolution)
    obs = env.observe()
    frames, proprio, states = [obs["pixels"]], [obs["proprio"]], [env.get_state()]
    for a in actions:
        obs, _, _, _, info = env.step(a)
        frames.append(obs["pixels"])
        proprio.append(obs["proprio"])
        states.append(info["state"])
    return {
        "obs": np.stack(frames).astype(np.uint8),
        "proprio": np.stack(proprio).astype(np.float32),
        "state": np.stack(states).astype(np.float64),
        "action": np.concatenate([np.asarray(actions, np.float32), np.full((1, 2), np.nan, np.float32)]),
        "seed": task.seed, "kind": "planner", "layout": np.asarray(task.layout, dtype=np.float64),
    }


_WORKER: dict = {}


def _init_worker(cfg_dict: dict) -> None:
    import torch

    torch.set_num_threads(1)
    os.environ["OMP_NUM_THREADS"] = "1"
    _load_planner(PlannerCollectConfig(**cfg_dict))


def _load_planner(cfg: PlannerCollectConfig) -> None:
    from gvpwm_ros.planning.factory import make_planner

    _WORKER["cfg"] = cfg
    _WORKER["planner"] = make_planner(cfg.method, cfg.env, cfg.horizon, world_model=cfg.world_model or None,
                                      preset=cfg.preset if cfg.method == "gvpwm" else "paper")


def _write_shard(args: tuple) -> tuple[int, list[dict]]:
    """Worker: plan and replay one shard's tasks, write the shard atomically. Returns (shard, episode summaries)."""
    from gvpwm_ros.eval.episode import run_episode

    out, shard, tasks = args
    cfg: PlannerCollectConfig = _WORKER["cfg"]
    path = Path(out) / shard_name(shard)
    if path.exists():
        return shard, []
    eps, summaries = [], []
    for task in tasks:
        record = run_episode(task, _WORKER["planner"], cfg.source, cfg.resolution, method=cfg.method)
        eps.append(replay_episode(task, np.asarray(record["actions"]), cfg.resolution))
        summaries.append({"task_id": task.task_id, "success": record["success"],
                          "position_error": record["position_error"], "plan_s": record["plan_s"]})
    write_shard(path, eps)
    with (Path(out) / "episodes.jsonl").open("a") as f:
        for s in summaries:
            f.write(json.dumps(s) + "\n")
    return shard, summaries


def collect_planner(cfg: PlannerCollectConfig, out: str | Path, progress: bool = True) -> dict:
    """Write cfg.episodes planner episodes to `out` (resumable: finished shards are kept), then its meta.json."""
    out = Path(out)
    claim_folder(out, asdict(cfg))
    shards = range(math.ceil(cfg.episodes / cfg.shard_size))
    n_todo = sum(not (out / shard_name(i)).exists() for i in shards)
    parallel = cfg.workers > 1 and n_todo > 1
    solved = done = 0
    with ExitStack() as stack:
        if parallel:
            pool = stack.enter_context(get_context("spawn").Pool(min(cfg.workers, n_todo), initializer=_init_worker,
                                                                 initargs=(asdict(cfg),)))
        tasks = training_tasks(cfg, pool.map if parallel else map)
        jobs = [(str(out), shard, tasks[i: i + cfg.shard_size])
                for shard, i in enumerate(range(0, len(tasks), cfg.shard_size))]
        todo = [j for j in jobs if not (out / shard_name(j[1])).exists()]
        t0 = time.time()
        bar = tqdm(total=cfg.episodes, initial=cfg.episodes - sum(len(j[2]) for j in todo),
                   desc=f"collect-planner {cfg.env}/{cfg.method}", unit="ep", disable=not progress)
        if parallel:
            results = pool.imap_unordered(_write_shard, todo)
        else:  # in this process, with its thread settings
            _load_planner(cfg)
            results = map(_write_shard, todo)
        for _, summaries in results:
            done += len(summaries)
            solved += sum(s["success"] for s in summaries)
            bar.update(len(summaries))
            bar.set_postfix(success=f"{solved}/{done}")
    bar.close()
    elapsed = time.time() - t0
    steps = done * cfg.horizon * cfg.frameskip
    meta = summarise(out, cfg, elapsed, steps)
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return meta
