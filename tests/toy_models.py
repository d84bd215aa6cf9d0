"""Toy latent world models for the planner tests: tiny nn.Modules implementing the LatentWorldModel protocol.

Images carry their visual latent exactly enough for planning tests: each entry is a 16-bit fixed-point number in
two bytes of the (8, 8, 3) frame (`frame(z)` writes it, `encode` reads it, resolution 8 / 65535 ~ 1e-4).
Proprio (when the model has a proprio part) is the latent's proprio part itself.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

RES = 8
SPAN = 4.0  # visual entries live in [-SPAN, SPAN]


def frame(z_visual) -> np.ndarray:
    """(V,) visual latent -> (RES, RES, 3) uint8 image that ToyWorldModel.encode maps back to it (to ~1e-4)."""
    z = np.asarray(z_visual, dtype=np.float64)
    code = np.round((np.clip(z, -SPAN, SPAN) + SPAN) / (2 * SPAN) * 65535).astype(np.int64)
    flat = np.zeros(RES * RES * 3, dtype=np.uint8)
    flat[0 : 2 * len(z) : 2], flat[1 : 2 * len(z) : 2] = code // 256, code % 256
    return flat.reshape(RES, RES, 3)


def frames(zs) -> np.ndarray:
    return np.stack([frame(z) for z in zs])


class ToyWorldModel(nn.Module):
    """z_{t+1} = z_t + B a_t (older history ignored): a linear model whose optimum is known in closed form.

    The latent is [visual (visual_dim) | proprio (proprio_dim)]; B maps the action chunk into both parts.
    frameskip 1: the normalised chunk is the one raw 2-D action divided by `action_scale`.
    """

    def __init__(self, B: torch.Tensor, visual_dim: int, history: int = 3, action_scale: float = 2.0,
                 action_low=(-1.0, -1.0), action_high=(1.0, 1.0)) -> None:
        super().__init__()
        self.history, self.frameskip, self.action_dim = history, 1, 2
        self.latent_dim, self.visual_dim = B.shape[0], visual_dim
        self.B = nn.Parameter(B.float())  # a parameter on purpose: planners must not touch its .grad
        self.register_buffer("action_low", torch.tensor(action_low, dtype=torch.float32))
        self.register_buffer("action_high", torch.tensor(action_high, dtype=torch.float32))
        self.action_scale = action_scale
        self.predict_calls = 0

    def encode(self, pixels: torch.Tensor, proprio: torch.Tensor | None = None) -> torch.Tensor:
        flat = pixels.reshape(len(pixels), -1).to(torch.float64)
        code = flat[:, 0 : 2 * self.visual_dim : 2] * 256 + flat[:, 1 : 2 * self.visual_dim : 2]
        z = (code / 65535 * 2 * SPAN - SPAN).float()
        return z if proprio is None else torch.cat([z, proprio.float()], dim=-1)

    def step(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        return z_hist[..., -1, :] + a_hist[..., -1, :] @ self.B.T

    def predict(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        assert z_hist.shape[-2] == self.history and a_hist.shape[-2] == self.history, (z_hist.shape, a_hist.shape)
        if not torch.compiler.is_compiling():  # a counter in a compiled program would be a recompile per call
            self.predict_calls += 1
        return self.step(z_hist, a_hist)

    def normalize_actions(self, raw: torch.Tensor) -> torch.Tensor:
        return raw.reshape(*raw.shape[:-2], 2) / self.action_scale

    def denormalize_actions(self, chunk: torch.Tensor) -> torch.Tensor:
        return (chunk * self.action_scale).reshape(*chunk.shape[:-1], 1, 2)


class HistoryMLPModel(ToyWorldModel):
    """A random MLP over the whole H-frame window: checks that the planners feed the right windows to predict."""

    def __init__(self, latent_dim: int = 4, visual_dim: int = 3, history: int = 3, seed: int = 0) -> None:
        super().__init__(torch.zeros(latent_dim, 2), visual_dim, history)
        g = torch.Generator().manual_seed(seed)
        d_in = history * (latent_dim + 2)
        self.W1 = nn.Parameter(torch.randn(d_in, 16, generator=g) / d_in**0.5)
        self.W2 = nn.Parameter(torch.randn(16, latent_dim, generator=g) / 4.0)

    def step(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        x = torch.cat([z_hist.flatten(-2), a_hist.flatten(-2)], dim=-1)
        return z_hist[..., -1, :] + torch.tanh(x @ self.W1) @ self.W2


def pointmass(proprio: bool = False) -> ToyWorldModel:
    """A 2-D point in a visual latent [x, y, 3] (the constant 3 makes phi(z) = z / ||z|| injective on positions, so
    cosine alignment pins positions), each step moving by 0.5 * a, a in [-1, 1]^2; with proprio, [x, y] again."""
    rows = [[0.5, 0.0], [0.0, 0.5], [0.0, 0.0]] + ([[0.5, 0.0], [0.0, 0.5]] if proprio else [])
    return ToyWorldModel(torch.tensor(rows), visual_dim=3)


def visual(xy) -> np.ndarray:
    """The pointmass's visual latent of a position."""
    return np.array([xy[0], xy[1], 3.0])


class ToySim:
    """The true system the toy model describes (for closed-loop tests): the latent itself is the state."""

    def __init__(self, model: ToyWorldModel, z0) -> None:
        self.model, self.z = model, torch.as_tensor(np.asarray(z0), dtype=torch.float32)
        self.pixels, self.proprio, self.actions = [], [], []
        self._record()

    def _record(self) -> None:
        self.pixels.append(frame(self.z[: self.model.visual_dim].numpy()))
        self.proprio.append(self.z[self.model.visual_dim :].numpy().copy())

    def step(self, raw_actions: np.ndarray) -> None:
        chunk = self.model.normalize_actions(torch.as_tensor(raw_actions, dtype=torch.float32))
        with torch.no_grad():
            self.z = self.z + chunk @ self.model.B.T
        self.actions.append(np.asarray(raw_actions, dtype=np.float32))
        self._record()

    def history(self):
        from gvpwm_ros.planning.base import History

        actions = np.stack(self.actions) if self.actions else np.zeros((0, 1, 2), dtype=np.float32)
        return History(pixels=np.stack(self.pixels), proprio=np.stack(self.proprio), actions=actions)
