"""f_psi: z_{t+1} = z_t + MLP([z_{t-H+1..t}, a_{t-H+1..t}]), a residual MLP over the H-frame history.

A compact MLP, not a transformer, because planning differentiates through it ~15,000 times per episode on 2 CPU
cores; the latent is small (2K keypoint coordinates + proprio), so an MLP sees the whole history at once.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from gvpwm_ros.world_model.config import WorldModelConfig


class ResidualBlock(nn.Module):
    def __init__(self, width: int, dropout: float) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(width)
        self.fc1 = nn.Linear(width, width)
        self.fc2 = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.drop(self.fc2(nn.functional.gelu(self.fc1(self.norm(x)))))


class Predictor(nn.Module):
    """(B, H, D) latents and (B, H, A) normalised action chunks -> (B, D) next latent."""

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        self.history = cfg.history
        d_in = cfg.history * (cfg.latent_dim + cfg.action_dim)
        self.inp = nn.Linear(d_in, cfg.hidden)
        self.blocks = nn.Sequential(*[ResidualBlock(cfg.hidden, cfg.dropout) for _ in range(cfg.layers)])
        self.norm = nn.LayerNorm(cfg.hidden)
        self.out = nn.Linear(cfg.hidden, cfg.latent_dim)
        nn.init.zeros_(self.out.weight)  # start as copy-last
        nn.init.zeros_(self.out.bias)

    def forward(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        assert z_hist.shape[-2] == self.history and a_hist.shape[-2] == self.history, (z_hist.shape, a_hist.shape)
        # Positions relative to the current frame make the motion, not the place, what the MLP reads.
        rel = z_hist - z_hist[..., -1:, :]
        x = torch.cat([rel[..., :-1, :].flatten(-2), z_hist[..., -1, :], a_hist.flatten(-2)], dim=-1)
        h = self.blocks(self.inp(x))
        return z_hist[..., -1, :] + self.out(self.norm(h))
