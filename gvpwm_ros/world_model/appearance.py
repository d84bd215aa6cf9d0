"""An appearance adapter in front of E_phi: any camera's frame redrawn as the project's renderer would draw it.

Why: the keypoint encoder has only seen one renderer, and fine-tuning its 24.6 k-parameter trunk on random looks
against its own latents moved a held-out look's latent error only from 0.0158 to 0.0124 in 1,000 steps while the
own look's went from 0 to 0.0013 (docs/findings.md). Every training state can be drawn in any look *and* in the own
look, so the task has a dense, exact target: the own-look frame of the same state. The adapter learns that
image-to-image map (a residual conv net at full resolution, receptive field 31 px, with the frame's mean features
as global context, which says what the background is); the frozen encoder then sees what it was trained on. Its
output layer starts at zero, so an untrained adapter is the identity and the world model is unchanged.
"""

from __future__ import annotations

import torch
import torch.nn as nn


class AppearanceAdapter(nn.Module):
    """(B, 3, R, R) float frame in [0, 1], any look -> (B, 3, R, R) the frame in the own look (residual)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        c = channels
        self.inp = nn.Sequential(nn.Conv2d(3, c, 3, padding=1), nn.GELU())
        self.context = nn.Linear(c, c)  # the frame's mean features: background and palette
        self.body = nn.Sequential(*[nn.Sequential(nn.Conv2d(c, c, 3, padding=d, dilation=d), nn.GroupNorm(4, c),
                                                  nn.GELU()) for d in (1, 2, 4, 8)])
        self.out = nn.Conv2d(c, 3, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        h = self.inp(images)
        h = h + self.context(h.mean(dim=(2, 3)))[:, :, None, None]
        return images + self.out(self.body(h))
