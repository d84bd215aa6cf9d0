"""`gvpwm video train|generate`: the first-last-frame video generator trained here, and plans pre-generated with it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "train the first-last-frame video generator (train), pre-generate a task set's video plans (generate)"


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
    from gvpwm_ros.video.generator.pregenerate import pregenerate

    torch.set_num_threads(args.threads)
    index = pregenerate(args.env, args.horizon, args.out, split=args.split, seed=args.seed, generator=args.generator,
                        n=args.n, steps=args.sampling_steps)
    print(json.dumps({"out": str(args.out), "plans": len(index["files"]), "frames": index["frames"],
                      "seconds_this_run": index["seconds_this_run"], "generator": index["settings"]["generator"]},
                     indent=1))
    return 0
