"""A blur- and appearance-robust E_phi: the encoder fine-tuned so that a motion-blurred frame, or a frame drawn
in another camera's look, encodes where its sharp frame in the project's own look would.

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

Another camera (Push-T, `look_fraction` > 0): a share of every batch re-renders the window's stored states in a
random look (envs/pusht_looks.py `training_look`: colours, wall widths, agent outline, goal region, camera blur and
noise) before the temporal mean, and the target is still the teacher's latent of the own-look sharp frame, so the
encoder learns to read poses, not colours. A look's goal region can be placed where a task places it: where the
block is later in the same episode (`future_goal_fraction`), so it overlaps the block as a real goal mark does.
The named looks (studio, workshop, lab, night) are never drawn; "studio" and "workshop" give the validation
figures.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from gvpwm_ros.data.dataset import load_dataset, load_shard
from gvpwm_ros.envs.pusht import DEFAULT_GOAL_POSE, render_pusht
from gvpwm_ros.envs.pusht_looks import VALIDATION_LOOKS, Look, camera, get_look, training_look
from gvpwm_ros.video.blur import blur_window
from gvpwm_ros.world_model.keypoints import KeypointEncoder, reconstruction_loss, to_float_images
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint, save_checkpoint


WARMUP = 50  # steps
FUTURE_GOAL_STEPS = 80  # a future goal region is the block's pose up to this many env steps later (Push-T T=80)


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
    look_fraction: float = 0.0
    """Share of each batch (beyond the sharp own-look frames) re-rendered in a random camera look (Push-T only):
    appearance invariance for cameras other than the project's renderer. 0: blur only."""
    adapter: int = 0
    """> 0: instead of fine-tuning the encoder, train an appearance adapter of this width in front of it
    (world_model/appearance.py), the encoder frozen, on the own-look frame of each input's window (pixels) and
    the teacher's latent of it; 0: fine-tune the encoder."""
    pixel_weight: float = 1.0
    """With an adapter: weight of its pixel loss (foreground-weighted MSE to the own-look frame) beside the latent
    MSE."""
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
    val_looks: tuple[str, ...] = field(default=VALIDATION_LOOKS)
    """Named looks the validation figures are reported in (sharp frames), when look_fraction > 0."""
    future_goal_fraction: float = 0.0
    """Share of drawn looks' goal regions placed where the block is later in the same episode, as a task's goal
    is (the rest at the published goal or a random pose). 0: regions independent of the block."""
    init: str = ""
    """A previous run's model.pt of the same teacher to start from (its adapter, or its fine-tuned encoder), so a
    run can go on where one ended with a fresh learning-rate schedule; "": start from the teacher."""

    def __post_init__(self) -> None:
        if not self.data:
            raise ValueError("BlurDistillConfig.data: give at least one training dataset")
        if not (isinstance(self.max_window, int) and self.max_window >= 2):
            raise ValueError(f"BlurDistillConfig.max_window must be an int >= 2, got {self.max_window!r}")
        if not 0.0 <= self.sharp_fraction < 1.0:
            raise ValueError(f"BlurDistillConfig.sharp_fraction must be in [0, 1), got {self.sharp_fraction!r}")
        if not 0.0 <= self.future_goal_fraction <= 1.0:
            raise ValueError(f"BlurDistillConfig.future_goal_fraction must be in [0, 1], got {self.future_goal_fraction!r}")
        if not 0.0 <= self.look_fraction <= 1.0:
            raise ValueError(f"BlurDistillConfig.look_fraction must be in [0, 1], got {self.look_fraction!r}")
        for name in self.val_looks:
            get_look(name)
        if not (isinstance(self.adapter, int) and self.adapter >= 0):
            raise ValueError(f"BlurDistillConfig.adapter must be an int >= 0, got {self.adapter!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 0):
            raise ValueError(f"BlurDistillConfig.max_steps must be an int >= 0, got {self.max_steps!r}")
        for name in ("minutes", "lr", "batch", "episodes", "val_episodes", "val_windows", "eval_every", "threads"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BlurDistillConfig.{name} must be > 0, got {getattr(self, name)!r}")


class FrameWindows:
    """Episodes' env-step frames and states in memory, and centred temporal means over them (the MB-k of
    video.blur), in the frames' own look or re-rendered from the states in another (Push-T)."""

    def __init__(self, folders: list[str], episodes: int, env: str | None = None) -> None:
        obs, states, starts, lengths = [], [], [], []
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
                states.append(shard.state)
                starts.extend(offset + shard.episode_start)
                lengths.extend(shard.episode_length)
                offset += len(shard.obs)
        if not lengths:
            raise ValueError(f"no episodes in {folders}")
        self.obs, self.states = np.concatenate(obs), np.concatenate(states)
        self.starts, self.lengths = np.asarray(starts), np.asarray(lengths)

    def sample(self, rng: np.random.Generator, n: int, max_window: int, sharp_fraction: float,
               k: int | None = None, look_fraction: float = 0.0, look: Look | None = None,
               with_own: bool = False, future_goal_fraction: float = 0.0) -> tuple[np.ndarray, ...]:
        """(n, R, R, 3) uint8 blurred inputs and (n,) indices of their centre frames (the teacher's targets);
        with_own, also (n, R, R, 3) each input's window in the own look (an appearance adapter's target).
        Sharp own-look frames make `sharp_fraction` of the batch; of the rest, `look_fraction` is drawn in random
        looks (or every frame in `look`, if given), each with a random blur window (k, if given). A look's goal
        region sits, in `future_goal_fraction` of the frames, where the block is later in the same episode (as
        a task's goal is placed), and otherwise at the published goal or a random pose, half and half."""
        episode = rng.integers(len(self.lengths), size=n)
        inputs, centres, own = [], [], []
        for e in episode:
            length, start = int(self.lengths[e]), int(self.starts[e])
            i = int(rng.integers(length))
            sharp = k is None and look is None and rng.random() < sharp_fraction
            drawn = look  # a random look only where look_fraction > 0, so blur-only runs draw what they always drew
            if look is None and not sharp and look_fraction > 0 and rng.random() < look_fraction:
                drawn = training_look(rng)
            # Own-look inputs are sharp or blurred (k >= 2); a drawn look is either (k >= 1).
            size = k if k is not None else 1 if sharp else int(rng.integers(1 if drawn else 2, max_window + 1))
            lo, hi = blur_window(i, size, length)
            if drawn is None or with_own:
                window = self.obs[start + lo : start + hi].astype(np.float64)
                own.append(np.floor(window.mean(0) + 0.5).astype(np.uint8))  # rounded as motion_blur rounds
            if drawn is None:
                inputs.append(own[-1])
            else:
                future = future_goal_fraction > 0 and rng.random() < future_goal_fraction
                region = self.future_block_pose(rng, start, length, i) if future else None
                inputs.append(self._render_window(rng, drawn, start + lo, start + hi, region))
            centres.append(start + i)
        if with_own:
            return np.stack(inputs), np.asarray(centres), np.stack(own)
        return np.stack(inputs), np.asarray(centres)

    def future_block_pose(self, rng: np.random.Generator, start: int, length: int, i: int) -> np.ndarray:
        """The block's pose 0 to FUTURE_GOAL_STEPS steps after frame i of the episode (clipped to its end): where
        a task's goal region is drawn, near the block, overlapping it in short tasks and under it at the goal."""
        j = min(length - 1, i + int(rng.integers(FUTURE_GOAL_STEPS + 1)))
        return self.states[start + j, 2:5].astype(np.float64)

    def _render_window(self, rng: np.random.Generator, look: Look, lo: int, hi: int,
                       region: np.ndarray | None = None) -> np.ndarray:
        """The temporal mean of frames lo:hi re-drawn in `look` (camera blur and noise applied once, after it),
        its goal region (if the look draws one) at `region`, or at the published goal or a random pose."""
        resolution = self.obs.shape[1]
        if region is None:
            region = DEFAULT_GOAL_POSE if rng.random() < 0.5 else np.array(
                [*rng.uniform(100, 400, size=2), rng.uniform(-np.pi, np.pi)])
        scene = dataclasses.replace(look, blur_sigma=0.0, noise_std=0.0)
        frames = np.stack([render_pusht(s, resolution, look=scene, goal_region=region) for s in self.states[lo:hi]])
        mean = np.floor(frames.astype(np.float64).mean(0) + 0.5).astype(np.uint8)
        return camera(mean, look, rng.bytes(8))


def _encode(encoder: torch.nn.Module, frames: np.ndarray) -> torch.Tensor:
    return encoder(to_float_images(torch.from_numpy(frames))).flatten(1)


def distill_loss(student: torch.nn.Module, teacher: WorldModel, blurred: np.ndarray, sharp: np.ndarray) -> torch.Tensor:
    """MSE between the student's keypoints of the blurred frames and the teacher's of their sharp centre frames."""
    with torch.no_grad():
        target = teacher.encode_visual(torch.from_numpy(sharp))
    return (_encode(student, blurred) - target).pow(2).mean()


def adapter_loss(student: KeypointEncoder, teacher: WorldModel, inputs: np.ndarray, own: np.ndarray,
                 pixel_weight: float) -> torch.Tensor:
    """An appearance adapter's loss: its redrawing of each input against the input's own-look frame (the
    foreground-weighted MSE the autoencoder was trained with) plus the frozen encoder's latent of the redrawing
    against its latent of that frame."""
    images, target = to_float_images(torch.from_numpy(inputs)), to_float_images(torch.from_numpy(own))
    redrawn = student.adapter(images)
    with torch.no_grad():
        z_target = teacher.encoder(target).flatten(1)
    latent = (teacher.encoder(redrawn).flatten(1) - z_target).pow(2).mean()
    c = teacher.cfg
    return latent + pixel_weight * reconstruction_loss(redrawn, target, c.ink_weight, c.colour_weight)


@torch.no_grad()
def validate(student: torch.nn.Module, teacher: WorldModel, val: FrameWindows, cfg: BlurDistillConfig,
             with_teacher: bool = True) -> dict:
    """Latent MSE to the teacher's sharp-frame latent per window size and validation look, for the student (and
    the teacher itself). A look's goal region is drawn at the published goal or a random pose, the same in every
    run, so the logs of runs compare; bench/look_latent_error.py places it as tasks do."""
    out = {}
    for k in cfg.windows:
        rng = np.random.default_rng(cfg.seed + 1000 + k)  # the same windows at every evaluation
        x, centres = val.sample(rng, cfg.val_windows, cfg.max_window, 0.0, k=k)
        target = teacher.encode_visual(torch.from_numpy(val.obs[centres]))
        out[f"mb{k}"] = {"student": float((_encode(student, x) - target).pow(2).mean())}
        if with_teacher:
            out[f"mb{k}"]["teacher"] = float((teacher.encode_visual(torch.from_numpy(x)) - target).pow(2).mean())
    for name in cfg.val_looks if cfg.look_fraction > 0 else ():
        rng = np.random.default_rng(cfg.seed + 2000)
        x, centres = val.sample(rng, cfg.val_windows, cfg.max_window, 0.0, k=1, look=get_look(name))
        target = teacher.encode_visual(torch.from_numpy(val.obs[centres]))
        out[f"look_{name}"] = {"student": float((_encode(student, x) - target).pow(2).mean())}
        if with_teacher:
            out[f"look_{name}"]["teacher"] = float((teacher.encode_visual(torch.from_numpy(x)) - target).pow(2).mean())
    return out


def _start_from(cfg: BlurDistillConfig, teacher: WorldModel) -> KeypointEncoder:
    """The encoder of cfg.init, checked to be this run's kind (adapter width) on this teacher's frozen trunk."""
    previous, _ = load_checkpoint(cfg.init)
    encoder = previous.encoder
    width = previous.cfg.appearance_adapter
    if width != cfg.adapter:
        raise ValueError(f"--init {cfg.init} has {'an adapter of width ' + str(width) if width else 'no adapter'}, "
                         f"but this run {'trains one of width ' + str(cfg.adapter) if cfg.adapter else 'fine-tunes the encoder'}")
    if cfg.adapter:  # the trunk behind the adapter must be the teacher's, or the adapter was fitted to another one
        trunk = {k: v for k, v in encoder.state_dict().items() if not k.startswith("adapter.")}
        theirs = teacher.encoder.state_dict()
        if trunk.keys() != theirs.keys() or any(not torch.equal(v, theirs[k]) for k, v in trunk.items()):
            raise ValueError(f"--init {cfg.init}: its adapter sits in front of another encoder than {cfg.checkpoint}'s")
    return encoder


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
    if cfg.look_fraction > 0 and env != "pusht":
        raise ValueError(f"look_fraction applies to Push-T models (the looks are Push-T's), not to a {env} model")
    train, val = FrameWindows(cfg.data, cfg.episodes, env), FrameWindows([cfg.val], cfg.val_episodes, env)
    teacher.requires_grad_(False)
    model_cfg = teacher.cfg
    start_from = _start_from(cfg, teacher) if cfg.init else None
    if cfg.adapter:  # the teacher's frozen encoder behind a new adapter, which alone learns
        model_cfg = dataclasses.replace(teacher.cfg, appearance_adapter=cfg.adapter)
        student = KeypointEncoder(model_cfg)
        student.load_state_dict(teacher.encoder.state_dict(), strict=False)  # all but the new adapter
        if start_from is not None:
            student.adapter.load_state_dict(start_from.adapter.state_dict())
        student.train().requires_grad_(False)
        student.adapter.requires_grad_(True)
        trained = list(student.adapter.parameters())
    else:
        student = copy.deepcopy(start_from or teacher.encoder).train().requires_grad_(True)
        trained = list(student.parameters())
    opt = torch.optim.Adam(trained, lr=cfg.lr)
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
        if cfg.adapter:
            x, _, own = train.sample(rng, cfg.batch, cfg.max_window, cfg.sharp_fraction,
                                     look_fraction=cfg.look_fraction, with_own=True,
                                     future_goal_fraction=cfg.future_goal_fraction)
            loss = adapter_loss(student, teacher, x, own, cfg.pixel_weight)
        else:
            x, centres = train.sample(rng, cfg.batch, cfg.max_window, cfg.sharp_fraction,
                                      look_fraction=cfg.look_fraction,
                                      future_goal_fraction=cfg.future_goal_fraction)
            loss = distill_loss(student, teacher, x, train.obs[centres])
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        record = {"step": step, "seconds": round(spent, 1), "loss": loss.item()}
        if step % cfg.eval_every == 0:
            record["val"] = validate(student.eval(), teacher, val, cfg, with_teacher=False)
            student.train()
            shown = {key: f"{value['student']:.2e}" for key, value in record["val"].items()
                     if key == "mb10" or key.startswith("look_")}
            bar.set_postfix(step=step, **shown)
        with log_path.open("a") as f:
            f.write(json.dumps(record) + "\n")
        bar.update(int(time.perf_counter() - start) - bar.n)
    bar.close()
    after = validate(student.eval(), teacher, val, cfg)
    model = teacher
    model.cfg, model.encoder = model_cfg, student.eval()  # the teacher's trunk, with the adapter if one was trained
    meta = dict(meta)
    meta["blur_distill"] = {"config": asdict(cfg), "steps": step, "val_before": before, "val_after": after}
    what = "motion blur and other cameras' looks" if cfg.look_fraction > 0 else "motion blur"
    how = f"an appearance adapter (width {cfg.adapter}) trained in front of its frozen encoder" if cfg.adapter else \
        "its encoder distilled"
    meta["note"] = (f"{cfg.checkpoint} with {how} for {what} (world_model/blur_robust.py): "
                    f"{step} steps in {cfg.minutes:g} min; decoder, predictor and proprio readout unchanged")
    ckpt = out / "model.pt"
    save_checkpoint(model, ckpt, meta)
    return ckpt
