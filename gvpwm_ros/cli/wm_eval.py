"""`gvpwm wm-eval`: held-out figures of a world model (probe on frozen and predicted latents, rollout errors)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "evaluate a world model on held-out data: state probes on frozen and predicted latents vs copy-last"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="world-model checkpoint (model.pt)")
    parser.add_argument("--train", required=True, help="train-split dataset the probe is fitted on (read with --probe "
                        "too, so that the rollout windows are the ones a fitted run scores)")
    parser.add_argument("--heldout", required=True, help="test-split dataset the figures come from")
    parser.add_argument("--out", type=Path, required=True, help="JSON output (a .md table is written beside it)")
    parser.add_argument("--kinds", default="expert", help="episode kinds scored, comma-separated (default expert)")
    parser.add_argument("--windows", type=int, default=1000, help="rollout windows (default 1000)")
    parser.add_argument("--probe-frames", type=int, default=120_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save-probe", type=Path, default=None, help="also save the fitted probe (for shipping)")
    parser.add_argument("--probe", default=None,
                        help="reuse a probe saved by an earlier wm-eval of a model with the same encoder instead of "
                             "fitting one (a predictor trained with gvpwm train --encoder-from)")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.world_model.evaluate import EvalConfig, evaluate, format_table, write_result

    cfg = EvalConfig(checkpoint=args.checkpoint, train=args.train, heldout=args.heldout,
                     kinds=tuple(args.kinds.split(",")), windows=args.windows, probe_frames=args.probe_frames,
                     seed=args.seed, probe=args.probe)
    result = evaluate(cfg, probe_out=args.save_probe)
    write_result(result, args.out)
    print(format_table(result))
    print(f"wrote {args.out}")
    return 0
