"""`gvpwm train`: train the world model (keypoint autoencoder, then the predictor on frozen latents)."""

from __future__ import annotations

import argparse
import json

HELP = "train a world model: stage 1 keypoint autoencoder (then frozen), stage 2 history-3 predictor"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", choices=("pusht", "wall"), required=True)
    parser.add_argument("--data", required=True, nargs="+", metavar="DIR",
                        help="training dataset folder(s) (train split; several: disjoint episodes, concatenated)")
    parser.add_argument("--val", required=True, help="validation dataset folder (val split)")
    parser.add_argument("--out", required=True, help="run folder: model.pt, log.jsonl, plots (resumes if present)")
    parser.add_argument("--ae-minutes", type=float, default=30.0, help="stage 1 wall-clock budget (default 30)")
    parser.add_argument("--predictor-minutes", type=float, default=40.0, help="stage 2 budget (default 40)")
    parser.add_argument("--ae-steps", type=int, default=0,
                        help="stage 1 step budget instead of --ae-minutes (default 0: the wall-clock budget)")
    parser.add_argument("--predictor-steps", type=int, default=0,
                        help="stage 2 step budget instead of --predictor-minutes: the same training on a machine "
                             "of any speed (default 0: the wall-clock budget)")
    parser.add_argument("--pose-weight", type=float, default=1.0,
                        help="stage 1 weight of the privileged pose target (linear head on the keypoints, "
                             "world_model/pose_head.py); 0 = reconstruction only (default 1)")
    parser.add_argument("--encoder-from", default="",
                        help="reuse this checkpoint's frozen encoder: skip stage 1, train a fresh predictor")
    parser.add_argument("--predictor-from", action="store_true",
                        help="with --encoder-from: fine-tune that checkpoint's predictor instead of a fresh one")
    parser.add_argument("--predictor-lr", type=float, default=5e-4,
                        help="stage 2 peak learning rate (default 5e-4; lower it to fine-tune)")
    parser.add_argument("--window-stride", type=int, default=1,
                        help="predictor windows start every N env steps (frameskip: 5x less encoding)")
    parser.add_argument("--extra-data", nargs="+", default=[], metavar="DIR",
                        help="further datasets mixed into every predictor batch, e.g. planner rollouts "
                             "(gvpwm data collect-planner), one folder per round")
    parser.add_argument("--extra-fraction", type=float, default=0.25,
                        help="share of each predictor batch drawn from --extra-data (default 0.25)")
    parser.add_argument("--select", choices=("val", "val_extra"), default="val",
                        help="loss that picks the kept checkpoint: the val set's (default) or the held-out tenth "
                             "of --extra-data's episodes")
    parser.add_argument("--rollout", type=int, default=10,
                        help="autoregressive steps in the predictor's training windows (default 10)")
    parser.add_argument("--pose-loss-weight", type=float, default=0.0,
                        help="predictor loss weight on the pose a linear map reads off the predicted latent "
                             "(block position and angle; default 0: plain latent MSE)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--model", default="{}", help='WorldModelConfig overrides as JSON, e.g. \'{"keypoints": 16}\'')
    precision = parser.add_mutually_exclusive_group()
    precision.add_argument("--bf16", dest="bf16", action="store_true", default=None,
                           help="bf16 autocast for the convolutions (default: where the CPU has bfloat16 units)")
    precision.add_argument("--no-bf16", dest="bf16", action="store_false",
                           help="train in float32 (default on CPUs without bfloat16 units, which emulate it slowly)")


def main(args: argparse.Namespace) -> int:
    from gvpwm_ros.world_model.plots import plot_run
    from gvpwm_ros.world_model.train import TrainConfig, train

    try:
        overrides = json.loads(args.model)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--model must be a JSON object: {exc}") from exc
    cfg = TrainConfig(env=args.env, data=args.data, val=args.val, out=args.out, seed=args.seed,
                      ae_minutes=args.ae_minutes, pose_weight=args.pose_weight, predictor_minutes=args.predictor_minutes,
                      ae_steps=args.ae_steps, predictor_steps=args.predictor_steps, threads=args.threads,
                      bf16=args.bf16, model=overrides, encoder_from=args.encoder_from,
                      predictor_from=args.predictor_from, predictor_lr=args.predictor_lr,
                      window_stride=args.window_stride, extra_data=args.extra_data,
                      extra_fraction=args.extra_fraction, pose_loss_weight=args.pose_loss_weight,
                      select=args.select, rollout=args.rollout)
    ckpt = train(cfg)
    for path in plot_run(args.out, args.val):
        print(f"wrote {path}")
    print(f"checkpoint: {ckpt}")
    return 0
