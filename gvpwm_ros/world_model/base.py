"""What a planner needs from a latent world model (E_phi, f_psi): the contract every planner is written against.

The latent of one frame is z = [visual part (visual_dim) | proprio part (latent_dim - visual_dim)]. Goals and video
plans are images only (no proprioception), so goal and video costs use the visual part z[..., :visual_dim]; the
dynamics constraints c_t = z_{t+1} - f(z_{t-H:t}, a_{t-H:t}) use the whole latent.

Actions inside the model are normalised action chunks: one model step spans `frameskip` env steps and its action is
their raw 2-D actions, normalised with the dataset statistics and concatenated (action_dim = 2 * frameskip).
"""

from __future__ import annotations

from typing import Protocol

import torch


class LatentWorldModel(Protocol):
    history: int
    """H: frames (and actions) the predictor conditions on (3)."""
    frameskip: int
    """Env steps per model step (5)."""
    action_dim: int
    """Normalised action-chunk size per model step (2 * frameskip)."""
    latent_dim: int
    """Size of a frame's full latent (visual + proprio)."""
    visual_dim: int
    """The first visual_dim latent entries come from the image alone."""
    action_low: torch.Tensor
    """(action_dim,) lower bound of normalised actions (from the data)."""
    action_high: torch.Tensor
    """(action_dim,) upper bound of normalised actions (from the data)."""

    def encode(self, pixels: torch.Tensor, proprio: torch.Tensor | None = None) -> torch.Tensor:
        """(B, R, R, 3) uint8 frames [+ (B, P) raw proprio] -> (B, latent_dim), or (B, visual_dim) without proprio."""
        ...

    def predict(self, z_hist: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        """f_psi: (B, H, latent_dim) latents and (B, H, action_dim) normalised actions -> (B, latent_dim) next latent.

        The last entries are the current step t: z_{t-H+1..t}, a_{t-H+1..t} predict z_{t+1}. Differentiable."""
        ...

    def normalize_actions(self, raw: torch.Tensor) -> torch.Tensor:
        """(..., frameskip, 2) raw env actions -> (..., action_dim) normalised chunk."""
        ...

    def denormalize_actions(self, chunk: torch.Tensor) -> torch.Tensor:
        """(..., action_dim) normalised chunk -> (..., frameskip, 2) raw env actions."""
        ...
