"""Generator checkpoints: a plain dict of tensors and values (format, version, config, state_dict, train), written
atomically and read with torch.load(weights_only=True); the shipped one per env is
gvpwm_ros/checkpoints/<env>_videogen.pt beside its manifest <env>_videogen.json."""

from __future__ import annotations

from pathlib import Path

from gvpwm_ros.blobs import read_blob, write_blob
from gvpwm_ros.video.generator.config import VideoGenConfig
from gvpwm_ros.video.generator.model import FirstLastFrameUNet

CHECKPOINT_FORMAT = "gvpwm-videogen"
CHECKPOINT_VERSION = 1
CHECKPOINT_DIR = Path(__file__).resolve().parents[2] / "checkpoints"
MAX_BYTES = 20 * 1024 * 1024
"""Shipped checkpoints stay under 20 MB."""


def default_generator_path(env: str) -> Path:
    return CHECKPOINT_DIR / f"{env}_videogen.pt"


def generator_path(path: str | Path, env: str) -> Path:
    """`path`, or the shipped checkpoint of `env` when it is empty; FileNotFoundError naming the command that makes
    one when the file is not there."""
    resolved = Path(path) if str(path) else default_generator_path(env)
    if not resolved.is_file():
        what = "the shipped video generator" if not str(path) else "video generator checkpoint"
        raise FileNotFoundError(
            f"{what} {resolved} not found: train one with `gvpwm video train --env {env} --data DIR --out RUN` "
            f"(docs/video-generation.md) and pass RUN/model.pt as the generator, or copy it to "
            f"{default_generator_path(env)}")
    return resolved


def save_generator(model: FirstLastFrameUNet, path: str | Path, train: dict | None = None,
                   half: bool = False) -> Path:
    """Write the model's weights (for a trained model: its EMA weights) with its config and training record.
    `half`: store the weights in float16 (half the file; load_generator reads them into the float32 model)."""
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    blob = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": model.cfg.to_dict(),
            "state_dict": state, "train": dict(train or {}), "storage": "float16" if half else "float32"}
    return write_blob(blob, path)


def generator_train_info(path: str | Path) -> dict:
    """The training record a checkpoint carries (its `train` dict), e.g. to re-save it in float16."""
    return dict(read_blob(Path(path), CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "video generator").get("train", {}))


def load_generator(path: str | Path) -> FirstLastFrameUNet:
    """The model of a checkpoint written by save_generator, in eval mode; errors name the file."""
    path = Path(path)
    blob = read_blob(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "video generator")
    try:
        model = FirstLastFrameUNet(VideoGenConfig(**blob["config"]))
        model.load_state_dict(blob["state_dict"])  # float16 storage is copied into the float32 parameters
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise ValueError(f"{path}: checkpoint does not match the video generator ({exc})") from exc
    return model.eval().requires_grad_(False)


_CACHE: dict[tuple, FirstLastFrameUNet] = {}


def cached_generator(path: str | Path) -> FirstLastFrameUNet:
    """load_generator, once per file version (path, size, mtime): an evaluation generates 50 plans per model."""
    path = Path(path).resolve()
    stat = path.stat()
    key = (str(path), stat.st_size, stat.st_mtime_ns)
    if key not in _CACHE:
        _CACHE.clear()  # one generator at a time: a replaced file's old model is not kept
        _CACHE[key] = load_generator(path)
    return _CACHE[key]
