"""An appearance adapter in front of E_phi: any camera's frame redrawn as the project's renderer would draw it.

Why: the keypoint encoder has only seen one renderer, and its latents are exact about it: GVP-WM on the shipped
model solves 0 of 50 validation tasks through the "studio" look, where the own look solves 46, although that look
moves the latent by only 0.016 (MSE; motion blur MB-10 moves it by 0.0003 and keeps 39 of 50). Fine-tuning the
encoder on random looks, or a residual conv net in front of it, brought that to 0.012-0.014 (docs/findings.md).

Every training state can be drawn in any look *and* in the own look, so the task has a dense, exact target: the
own-look frame of the same state. The own look has four colours (background, walls, block, agent) and every pixel
of it, anti-aliased edges and motion-blurred frames included, is a mixture of them. So the adapter classifies:
a conv net at full resolution (receptive field 31 px; its inputs are the frame, the frame less its median
colour, which is the background's, and the pixel coordinates, which say where the walls are; the frame's mean
features are global context) gives each pixel a softmax over the four parts, and
the output is that mixture of the own look's colours. A goal region drawn on the table, an outline around the
agent, camera noise and blur all map onto the four parts; the frozen encoder then sees what it was trained on.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from gvpwm_ros.world_model.keypoints import coord_grid

OWN_COLOURS = ((255, 255, 255), (211, 211, 211), (119, 136, 153), (65, 105, 225))
"""The own look's parts (envs/pusht.py DEFAULT_LOOK): background, walls, block, agent."""


class AppearanceAdapter(nn.Module):
    """(B, 3, R, R) float frame in [0, 1], any look -> (B, 3, R, R) the frame in the own look: per pixel, a
    softmax mixture of the own look's four colours."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        c = channels
        self.inp = nn.Sequential(nn.Conv2d(8, c, 3, padding=1), nn.GELU())
        self.context = nn.Linear(c, c)  # the frame's mean features: background and palette
        self.body = nn.Sequential(*[nn.Sequential(nn.Conv2d(c, c, 3, padding=d, dilation=d), nn.GroupNorm(4, c),
                                                  nn.GELU()) for d in (1, 2, 4, 8)])
        self.parts = nn.Conv2d(c, len(OWN_COLOURS), 1)
        self.register_buffer("colours", torch.tensor(OWN_COLOURS, dtype=torch.float32) / 255.0, persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        background = images.flatten(2).median(dim=2).values[:, :, None, None]  # most of a frame is background
        b, _, r, _ = images.shape
        grid = coord_grid(r, images.device, images.dtype).expand(b, -1, -1, -1)  # the walls are where they are
        h = self.inp(torch.cat([images, images - background, grid], dim=1))
        h = h + self.context(h.mean(dim=(2, 3)))[:, :, None, None]
        weights = torch.softmax(self.parts(self.body(h)), dim=1)  # (B, 4, R, R)
        return torch.einsum("bkhw,kc->bchw", weights, self.colours)
