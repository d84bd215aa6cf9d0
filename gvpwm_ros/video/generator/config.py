"""The generator's configuration: architecture, frame count and noise schedule, saved in every checkpoint."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

ENVS = ("pusht", "wall")
PREDICTION_TYPES = ("sample", "v_prediction", "epsilon")


@dataclass
class VideoGenConfig:
    """A first-last-frame video diffusion model at the observation resolution (model.FirstLastFrameUNet).

    The default (4.4 M parameters, 17.6 MB in float32) makes one 26-frame plan in ~4 s on 2 shared CPU cores with
    20 DPM-Solver++ steps (bench/generation_speed.py)."""

    env: str = "pusht"
    """The env whose frames it was trained on."""
    resolution: int = 64
    """Side of the square RGB frames, pixels (the observations')."""
    frames: int = 26
    """F, frames of a generated plan, start and goal included (F - 2 are generated). Fixed: the UNet stacks the
    frames on its channels. 26 is T + 1 at T = 25 (one frame per model step); longer horizons get the same 26
    frames farther apart, aligned to the model step by align.temporal_align."""
    channels: tuple[int, ...] = (32, 64, 128, 128)
    """Output channels of the UNet's levels, full resolution first (each further level halves the side)."""
    attention: tuple[bool, ...] = (False, False, False, True)
    """Self-attention in each level's blocks (the lowest, 8 x 8 at 64 px, by default)."""
    layers_per_block: int = 1
    """ResNet layers per UNet block."""
    prediction_type: str = "sample"
    """What the UNet predicts: sample (the clean in-between frames, the default), v_prediction (the velocity) or
    epsilon (the noise). v and epsilon ask the UNet to output the per-pixel noise of all 3 (F - 2) = 72 stacked
    channels through a first level of 32: trained so for 2,000 steps on Push-T, it could not (its v error stayed
    near 0.9 at low noise levels) and its samples kept the noise. The clean frames are smooth and mostly the
    scene of o_0 and o_g, which that width carries."""
    residual: bool = False
    """Add o_0 to the UNet's output (with sample prediction): the network predicts how each in-between frame
    differs from the start, so the scene that does not move (the Wall's walls, the table) need not pass through
    its narrow first level. The shipped Wall generator uses it; the Push-T one predates it."""
    train_timesteps: int = 1000
    """Steps of the training noise schedule (DDPM)."""
    beta_schedule: str = "squaredcos_cap_v2"
    """The DDPM noise schedule (the cosine schedule: less time spent at near-clean noise levels on small images)."""

    def __post_init__(self) -> None:
        self.channels = tuple(int(c) for c in self.channels)  # a loaded config holds lists
        self.attention = tuple(bool(a) for a in self.attention)
        if self.env not in ENVS:
            raise ValueError(f"unknown env {self.env!r}: expected one of {', '.join(ENVS)}")
        if self.frames < 3:
            raise ValueError(f"frames must be >= 3 (start, goal and one generated frame), got {self.frames}")
        if not self.channels or min(self.channels) < 1 or len(self.attention) != len(self.channels):
            raise ValueError(f"channels {self.channels} must be positive widths, one attention flag per level "
                             f"(got {len(self.attention)})")
        if self.resolution % 2 ** (len(self.channels) - 1):
            raise ValueError(f"resolution {self.resolution} must be divisible by 2^{len(self.channels) - 1} "
                             f"({len(self.channels)} UNet levels)")
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"prediction_type must be one of {PREDICTION_TYPES}, got {self.prediction_type!r}")
        if self.residual and self.prediction_type != "sample":
            raise ValueError("residual needs prediction_type 'sample': it adds o_0 to a predicted clean frame")
        if self.layers_per_block < 1 or self.train_timesteps < 2:
            raise ValueError("layers_per_block must be >= 1 and train_timesteps >= 2")

    @property
    def generated(self) -> int:
        """Frames the UNet denoises: all but the start and the goal."""
        return self.frames - 2

    @property
    def norm_groups(self) -> int:
        """GroupNorm groups: 32 where every width allows it (the diffusers default), fewer for narrow test models."""
        return math.gcd(32, *self.channels)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"], d["attention"] = list(self.channels), list(self.attention)
        return d
