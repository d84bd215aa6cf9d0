"""f_psi: z_{t+1} = z_t + MLP([z_{t-H+1..t}, a_{t-H+1..t}]), a residual MLP over the H-frame history.

A compact MLP, not a transformer, because planning differentiates through it ~15,000 times per episode on 2 CPU
cores; the latent is small (2K keypoint coordinates + proprio), so an MLP sees the whole history at once.
forward_vjp is the same function with its input gradient written out, for the planner's hot path.
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn as nn
import torch.nn.functional as F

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

    @torch.no_grad()
    def forward_vjp(self, z_hist: torch.Tensor,
                    a_hist: torch.Tensor) -> tuple[torch.Tensor, Callable[[torch.Tensor], tuple[torch.Tensor, ...]]]:
        """forward() on (B, H, D), (B, H, A) and its vector-Jacobian product: returns (out, vjp), where
        vjp(g) = (dL/dz_hist, dL/da_hist) for g = dL/dout (B, D). Input gradients only, no weight gradients.

        Why: GVP-WM evaluates this gradient ~2,500 times per episode at batches of 1-25, where autograd's recording
        and engine cost about a fifth of the time (the rest is reading the 8 MB of weights, twice). The backward pass
        calls the same ATen kernels autograd would (tests check it against autograd), so the numbers are the same."""
        if self.training and any(b.drop.p > 0 for b in self.blocks):
            raise RuntimeError("forward_vjp is for planning (eval mode): it does not apply dropout")
        B, H, D = z_hist.shape
        rel = z_hist - z_hist[:, -1:, :]
        x = torch.cat([rel[:, :-1].flatten(1), z_hist[:, -1], a_hist.flatten(1)], dim=1)
        h = F.linear(x, self.inp.weight, self.inp.bias)
        saved = []  # per block: its input h, LayerNorm's mean and 1/std, fc1's output (GELU's input)
        for blk in self.blocks:
            u, mean, rstd = torch.ops.aten.native_layer_norm(h, blk.norm.normalized_shape, blk.norm.weight,
                                                             blk.norm.bias, blk.norm.eps)
            v = F.linear(u, blk.fc1.weight, blk.fc1.bias)
            saved.append((h, mean, rstd, v))
            h = h + F.linear(F.gelu(v), blk.fc2.weight, blk.fc2.bias)
        u, mean, rstd = torch.ops.aten.native_layer_norm(h, self.norm.normalized_shape, self.norm.weight,
                                                         self.norm.bias, self.norm.eps)
        out = torch.addmm(self.out.bias, u, self.out.weight.t()).add_(z_hist[:, -1])

        def layer_norm_vjp(g: torch.Tensor, norm: nn.LayerNorm, inp: torch.Tensor, mean: torch.Tensor,
                           rstd: torch.Tensor) -> torch.Tensor:
            return torch.ops.aten.native_layer_norm_backward(g, inp, norm.normalized_shape, mean, rstd, norm.weight,
                                                             norm.bias, [True, False, False])[0]

        @torch.no_grad()
        def vjp(g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            g_h = layer_norm_vjp(g @ self.out.weight, self.norm, h, mean, rstd)
            for blk, (h_in, m, r, v) in zip(reversed(self.blocks), reversed(saved)):
                g_v = torch.ops.aten.gelu_backward(g_h @ blk.fc2.weight, v)
                g_h = g_h + layer_norm_vjp(g_v @ blk.fc1.weight, blk.norm, h_in, m, r)
            g_x = g_h @ self.inp.weight  # (B, (H - 1) D + D + H A), in the order forward() concatenated x
            k = (H - 1) * D
            g_rel = g_x[:, :k].view(B, H - 1, D)
            g_z = torch.empty_like(z_hist)
            g_z[:, :-1] = g_rel
            # z_t enters directly, through the residual output, and in every rel = z_i - z_t
            g_z[:, -1] = g_x[:, k : k + D] + g - g_rel.sum(1)
            return g_z, g_x[:, k + D :].reshape(a_hist.shape)

        return out, vjp
