"""World-model configuration: a plain dataclass saved inside every checkpoint."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass
class WorldModelConfig:
    """Encoder E_phi (keypoint autoencoder, frozen after pre-training) and predictor f_psi (residual MLP)."""

    env: str = "pusht"
    """Which simulator's data the model was trained on (pusht or wall)."""
    resolution: int = 64
    """Input image side, pixels."""
    keypoints: int = 16
    """K: spatial-softmax keypoints; the visual latent is their (x, y) in [-1, 1]: 2K numbers."""
    encoder_channels: int = 32
    """Width of the encoder's and decoder's conv trunks."""
    appearance_adapter: int = 0
    """Width of the appearance adapter in front of the encoder (world_model/appearance.py: other cameras' frames
    redrawn in the own look); 0: none."""
    ink_weight: float = 20.0
    """Autoencoder loss weight added on drawn (non-white) pixels: Push-T's block. Wall's walls are large static
    areas, so its model uses a small value."""
    colour_weight: float = 100.0
    """Autoencoder loss weight added on saturated colours: Push-T's agent, Wall's dot (small, and what moves)."""
    heatmap_sigma: float = 0.07
    """Std (in [-1, 1] image units) of the Gaussian the decoder draws for each keypoint."""
    proprio_dim: int = 4
    """Proprioception size (Push-T 4: agent x, y, vx, vy; Wall 2: dot x, y)."""
    proprio_scale: float = 1.0
    """Weight of the normalised proprio part in the latent (how much it counts in the dynamics constraints)."""
    history: int = 3
    """H: frames the predictor conditions on."""
    frameskip: int = 5
    """Env steps per model step."""
    env_action_dim: int = 2
    """Raw action size per env step."""
    hidden: int = 512
    """Predictor MLP width."""
    layers: int = 4
    """Predictor residual blocks."""
    dropout: float = 0.0
    """Predictor dropout (training only)."""
    action_stats: dict = field(default_factory=dict)
    """Dataset action statistics (mean, std, p01, p99 per raw dimension) used to normalise actions."""
    proprio_stats: dict = field(default_factory=dict)
    """Dataset proprio mean and std used to normalise proprioception."""

    def __post_init__(self) -> None:
        if self.env not in ("pusht", "wall"):
            raise ValueError(f"env must be pusht or wall, got {self.env!r}")
        for name in ("resolution", "keypoints", "encoder_channels", "history", "frameskip", "hidden", "layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.appearance_adapter < 0:
            raise ValueError(f"appearance_adapter must be >= 0, got {self.appearance_adapter}")
        if self.resolution % 4:
            raise ValueError(f"resolution must be a multiple of 4, got {self.resolution}")

    @property
    def visual_dim(self) -> int:
        return 2 * self.keypoints

    @property
    def latent_dim(self) -> int:
        return self.visual_dim + self.proprio_dim

    @property
    def action_dim(self) -> int:
        return self.frameskip * self.env_action_dim

    def to_dict(self) -> dict:
        return asdict(self)
