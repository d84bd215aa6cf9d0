"""E_phi: a keypoint autoencoder. The encoder maps an image to K spatial-softmax keypoints (x, y in [-1, 1]); the
decoder (kept for pictures only) redraws the image from Gaussian blobs at those keypoints.

Why keypoints: the predictor needs a compact latent (planning takes ~15,000 gradient steps through it per episode),
and a 128-d conv bottleneck lost the block's pose (a probe could not read it back from the latent) while keypoints
keep the geometry explicit: a rigid push moves the block's keypoints rigidly, which a small MLP can learn.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from gvpwm_ros.world_model.config import WorldModelConfig


def coord_grid(size: int, device=None, dtype=None) -> torch.Tensor:
    """(2, size, size) pixel-centre coordinates in [-1, 1]: channel 0 is x (columns), 1 is y (rows)."""
    c = (torch.arange(size, device=device, dtype=dtype) + 0.5) / size * 2 - 1
    y, x = torch.meshgrid(c, c, indexing="ij")
    return torch.stack([x, y])


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation),
                         nn.GroupNorm(8, cout), nn.GELU())


class KeypointEncoder(nn.Module):
    """(B, 3, R, R) float images in [0, 1] -> (B, K, 2) keypoints, via heatmaps at R/2 and a spatial softmax."""

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        c = cfg.encoder_channels
        # Downsample first (cost), then widen the receptive field with dilation so a heatmap can tell the T's parts
        # apart (the block spans ~30 of the 64 pixels).
        self.trunk = nn.Sequential(
            _block(5, c // 2, stride=2), _block(c // 2, c), _block(c, c, dilation=2), _block(c, c, dilation=4),
            nn.Conv2d(c, cfg.keypoints, 1),
        )
        self.log_temperature = nn.Parameter(torch.tensor(0.0))
        self.adapter = None
        """Optional: other cameras' frames redrawn in the own look before the trunk (world_model/appearance.py)."""
        if cfg.appearance_adapter:
            from gvpwm_ros.world_model.appearance import AppearanceAdapter  # it draws on coord_grid, defined here

            self.adapter = AppearanceAdapter(cfg.appearance_adapter)
        self.register_buffer("grid", coord_grid(cfg.resolution), persistent=False)
        self.register_buffer("half_grid", coord_grid(cfg.resolution // 2).flatten(1), persistent=False)

    def heatmaps(self, images: torch.Tensor) -> torch.Tensor:
        if self.adapter is not None:
            images = self.adapter(images)
        x = torch.cat([images, self.grid.expand(len(images), -1, -1, -1)], dim=1)
        logits = self.trunk(x)  # (B, K, R/2, R/2)
        b, k = logits.shape[:2]
        return torch.softmax(logits.flatten(2) * self.log_temperature.exp(), dim=-1).view(b, k, -1)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        attention = self.heatmaps(images)  # (B, K, N) sums to 1 over N
        return torch.einsum("bkn,cn->bkc", attention, self.half_grid)  # (B, K, 2) expected (x, y)


class KeypointDecoder(nn.Module):
    """(B, K, 2) keypoints -> (B, 3, R, R) image: Gaussian blobs (one channel per keypoint) + coordinates -> convs."""

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        c = cfg.encoder_channels
        self.sigma = cfg.heatmap_sigma
        # Everything runs at R/2; a sub-pixel conv (pixel shuffle) makes the full-resolution picture. A conv layer at
        # full resolution cost 2/3 of a training step (measured: 0.62 s vs 0.13 s for the encoder, batch 128).
        self.net = nn.Sequential(
            _block(cfg.keypoints + 2, c), _block(c, c, dilation=2), _block(c, c),
            nn.Conv2d(c, 3 * 4, 3, padding=1), nn.PixelShuffle(2),
        )
        self.register_buffer("half_grid", coord_grid(cfg.resolution // 2), persistent=False)

    def forward(self, keypoints: torch.Tensor) -> torch.Tensor:
        grid = self.half_grid  # (2, S, S)
        d2 = ((grid[None, None] - keypoints[..., None, None]) ** 2).sum(2)  # (B, K, S, S)
        blobs = torch.exp(-d2 / (2 * self.sigma**2))
        x = torch.cat([blobs, grid.expand(len(keypoints), -1, -1, -1)], dim=1)
        return torch.sigmoid(self.net(x))


def foreground_weights(images: torch.Tensor, ink_weight: float = 20.0, colour_weight: float = 100.0) -> torch.Tensor:
    """Per-pixel loss weights: 1 on the (white) background, + ink_weight where anything is drawn, + colour_weight on
    saturated colours (Push-T's blue agent, Wall's red dot).

    The background is most of every frame, so an unweighted loss is minimised by a blank image; and the agent is a
    4-pixel disc at 64 x 64 that a merely foreground-weighted loss ignores (it vanished from reconstructions)."""
    ink = (1.0 - images.min(dim=1, keepdim=True).values) > 0.05  # anything not white
    chroma = (images.max(dim=1, keepdim=True).values - images.min(dim=1, keepdim=True).values) > 0.25
    return 1.0 + ink_weight * ink.float() + colour_weight * chroma.float()


def reconstruction_loss(decoded: torch.Tensor, images: torch.Tensor, ink_weight: float = 20.0,
                        colour_weight: float = 100.0) -> torch.Tensor:
    w = foreground_weights(images, ink_weight, colour_weight)
    return (w * (decoded - images) ** 2).sum() / (w.sum() * 3)


def to_float_images(pixels: torch.Tensor) -> torch.Tensor:
    """(B, R, R, 3) uint8 -> (B, 3, R, R) float in [0, 1]."""
    return pixels.permute(0, 3, 1, 2).float() / 255.0


def resize_if_needed(images: torch.Tensor, resolution: int) -> torch.Tensor:
    if images.shape[-1] == resolution:
        return images
    return F.interpolate(images, size=(resolution, resolution), mode="area")
