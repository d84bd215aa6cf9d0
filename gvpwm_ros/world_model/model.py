"""The world model (E_phi, f_psi) as planners see it (gvpwm_ros.world_model.base.LatentWorldModel), and its checkpoints.

Checkpoints are plain dicts of state dicts and a config dict, loaded with torch.load(weights_only=True): never a
pickled module, so loading runs no code.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn

from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.keypoints import KeypointDecoder, KeypointEncoder, resize_if_needed, to_float_images
from gvpwm_ros.world_model.predictor import Predictor

CHECKPOINT_FORMAT = "gvpwm-world-model"
CHECKPOINT_VERSION = 2  # 2: sub-pixel decoder


class WorldModel(nn.Module):
    """Keypoint encoder (frozen once pre-trained) + proprio normalisation + residual MLP predictor."""

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = KeypointEncoder(cfg)
        self.decoder = KeypointDecoder(cfg)
        self.predictor = Predictor(cfg)
        self.proprio_readout: nn.Linear | None = None
        """Optional: the latent's proprio position entries read linearly from the visual latent
        (fit_proprio_readout), for frames that come without proprioception: goal images and video plans."""
        self.history, self.frameskip = cfg.history, cfg.frameskip
        self.latent_dim, self.visual_dim, self.action_dim = cfg.latent_dim, cfg.visual_dim, cfg.action_dim
        a, p = cfg.action_stats, cfg.proprio_stats
        k = cfg.env_action_dim
        mean = torch.tensor(a.get("action_mean", [0.0] * k), dtype=torch.float32)
        std = torch.tensor(a.get("action_std", [1.0] * k), dtype=torch.float32).clamp_min(1e-3)
        self.register_buffer("action_mean", mean)
        self.register_buffer("action_std", std)
        # tanh bounds from the data: the 1st and 99th percentiles of each raw action dimension (normalised).
        lo = (torch.tensor(a.get("action_p01", [-1.0] * k)) - mean) / std
        hi = (torch.tensor(a.get("action_p99", [1.0] * k)) - mean) / std
        self.register_buffer("action_low", lo.repeat(cfg.frameskip).float())
        self.register_buffer("action_high", hi.repeat(cfg.frameskip).float())
        self.register_buffer("proprio_mean", torch.tensor(p.get("proprio_mean", [0.0] * cfg.proprio_dim)).float())
        self.register_buffer("proprio_std",
                             torch.tensor(p.get("proprio_std", [1.0] * cfg.proprio_dim)).float().clamp_min(1e-3))

    # ----- E_phi -----
    def encode_visual(self, pixels: torch.Tensor) -> torch.Tensor:
        """(B, R', R', 3) uint8 (any R', resized) -> (B, 2K) keypoint coordinates."""
        if pixels.dtype != torch.uint8 or pixels.ndim != 4 or pixels.shape[-1] != 3:
            raise ValueError(f"expected (B, R, R, 3) uint8 images, got {tuple(pixels.shape)} {pixels.dtype}")
        images = resize_if_needed(to_float_images(pixels.to(self.action_mean.device)), self.cfg.resolution)
        return self.encoder(images).flatten(1)

    def encode_proprio(self, proprio: torch.Tensor) -> torch.Tensor:
        """(B, P) raw proprio -> (B, P) normalised and scaled: the latent's proprio part."""
        proprio = proprio.to(self.proprio_mean)
        return (proprio - self.proprio_mean) / self.proprio_std * self.cfg.proprio_scale

    def encode(self, pixels: torch.Tensor, proprio: torch.Tensor | None = None) -> torch.Tensor:
        z = self.encode_visual(pixels)
        return z if proprio is None else torch.cat([z, self.encode_proprio(proprio)], dim=-1)

    @property
    def readout_dim(self) -> int:
        """How many proprio entries (the position, first) proprio_position() gives; 0 without a readout."""
        return 0 if self.proprio_readout is None else self.proprio_readout.out_features

    def proprio_position(self, z_visual: torch.Tensor) -> torch.Tensor:
        """(B, visual_dim) -> (B, readout_dim): the latent's normalised proprio position (Push-T agent x, y; Wall dot
        x, y) as the image shows it. Fitted on observation pairs (image, proprioception) of the training data."""
        if self.proprio_readout is None:
            raise ValueError("this world model has no proprio readout (fit one with fit_proprio_readout)")
        return self.proprio_readout(z_visual)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """(B, >= 2K) latents -> (B, R, R, 3) uint8 pictures (visualisation only)."""
        k = self.cfg.keypoints
        images = self.decoder(z[..., : 2 * k].reshape(-1, k, 2))
        return (images.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1)

    # ----- f_psi -----
    def predict(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        return self.predictor(z_hist, a_hist)

    def rollout(self, z_hist: torch.Tensor, a_hist: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Open loop: (B, H, D) history, (B, H-1, A) past actions, (B, N, A) future actions -> (B, N, D) latents.

        The first future action is the current step's: it joins the past H-1 to predict z_{t+1}."""
        z, a = z_hist, a_hist
        out = []
        for i in range(actions.shape[1]):
            a = torch.cat([a, actions[:, i: i + 1]], dim=1)[:, -self.history:]
            nxt = self.predict(z, a)
            out.append(nxt)
            z = torch.cat([z[:, 1:], nxt[:, None]], dim=1)
            a = a[:, 1:]
        return torch.stack(out, dim=1)

    # ----- actions -----
    def normalize_actions(self, raw: torch.Tensor) -> torch.Tensor:
        raw = raw.to(self.action_mean)
        return ((raw - self.action_mean) / self.action_std).flatten(-2)

    def denormalize_actions(self, chunk: torch.Tensor) -> torch.Tensor:
        raw = chunk.reshape(*chunk.shape[:-1], self.frameskip, self.cfg.env_action_dim)
        return raw * self.action_std + self.action_mean


def save_checkpoint(model: WorldModel, path: str | Path, meta: dict | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": model.cfg.to_dict(),
               "encoder": model.encoder.state_dict(), "decoder": model.decoder.state_dict(),
               "predictor": model.predictor.state_dict(), "meta": meta or {}}
    if model.proprio_readout is not None:
        payload["proprio_readout"] = model.proprio_readout.state_dict()
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> tuple[WorldModel, dict]:
    """(model in eval mode, meta) from a checkpoint file; clear errors for a missing or corrupt file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"world-model checkpoint {path} not found")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or foreign files
        raise ValueError(f"world-model checkpoint {path} is corrupt or not a checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a {CHECKPOINT_FORMAT} checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {payload.get('version')}, expected {CHECKPOINT_VERSION}")
    model = WorldModel(WorldModelConfig(**payload["config"]))
    for name in ("encoder", "decoder", "predictor"):
        try:
            getattr(model, name).load_state_dict(payload[name])
        except (KeyError, RuntimeError) as exc:
            raise ValueError(f"{path}: {name} weights do not fit the config: {exc}") from exc
    if "proprio_readout" in payload:  # optional (checkpoints made before it have none)
        weight = payload["proprio_readout"]["weight"]
        model.proprio_readout = nn.Linear(weight.shape[1], weight.shape[0])
        model.proprio_readout.load_state_dict(payload["proprio_readout"])
    model.eval()
    model.requires_grad_(False)
    return model, payload.get("meta", {})


@torch.no_grad()
def fit_proprio_readout(model: WorldModel, visual: torch.Tensor, proprio_latent: torch.Tensor,
                        dims: int = 2) -> float:
    """Least-squares linear map from frozen visual latents (N, visual_dim) to the first `dims` entries of the latent's
    proprio part (N, >= dims), set as model.proprio_readout. Returns the fit's RMS error in normalised units.

    Proprioception is part of each observation in the data (not privileged state), so the readout is learned from
    observations only. It is linear because the pre-trained keypoints hold the agent's position linearly (the pose
    head of stage 1 reads it that way)."""
    x = torch.cat([visual.double(), torch.ones(len(visual), 1, dtype=torch.float64)], dim=1)
    y = proprio_latent[:, :dims].double()
    solution = torch.linalg.lstsq(x, y).solution  # (visual_dim + 1, dims)
    readout = nn.Linear(visual.shape[1], dims)
    readout.weight.copy_(solution[:-1].T.float())
    readout.bias.copy_(solution[-1].float())
    readout.requires_grad_(False)
    model.proprio_readout = readout
    return float((x @ solution - y).pow(2).mean().sqrt())
