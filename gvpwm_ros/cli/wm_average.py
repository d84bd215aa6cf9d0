"""`gvpwm wm-average`: one world model whose predictor is the weight average of fine-tunes of one model."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "average the predictors of world models fine-tuned from one model (a model soup; same encoder)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoints", nargs="+", help="two or more world-model checkpoints sharing one encoder "
                        "(gvpwm train --encoder-from the same model)")
    parser.add_argument("--out", type=Path, required=True, help="the averaged checkpoint (model.pt)")
    parser.add_argument("--weights", type=float, nargs="+", default=None,
                        help="one positive weight per checkpoint (normalised to sum 1; default: uniform)")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.world_model.average import average_world_models
    from gvpwm_ros.world_model.model import save_checkpoint

    model, meta = average_world_models(args.checkpoints, args.weights)
    save_checkpoint(model, args.out, meta)
    shares = ", ".join(f"{p} ({w:.3f})" for p, w in zip(meta["average"]["checkpoints"], meta["average"]["weights"]))
    print(f"wrote {args.out}: the predictor averaged over {shares}")
    return 0
