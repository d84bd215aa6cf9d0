"""A blur-robust E_phi: the encoder fine-tuned so that a motion-blurred frame encodes where its sharp frame would.

Why: GVP-WM sees a video plan only through E_phi, and our keypoint encoder was trained on sharp simulator frames.
A generated video smears fast motion; under MB-10 (the paper's heaviest blur) the frozen encoder places the agent
8.4 units off its true position (median, p90 23; `bench/video_latent_error.py`), and on the Push-T tasks where it
is worse than the median, GVP-WM and UniPi both solve 4 of 25 against 12 of 25 below it. A pretrained encoder
like DINO-WM's DINOv2 has seen blurred photographs; ours gets that invariance by distillation:

    student(mean(frames[i - (k-1)//2 : i + k//2 + 1])) ~ teacher(frames[i]),   k ~ U{2 .. max_window}

with sharp frames (k = 1, target the teacher's own latent) in `sharp_fraction` of every batch so that the latent
space the predictor was trained in stays put. The student starts from the teacher, the decoder, predictor and
proprio readout are the teacher's unchanged: the result is a drop-in world model whose encoder the planner uses
for observations, goal and video alike (one E_phi, as in the paper). The windows are drawn from the training
data's episodes with the same centred window as `gvpwm_ros.video.blur` and a range of sizes, not just the
evaluation's 3, 5 and 10.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from gvpwm_ros.data.dataset import load_dataset, load_shard
from gvpwm_ros.video.blur import blur_window
from gvpwm_ros.world_model.keypoints import to_float_images
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint, save_checkpoint


WARMUP = 50  # steps


@dataclass
class BlurDistillConfig:
    checkpoint: str
    """Teacher world model: its encoder is distilled; its decoder, predictor and readout are kept as they are."""
    data: list[str]
    """Env-step datasets (train split) the frame windows come from."""
    val: str
    """Dataset (val split) the figures in the checkpoint's meta come from."""
    out: str
    """Run folder: model.pt, log.jsonl."""
    minutes: float = 15.0
    """Wall-clock budget of the fine-tuning (cosine learning-rate decay over it)."""
    max_steps: int = 0
    """Stop after this many steps, and decay the learning rate over them instead of the budget (0: no cap)."""
    max_window: int = 12
    """Largest blur window k drawn (env-step frames)."""
    sharp_fraction: float = 0.25
    """Share of each batch that is sharp frames (k = 1): keeps the observations' latents where they were."""
    lr: float = 3e-4
    batch: int = 64
    episodes: int = 200
    """Training episodes loaded (whole shards, first ones first): frames for windows, ~0.25 GB per 50 episodes."""
    val_episodes: int = 50
    val_windows: int = 1000
    eval_every: int = 1000
    """Steps between validations (each encodes 2 x val_windows frames per window size: ~10 s at the defaults)."""
    seed: int = 0
    threads: int = 2
    windows: tuple[int, ...] = field(default=(1, 3, 5, 10))
    """Window sizes the validation figures are reported at."""

    def __post_init__(self) -> None:
        if not self.data:
            raise ValueError("BlurDistillConfig.data: give at least one training dataset")
        if not (isinstance(self.max_window, int) and self.max_window >= 2):
            raise ValueError(f"BlurDistillConfig.max_window must be an int >= 2, got {self.max_window!r}")
        if not 0.0 <= self.sharp_fraction < 1.0:
            raise ValueError(f"BlurDistillConfig.sharp_fraction must be in [0, 1), got {self.sharp_fraction!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 0):
            raise ValueError(f"BlurDistillConfig.max_steps must be an int >= 0, got {self.max_steps!r}")
        for name in ("minutes", "lr", "batch", "episodes", "val_episodes", "val_windows", "eval_every", "threads"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BlurDistillConfig.{name} must be > 0, got {getattr(self, name)!r}")


class FrameWindows:
    """Episodes' env-step frames in memory, and centred temporal means over them (the MB-k of video.blur)."""

    def __init__(self, folders: list[str], episodes: int, env: str | None = None) -> None:
        obs, starts, lengths = [], [], []
        offset = 0
        for folder in folders:
            meta = load_dataset(folder, with_obs=False).meta
            if env is not None and meta.get("env") != env:
                raise ValueError(f"{folder} holds {meta.get('env')} data, but the world model is a {env} model")
            for name in meta["shards"]:
                if len(lengths) >= episodes:
                    break
                shard = load_shard(folder, meta, name)
                obs.append(shard.obs)
                starts.extend(offset + shard.episode_start)
                lengths.extend(shard.episode_length)
                offset += len(shard.obs)
        if not lengths:
            raise ValueError(f"no episodes in {folders}")
        self.obs = np.concatenate(obs)
        self.starts, self.lengths = np.asarray(starts), np.asarray(lengths)

    def sample(self, rng: np.random.Generator, n: int, max_window: int, sharp_fraction: float,
               k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(n, R, R, 3) uint8 blurred inputs and (n,) indices of their centre frames (the teacher's targets)."""
        episode = rng.integers(len(self.lengths), size=n)
        inputs, centres = [], []
        for e in episode:
            length, start = int(self.lengths[e]), int(self.starts[e])
            i = int(rng.integers(length))
            size = k if k is not None else 1 if rng.random() < sharp_fraction else int(rng.integers(2, max_window + 1))
            lo, hi = blur_window(i, size, length)
            window = self.obs[start + lo : start + hi].astype(np.float64)
            inputs.append(np.floor(window.mean(0) + 0.5).astype(np.uint8))  # rounded as motion_blur rounds
            centres.append(start + i)
        return np.stack(inputs), np.asarray(centres)


def _encode(encoder: torch.nn.Module, frames: np.ndarray) -> torch.Tensor:
    return encoder(to_float_images(torch.from_numpy(frames))).flatten(1)


def distill_loss(student: torch.nn.Module, teacher: WorldModel, blurred: np.ndarray, sharp: np.ndarray) -> torch.Tensor:
    """MSE between the student's keypoints of the blurred frames and the teacher's of their sharp centre frames."""
    with torch.no_grad():
        target = teacher.encode_visual(torch.from_numpy(sharp))
    return (_encode(student, blurred) - target).pow(2).mean()


@torch.no_grad()
def validate(student: torch.nn.Module, teacher: WorldModel, val: FrameWindows, cfg: BlurDistillConfig,
             with_teacher: bool = True) -> dict:
    """Latent MSE to the teacher's sharp-frame latent per window size, for the student (and the teacher itself)."""
    out = {}
    for k in cfg.windows:
        rng = np.random.default_rng(cfg.seed + 1000 + k)  # the same windows at every evaluation
        x, centres = val.sample(rng, cfg.val_windows, cfg.max_window, 0.0, k=k)
        target = teacher.encode_visual(torch.from_numpy(val.obs[centres]))
        out[f"mb{k}"] = {"student": float((_encode(student, x) - target).pow(2).mean())}
        if with_teacher:
            out[f"mb{k}"]["teacher"] = float((teacher.encode_visual(torch.from_numpy(x)) - target).pow(2).mean())
    return out


def distill(cfg: BlurDistillConfig) -> Path:
    """Fine-tune the teacher's encoder for cfg.minutes and write the world model with it to cfg.out/model.pt."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    teacher, meta = load_checkpoint(cfg.checkpoint)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "log.jsonl"
    log_path.write_text("")
    env = teacher.cfg.env  # the model's own config says which env's frames it encodes
    train, val = FrameWindows(cfg.data, cfg.episodes, env), FrameWindows([cfg.val], cfg.val_episodes, env)
    student = copy.deepcopy(teacher.encoder).train().requires_grad_(True)
    opt = torch.optim.Adam(student.parameters(), lr=cfg.lr)
    before = validate(student.eval(), teacher, val, cfg)
    student.train()
    budget, start, step = cfg.minutes * 60.0, time.perf_counter(), 0
    bar = tqdm(total=int(budget), desc="distill encoder (seconds)", unit="s")
    while (spent := time.perf_counter() - start) < budget and not (cfg.max_steps and step >= cfg.max_steps):
        # Cosine over the wall-clock budget (shared cores change the step speed), or over max_steps if capped.
        # A linear warm-up first: Adam's first steps are full-size whatever the gradient, and the student starts
        # at the teacher, which is where it should stay on sharp frames.
        progress = step / cfg.max_steps if cfg.max_steps else spent / budget
        for group in opt.param_groups:
            group["lr"] = cfg.lr * min(1.0, (step + 1) / WARMUP) * 0.5 * (1 + math.cos(math.pi * progress))
        x, centres = train.sample(rng, cfg.batch, cfg.max_window, cfg.sharp_fraction)
        loss = distill_loss(student, teacher, x, train.obs[centres])
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        record = {"step": step, "seconds": round(spent, 1), "loss": loss.item()}
        if step % cfg.eval_every == 0:
            record["val"] = validate(student.eval(), teacher, val, cfg, with_teacher=False)
            student.train()
            bar.set_postfix(step=step, mb10=f"{record['val'].get('mb10', {}).get('student', float('nan')):.2e}")
        with log_path.open("a") as f:
            f.write(json.dumps(record) + "\n")
        bar.update(int(time.perf_counter() - start) - bar.n)
    bar.close()
    after = validate(student.eval(), teacher, val, cfg)
    model = teacher
    model.encoder.load_state_dict(student.state_dict())
    meta = dict(meta)
    meta["blur_distill"] = {"config": asdict(cfg), "steps": step, "val_before": before, "val_after": after}
    meta["note"] = (f"{cfg.checkpoint} with its encoder distilled for motion blur (world_model/blur_robust.py): "
                    f"{step} steps in {cfg.minutes:g} min; decoder, predictor and proprio readout unchanged")
    ckpt = out / "model.pt"
    save_checkpoint(model, ckpt, meta)
    return ckpt
