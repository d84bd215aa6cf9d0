"""`gvpwm video train|generate`: the first-last-frame video generator trained here, and plans pre-generated with it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = ("train the first-last-frame video generator (train), pre-generate a task set's video plans (generate), score "
        "plans' physical plausibility from their pixels (quality)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="<action>", required=True)

    t = sub.add_parser("train", help="train the generator on a dataset's expert episodes (resumable)")
    t.add_argument("--env", choices=("pusht", "wall"), required=True)
    t.add_argument("--data", nargs="+", required=True, metavar="DIR",
                   help="dataset folder(s) from gvpwm data collect (train split); their expert episodes are used")
    t.add_argument("--out", required=True, help="run folder: model.pt, manifest.json, state.pt (re-run: continues)")
    t.add_argument("--val", default="", help="validation dataset folder (default: hold out the last tenth of the "
                                             "expert episodes)")
    t.add_argument("--steps", type=int, default=2000, help="optimiser steps (default 2000, ~1-2 h on 2 cores)")
    t.add_argument("--batch-size", type=int, default=16, help="clips per step (default 16)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    t.add_argument("--model", default="{}", help='VideoGenConfig overrides as JSON, e.g. \'{"frames": 17}\'')

    g = sub.add_parser("generate", help="generate a task set's plans into files, one per task")
    g.add_argument("--env", choices=("pusht", "wall"), required=True)
    g.add_argument("--horizon", type=int, required=True, help="T of the task set <env>_T<horizon>")
    g.add_argument("--split", choices=("val", "test"), default="val", help="task set split (default val)")
    g.add_argument("--seed", type=int, default=0, help="generation seed (default 0)")
    g.add_argument("--out", type=Path, required=True, help="folder: <task_id>.npz per task and index.json")
    g.add_argument("--generator", default="", help="checkpoint (default: the shipped <env>_videogen.pt)")
    g.add_argument("--n", type=int, default=None, help="the first n tasks (default all)")
    g.add_argument("--sampling-steps", type=int, default=20, help="DPM-Solver++ steps (default 20)")
    g.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    g.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local (default) or ray: one plan per Ray task (docs/cluster.md)")
    g.add_argument("--address", default=None, help="with --backend ray: the cluster (default a local instance)")
    g.add_argument("--cpus-per-task", type=float, default=1.0, help="with --backend ray: CPUs per plan (1)")
    g.add_argument("--gpus-per-task", type=float, default=0.0, help="with --backend ray: GPUs per plan (0)")

    q = sub.add_parser("quality", help="first/last-frame fidelity and per-frame plausibility detectors over the video "
                                       "sources of a task set (gvpwm_ros/video/quality.py)")
    q.add_argument("--env", choices=("pusht", "wall"), required=True)
    q.add_argument("--horizon", type=int, required=True)
    q.add_argument("--split", choices=("val", "test"), default="val", help="task set split (default val)")
    q.add_argument("--sources", default="", help="comma-separated video sources (default: oracle, generated and "
                                                 "the env's synthetic corruptions)")
    q.add_argument("--seeds", default="0", help="generation seeds of the generated source, comma-separated (0,1,2)")
    q.add_argument("--generator", default="", help="checkpoint (default: the shipped <env>_videogen.pt)")
    q.add_argument("--n", type=int, default=50, help="the first n tasks (default 50)")
    q.add_argument("--out", type=Path, default=Path("results/eval"),
                   help="results folder: writes OUT/SPLIT/video_quality.json (merged per env and T) and "
                        "OUT/SPLIT/plans_<env>_T<T>.png (oracle above generated, 3 tasks)")
    q.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")


def main(args: argparse.Namespace) -> int:
    import torch

    if args.action == "train":
        from gvpwm_ros.video.generator.train import VideoTrainConfig, train

        try:
            overrides = json.loads(args.model)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--model must be a JSON object: {exc}") from None
        if not isinstance(overrides, dict):
            raise ValueError("--model must be a JSON object")
        cfg = VideoTrainConfig(env=args.env, data=args.data, out=args.out, val=args.val, steps=args.steps,
                               batch_size=args.batch_size, seed=args.seed, threads=args.threads, model=overrides)
        path = train(cfg)
        manifest = json.loads((Path(args.out) / "manifest.json").read_text())
        print(json.dumps({"checkpoint": str(path), "size_bytes": manifest["size_bytes"],
                          "parameters": manifest["parameters"], **{k: manifest["training"][k] for k in
                                                                   ("steps", "seconds", "val_loss", "finished")}},
                         indent=1))
        return 0
    torch.set_num_threads(args.threads)
    if args.action == "quality":
        return quality(args)
    from gvpwm_ros.video.generator.pregenerate import pregenerate

    ray_options = None
    if args.backend == "ray":
        from gvpwm_ros.eval.ray_backend import RayOptions

        ray_options = RayOptions(args.address, args.cpus_per_task, args.gpus_per_task)
    index = pregenerate(args.env, args.horizon, args.out, split=args.split, seed=args.seed, generator=args.generator,
                        n=args.n, steps=args.sampling_steps, backend=args.backend, ray_options=ray_options)
    print(json.dumps({"out": str(args.out), "plans": len(index["files"]), "frames": index["frames"],
                      "seconds_this_run": index["seconds_this_run"], "generator": index["settings"]["generator"]},
                     indent=1))
    return 0


def quality(args: argparse.Namespace) -> int:
    import cv2

    from gvpwm_ros.video.quality import DETECTORS, sample_strip, score_sources
    from gvpwm_ros.video.sources import SOURCES

    sources = [s.strip() for s in args.sources.split(",") if s.strip()] or [
        s for s in ("oracle", "generated", "mb10", "teleport", "bilocation", "morph", "rigid_violation")
        if args.env in SOURCES[s].envs]
    seeds = tuple(int(k) for k in args.seeds.split(",") if k.strip())
    rows = score_sources(args.env, args.horizon, sources, args.split, args.n, seeds, args.generator)
    folder = args.out / args.split
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "video_quality.json"
    table = json.loads(path.read_text()) if path.exists() else {}
    table[f"{args.env}_T{args.horizon}"] = {"env": args.env, "horizon": args.horizon, "n": args.n, "sources": rows}
    path.write_text(json.dumps(dict(sorted(table.items())), indent=1) + "\n")
    if "generated" in sources:
        strip = sample_strip(args.env, args.horizon, args.split, seed=seeds[0], generator=args.generator)
        cv2.imwrite(str(folder / f"plans_{args.env}_T{args.horizon}.png"), strip[..., ::-1])
    print("| source | plans | start error | goal error | " + " | ".join(DETECTORS) + " |")
    print("|---|---|---|---|" + "---|" * len(DETECTORS))
    for source, r in rows.items():
        print(f"| {source} | {r['plans']} | {r['start_error_mean']:.1f} | {r['goal_error_mean']:.1f} | "
              + " | ".join(f"{r[f'{d}_plans']:.2f}" for d in DETECTORS) + " |")
    print(f"wrote {path}")
    return 0
