"""Optional privileged target for stage 1: a linear head reads the simulator's pose from the keypoints.

Why: DINO-WM's encoder comes from web-scale pre-training; ours sees ~100k frames for half an hour on 2 CPU cores. With
reconstruction alone the keypoints found the block only roughly (8.4 units, 6.2 deg) and some stayed dead, and a
predictor could not keep the block's angle (results/wm/). A *linear* head is the right inductive bias: if keypoints
sit on fixed points of a rigid body, its position is linear in them (a mean) and so are cos and sin of its angle
(differences of two keypoints are the body vector rotated). So the head pulls keypoints onto the block rigidly,
which is what an MLP predictor can then move.

The state is used only while the encoder pre-trains (a training-time privilege, like a labelled pre-training set);
the encoder is frozen afterwards, the predictor learns on latents alone, and no planner ever sees the state. The head
is discarded with stage 1; `gvpwm wm-eval` fits its own probe as before.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

from gvpwm_ros.envs.pusht import ARENA as PUSHT_SIZE
from gvpwm_ros.envs.wall import CANVAS as WALL_SIZE


def pose_targets(state: np.ndarray, env: str, layout: np.ndarray | None = None) -> np.ndarray:
    """(N, S) simulator states (and, for Wall, (N, 2) layouts: wall_x, door_y) -> (N, P) targets in about [-1, 1].

    Push-T (6): agent x, y, block x, y scaled to the arena, cos and sin of the block angle (velocities are not in a
    single image). Wall (4): the dot's x, y and the wall's x and door's y, since where the door is decides where the
    dot can go and the latent must show it."""
    state = np.asarray(state, dtype=np.float64)
    if env == "pusht":
        xy = state[:, :4] / (PUSHT_SIZE / 2) - 1
        return np.concatenate([xy, np.cos(state[:, 4:5]), np.sin(state[:, 4:5])], axis=1).astype(np.float32)
    if env == "wall":
        if layout is None or np.shape(layout) != (len(state), 2):
            raise ValueError(f"Wall pose targets need a (N, 2) layout per state, got {np.shape(layout)}")
        both = np.concatenate([state[:, :2], np.asarray(layout, dtype=np.float64)], axis=1)
        return (both / (WALL_SIZE / 2) - 1).astype(np.float32)
    raise ValueError(f"no pose targets for env {env!r}")


def frame_pose_targets(data, frames: np.ndarray) -> np.ndarray:
    """Pose targets of dataset frames (a gvpwm_ros.data.dataset.Dataset and frame indices)."""
    env = data.meta["env"]
    layout = None
    if env == "wall":
        layout = data.layouts[data.episode_of(frames)]
    return pose_targets(data.state[frames], env, layout)


class PoseHead(nn.Module):
    """Linear map from the 2K keypoint coordinates to the pose targets."""

    def __init__(self, keypoints: int, targets: int) -> None:
        super().__init__()
        self.linear = nn.Linear(2 * keypoints, targets)

    def forward(self, keypoints: torch.Tensor) -> torch.Tensor:
        return self.linear(keypoints.flatten(1))
