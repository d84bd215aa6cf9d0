"""Pictures of a training run: loss curves, and decoded open-loop rollouts next to the true frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint


def plot_losses(log_path: Path, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    records = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    ae = [r for r in records if r["stage"] == "ae"]
    pred = [r for r in records if r["stage"] == "predictor"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    if ae:
        axes[0].semilogy([r["step"] for r in ae], [r["loss"] for r in ae])
    axes[0].set(title="stage 1: keypoint autoencoder", xlabel="step", ylabel="weighted reconstruction MSE")
    if pred:
        steps = [r["step"] for r in pred]
        axes[1].semilogy(steps, [r["loss"] for r in pred], label="train rollout loss")
        axes[1].semilogy(steps, [r["val_loss"] for r in pred], label="val rollout loss")
        axes[1].semilogy(steps, [r["mse_5"] for r in pred], label="val 5-step keypoint MSE", ls="--")
        axes[1].legend()
    axes[1].set(title="stage 2: predictor on frozen latents", xlabel="step")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


@torch.no_grad()
def rollout_strip(model: WorldModel, data_dir: str, out: Path, windows: int = 4, steps: int = 10,
                  seed: int = 0) -> Path:
    """Rows of true frames (every model step) above the decoded open-loop predictions from the same start."""
    import cv2

    data = load_dataset(data_dir)
    if "expert" in set(data.kinds.tolist()):
        data = data.select(("expert",))
    h, k = model.history, model.frameskip
    rng = np.random.default_rng(seed)
    starts = rng.choice(data.window_starts(h + steps, k), windows, replace=False)
    w = data.windows(starts, h + steps, k)
    b, n = w["obs"].shape[:2]
    z = model.encode(torch.from_numpy(w["obs"].reshape(b * n, *w["obs"].shape[2:])),
                     torch.from_numpy(w["proprio"].reshape(b * n, -1))).view(b, n, -1)
    a = model.normalize_actions(torch.from_numpy(w["action"]).view(b, n - 1, k, -1))
    pred = model.rollout(z[:, :h], a[:, : h - 1], a[:, h - 1:])
    decoded = model.decode(pred.flatten(0, 1)).view(b, steps, *w["obs"].shape[2:]).numpy()
    size = 96
    rows = []
    for i in range(b):
        true = [cv2.resize(f, (size, size), interpolation=cv2.INTER_NEAREST) for f in w["obs"][i, h:]]
        fake = [cv2.resize(f, (size, size), interpolation=cv2.INTER_NEAREST) for f in decoded[i]]
        rows.append(np.concatenate([np.concatenate(true, 1), np.concatenate(fake, 1),
                                    np.full((6, size * steps, 3), 255, np.uint8)], 0))
    image = np.concatenate(rows, 0)
    cv2.imwrite(str(out), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return out


def plot_run(run_dir: str | Path, val_dir: str) -> list[Path]:
    run_dir = Path(run_dir)
    model, _ = load_checkpoint(run_dir / "model.pt")
    return [plot_losses(run_dir / "log.jsonl", run_dir / "losses.png"),
            rollout_strip(model, val_dir, run_dir / "rollouts.png")]
