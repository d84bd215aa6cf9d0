"""`gvpwm train-idm`: train the inverse-dynamics model that the UniPi baseline executes video plans with."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "train the UniPi baseline's inverse-dynamics model on a collected dataset"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", choices=("pusht", "wall"), required=True)
    parser.add_argument("--data", type=Path, required=True, help="training dataset folder (gvpwm data collect)")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint file to write (.pt)")
    parser.add_argument("--val", type=Path, default=None,
                        help="validation dataset folder (default: hold out the last 10%% of the training episodes)")
    parser.add_argument("--minutes", type=float, default=0.0, help="wall-clock budget (default 0: none)")
    parser.add_argument("--steps", type=int, default=20_000, help="optimiser steps at most (default 20000)")
    parser.add_argument("--batch-size", type=int, default=64, help="frame pairs per step (default 64)")
    parser.add_argument("--frameskip", type=int, default=5, help="env steps between the two frames (default 5)")
    parser.add_argument("--proprio", action="store_true", help="also feed the first frame's proprioception")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--device", default="auto", help="cpu, cuda, or auto (cuda when available)")


def main(args: argparse.Namespace) -> int:
    import torch

    from gvpwm_ros.data.dataset import load_dataset
    from gvpwm_ros.planning.inverse_dynamics import IDMConfig, IDMTrainConfig, train_idm

    data = load_dataset(args.data)
    val = load_dataset(args.val) if args.val is not None else None
    for path, d in ((args.data, data), (args.val, val)):
        if d is not None and d.meta.get("env") != args.env:
            raise ValueError(f"{path} holds {d.meta.get('env')} data, not {args.env}")
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    cfg = IDMConfig(resolution=int(data.meta["resolution"]), frameskip=args.frameskip,
                    proprio_dim=data.proprio.shape[1] if args.proprio else 0)
    tcfg = IDMTrainConfig(steps=args.steps, minutes=args.minutes, batch_size=args.batch_size, seed=args.seed)
    _, log = train_idm(data, cfg, tcfg, out=args.out, val_data=val, device=device)
    val_loss = log["val_loss"][-1][1] if log["val_loss"] else None
    print(json.dumps({"checkpoint": str(args.out), "steps": log["steps"], "seconds": log["seconds"],
                      "windows": log["windows"], "val_windows": log["val_windows"], "val_loss": val_loss,
                      "device": device}, indent=1))
    return 0
