"""`gvpwm train-idm`: train the inverse-dynamics model that the UniPi baseline executes video plans with."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "train the UniPi baseline's inverse-dynamics model on a collected dataset"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", choices=("pusht", "wall"), required=True)
    parser.add_argument("--data", type=Path, nargs="+", required=True,
                        help="training dataset folder(s) (gvpwm data collect; several must hold different episodes)")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint file to write (.pt)")
    parser.add_argument("--val", type=Path, default=None,
                        help="validation dataset folder (default: hold out the last 10%% of the training episodes)")
    parser.add_argument("--minutes", type=float, default=0.0, help="wall-clock budget (default 0: none)")
    parser.add_argument("--steps", type=int, default=20_000, help="optimiser steps at most (default 20000)")
    parser.add_argument("--batch-size", type=int, default=64, help="frame pairs per step (default 64)")
    parser.add_argument("--frameskip", type=int, default=5, help="env steps between the two frames (default 5)")
    parser.add_argument("--proprio", action="store_true", help="also feed the first frame's proprioception")
    parser.add_argument("--frames-gb", type=float, default=12.0,
                        help="memory for frames (default 12): larger data is streamed, that many GB of shards "
                             "resident at a time, one swapped every --swap-every steps")
    parser.add_argument("--swap-every", type=int, default=20, help="steps between shard swaps when streaming")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--device", default="auto", help="cpu, cuda, or auto (cuda when available)")


def main(args: argparse.Namespace) -> int:
    import torch

    from gvpwm_ros.data.dataset import load_dataset, load_training_data
    from gvpwm_ros.data.shard_pool import ShardPool, frame_bytes, shard_files
    from gvpwm_ros.planning.inverse_dynamics import IDMConfig, IDMTrainConfig, train_idm

    if args.frames_gb <= 0 or args.swap_every < 1:
        raise ValueError(f"--frames-gb must be > 0 and --swap-every >= 1, got {args.frames_gb}, {args.swap_every}")
    folders = [str(f) for f in args.data]
    index = load_training_data(folders, with_obs=False)  # every episode but no frames: sizes, stats, overlap check
    val = load_dataset(args.val) if args.val is not None else None
    for path, d in ((" ".join(folders), index), (args.val, val)):
        if d is not None and d.meta.get("env") != args.env:
            raise ValueError(f"{path} holds {d.meta.get('env')} data, not {args.env}")
    need, budget = frame_bytes(index), args.frames_gb * 1e9
    if need <= budget:
        data = load_training_data(folders, with_obs=True)
    else:
        if val is None:
            raise ValueError(f"the frames of {' '.join(folders)} ({need / 1e9:.1f} GB) exceed --frames-gb "
                             f"{args.frames_gb:g}: streaming them needs a validation folder (--val)")
        resident = max(2, int(budget // (need / len(shard_files(index)))))
        data = ShardPool(index, resident=resident, frameskip=args.frameskip, swap_every=args.swap_every,
                         seed=args.seed)
        print(f"train-idm: {need / 1e9:.1f} GB of frames > --frames-gb {args.frames_gb:g}: streaming "
              f"{data.resident} of {len(data.files)} shards at a time, one swapped every {args.swap_every} steps")
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    cfg = IDMConfig(resolution=int(index.meta["resolution"]), frameskip=args.frameskip,
                    proprio_dim=index.proprio.shape[1] if args.proprio else 0)
    tcfg = IDMTrainConfig(steps=args.steps, minutes=args.minutes, batch_size=args.batch_size, seed=args.seed)
    _, log = train_idm(data, cfg, tcfg, out=args.out, val_data=val, device=device)
    val_loss = log["val_loss"][-1][1] if log["val_loss"] else None
    print(json.dumps({"checkpoint": str(args.out), "data": folders, "steps": log["steps"], "seconds": log["seconds"],
                      "windows": log["windows"], "val_windows": log["val_windows"], "val_loss": val_loss,
                      **{k: log[k] for k in ("shards", "resident_shards", "shard_swaps") if k in log},
                      "device": device}, indent=1))
    return 0
