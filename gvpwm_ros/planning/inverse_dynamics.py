"""Inverse dynamics for the UniPi baseline: which action chunk turns one frame into the next.

UniPi (Du et al., 2023) executes a video plan with an inverse-dynamics model: given the current observation and
the plan's next frame, one model step (`frameskip` env steps) apart, it predicts the action chunk between them.
Nothing checks that the chunk is feasible or that the plan is: this is the baseline that GVP-WM's world-model
grounding is compared against, given the same plans.

The model is a small conv net on the two frames and their difference (what changed is what the action did),
optionally with the first frame's proprioception, predicting the normalised chunk: the frameskip raw 2-D actions,
each normalised with the dataset's action mean and std, concatenated (2 * frameskip values, as the world model's
actions). The statistics are buffers, so a checkpoint is self-contained.

Checkpoints are `torch.save` dicts of plain values and tensors (format, version, config, state_dict, train), loaded
with `torch.load(weights_only=True)`.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from gvpwm_ros.blobs import read_blob, write_blob
from gvpwm_ros.data.dataset import Dataset
from gvpwm_ros.data.shard_pool import ShardPool

CHECKPOINT_FORMAT = "gvpwm-idm"
CHECKPOINT_VERSION = 1


@dataclass
class IDMConfig:
    """Architecture of the inverse-dynamics model."""

    resolution: int = 64
    """Side of the square RGB frames, pixels (the dataset's)."""
    frameskip: int = 5
    """Env steps between the two frames; the output is their frameskip raw actions."""
    proprio_dim: int = 0
    """Proprioception size fed with the first frame (Push-T 4, Wall 2); 0 uses the frames only, as UniPi does."""
    channels: tuple[int, ...] = (32, 64, 128, 256)
    """Output channels of the stride-2 conv layers."""
    hidden: int = 256
    """Width of the MLP head."""

    def __post_init__(self) -> None:
        self.channels = tuple(int(c) for c in self.channels)  # a loaded config holds a list
        if self.resolution < 8 or self.frameskip < 1 or self.proprio_dim < 0 or self.hidden < 1:
            raise ValueError(f"bad IDMConfig: resolution {self.resolution} (>= 8), frameskip {self.frameskip} (>= 1), "
                             f"proprio_dim {self.proprio_dim} (>= 0), hidden {self.hidden} (>= 1)")
        if not self.channels or min(self.channels) < 1:
            raise ValueError(f"IDMConfig.channels must be positive conv widths, got {self.channels}")

    @property
    def action_dim(self) -> int:
        return 2 * self.frameskip


@dataclass
class IDMTrainConfig:
    """How `train_idm` trains."""

    steps: int = 20_000
    """Optimiser steps at most."""
    minutes: float = 0.0
    """Wall-clock budget; 0 means none. The cosine schedule ends at whichever of steps and minutes comes first."""
    batch_size: int = 64
    """Windows (frame pairs) per step."""
    lr: float = 3e-4
    """Peak AdamW learning rate."""
    lr_min: float = 1e-5
    """Learning rate at the end of the cosine decay."""
    warmup_steps: int = 200
    """Linear warm-up steps."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    grad_clip: float = 1.0
    """Gradient-norm clip."""
    val_every: int = 500
    """Steps between validation losses."""
    val_windows: int = 2048
    """Validation windows at most (a fixed seeded subset)."""
    val_fraction: float = 0.1
    """Without a validation dataset: share of the training episodes held out (the last ones), at least one."""
    checkpoint_every: int = 2000
    """Steps between checkpoints (and one at the end)."""
    seed: int = 0
    """Seeds the initial weights, the batch order and the validation subset."""

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1 or self.val_every < 1 or self.checkpoint_every < 1:
            raise ValueError("steps, batch_size, val_every and checkpoint_every must be positive")
        if self.minutes < 0 or not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"minutes must be >= 0 and val_fraction in [0, 1), got {self.minutes}, "
                             f"{self.val_fraction}")


def _groups(channels: int) -> int:
    return math.gcd(8, channels)


class InverseDynamicsModel(nn.Module):
    """(frame o_t, frame o_{t+k} [, proprio p_t]) -> normalised action chunk a_{t:t+k} (2k values)."""

    def __init__(self, cfg: IDMConfig, action_mean: np.ndarray, action_std: np.ndarray,
                 proprio_mean: np.ndarray | None = None, proprio_std: np.ndarray | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("action_mean", torch.as_tensor(np.asarray(action_mean), dtype=torch.float32))
        self.register_buffer("action_std", torch.as_tensor(np.maximum(np.asarray(action_std), 1e-6),
                                                           dtype=torch.float32))
        p = cfg.proprio_dim
        pm = np.zeros(p) if proprio_mean is None else np.asarray(proprio_mean)
        ps = np.ones(p) if proprio_std is None else np.maximum(np.asarray(proprio_std), 1e-6)
        if self.action_mean.shape != (2,) or self.action_std.shape != (2,) or pm.shape != (p,) or ps.shape != (p,):
            raise ValueError(f"statistics must be (2,) for actions and ({p},) for proprio, got "
                             f"{tuple(self.action_mean.shape)}, {tuple(self.action_std.shape)}, {pm.shape}, {ps.shape}")
        self.register_buffer("proprio_mean", torch.as_tensor(pm, dtype=torch.float32))
        self.register_buffer("proprio_std", torch.as_tensor(ps, dtype=torch.float32))
        layers, prev = [], 9  # o_t, o_{t+k} and o_{t+k} - o_t
        for c in cfg.channels:
            layers += [nn.Conv2d(prev, c, 4, stride=2, padding=1), nn.GroupNorm(_groups(c), c), nn.SiLU()]
            prev = c
        self.encoder = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(4), nn.Flatten())
        self.head = nn.Sequential(
            nn.Linear(prev * 16 + p, cfg.hidden), nn.SiLU(),
            nn.Linear(cfg.hidden, cfg.hidden), nn.SiLU(),
            nn.Linear(cfg.hidden, cfg.action_dim),
        )

    def forward(self, obs: torch.Tensor, next_obs: torch.Tensor, proprio: torch.Tensor | None = None) -> torch.Tensor:
        """(B, R, R, 3) uint8 frames o_t and o_{t+k} [+ (B, P) raw proprio] -> (B, 2k) normalised chunk."""
        a = obs.float().permute(0, 3, 1, 2) / 127.5 - 1.0  # (B, 3, R, R) in [-1, 1]
        b = next_obs.float().permute(0, 3, 1, 2) / 127.5 - 1.0
        h = self.encoder(torch.cat([a, b, b - a], dim=1))  # (B, C * 16)
        if self.cfg.proprio_dim:
            if proprio is None:
                raise ValueError(f"this model takes the first frame's proprio ({self.cfg.proprio_dim} values)")
            h = torch.cat([h, (proprio.float() - self.proprio_mean) / self.proprio_std], dim=1)
        return self.head(h)

    def normalize_actions(self, raw: torch.Tensor) -> torch.Tensor:
        """(..., k, 2) raw env actions -> (..., 2k) normalised chunk."""
        return ((raw - self.action_mean) / self.action_std).flatten(-2)

    def denormalize_actions(self, chunk: torch.Tensor) -> torch.Tensor:
        """(..., 2k) normalised chunk -> (..., k, 2) raw env actions."""
        return chunk.unflatten(-1, (self.cfg.frameskip, 2)) * self.action_std + self.action_mean


def build_model(cfg: IDMConfig, stats: dict) -> InverseDynamicsModel:
    """A fresh model normalising with a dataset's `stats` (meta.json)."""
    p = cfg.proprio_dim
    return InverseDynamicsModel(cfg, stats["action_mean"], stats["action_std"],
                                stats["proprio_mean"][:p] if p else None, stats["proprio_std"][:p] if p else None)


NORMALISATION = ("action_mean", "action_std", "proprio_mean", "proprio_std")


def save_idm(model: InverseDynamicsModel, path: str | Path, train: dict | None = None, half: bool = False) -> Path:
    """Write a checkpoint atomically (a crash mid-write leaves the previous one). `half`: store the weights in
    float16 (half the file; load_idm reads them back into the float32 model), the normalisation in float32."""
    config = asdict(model.cfg)
    config["channels"] = list(config["channels"])
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() and k not in NORMALISATION else v for k, v in state.items()}
    blob = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": config, "state_dict": state,
            "train": dict(train or {}), "storage": "float16" if half else "float32"}
    return write_blob(blob, path)


def load_idm(path: str | Path, map_location: str | torch.device = "cpu") -> InverseDynamicsModel:
    """Load a checkpoint written by `save_idm` (eval mode); errors name the file."""
    path = Path(path)
    blob = read_blob(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "inverse-dynamics",
                     hint="train one with `gvpwm train-idm`", map_location=map_location)
    try:
        cfg = IDMConfig(**blob["config"])
        sd = blob["state_dict"]
        model = InverseDynamicsModel(cfg, sd["action_mean"].numpy(), sd["action_std"].numpy(),
                                     sd["proprio_mean"].numpy(), sd["proprio_std"].numpy())
        model.load_state_dict(sd)  # float16 storage is copied into the float32 parameters
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise ValueError(f"{path}: checkpoint does not match the inverse-dynamics model ({exc})") from exc
    return model.to(map_location).eval()


def idm_train_info(path: str | Path) -> dict:
    """The training record a checkpoint carries (its `train` dict), e.g. to re-save it in float16."""
    return dict(read_blob(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "inverse-dynamics").get("train", {}))


def _batch(data: Dataset, starts: np.ndarray, frameskip: int, device: torch.device) -> tuple[torch.Tensor, ...]:
    return _tensors(data.windows(starts, num_frames=2, frameskip=frameskip), frameskip, device)


def _tensors(w: dict[str, np.ndarray], frameskip: int, device: torch.device) -> tuple[torch.Tensor, ...]:
    """Windows of 2 frames (Dataset.windows, ShardPool.sample) -> (o_t, o_{t+k}, p_t, raw chunk (B, k, 2))."""
    return (torch.from_numpy(w["obs"][:, 0]).to(device), torch.from_numpy(w["obs"][:, 1]).to(device),
            torch.from_numpy(w["proprio"][:, 0]).to(device),
            torch.from_numpy(w["action"][:, 0].reshape(len(w["obs"]), frameskip, 2)).to(device))


def _loss(model: InverseDynamicsModel, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
    obs, nxt, proprio, raw = batch
    p = model.cfg.proprio_dim
    pred = model(obs, nxt, proprio[:, :p] if p else None)
    return F.mse_loss(pred, model.normalize_actions(raw))


@torch.no_grad()
def evaluate(model: InverseDynamicsModel, data: Dataset, starts: np.ndarray, batch_size: int = 256) -> float:
    """Mean squared error on the normalised chunks of the windows starting at `starts`."""
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    total = 0.0
    for i in range(0, len(starts), batch_size):
        chunk = starts[i:i + batch_size]
        total += float(_loss(model, _batch(data, chunk, model.cfg.frameskip, device))) * len(chunk)
    model.train(was_training)
    return total / max(len(starts), 1)


def _check_data(data: Dataset, cfg: IDMConfig, what: str) -> None:
    if data.obs.shape[1] != cfg.resolution:
        raise ValueError(f"{what} frames are {data.obs.shape[1]} px, the model's resolution is {cfg.resolution}")
    if cfg.proprio_dim > data.proprio.shape[1]:
        raise ValueError(f"{what} has {data.proprio.shape[1]} proprio values, the model wants {cfg.proprio_dim}")


def train_idm(data: Dataset | ShardPool, cfg: IDMConfig, tcfg: IDMTrainConfig, out: str | Path | None = None,
              val_data: Dataset | None = None, device: str | torch.device = "cpu",
              progress: bool = True) -> tuple[InverseDynamicsModel, dict]:
    """Train on every 2-frame window of `data` at cfg.frameskip; returns the model and a log of the losses.

    `data` is a dataset in memory, or a ShardPool of 2-frame windows at cfg.frameskip for data larger than memory
    (which then needs `val_data`). Validation uses `val_data`, or else the last episodes of `data` (held out from
    training). Checkpoints go to `out` every tcfg.checkpoint_every steps and at the end. Seeds torch's global
    generator with tcfg.seed."""
    device = torch.device(device)
    pool = data if isinstance(data, ShardPool) else None
    if pool is not None:
        if (pool.num_frames, pool.frameskip) != (2, cfg.frameskip):
            raise ValueError(f"the shard pool cuts {pool.num_frames}-frame windows at frame skip {pool.frameskip}; "
                             f"the model wants 2 frames at {cfg.frameskip}")
        if val_data is None:
            raise ValueError("training from a shard pool needs a validation dataset (val_data)")
        data = pool.index
        _check_data(pool.shards[0][0], cfg, "training data")
    else:
        _check_data(data, cfg, "training data")
    torch.manual_seed(tcfg.seed)
    rng = np.random.default_rng(tcfg.seed)
    starts = data.window_starts(num_frames=2, frameskip=cfg.frameskip)
    if val_data is not None:
        _check_data(val_data, cfg, "validation data")
        val_set, val_starts = val_data, val_data.window_starts(num_frames=2, frameskip=cfg.frameskip)
    else:
        n_eps = len(data.episode_start)
        held = max(1, int(round(tcfg.val_fraction * n_eps))) if n_eps > 1 and tcfg.val_fraction > 0 else 0
        is_val = data.episode_of(starts) >= n_eps - held
        val_set, val_starts, starts = data, starts[is_val], starts[~is_val]
    if len(starts) == 0:
        raise ValueError(f"no training windows: episodes must be longer than frameskip {cfg.frameskip} steps")
    if len(val_starts) > tcfg.val_windows:
        val_starts = np.sort(rng.choice(val_starts, tcfg.val_windows, replace=False))

    model = build_model(cfg, data.stats).to(device).train()
    opt = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    budget = tcfg.minutes * 60.0
    log = {"train_loss": [], "val_loss": [], "windows": int(len(starts)), "val_windows": int(len(val_starts))}

    def validate(step: int) -> None:
        if len(val_starts):
            log["val_loss"].append((step, evaluate(model, val_set, val_starts)))

    def checkpoint(step: int) -> None:
        if out is not None:
            save_idm(model, out, {"step": step, "val_loss": log["val_loss"][-1][1] if log["val_loss"] else None,
                                  "train_config": asdict(tcfg), "env": data.meta.get("env", "")})

    validate(0)
    t0, step, smooth = time.time(), 0, None
    bar = tqdm(total=tcfg.steps, desc="train-idm", unit="step", disable=not progress)
    while step < tcfg.steps:
        elapsed = time.time() - t0
        if budget and elapsed >= budget:
            break
        frac = max(step / tcfg.steps, elapsed / budget if budget else 0.0)
        lr = tcfg.lr_min + 0.5 * (tcfg.lr - tcfg.lr_min) * (1.0 + math.cos(math.pi * frac))
        lr *= min(1.0, (step + 1) / tcfg.warmup_steps) if tcfg.warmup_steps else 1.0
        for group in opt.param_groups:
            group["lr"] = lr
        if pool is not None:
            batch = _tensors(pool.sample(tcfg.batch_size), cfg.frameskip, device)
        else:
            batch = _batch(data, rng.choice(starts, tcfg.batch_size), cfg.frameskip, device)
        loss = _loss(model, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
        opt.step()
        step += 1
        value = loss.item()
        smooth = value if smooth is None else 0.98 * smooth + 0.02 * value
        log["train_loss"].append(value)
        if step % tcfg.val_every == 0:
            validate(step)
        if step % tcfg.checkpoint_every == 0:
            checkpoint(step)
        bar.update(1)
        bar.set_postfix(loss=f"{smooth:.4f}", val=f"{log['val_loss'][-1][1]:.4f}" if log["val_loss"] else "-")
    bar.close()
    if not log["val_loss"] or log["val_loss"][-1][0] != step:
        validate(step)
    checkpoint(step)
    log.update(steps=step, seconds=round(time.time() - t0, 2))
    if pool is not None:
        log.update(shards=len(pool.files), resident_shards=pool.resident, shard_swaps=pool.swaps)
    return model.eval(), log
