#!/usr/bin/env python3
"""Copy a trained inverse-dynamics model (UniPi's) into gvpwm_ros/checkpoints/<env>_idm.pt with a manifest.

    .venv/bin/python scripts/ship_idm.py --env pusht --checkpoint runs/pusht_idm/idm.pt --data data/pusht_train \
        --val data/pusht_val --command "gvpwm train-idm --env pusht ..."

Under another name (`--name`) a model ships beside the default, for `gvpwm eval run --idm`.

The manifest holds what tests/test_shipped_models.py checks the shipped file against (its validation MSE on the
normalised action chunks) and how to make it again.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import shutil
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
MAX_BYTES = 20 * 1024 * 1024


def _dataset(folder: Path) -> dict:
    """What a dataset's meta.json says about how it was collected (its split fixes the episode seed range)."""
    meta = json.loads((folder / "meta.json").read_text())
    return {"path": str(folder), "collect": meta.get("collect"), "episodes": meta.get("episodes")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", required=True, choices=("pusht", "wall"))
    p.add_argument("--checkpoint", required=True, type=Path, help="written by gvpwm train-idm --out")
    p.add_argument("--data", required=True, type=Path, nargs="+", help="the training dataset folder(s)")
    p.add_argument("--name", default="", help="file stem (default <env>_idm, the default checkpoint)")
    p.add_argument("--val", type=Path, default=None, help="the validation dataset folder")
    p.add_argument("--command", action="append", default=[], help="a command that made it (repeat, in order)")
    p.add_argument("--half", action="store_true", help="store the weights in float16 (half the file; loaded as "
                   "float32: the shipped IDMs are stored so)")
    args = p.parse_args()

    if args.checkpoint.stat().st_size > MAX_BYTES:
        raise SystemExit(f"{args.checkpoint} is over the 20 MB limit for shipped checkpoints")
    out = ROOT / "gvpwm_ros" / "checkpoints" / f"{args.name or args.env + '_idm'}.pt"
    if args.half:
        from gvpwm_ros.planning.inverse_dynamics import idm_train_info, load_idm, save_idm

        save_idm(load_idm(args.checkpoint), out, train=idm_train_info(args.checkpoint), half=True)
    else:
        shutil.copyfile(args.checkpoint, out)
    blob = torch.load(out, weights_only=True)
    train = dict(blob.get("train", {}))
    if train.get("val_loss") is None:
        raise SystemExit(f"{args.checkpoint} records no validation loss: train it with --val or a held-out share")
    manifest = {
        "checkpoint": out.name,
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "size_bytes": out.stat().st_size,
        "config": blob["config"],
        "storage": blob.get("storage", "float32"),
        "commands": args.command,
        "data": {**{"train" if i == 0 else f"train_{i}": _dataset(f) for i, f in enumerate(args.data)},
                 **({"val": _dataset(args.val)} if args.val else {})},
        "training": train,
        "machine": {"platform": platform.platform(), "torch": torch.__version__},
        "what": "UniPi's inverse dynamics: frames o_t, o_{t+k} -> the k raw actions between them (normalised chunk); "
                "val_loss is the MSE on normalised chunks of the validation windows",
    }
    (out.with_suffix(".json")).write_text(json.dumps(manifest, indent=1) + "\n")
    print(json.dumps({k: manifest[k] for k in ("checkpoint", "size_bytes", "training")}, indent=1))


if __name__ == "__main__":
    main()
