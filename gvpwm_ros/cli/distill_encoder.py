"""`gvpwm distill-encoder`: make a world model's encoder robust to motion blur and camera looks (world_model/blur_robust.py)."""

from __future__ import annotations

import argparse

HELP = ("fine-tune a world model's encoder so motion-blurred video frames (and, with --look-fraction, frames in "
        "other cameras' looks) encode as their sharp own-look frames do")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="teacher world model (.pt): its encoder is distilled")
    parser.add_argument("--data", required=True, nargs="+", metavar="DIR", help="training dataset folder(s)")
    parser.add_argument("--val", required=True, help="validation dataset folder (val split)")
    parser.add_argument("--out", required=True, help="run folder: model.pt and log.jsonl")
    parser.add_argument("--minutes", type=float, default=15.0, help="wall-clock budget (default 15)")
    parser.add_argument("--max-steps", type=int, default=0,
                        help="stop after this many steps and decay the learning rate over them (with a --minutes "
                             "large enough, the same run on a machine of any speed; default 0: no cap)")
    parser.add_argument("--max-window", type=int, default=12, help="largest blur window drawn, env steps (default 12)")
    parser.add_argument("--sharp-fraction", type=float, default=0.25,
                        help="share of sharp frames in each batch (default 0.25)")
    parser.add_argument("--look-fraction", type=float, default=0.0,
                        help="share of each batch drawn in random camera looks (Push-T): appearance robustness for "
                             "other cameras (default 0: blur only)")
    parser.add_argument("--future-goal-fraction", type=float, default=0.0,
                        help="share of drawn goal regions placed where the block is later in the same episode, as "
                             "a task's goal is (default 0: the published goal or a random pose)")
    parser.add_argument("--adapter", type=int, default=0,
                        help="train an appearance adapter of this width in front of the frozen encoder instead of "
                             "fine-tuning it (world_model/appearance.py; default 0: fine-tune the encoder)")
    parser.add_argument("--init", default="", metavar="MODEL",
                        help="start from a previous run's model.pt of the same teacher (its adapter or fine-tuned "
                             "encoder) with a fresh learning-rate schedule: a longer run in parts (default: the "
                             "teacher)")
    parser.add_argument("--episodes", type=int, default=200, help="training episodes loaded (default 200)")
    parser.add_argument("--lr", type=float, default=3e-4, help="peak learning rate (default 3e-4)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.world_model.blur_robust import BlurDistillConfig, distill

    cfg = BlurDistillConfig(checkpoint=args.checkpoint, data=args.data, val=args.val, out=args.out,
                            minutes=args.minutes, max_steps=args.max_steps, max_window=args.max_window,
                            sharp_fraction=args.sharp_fraction, look_fraction=args.look_fraction,
                            future_goal_fraction=args.future_goal_fraction,
                            adapter=args.adapter, init=args.init,
                            episodes=args.episodes, lr=args.lr, seed=args.seed, threads=args.threads)
    ckpt = distill(cfg)
    print(f"checkpoint: {ckpt}")
    return 0
