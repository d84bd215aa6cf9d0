"""On-policy data: the trajectories a planner drives, as a dataset for the world model (one DAgger iteration).

A planner exploits its world model, so it steers into states the scripted expert and explorer rarely visit, and there
the model errs most (its block error along GVP-WM's own trajectories was measured at twice that along the
expert's). Rolling the planner out on *training* tasks and adding those episodes to the predictor's data
(`gvpwm train --extra-data`) puts the training distribution where planning happens.

Tasks are expert segments cut exactly like the evaluation task sets (data/tasks.py), from a seed range of their own
(PLANNER_SEED_BASE), so no training episode ever shares a start with an evaluation task. Each episode executes the
planner for T model steps with the task's video plan, then its actions are replayed in a fresh simulator to keep
every env step's frame, proprio and state (the simulator is deterministic, the eval episode only keeps model steps).
The folder is an ordinary dataset (data/dataset.py) whose episodes have kind "planner".

With `branches`, each episode also yields short episodes of kind "branch": in the last MPC steps, some of GVP-WM's
sampling-refinement candidates are executed in the simulator from the episode's real state. The refinement picks the
candidate its model costs lowest, so its best-ranked candidates are those whose outcomes the model gets most wrong in
its own favour (with each candidate's real outcome encoded, the same cost would pick a success in 86 of 100 end
states, with the model's own rollouts in 63). Those pushes with their real outcomes are the data a predictor
fine-tuned for planning needs (`gvpwm train --encoder-from M --predictor-from --extra-data DIR`).
"""

from __future__ import annotations

import json
import math
import os
import time
from contextlib import ExitStack, contextmanager, nullcontext
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterator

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
    overrides: dict = field(default_factory=dict)
    """Planner config fields over the preset, as `gvpwm eval run --set` takes them (e.g. {"compile": true})."""
    frameskip: int = 5
    resolution: int = 64
    shard_size: int = 10
    """Episodes per shard file (small: one shard is minutes of planning)."""
    workers: int = 2
    """Processes, one thread each."""
    branches: int = 0
    """GVP-WM only: at every MPC step with at most branch_last model steps left, this many of the sampling
    refinement's candidates are executed from the episode's real state, each as an episode of kind "branch": the
    model's lowest-cost ones (the pick first) for half of them, draws from the rest for the others. 0: none."""
    branch_last: int = 10
    """Branch at the MPC steps with at most this many model steps left (the end, where the refinement decides)."""
    branch_steps: int = 5
    """Model steps each branch executes after its history (H - 1 model steps of the real episode before it), so it
    holds one predictor window of H + branch_steps frames (`gvpwm train --rollout branch_steps`). A candidate
    shorter than that (fewer steps left) is continued by draws of N(0, sigma2) within the action bounds."""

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
        if self.branches < 0 or self.branch_last < 1 or self.branch_steps < 1:
            raise ValueError("branches must be >= 0, branch_last and branch_steps >= 1")
        if self.branches and self.method != "gvpwm":
            raise ValueError(f"branches need GVP-WM's sampling refinement; method is {self.method!r}")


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
    return _executed(env, actions, [obs["pixels"]], [obs["proprio"]], [env.get_state()], np.zeros((0, 2)),
                     task.seed, "planner", np.asarray(task.layout, dtype=np.float64))


def branch_episode(task: Task, episode: dict, start: int, actions: np.ndarray, prefix: int, resolution: int) -> dict:
    """The real episode's `prefix` env steps before env step `start`, then `actions` (raw, (n, 2)) executed from its
    state there, in the dataset's episode layout (kind "branch")."""
    first = start - prefix
    env = task.make_env(resolution)
    env.set_state(episode["state"][start])
    window = slice(first, start + 1)
    return _executed(env, actions, list(episode["obs"][window]), list(episode["proprio"][window]),
                     list(episode["state"][window]), episode["action"][first:start], task.seed, "branch",
                     episode["layout"])


def _executed(env, actions: np.ndarray, frames: list, proprio: list, states: list, past_actions: np.ndarray,
              seed: int, kind: str, layout: np.ndarray) -> dict:
    """Step `env` through `actions`, appending each observation to the episode so far (frames, proprio, states
    and the actions that led to them), and return it in the dataset's episode layout."""
    for a in actions:
        obs, _, _, _, info = env.step(a)
        frames.append(obs["pixels"])
        proprio.append(obs["proprio"])
        states.append(info["state"])
    return {
        "obs": np.stack(frames).astype(np.uint8),
        "proprio": np.stack(proprio).astype(np.float32),
        "state": np.stack(states).astype(np.float64),
        "action": np.concatenate([np.asarray(past_actions, np.float32), np.asarray(actions, np.float32),
                                  np.full((1, 2), np.nan, np.float32)]),
        "seed": seed, "kind": kind, "layout": layout,
    }


def branch_heads(refinement: dict, count: int, steps: int, low, high, sigma2: float,
                 rng: np.random.Generator):
    """(count, steps, A) normalised candidate heads to execute: the ceil(count / 2) lowest-cost candidates, then
    draws without replacement from the rest; each continued to `steps` model steps by draws of N(0, sigma2) clipped
    to [low, high]."""
    import torch

    heads, costs = refinement["heads"].cpu(), refinement["costs"].cpu()
    order = torch.argsort(costs).numpy()
    top = order[: (count + 1) // 2]
    rest = order[len(top):]
    drawn = rng.choice(rest, size=min(count - len(top), len(rest)), replace=False)
    chosen = heads[torch.as_tensor(np.concatenate([top, drawn]).astype(np.int64))]
    h = chosen.shape[1]
    if h < steps:
        more = torch.as_tensor(rng.standard_normal((len(chosen), steps - h, chosen.shape[2])), dtype=chosen.dtype)
        chosen = torch.cat([chosen, (math.sqrt(sigma2) * more).clamp(low, high)], dim=1)
    return chosen[:, :steps]


@contextmanager
def captured_refinements(planner, keep: Callable[[int], bool]) -> Iterator[dict[int, dict]]:
    """While open, planner.plan keeps the sampling refinement's candidates (planner.last_refinement: heads, costs,
    the subproblem and target) of every MPC step `keep(step)` accepts, as step -> dict; the class's plan after."""
    captured, plan = {}, planner.plan

    def spy(history, step):
        planner.last_refinement = None
        result = plan(history, step)
        if planner.last_refinement is not None and keep(step):
            captured[step] = planner.last_refinement
        return result

    planner.plan = spy
    try:
        yield captured
    finally:
        del planner.plan  # the class's method again


def branches_of(task: Task, episode: dict, captured: dict[int, dict], planner, cfg: "PlannerCollectConfig") -> list[dict]:
    """The branch episodes of one planner episode from its captured refinements (branch_steps_of's MPC steps),
    deterministic in the task's seed."""
    wm = planner.world_model
    k, prefix_steps = task.frameskip, wm.history - 1
    rng = np.random.default_rng([task.seed, 7])
    low, high = planner.low.detach().cpu(), planner.high.detach().cpu()
    out = []
    for step in sorted(captured):
        heads = branch_heads(captured[step], cfg.branches, cfg.branch_steps, low, high, planner.config.sigma2, rng)
        raw = wm.denormalize_actions(heads.to(low.dtype)).numpy().reshape(len(heads), -1, 2)
        out.extend(branch_episode(task, episode, step * k, a.astype(np.float64), prefix_steps * k, cfg.resolution)
                   for a in raw)
    return out


def branch_steps_of(task: Task, planner, cfg: "PlannerCollectConfig") -> Callable[[int], bool]:
    """Which MPC steps branch: at most cfg.branch_last model steps left, and the H - 1 steps of history before."""
    first = planner.world_model.history - 1
    return lambda step: step >= first and task.horizon - step <= cfg.branch_last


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
                                      preset=cfg.preset if cfg.method == "gvpwm" else "paper",
                                      overrides=cfg.overrides or None)


def _write_shard(args: tuple) -> tuple[int, list[dict]]:
    """Worker: plan and replay one shard's tasks, write the shard atomically. Returns (shard, episode summaries)."""
    from gvpwm_ros.eval.episode import run_episode

    out, shard, tasks = args
    cfg: PlannerCollectConfig = _WORKER["cfg"]
    path = Path(out) / shard_name(shard)
    if path.exists():
        return shard, []
    eps, summaries = [], []
    planner = _WORKER["planner"]
    for task in tasks:
        spy = captured_refinements(planner, branch_steps_of(task, planner, cfg)) if cfg.branches else nullcontext({})
        with spy as captured:
            record = run_episode(task, planner, cfg.source, cfg.resolution, method=cfg.method)
        episode = replay_episode(task, np.asarray(record["actions"]), cfg.resolution)
        branches = branches_of(task, episode, captured, planner, cfg) if cfg.branches else []
        eps.extend([episode, *branches])
        summaries.append({"task_id": task.task_id, "success": record["success"],
                          "position_error": record["position_error"], "plan_s": record["plan_s"],
                          "branches": len(branches)})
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
    solved = done = branched = 0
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
            branched += sum(s["branches"] for s in summaries)
            bar.update(len(summaries))
            bar.set_postfix(success=f"{solved}/{done}")
    bar.close()
    elapsed = time.time() - t0
    steps = (done * cfg.horizon + branched * cfg.branch_steps) * cfg.frameskip  # simulated: branches' histories are copies
    meta = summarise(out, cfg, elapsed, steps)
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return meta
