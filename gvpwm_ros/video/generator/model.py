"""The denoiser: a diffusers UNet2DModel over the in-between frames stacked on channels, conditioned on o_0 and o_g.

The paper's generator (Wan2.1-FLF2V) is given the first and last frames and fills in the rest (first-last-frame
masking). Here the F - 2 in-between frames of a plan, noised, are stacked on the channel axis (3 (F - 2) channels)
and the clean start and goal observations are concatenated to them as 6 conditioning channels: the network sees
both ends at every denoising step and outputs only the frames between them, so a plan's first and last frames are
o_0 and o_g exactly. The plan's span (T x frameskip env steps) enters as the UNet's class embedding of type
"timestep": the same sinusoidal projection and MLP as the noise level, summed with it, so any horizon between the
trained ones is a valid input (T = 25, 50 and 80 ask for slower or faster motion through the same frame count).
With `residual`, the output is added to o_0: the UNet predicts only what changes from the start.
"""

from __future__ import annotations

import torch
from diffusers import UNet2DModel
from torch import nn

from gvpwm_ros.video.generator.config import VideoGenConfig


def to_model_frames(frames: torch.Tensor) -> torch.Tensor:
    """(..., R, R, 3) uint8 -> (..., 3, R, R) float in [-1, 1]."""
    return frames.float().movedim(-1, -3) / 127.5 - 1.0


def to_uint8_frames(x: torch.Tensor) -> torch.Tensor:
    """(..., 3, R, R) float in [-1, 1] (clipped) -> (..., R, R, 3) uint8, rounded half up."""
    return torch.floor((x.clamp(-1.0, 1.0) + 1.0) * 127.5 + 0.5).to(torch.uint8).movedim(-3, -1)


class FirstLastFrameUNet(nn.Module):
    """(noisy in-between frames, noise timestep, o_0, o_g, span) -> the UNet's prediction for the in-between frames."""

    def __init__(self, cfg: VideoGenConfig) -> None:
        super().__init__()
        self.cfg = cfg
        widths = [c for c, a in zip(cfg.channels, cfg.attention) if a] or [cfg.channels[-1]]
        self.unet = UNet2DModel(
            sample_size=cfg.resolution,
            in_channels=3 * cfg.generated + 6,
            out_channels=3 * cfg.generated,
            block_out_channels=cfg.channels,
            layers_per_block=cfg.layers_per_block,
            down_block_types=tuple("AttnDownBlock2D" if a else "DownBlock2D" for a in cfg.attention),
            up_block_types=tuple("AttnUpBlock2D" if a else "UpBlock2D" for a in reversed(cfg.attention)),
            norm_num_groups=cfg.norm_groups,
            attention_head_dim=min(32, *widths),
            class_embed_type="timestep",
        )

    def forward(self, noisy: torch.Tensor, timestep: torch.Tensor, start: torch.Tensor, goal: torch.Tensor,
                span: torch.Tensor) -> torch.Tensor:
        """noisy (B, F - 2, 3, R, R), timestep (B,), start and goal (B, 3, R, R) in [-1, 1], span (B,) env steps
        -> (B, F - 2, 3, R, R)."""
        b, n = noisy.shape[:2]
        x = torch.cat([noisy.reshape(b, n * 3, *noisy.shape[-2:]), start, goal], dim=1)
        out = self.unet(x, timestep, class_labels=span.to(x.dtype), return_dict=False)[0].reshape(noisy.shape)
        return out + start.unsqueeze(1) if self.cfg.residual else out

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
