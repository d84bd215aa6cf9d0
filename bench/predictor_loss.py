"""Compare world-model checkpoints on the same windows of any dataset: the predictor's training objective, per step.

Validation loss in a training log is on the validation split only, and each run logs its own; this scores several
checkpoints on one dataset's windows with the exact loss `gvpwm train` minimises (world_model/train.rollout_loss):
e.g. the shipped model and one trained with planner rollouts (`--extra-data`), on the held-out planner episodes.
Checkpoints that share an encoder (`gvpwm train --encoder-from`) are also scored by the block position the encoder's
probe reads off their predictions: block, agent, and the two together (the joint norm a Push-T success test
thresholds at 20 units).

    python bench/predictor_loss.py data/pusht_planner --episodes-mod 10 9 \
        --checkpoint gvpwm_ros/checkpoints/pusht_wm.pt --checkpoint runs/pusht_dagger1/model.pt \
        --out results/bench/predictor_loss_planner_heldout.json

Since session 24 `gvpwm train` holds its extra data out by seed (a planner episode goes with its refinement
branches): `--seeds-mod 10 9` selects those windows.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.world_model.evaluate import load_probe
from gvpwm_ros.world_model.model import load_checkpoint
from gvpwm_ros.world_model.train import TrainConfig, latent_table, rollout_loss

CHECKPOINTS = Path(__file__).resolve().parents[1] / "gvpwm_ros" / "checkpoints"


@torch.no_grad()
def score(ckpt: str, data, starts: np.ndarray, rollout: int, probe=None) -> dict:
    """Discounted rollout loss and the visual latent MSE after 1, 5 and `rollout` steps on the given windows, and
    with a probe (the encoder's, world_model/evaluate.py) the median block position error at those steps."""
    model, _ = load_checkpoint(ckpt)
    model.eval()
    cfg = TrainConfig(rollout=rollout)
    h, k = model.history, model.frameskip
    n = h + rollout
    frames = starts[:, None] + k * np.arange(n)[None]
    z_all = torch.from_numpy(latent_table(model, data, "encode", frames=np.unique(frames)))  # fp32, as planning
    steps = starts[:, None] + np.arange((n - 1) * k)[None]
    z = z_all[frames]
    a = model.normalize_actions(torch.from_numpy(data.action[steps].reshape(len(starts), n - 1, k, -1)))
    loss, m = rollout_loss(model, z, a, cfg)
    per_step = m["mse_per_step"]
    row = {"checkpoint": ckpt, "loss": float(loss), "visual_mse_1": per_step[0], "visual_mse_5": per_step[4],
           f"visual_mse_{rollout}": per_step[-1]}
    if probe is not None:  # Push-T: the positions the probe reads off each prediction, against the true ones
        pred = model.rollout(z[:, :h], a[:, : h - 1], a[:, h - 1:])[..., : model.visual_dim]
        pose = probe(pred.reshape(-1, model.visual_dim)).reshape(len(starts), rollout, -1).numpy()
        truth = data.state[frames[:, h:]]
        errors = {"block": np.linalg.norm(pose[..., 2:4] - truth[..., 2:4], axis=-1),  # (B, R) env units
                  "agent": np.linalg.norm(pose[..., :2] - truth[..., :2], axis=-1),
                  # the success test's joint norm over agent and block position (envs/pusht_geometry.py)
                  "joint": np.linalg.norm(pose[..., :4] - truth[..., :4], axis=-1)}
        for name, err in errors.items():
            for j in (1, 5, rollout):
                row[f"{name}_error_{j}_median"] = float(np.median(err[:, j - 1]))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", help="dataset folder")
    parser.add_argument("--checkpoint", action="append", required=True, help="world-model checkpoint (repeatable)")
    parser.add_argument("--episodes-mod", type=int, nargs=2, metavar=("M", "R"), default=None,
                        help="only episodes whose index i has i %% M == R")
    parser.add_argument("--seeds-mod", type=int, nargs=2, metavar=("M", "R"), default=None,
                        help="only episodes whose seed s has s %% M == R (10 9: gvpwm train's held-out extra "
                             "episodes, a planner episode with its refinement branches)")
    parser.add_argument("--rollout", type=int, default=10, help="autoregressive steps (default 10, as training)")
    parser.add_argument("--probe", default=str(CHECKPOINTS / "pusht_probe.pt"),
                        help="Push-T probe of the checkpoints' (shared) encoder; '' for none")
    parser.add_argument("--max-windows", type=int, default=4096)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = load_dataset(args.data, with_obs=False)
    model, _ = load_checkpoint(args.checkpoint[0])
    starts = data.window_starts(model.history + args.rollout, model.frameskip)
    if args.episodes_mod:
        m, r = args.episodes_mod
        starts = starts[data.episode_of(starts) % m == r]
    if args.seeds_mod:
        m, r = args.seeds_mod
        starts = starts[data.seeds[data.episode_of(starts)] % m == r]
    starts = starts[:: max(1, len(starts) // args.max_windows)][: args.max_windows]
    if len(starts) == 0:
        raise SystemExit(f"{args.data}: no windows of {model.history + args.rollout} frames")
    probe = load_probe(Path(args.probe)) if args.probe and data.meta["env"] == "pusht" else None
    rows = [score(c, data, starts, args.rollout, probe) for c in args.checkpoint]
    for r in rows:
        print(json.dumps(r))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"data": args.data, "episodes_mod": args.episodes_mod,
                                        "seeds_mod": args.seeds_mod, "windows": int(len(starts)),
                                        "rows": rows}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
