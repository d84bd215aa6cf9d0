"""Training of the world model in two stages, as the paper requires a frozen encoder:

1. the keypoint autoencoder on single frames (E_phi and a decoder for pictures), with the simulator's pose as an
   optional privileged target of a linear head on the keypoints (pose_head.py says why);
2. E_phi frozen: every frame is encoded once, then f_psi learns multi-step rollouts on those latents.

Seeded, resumable (stage 1 from its checkpoint; stage 2 from predictor_resume.pt, saved every checkpoint_every_s,
with the encoded latents cached in latents.pt), JSONL logs, tqdm progress, PNG plots at the end. A wall-clock
budget resumes with the time it had left; a step budget (predictor_steps) ends bit-identical to an uninterrupted run.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from gvpwm_ros.data.dataset import Dataset, concat_datasets, load_dataset, load_training_data
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.keypoints import reconstruction_loss, to_float_images
from gvpwm_ros.world_model.model import WorldModel, fit_proprio_readout, load_checkpoint, save_checkpoint
from gvpwm_ros.world_model.pose_head import PoseHead, frame_pose_targets


@dataclass
class TrainConfig:
    """`gvpwm train` settings."""

    env: str = "pusht"
    data: str | list[str] = "data/pusht_train"
    """Training dataset folder (train split), or several with disjoint episodes (e.g. `gvpwm data collect
    --first-episode`), concatenated; a fresh model's normalisation statistics are the first folder's."""
    val: str = "data/pusht_val"
    """Validation dataset folder (val split): model selection only."""
    out: str = "runs/pusht"
    """Run folder: checkpoints, log.jsonl, plots."""
    seed: int = 0
    ae_minutes: float = 30.0
    """Wall-clock budget of stage 1 (autoencoder), unless ae_steps is set."""
    predictor_minutes: float = 40.0
    """Wall-clock budget of stage 2 (predictor), unless predictor_steps is set."""
    ae_steps: int = 0
    predictor_steps: int = 0
    """Step budgets of the two stages; 0 (the default) leaves each stage to its wall-clock budget. A step budget
    trains the same model on a machine of any speed (a host taking half the CPU halves the steps a wall-clock budget
    gets): use it to repeat a run, e.g. the 12,150 predictor steps v4 reached in its 40 minutes."""
    ae_batch: int = 128
    ae_lr: float = 1e-3
    predictor_batch: int = 256
    predictor_lr: float = 5e-4
    pose_weight: float = 1.0
    """Stage 1 only: weight of the privileged pose target (world_model/pose_head.py: a linear head reads the
    simulator's pose from the keypoints). 0 trains the autoencoder on reconstruction alone."""
    rollout: int = 10
    """Autoregressive steps in the predictor's training windows."""
    window_stride: int = 1
    """Predictor training windows start every `window_stride` env steps of an episode. Windows one step apart are
    near duplicates; with window_stride = frameskip only every frameskip-th frame is ever encoded, which makes a
    dataset 5x larger as cheap to encode (encoding runs at ~1,000 frames/s here)."""
    pose_loss_weight: float = 0.0
    """Stage 2: weight of a loss on the pose a linear map reads off the predicted visual latent (pose_map_from_latents,
    fitted once on the training latents and states). 0 is the plain latent MSE of the shipped models."""
    rollout_discount: float = 0.95
    """Weight of rollout step k is discount^k."""
    proprio_loss_weight: float = 0.2
    """Weight of the proprio part of the latent in the predictor loss (keypoints weigh 1)."""
    weight_decay: float = 0.01
    bf16: bool | None = None
    """bf16 autocast for the convolutions: 2 to 2.5x faster on CPUs with bfloat16 units (AMX, AVX512-BF16), and far
    slower on CPUs without them, which emulate it (an AMD EPYC, one thread: 15 frames/s encoded against 236 in
    float32, bench/encode_speed.py). None (the default) picks it where the CPU has the units (cpu_has_bf16); True
    or False forces it."""
    threads: int = 2
    checkpoint_every_s: float = 300.0
    """How often each stage saves what a resumed run continues from (stage 2: predictor_resume.pt)."""
    model: dict = field(default_factory=dict)
    """WorldModelConfig overrides (e.g. {"keypoints": 16})."""
    encoder_from: str = ""
    """A world-model checkpoint whose pre-trained encoder (with its decoder, config and normalisation statistics)
    is reused frozen: stage 1 is skipped and a fresh predictor trains, e.g. on more data. Only predictor fields
    (hidden, layers, dropout) may then be overridden in `model`."""
    predictor_from: bool = False
    """With encoder_from: start stage 2 from that checkpoint's predictor instead of a fresh one (fine-tuning, e.g.
    with pose_loss_weight > 0 and a lower predictor_lr), so what it learned, on-policy data included, is kept."""

    extra_data: list[str] = field(default_factory=list)
    """Stage 2 only: further training datasets, concatenated and mixed into every batch, typically a planner's own
    trajectories (`gvpwm data collect-planner`, data/planner_rollouts.py says why; one folder per DAgger round).
    Their windows start every env step. A single folder may be given as a string."""
    extra_fraction: float = 0.25
    """Share of each predictor batch drawn from `extra_data` (a small on-policy set would otherwise be ~3 % of
    the windows and barely move the model)."""
    select: str = "val"
    """Which loss picks the checkpoint kept: "val" (the val dataset's windows) or "val_extra" (the held-out tenth of
    `extra_data`'s episodes: for a fine-tune aimed at the planner's distribution, e.g. refinement branches)."""

    def __post_init__(self) -> None:
        if not isinstance(self.window_stride, int) or self.window_stride < 1:
            raise ValueError(f"window_stride must be a positive int, got {self.window_stride!r}")
        if isinstance(self.data, (list, tuple)):
            if not self.data:
                raise ValueError("data needs at least one dataset folder")
            self.data = self.data[0] if len(self.data) == 1 else list(self.data)
        if isinstance(self.extra_data, str):
            self.extra_data = [self.extra_data] if self.extra_data else []
        if self.bf16 is None:
            self.bf16 = cpu_has_bf16()
        if self.predictor_from and not self.encoder_from:
            raise ValueError("predictor_from needs encoder_from: the checkpoint whose predictor is fine-tuned")
        if not self.pose_loss_weight >= 0.0:
            raise ValueError(f"pose_loss_weight must be >= 0, got {self.pose_loss_weight}")
        for name in ("ae_steps", "predictor_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name} must be an int >= 0 (0: the wall-clock budget), got {value!r}")
        if not 0.0 < self.extra_fraction < 1.0:
            raise ValueError(f"extra_fraction must be in (0, 1), got {self.extra_fraction}")
        if self.select not in ("val", "val_extra"):
            raise ValueError(f"select must be 'val' or 'val_extra', got {self.select!r}")
        if self.select == "val_extra" and not self.extra_data:
            raise ValueError("select='val_extra' needs extra_data: its held-out episodes are what it selects on")
        if not isinstance(self.rollout, int) or isinstance(self.rollout, bool) or self.rollout < 1:
            raise ValueError(f"rollout must be an int >= 1, got {self.rollout!r}")


def cpu_has_bf16(cpuinfo: str | None = None) -> bool:
    """Whether the CPU computes bfloat16 natively (the avx512_bf16 or amx_bf16 flag of /proc/cpuinfo, or of
    `cpuinfo`); False where that cannot be read, so an unknown CPU trains in float32, slower at worst by 2.5x."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    return not {"avx512_bf16", "amx_bf16"}.isdisjoint(cpuinfo.split())


class Logger:
    def __init__(self, path: Path) -> None:
        self.path = path

    def __call__(self, **record) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")


class Budget:
    """A stage's budget: `steps` optimizer steps when > 0, else `seconds` of its own compute time.

    `progress` drives the learning-rate schedule. Under a wall-clock budget it is time spent, not a step count
    estimated from the first steps: when the cores are shared for part of a run the steps' speed changes, and a
    step-count estimate ended at lr 0 with a third of the budget left (v3 predictor, first try)."""

    def __init__(self, seconds: float, steps: int) -> None:
        self.seconds, self.steps = seconds, steps

    def progress(self, step: int, spent: float) -> float:
        return step / self.steps if self.steps else spent / self.seconds

    def done(self, step: int, spent: float) -> bool:
        return self.progress(step, spent) >= 1.0

    def bar(self, desc: str, step: int, spent: float) -> tqdm:
        if self.steps:
            return tqdm(total=self.steps, initial=step, desc=desc, unit="step")
        return tqdm(total=int(self.seconds), initial=int(spent), desc=desc, unit="s")

    def advance(self, bar: tqdm, step: int, spent: float) -> None:
        bar.update((step if self.steps else int(spent)) - bar.n)


def _cosine(step: int, progress: float, lr: float, warmup: int = 100) -> float:
    """Linear warm-up over `warmup` steps, then cosine decay over the budget (progress: Budget.progress)."""
    if step < warmup:
        return lr * (step + 1) / warmup
    return lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def train_autoencoder(model: WorldModel, data: Dataset, cfg: TrainConfig, log: Logger, ckpt: Path,
                      state: dict) -> None:
    """Stage 1: reconstruct random frames through the keypoint bottleneck, under its budget (Budget)."""
    rng = np.random.default_rng(cfg.seed)
    head = PoseHead(model.cfg.keypoints, frame_pose_targets(data, np.arange(1)).shape[1])
    if "pose_head" in state:
        head.load_state_dict(state["pose_head"])
    params = list(model.encoder.parameters()) + list(model.decoder.parameters())
    opt = torch.optim.AdamW(params + list(head.parameters()), lr=cfg.ae_lr, weight_decay=1e-4)
    if "ae_opt" in state:
        opt.load_state_dict(state["ae_opt"])
    budget = Budget(cfg.ae_minutes * 60, cfg.ae_steps)
    spent = state.get("ae_seconds", 0.0)
    step = state.get("ae_step", 0)
    bar = budget.bar("stage 1 autoencoder", step, spent)
    last_ckpt = time.time()
    while not budget.done(step, spent):
        t0 = time.time()
        idx = np.sort(rng.integers(0, len(data.obs), cfg.ae_batch))
        images = to_float_images(torch.from_numpy(data.obs[idx]))
        for g in opt.param_groups:
            g["lr"] = _cosine(step, budget.progress(step, spent), cfg.ae_lr)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
            keypoints = model.encoder(images)
            decoded = model.decoder(keypoints)
        recon = reconstruction_loss(decoded.float(), images, model.cfg.ink_weight, model.cfg.colour_weight)
        pose = ((head(keypoints.float()) - torch.from_numpy(frame_pose_targets(data, idx))) ** 2).mean()
        loss = recon + cfg.pose_weight * pose
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        step += 1
        dt = time.time() - t0
        spent += dt
        budget.advance(bar, step, spent)
        if step == 1 or step % 50 == 0 or budget.done(step, spent):  # the first: where the losses start
            log(stage="ae", step=step, seconds=round(spent, 1), loss=float(loss.detach()), recon=float(recon.detach()),
                pose=float(pose.detach()), lr=opt.param_groups[0]["lr"])
            bar.set_postfix(recon=f"{float(recon.detach()):.5f}", pose=f"{float(pose.detach()):.5f}")
        if time.time() - last_ckpt > cfg.checkpoint_every_s:
            state.update(ae_step=step, ae_seconds=spent, ae_opt=opt.state_dict(),
                         pose_head=head.state_dict())
            save_checkpoint(model, ckpt, {"train": state_for_meta(state, cfg)})
            torch.save({k: v for k, v in state.items()}, ckpt.with_suffix(".state"))
            last_ckpt = time.time()
    bar.close()
    state.update(ae_step=step, ae_seconds=spent, ae_done=True)
    state.pop("ae_opt", None)
    state.pop("pose_head", None)  # its job ends with stage 1


@torch.no_grad()
def encode_frames(model: WorldModel, obs: np.ndarray, batch: int = 128, desc: str = "encode",
                  bf16: bool = False) -> np.ndarray:
    """Frozen E_phi over every frame: (F, R, R, 3) uint8 -> (F, 2K) float32.

    bf16 autocast is 2.5x faster here and moves keypoints by at most ~0.004 (0.1 pixel): used for the predictor's
    training latents (600k frames), not where latents are compared against fp32 ones."""
    out = np.zeros((len(obs), model.visual_dim), dtype=np.float32)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        for i in tqdm(range(0, len(obs), batch), desc=desc, unit="batch", leave=False):
            out[i: i + batch] = model.encode_visual(torch.from_numpy(obs[i: i + batch])).float().numpy()
    return out


def latent_table(model: WorldModel, data: Dataset, desc: str, bf16: bool = False,
                 frames: np.ndarray | None = None) -> np.ndarray:
    """(F, D) full latents of every frame: frozen keypoints + normalised proprio, encoded shard by shard when the
    frames are not in memory. With `frames` (sorted indices) only those are encoded; the other rows are NaN, so a
    window that reads one fails loudly instead of training on zeros."""
    wanted = np.arange(data.num_frames) if frames is None else np.asarray(frames)
    visual = np.full((data.num_frames, model.visual_dim), np.nan, dtype=np.float32)
    offset = 0
    for obs in data.iter_obs():
        local = wanted[(wanted >= offset) & (wanted < offset + len(obs))] - offset
        visual[local + offset] = encode_frames(model, obs[local] if len(local) < len(obs) else obs, desc=desc, bf16=bf16)
        offset += len(obs)
    proprio = model.encode_proprio(torch.from_numpy(data.proprio)).numpy()
    return np.concatenate([visual, proprio], axis=1)


def window_frames(starts: np.ndarray, n: int, k: int) -> np.ndarray:
    """Sorted indices of the frames that n-frame windows at frame skip k, starting at `starts`, read."""
    return np.unique(np.asarray(starts)[:, None] + k * np.arange(n)[None])


def rollout_loss(model: WorldModel, z: torch.Tensor, a: torch.Tensor, cfg: TrainConfig,
                 pose_map: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """Teacher-forced H-frame history, then `rollout` autoregressive predictions, discounted MSE per step; with a
    pose map (pose_map_from_latents), plus cfg.pose_loss_weight times the error it reads off the visual latent."""
    h = model.history
    pred = model.rollout(z[:, :h], a[:, : h - 1], a[:, h - 1:])  # (B, R, D)
    target = z[:, h:]
    v = model.visual_dim
    err_v = ((pred[..., :v] - target[..., :v]) ** 2).mean(-1)  # (B, R)
    err_p = ((pred[..., v:] - target[..., v:]) ** 2).mean(-1)
    w = cfg.rollout_discount ** torch.arange(pred.shape[1], dtype=pred.dtype)
    per_step = err_v + cfg.proprio_loss_weight * err_p
    if pose_map is not None:
        per_step = per_step + cfg.pose_loss_weight * (((pred[..., :v] - target[..., :v]) @ pose_map) ** 2).mean(-1)
    loss = (per_step.mean(0) * w).sum() / w.sum()
    err_v = err_v.detach().mean(0)
    return loss, {"mse_1": float(err_v[0]), "mse_5": float(err_v[min(4, len(err_v) - 1)]),
                  "mse_per_step": err_v.tolist()}


def pose_map_from_latents(z_visual: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """(V, P) least-squares linear map from visual latents to pose targets (pose_head.pose_targets), with a bias that
    drops out of differences. Errors of a prediction seen through it are errors of the pose it shows: the block's
    position and angle, which a plain latent MSE weighs no more than the agent's keypoints that move far more."""
    x = torch.cat([z_visual.double(), torch.ones(len(z_visual), 1, dtype=torch.float64)], dim=1)
    sol = torch.linalg.lstsq(x, targets.double()).solution
    return sol[:-1].float()


def train_predictor(model: WorldModel, train: Dataset, val: Dataset, cfg: TrainConfig, log: Logger, ckpt: Path,
                    state: dict) -> None:
    """Stage 2: f_psi on frozen latents, best validation checkpoint kept."""
    torch.manual_seed(cfg.seed + 1)
    rng = np.random.default_rng(cfg.seed + 1)
    n = model.history + cfg.rollout
    k = model.frameskip
    starts = train.window_starts(n, k, stride=cfg.window_stride)
    # Only the frames some window reads are encoded (with window_stride = frameskip, every frameskip-th one).
    used = window_frames(starts, n, k)
    extra_data = _extra_data(model, cfg) if cfg.extra_data else None
    tables = {"train": lambda: latent_table(model, train, "encode train", bf16=cfg.bf16, frames=used),
              "val": lambda: latent_table(model, val, "encode val", bf16=cfg.bf16)}
    if extra_data is not None:
        # A refinement branch (36 frames) holds one window, which reads 8 of its frames: the rest are not encoded.
        extra_used = window_frames(extra_data.window_starts(n, k), n, k)
        tables["extra"] = lambda: latent_table(model, extra_data, "encode extra", bf16=cfg.bf16, frames=extra_used)
    latents = cached_latents(model, cfg, ckpt.with_name("latents.pt"), tables)
    z_train, z_val = latents["train"], latents["val"]
    val_starts = val.window_starts(n, k)[:: 7][:4096]

    def batch(data: Dataset, z_all: torch.Tensor, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        frames = idx[:, None] + k * np.arange(n)[None]
        steps = idx[:, None] + np.arange((n - 1) * k)[None]
        raw = torch.from_numpy(data.action[steps].reshape(len(idx), n - 1, k, -1))
        return z_all[frames], model.normalize_actions(raw)

    zv, av = batch(val, z_val, val_starts)
    extra = _extra_windows(cfg, extra_data, latents["extra"], n, k) if extra_data is not None else None
    pose_map = None
    if cfg.pose_loss_weight > 0:  # fitted on the training frames the windows read (the state: training only)
        rows = used[:: max(1, len(used) // 200_000)]
        pose_map = pose_map_from_latents(z_train[rows, : model.visual_dim],
                                         torch.from_numpy(frame_pose_targets(train, rows)))
    n_extra = round(cfg.extra_fraction * cfg.predictor_batch) if extra else 0
    model.predictor.train()
    model.predictor.requires_grad_(True)
    opt = torch.optim.AdamW(model.predictor.parameters(), lr=cfg.predictor_lr, weight_decay=cfg.weight_decay)
    budget = Budget(cfg.predictor_minutes * 60, cfg.predictor_steps)
    spent, step = 0.0, 0
    best = float("inf")
    resume = ckpt.with_name("predictor_resume.pt")
    if resume.exists():  # an interrupted run: continue from its last save, on the same batch stream
        saved = torch.load(resume, weights_only=False)
        if _run_settings(saved["config"]) != _run_settings(asdict(cfg)):
            raise ValueError(f"{resume} belongs to a run with other settings; give a new --out (or delete it)")
        model.predictor.load_state_dict(saved["predictor"])
        opt.load_state_dict(saved["opt"])
        rng.bit_generator.state = saved["rng"]
        torch.set_rng_state(saved["torch_rng"])
        step, spent, best = saved["step"], saved["spent"], saved["best"]
        state.update(saved["state"])
        log(stage="predictor_resumed", step=step, seconds=round(spent, 1), best_val=best)

    def validate() -> tuple[torch.Tensor, dict]:
        model.predictor.eval()
        with torch.no_grad():
            vloss, vm = rollout_loss(model, zv, av, cfg, pose_map)
            vm.pop("mse_per_step")
            if extra:  # held-out extra episodes: the planner's distribution (selects with select="val_extra")
                vm["val_extra"] = float(rollout_loss(model, *batch(extra["data"], extra["z"], extra["val"]), cfg,
                                                     pose_map)[0])
        model.predictor.train()
        return vloss, vm

    if cfg.predictor_from and step == 0:  # a fine-tune's starting point, on the same windows its steps are judged on
        vloss, vm = validate()
        log(stage="predictor_start", step=0, val_loss=float(vloss), **vm)
    last_save = time.time()
    bar = budget.bar("stage 2 predictor", step, spent)
    while not budget.done(step, spent):
        t0 = time.time()
        z, a = batch(train, z_train, starts[rng.integers(0, len(starts), cfg.predictor_batch - n_extra)])
        if extra:
            ze, ae = batch(extra["data"], extra["z"], extra["starts"][rng.integers(0, len(extra["starts"]), n_extra)])
            z, a = torch.cat([z, ze]), torch.cat([a, ae])
        for g in opt.param_groups:
            g["lr"] = _cosine(step, budget.progress(step, spent), cfg.predictor_lr)
        loss, _ = rollout_loss(model, z, a, cfg, pose_map)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.predictor.parameters(), 1.0)
        opt.step()
        step += 1
        spent += time.time() - t0
        budget.advance(bar, step, spent)
        if step % 500 == 0 or budget.done(step, spent):
            vloss, vm = validate()
            log(stage="predictor", step=step, seconds=round(spent, 1), loss=float(loss.detach()), val_loss=float(vloss),
                lr=opt.param_groups[0]["lr"], **vm)
            bar.set_postfix(loss=f"{float(loss.detach()):.5f}", val=f"{float(vloss):.5f}")
            score = float(vloss) if cfg.select == "val" else vm["val_extra"]
            if score < best:
                best = score
                state.update(predictor_step=step, predictor_seconds=spent, best_val=best)
                save_checkpoint(model, ckpt, {"train": state_for_meta(state, cfg)})
        if time.time() - last_save > cfg.checkpoint_every_s and not budget.done(step, spent):
            _atomic_save({"config": asdict(cfg), "predictor": model.predictor.state_dict(), "opt": opt.state_dict(),
                          "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "step": step,
                          "spent": spent, "best": best, "state": {k: v for k, v in state.items()
                                                                  if k in ("predictor_step", "predictor_seconds",
                                                                           "best_val")}}, resume)
            last_save = time.time()
    bar.close()
    resume.unlink(missing_ok=True)
    model.predictor.eval()
    add_proprio_readout(ckpt, z_train, log, {"predictor_steps_run": step, "predictor_seconds_run": round(spent, 1)})


def _extra_data(model: WorldModel, cfg: TrainConfig) -> Dataset:
    """cfg.extra_data's folders as one dataset (no frames in memory), after checking they suit the model."""
    data = concat_datasets([load_dataset(p, with_obs=False) for p in cfg.extra_data])
    if data.meta["env"] != cfg.env or data.meta["resolution"] != model.cfg.resolution:
        raise ValueError(f"{cfg.extra_data} holds {data.meta['env']} data at {data.meta['resolution']} px, "
                         f"not {cfg.env} at {model.cfg.resolution} px")
    return data


def _extra_windows(cfg: TrainConfig, data: Dataset, z: torch.Tensor, n: int, k: int) -> dict:
    """The extra data's window starts with its latents `z`; the episodes whose seed ends in 9 (a tenth) are held out
    for the val_extra log. By seed, not by position: a planner episode and its refinement branches
    (data/planner_rollouts.py) share their task's seed and start from the same states, so they are held out together
    and val_extra measures tasks the fine-tune has not seen."""
    starts = data.window_starts(n, k)
    if len(starts) == 0:
        raise ValueError(f"{cfg.extra_data}: no episode is long enough for a {n}-frame window at frame skip {k}")
    held_out = data.seeds[data.episode_of(starts)] % 10 == 9
    if held_out.all() or not held_out.any():  # too few episodes to hold any out: validate on all of them
        held_out[:] = False
        val = starts
    else:
        val = starts[held_out]
    return {"data": data, "z": z, "starts": starts[~held_out], "val": val}


RESUME_IGNORED = ("threads", "checkpoint_every_s")
"""Settings a resumed run may change: they do not change what is trained."""


def _run_settings(config: dict) -> dict:
    return {k: v for k, v in config.items() if k not in RESUME_IGNORED}


def _atomic_save(obj: object, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def encoder_fingerprint(model: WorldModel) -> str:
    """sha256 of the frozen encoder's weights: which encoder a cached latent table came from."""
    h = hashlib.sha256()
    for name, tensor in sorted(model.encoder.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def cached_latents(model: WorldModel, cfg: TrainConfig, path: Path, tables: dict) -> dict:
    """The predictor's latent tables (name -> function that encodes it), kept in the run folder: encoding 6,000
    episodes takes a quarter of an hour here, which a resumed run would otherwise spend again. A cache made by
    another encoder, other data or other encoding settings is ignored and rewritten."""
    key = {"encoder": encoder_fingerprint(model), "data": cfg.data, "val": cfg.val, "extra_data": cfg.extra_data,
           "window_stride": cfg.window_stride, "rollout": cfg.rollout, "bf16": cfg.bf16,
           "model": {k: v for k, v in model.cfg.to_dict().items() if k not in PREDICTOR_FIELDS}}
    if path.exists():
        cached = torch.load(path, weights_only=False)
        if cached.get("key") == key:
            return cached["tables"]
    out = {name: torch.from_numpy(encode()) for name, encode in tables.items()}
    _atomic_save({"key": key, "tables": out}, path)
    return out


def add_proprio_readout(ckpt: Path, z_table: torch.Tensor, log: Logger, run: dict | None = None,
                        max_rows: int = 200_000) -> None:
    """Fit the proprio readout (model.fit_proprio_readout) on encoded training frames into the best checkpoint;
    `run` (the stage's totals: steps and seconds run) goes into its training record."""
    model, meta = load_checkpoint(ckpt)
    if run:
        meta.setdefault("train", {}).update(run)
    rows = torch.isfinite(z_table[:, 0]).nonzero()[:, 0]
    rows = rows[:: max(1, len(rows) // max_rows)]
    V = model.visual_dim
    rms = fit_proprio_readout(model, z_table[rows, :V], z_table[rows, V:])
    save_checkpoint(model, ckpt, meta)
    log(stage="proprio_readout", frames=int(len(rows)), rms=rms)


def state_for_meta(state: dict, cfg: TrainConfig) -> dict:
    return {"config": asdict(cfg), **{k: v for k, v in state.items() if not k.endswith("_opt") and k != "pose_head"}}


PREDICTOR_FIELDS = ("hidden", "layers", "dropout")


def predictor_on_encoder(cfg: TrainConfig) -> tuple[WorldModel, dict]:
    """A model with cfg.encoder_from's encoder and decoder (stage 1 done) and a freshly initialised predictor, or
    with cfg.predictor_from that checkpoint's predictor (its architecture: `model` may then set dropout only)."""
    source, _ = load_checkpoint(cfg.encoder_from)
    if source.cfg.env != cfg.env:
        raise ValueError(f"{cfg.encoder_from} is a {source.cfg.env} model, not {cfg.env}")
    bad = sorted(set(cfg.model) - set(PREDICTOR_FIELDS))
    if bad:
        raise ValueError(f"with an encoder from {cfg.encoder_from}, only predictor fields {PREDICTOR_FIELDS} can be "
                         f"overridden, got {bad}")
    if cfg.predictor_from:
        changed = sorted(k for k in set(cfg.model) - {"dropout"} if cfg.model[k] != getattr(source.cfg, k))
        if changed:
            raise ValueError(f"predictor_from fine-tunes {cfg.encoder_from}'s predictor as it is: {changed} cannot "
                             "change (only dropout)")
    model = WorldModel(WorldModelConfig(**{**source.cfg.to_dict(), **cfg.model}))
    model.encoder.load_state_dict(source.encoder.state_dict())
    model.decoder.load_state_dict(source.decoder.state_dict())
    if cfg.predictor_from:
        model.predictor.load_state_dict(source.predictor.state_dict())
    return model, {"started": time.strftime("%Y-%m-%d %H:%M:%S"), "ae_done": True, "encoder_from": cfg.encoder_from,
                   "predictor_from": cfg.encoder_from if cfg.predictor_from else ""}


def train(cfg: TrainConfig) -> Path:
    """Both stages; resumes stage 1 from `out/model.pt` + `model.state`, and skips it once done."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    log = Logger(out / "log.jsonl")
    ckpt = out / "model.pt"
    state_path = ckpt.with_suffix(".state")
    saved = torch.load(state_path, weights_only=True) if ckpt.exists() and state_path.exists() else None
    # Stage 2 needs latents only: without stage 1 to run, frames are encoded shard by shard, never all in memory.
    needs_frames = not (cfg.encoder_from or (saved or {}).get("ae_done"))
    train_data = load_training_data(cfg.data, with_obs=needs_frames)
    val_data = load_dataset(cfg.val)
    if train_data.meta["env"] != cfg.env:
        raise ValueError(f"{cfg.data} holds {train_data.meta['env']} data, not {cfg.env}")
    if saved is not None:
        model, _ = load_checkpoint(ckpt)
        model.requires_grad_(True)
        state = saved
    elif cfg.encoder_from:
        model, state = predictor_on_encoder(cfg)
    else:
        stats = train_data.stats
        mcfg = WorldModelConfig(env=cfg.env, resolution=train_data.meta["resolution"],
                                proprio_dim=train_data.proprio.shape[1],
                                action_stats={k: v for k, v in stats.items() if k.startswith("action")},
                                proprio_stats={k: v for k, v in stats.items() if k.startswith("proprio")},
                                **cfg.model)
        model = WorldModel(mcfg)
        state = {"started": time.strftime("%Y-%m-%d %H:%M:%S")}
    model.train()
    if not state.get("ae_done"):
        train_autoencoder(model, train_data, cfg, log, ckpt, state)
        save_checkpoint(model, ckpt, {"train": state_for_meta(state, cfg)})
        torch.save(state, state_path)
    model.encoder.eval()
    model.encoder.requires_grad_(False)  # frozen from here on
    model.decoder.requires_grad_(False)
    if not state.get("predictor_done"):
        train_predictor(model, train_data, val_data, cfg, log, ckpt, state)
        state["predictor_done"] = True
        torch.save(state, state_path)
    return ckpt
