"""`gvpwm data collect|collect-planner|tasks|info`: datasets for the world model and the fixed evaluation task sets."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "collect datasets (collect, collect-planner), make the fixed evaluation task sets (tasks), describe a dataset (info)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="<action>", required=True)

    c = sub.add_parser("collect", help="roll out the scripted expert and exploration policies into a dataset")
    c.add_argument("--env", choices=("pusht", "wall"), required=True)
    c.add_argument("--episodes", type=int, required=True, help="number of episodes")
    c.add_argument("--out", type=Path, required=True, help="dataset folder (resumable: finished shards are kept)")
    c.add_argument("--split", choices=("train", "val", "test"), default="train", help="seed range (default train)")
    c.add_argument("--first-episode", type=int, default=0,
                   help="index of the first episode in the split (extend a dataset: the count of the folders before)")
    c.add_argument("--steps", type=int, default=0, help="env steps per episode (0: 400 Push-T, 120 Wall)")
    c.add_argument("--expert-fraction", type=float, default=0.5, help="share of expert episodes (default 0.5)")
    c.add_argument("--resolution", type=int, default=64, help="observation side in pixels (default 64)")
    c.add_argument("--shard-size", type=int, default=50, help="episodes per shard file (default 50)")
    c.add_argument("--workers", type=int, default=2, help="processes (default 2)")

    p = sub.add_parser("collect-planner", help="roll a planner out on training tasks into a dataset (on-policy data "
                       "for the world model: gvpwm train --extra-data)")
    p.add_argument("--env", choices=("pusht", "wall"), required=True)
    p.add_argument("--episodes", type=int, required=True, help="number of planner episodes")
    p.add_argument("--out", type=Path, required=True, help="dataset folder (resumable: finished shards are kept)")
    p.add_argument("--first-task", type=int, default=0,
                   help="index of the first training task (a later round: the episodes of the rounds before)")
    p.add_argument("--horizon", type=int, default=25, help="T of the training tasks, model steps (default 25)")
    p.add_argument("--method", choices=("gvpwm", "mpc_cem", "mpc_gd", "unipi"), default="gvpwm")
    p.add_argument("--preset", choices=("paper", "tuned"), default="tuned", help="GVP-WM preset (default tuned)")
    p.add_argument("--source", default="oracle", help="video source of each task (default oracle)")
    p.add_argument("--world-model", default="", help="checkpoint the planner uses (default: shipped)")
    p.add_argument("--shard-size", type=int, default=10, help="episodes per shard file (default 10)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="planner config field over the preset, as gvpwm eval run --set (repeatable)")
    p.add_argument("--branches", type=int, default=0,
                   help="GVP-WM: refinement candidates executed as episodes of their own at each of the last MPC "
                        "steps, half the model's best, half drawn (default 0: none)")
    p.add_argument("--branch-last", type=int, default=10,
                   help="branch at the MPC steps with at most this many model steps left (default 10)")
    p.add_argument("--branch-steps", type=int, default=5,
                   help="model steps each branch executes after its history (default 5)")

    t = sub.add_parser("tasks", help="make a fixed task set of held-out expert segments")
    t.add_argument("--env", choices=("pusht", "wall"), required=True)
    t.add_argument("--horizon", type=int, required=True, help="T, in model steps")
    t.add_argument("--n", type=int, default=50, help="number of tasks (default 50)")
    t.add_argument("--frameskip", type=int, default=5, help="env steps per model step (default 5)")
    t.add_argument("--split", choices=("val", "test"), default="val",
                   help="seed range: val (for every choice of preset, model or option) or test (for reporting)")
    t.add_argument("--out", type=Path, default=None, help="folder (default: the shipped gvpwm_ros/tasksets/<split>)")

    i = sub.add_parser("info", help="print a dataset's or task set's summary")
    i.add_argument("path", type=Path, help="dataset folder or task-set .npz")


def main(args: argparse.Namespace) -> int:
    if args.action == "collect":
        from gvpwm_ros.data.collect import CollectConfig, collect

        cfg = CollectConfig(env=args.env, split=args.split, episodes=args.episodes, first_episode=args.first_episode,
                            steps=args.steps,
                            expert_fraction=args.expert_fraction, resolution=args.resolution,
                            shard_size=args.shard_size, workers=args.workers)
        meta = collect(cfg, args.out)
        _print_summary(meta)
        return 0
    if args.action == "collect-planner":
        from gvpwm_ros.cli.eval import parse_overrides
        from gvpwm_ros.data.planner_rollouts import PlannerCollectConfig, collect_planner

        cfg = PlannerCollectConfig(env=args.env, horizon=args.horizon, episodes=args.episodes,
                                   first_task=args.first_task, method=args.method,
                                   preset=args.preset, source=args.source, world_model=args.world_model,
                                   overrides=parse_overrides(args.set), shard_size=args.shard_size,
                                   workers=args.workers, branches=args.branches, branch_last=args.branch_last,
                                   branch_steps=args.branch_steps)
        meta = collect_planner(cfg, args.out)
        _print_summary(meta)
        return 0
    if args.action == "tasks":
        from gvpwm_ros.data.tasks import make_taskset, save_taskset, taskset_path

        if args.n < 1 or args.horizon < 1:
            raise ValueError("--n and --horizon must be positive")
        tasks = make_taskset(args.env, args.horizon, args.n, args.frameskip, split=args.split)
        path = taskset_path(args.env, args.horizon, args.out, args.split)
        meta = save_taskset(tasks, path, args.split)
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
        print(json.dumps(meta["difficulty"], indent=1))
        return 0
    return _info(args.path)


def _print_summary(meta: dict) -> None:
    keys = ("env", "resolution", "episodes", "size_bytes", "collection")
    print(json.dumps({k: meta[k] for k in keys if k in meta}, indent=1))


def _info(path: Path) -> int:
    if path.suffix == ".npz":
        import numpy as np

        if not path.exists():
            raise FileNotFoundError(f"{path} not found")
        with np.load(path) as z:
            if "meta" not in z.files:
                raise ValueError(f"{path} is not a task set")
            print(json.dumps(json.loads(str(z["meta"])), indent=1))
        return 0
    meta_path = path / "meta.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{meta_path} not found: not a dataset folder")
    meta = json.loads(meta_path.read_text())
    _print_summary(meta)
    if "stats" in meta:
        print(json.dumps(meta["stats"], indent=1))
    return 0
