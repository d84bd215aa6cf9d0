"""`gvpwm wm-eval`: is the world model good enough to plan with? Judged by the state read back from its latents.

Latent MSE alone misleads: a predictor can beat copy-last on MSE and still lose the block's pose. So a small probe,
fitted on train-split frozen latents, reads the true state from
  - held-out frozen latents (does E_phi keep the pose?), and
  - the predictor's open-loop rollouts at 1, 5, 10 and 25 model steps (do imagined futures keep it?),
next to the copy-the-last-latent baseline in the same units.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
from tqdm import tqdm

from gvpwm_ros.data.dataset import Dataset, load_dataset
from gvpwm_ros.envs.pusht_geometry import wrap_angle
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint
from gvpwm_ros.world_model.train import latent_table

HORIZONS = (1, 5, 10, 25)


@dataclass
class EvalConfig:
    checkpoint: str
    train: str = "data/pusht_train"
    """Dataset the probe is fitted on (train split: the probe's own training data)."""
    heldout: str = "data/pusht_test"
    """Held-out dataset (test split) the figures come from."""
    kinds: tuple[str, ...] = ("expert",)
    """Episode kinds scored (the task distribution: expert segments)."""
    probe_frames: int = 120_000
    probe_steps: int = 4000
    windows: int = 1000
    seed: int = 0
    threads: int = 2
    probe: str | None = None
    """A probe saved by an earlier wm-eval (--save-probe) to reuse instead of fitting one.
    The probe reads only the encoder's latents, so a predictor trained on a frozen encoder (gvpwm train
    --encoder-from) is scored with its encoder's probe: the same figures for the frozen latent, in seconds instead
    of the probe's quarter of an hour."""


def probe_targets(env: str, state: np.ndarray) -> np.ndarray:
    """What the probe regresses: Push-T agent xy, block xy, cos, sin of the block angle; Wall dot xy."""
    if env == "pusht":
        return np.concatenate([state[..., :4], np.cos(state[..., 4:5]), np.sin(state[..., 4:5])], axis=-1)
    return state[..., :2]


class Probe(nn.Module):
    """A small MLP from the visual latent to the state: the pose may be held nonlinearly (a linear probe fails)."""

    def __init__(self, d_in: int, d_out: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_in, 256), nn.GELU(), nn.Linear(256, 256), nn.GELU(), nn.Linear(256, d_out))
        self.register_buffer("mu", torch.zeros(d_out))
        self.register_buffer("sd", torch.ones(d_out))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z) * self.sd + self.mu


@torch.enable_grad()
def fit_probe(z: np.ndarray, y: np.ndarray, steps: int, seed: int) -> Probe:
    torch.manual_seed(seed)
    probe = Probe(z.shape[1], y.shape[1])
    probe.mu.copy_(torch.from_numpy(y.mean(0)).float())
    probe.sd.copy_(torch.from_numpy(y.std(0) + 1e-6).float())
    zt, yt = torch.from_numpy(z).float(), torch.from_numpy(y).float()
    opt = torch.optim.AdamW(probe.parameters(), lr=2e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    rng = np.random.default_rng(seed)
    for _ in tqdm(range(steps), desc="fit probe", leave=False):
        idx = torch.from_numpy(rng.integers(0, len(zt), 512))
        loss = (((probe(zt[idx]) - yt[idx]) / probe.sd) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    probe.eval()
    return probe


def pose_errors(env: str, pred: np.ndarray, state: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample errors of probe outputs against true states, in env units and degrees."""
    if env == "wall":
        return {"dot_position": np.linalg.norm(pred[..., :2] - state[..., :2], axis=-1)}
    angle = np.arctan2(pred[..., 5], pred[..., 4])
    return {
        "agent_position": np.linalg.norm(pred[..., :2] - state[..., :2], axis=-1),
        "block_position": np.linalg.norm(pred[..., 2:4] - state[..., 2:4], axis=-1),
        "block_angle_deg": np.rad2deg(np.abs(wrap_angle(angle - state[..., 4]))),
    }


def _summary(errors: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    return {k: {"median": round(float(np.median(v)), 3), "p90": round(float(np.percentile(v, 90)), 3)}
            for k, v in errors.items()}


def state_distance(env: str, a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
    """Copy-last in state units: how far the true state moved (the error of predicting 'nothing changes')."""
    if env == "wall":
        return {"dot_position": np.linalg.norm(a[..., :2] - b[..., :2], axis=-1)}
    return {"agent_position": np.linalg.norm(a[..., :2] - b[..., :2], axis=-1),
            "block_position": np.linalg.norm(a[..., 2:4] - b[..., 2:4], axis=-1),
            "block_angle_deg": np.rad2deg(np.abs(wrap_angle(a[..., 4] - b[..., 4])))}


def save_probe(probe: Probe, path: Path) -> None:
    torch.save({"d_in": probe.net[0].in_features, "d_out": probe.net[-1].out_features,
                "state": probe.state_dict()}, path)


def load_probe(path: Path) -> Probe:
    payload = torch.load(path, weights_only=True)
    probe = Probe(payload["d_in"], payload["d_out"])
    probe.load_state_dict(payload["state"])
    probe.eval()
    return probe


def rollout_horizons(episode_frames: int, history: int, frameskip: int) -> tuple[int, ...]:
    """HORIZONS that fit in an episode of `episode_frames` frames after an H-frame history; if the longest does not
    fit (Wall's 120-step episodes hold 22 model steps after the history), the longest that does replaces it."""
    longest = (episode_frames - 1) // frameskip - (history - 1)  # window_starts needs (H + n - 1) k < frames
    if longest < 1:
        raise ValueError(f"episodes of {episode_frames} frames hold no {history}-frame history and a model step")
    fitting = tuple(n for n in HORIZONS if n <= longest)
    return fitting if max(HORIZONS) in fitting else (*fitting, longest)


@torch.no_grad()
def evaluate(cfg: EvalConfig, model: WorldModel | None = None, probe_out: Path | None = None) -> dict:
    torch.set_num_threads(cfg.threads)
    t0 = time.time()
    if model is None:
        model, _ = load_checkpoint(cfg.checkpoint)
    env = model.cfg.env
    rng = np.random.default_rng(cfg.seed)
    train: Dataset = load_dataset(cfg.train, with_obs=False)  # the probe's frames are read shard by shard
    held: Dataset = load_dataset(cfg.heldout).select(cfg.kinds)
    if train.meta["collect"]["split"] == held.meta["collect"]["split"]:
        raise ValueError("the probe's training data and the held-out data come from the same split")

    # 1. Probe on frozen train latents (visual part only: the image must hold the pose, not the proprio). The
    # frames are drawn even when a saved probe is reused, so that the rollout windows below are the same either way.
    idx = np.sort(rng.choice(train.num_frames, min(cfg.probe_frames, train.num_frames), replace=False))
    if cfg.probe is not None:
        probe = load_probe(Path(cfg.probe))
        targets = probe_targets(env, held.state[:1]).shape[1]
        if (probe.net[0].in_features, probe.net[-1].out_features) != (model.visual_dim, targets):
            raise ValueError(f"probe {cfg.probe} maps {probe.net[0].in_features} latent entries to "
                             f"{probe.net[-1].out_features} targets, but this {env} model's visual latent has "
                             f"{model.visual_dim} entries and {targets} targets: a probe of another encoder")
    else:
        sub = Dataset(train.meta, train.obs_at(idx), train.proprio[idx], train.state[idx], train.action[idx],
                      np.array([0]), np.array([len(idx)]), train.seeds[:1], train.kinds[:1], train.layouts[:1])
        z_train = latent_table(model, sub, "encode probe frames")[:, : model.visual_dim]
        probe = fit_probe(z_train, probe_targets(env, sub.state), cfg.probe_steps, cfg.seed)
        del sub
    if probe_out is not None:
        save_probe(probe, probe_out)
    del train
    # 2. Held-out frozen latents.
    z_held = latent_table(model, held, "encode held-out")
    frozen = probe(torch.from_numpy(z_held[:, : model.visual_dim])).numpy()
    result: dict = {"env": env, "checkpoint": cfg.checkpoint, "eval_config": asdict(cfg),
                    "heldout_frames": int(len(held.obs)), "frozen_probe": _summary(pose_errors(env, frozen, held.state))}
    # 3. Open-loop rollouts from real 3-frame histories of held-out expert windows.
    h, k = model.history, model.frameskip
    horizons = rollout_horizons(int(held.episode_length.max()), h, k)
    n_max = max(horizons)
    starts = held.window_starts(h + n_max, k)
    starts = np.sort(rng.choice(starts, min(cfg.windows, len(starts)), replace=False))
    frames = starts[:, None] + k * np.arange(h + n_max)[None]
    steps = starts[:, None] + np.arange((h + n_max - 1) * k)[None]
    z = torch.from_numpy(z_held[frames])
    raw = torch.from_numpy(held.action[steps].reshape(len(starts), h + n_max - 1, k, -1))
    a = model.normalize_actions(raw)
    pred = model.rollout(z[:, :h], a[:, : h - 1], a[:, h - 1:])  # (W, 25, D)
    v = model.visual_dim
    rollouts = {}
    for n in horizons:
        true_z, last_z = z[:, h - 1 + n, :v], z[:, h - 1, :v]
        true_state, last_state = held.state[frames[:, h - 1 + n]], held.state[frames[:, h - 1]]
        pose_pred = probe(pred[:, n - 1, :v]).numpy()
        pose_copy = probe(last_z).numpy()
        rollouts[str(n)] = {
            "latent_mse": round(float(((pred[:, n - 1, :v] - true_z) ** 2).mean()), 6),
            "latent_mse_copy_last": round(float(((last_z - true_z) ** 2).mean()), 6),
            "probe_on_prediction": _summary(pose_errors(env, pose_pred, true_state)),
            "probe_on_copy_last": _summary(pose_errors(env, pose_copy, true_state)),
            "true_copy_last": _summary(state_distance(env, last_state, true_state)),
        }
    result["rollout"] = rollouts
    result["windows"] = int(len(starts))
    result["seconds"] = round(time.time() - t0, 1)
    return result


def format_table(result: dict) -> str:
    """The figures as a Markdown table (medians; p90 in parentheses)."""
    lines = [f"### wm-eval {result['env']} ({result['checkpoint']})", ""]
    fp = result["frozen_probe"]
    lines.append("| figure | " + " | ".join(fp) + " |")
    lines.append("|---" * (len(fp) + 1) + "|")

    def row(name: str, d: dict) -> str:
        return f"| {name} | " + " | ".join(f"{d[k]['median']:.2f} ({d[k]['p90']:.2f})" for k in fp) + " |"

    lines.append(row("frozen latent, probe", fp))
    for n, r in result["rollout"].items():
        lines.append(row(f"{n}-step prediction, probe", r["probe_on_prediction"]))
        lines.append(row(f"{n}-step copy-last latent, probe", r["probe_on_copy_last"]))
        lines.append(row(f"{n}-step copy-last true state", r["true_copy_last"]))
    lines.append("")
    lines.append("| model steps | latent MSE | copy-last latent MSE |")
    lines.append("|---|---|---|")
    for n, r in result["rollout"].items():
        lines.append(f"| {n} | {r['latent_mse']:.5f} | {r['latent_mse_copy_last']:.5f} |")
    return "\n".join(lines)


def write_result(result: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    out.with_suffix(".md").write_text(format_table(result) + "\n")
