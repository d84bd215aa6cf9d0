"""Wall: a dot navigates through the door of a wall (DINO-WM's Wall set-up), pure numpy."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

from gvpwm_ros.envs.validation import check_action

CANVAS = 65.0  # side of the world, pixels
BORDER = 5.0  # border walls reach this far in
WALL_HALF_WIDTH = 3.0  # the wall spans x in [wall_x - 3, wall_x + 3]
DOOR_HALF_HEIGHT = 4.0
DOT_SIGMA = 1.7
MARGIN = 1.0  # the dot's centre keeps this far from every wall face
SUCCESS_DISTANCE = 4.5
WALL_X_RANGE = (30.0, 34.0)  # keeps the published start/goal x ranges on either side of the wall
DOOR_Y_RANGE = (14.0, 51.0)
START_X, GOAL_X, Y_RANGE = (7.4, 25.6), (38.4, 56.6), (7.4, 56.6)
DOT_COLOR = (255, 0, 0)


@dataclass
class WallConfig:
    """Wall constants (reference-setups.md)."""

    resolution: int = 64
    """Side of the square RGB observation, pixels."""
    step_size: float = 2.0
    """Pixels moved per unit action: next = pos + step_size * action, before collisions."""
    substeps: int = 8
    """Collision is resolved over this many equal sub-moves, per axis (the dot slides along walls)."""

    def __post_init__(self) -> None:
        if not 8 <= self.resolution <= 1024:
            raise ValueError(f"resolution must be in [8, 1024] pixels, got {self.resolution}")


class WallEnv(gym.Env):
    """
    ## Description
    A 65 x 65 world with border walls 5 pixels in and a vertical wall (6 wide) at `wall_x`, open by a door of
    half-height 4 around `door_y`. The agent is a dot (drawn as a red Gaussian of sigma 1.7) that must reach a goal
    on the other side. Layout (wall_x, door_y) varies per episode: wall_x in [30, 34], door_y in [14, 51].

    ## Action space
    `Box(-1, 1, (2,), float32)`: the dot moves by 2 * action pixels. Out-of-range actions are clipped to [-1, 1];
    NaN, inf or a wrong shape raise ValueError. A move into a wall stops at it, axis by axis (sliding along it).

    ## Observation space
    `Dict(pixels=Box(0, 255, (R, R, 3), uint8), proprio=Box(2,))`: render and dot position.

    ## State
    `get_state()`: float64 (2,), the dot x, y in pixels. The layout is part of the episode: `reset(layout=...)`,
    read back with `env.layout` (float64 (2,): wall_x, door_y).

    ## Reward and termination
    Reward is minus the distance to the goal; no termination (evaluation scores the final state).
    Success: ||goal - pos|| < 4.5.

    ## Starting state
    Start x in [7.4, 25.6], goal x in [38.4, 56.6], y in [7.4, 56.6] for both, swapped half the time.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = "rgb_array", **config: Any) -> None:
        self.config = WallConfig(**config)
        self.render_mode = render_mode
        r = self.config.resolution
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict({
            "pixels": gym.spaces.Box(0, 255, shape=(r, r, 3), dtype=np.uint8),
            "proprio": gym.spaces.Box(0.0, CANVAS, shape=(2,), dtype=np.float32),
        })
        self.layout = np.array([32.0, 32.0])
        self.goal_state = np.array([48.0, 32.0])
        self._pos = np.array([16.0, 32.0])

    # ----- geometry -----
    def blocked(self, p: np.ndarray) -> bool:
        """Whether a dot centre at p is inside a wall (faces grown by MARGIN)."""
        lo, hi = BORDER + MARGIN, CANVAS - 1 - BORDER - MARGIN
        if p[0] < lo or p[0] > hi or p[1] < lo or p[1] > hi:
            return True
        wall_x, door_y = self.layout
        in_wall = abs(p[0] - wall_x) < WALL_HALF_WIDTH + MARGIN
        in_door = abs(p[1] - door_y) < DOOR_HALF_HEIGHT - MARGIN
        return bool(in_wall and not in_door)

    def get_state(self) -> np.ndarray:
        return self._pos.copy()

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (2,) or not np.all(np.isfinite(state)):
            raise ValueError(f"Wall state must be 2 finite floats (dot x, y), got {state!r}")
        if self.blocked(state):
            raise ValueError(f"Wall state {state.tolist()} lies inside a wall of layout {self.layout.tolist()}")
        self._pos = state.copy()

    # ----- gymnasium API -----
    def reset(self, *, seed: int | None = None, options: dict | None = None, state: np.ndarray | None = None,
              goal: np.ndarray | None = None, layout: np.ndarray | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        state, goal, layout = options.get("state", state), options.get("goal", goal), options.get("layout", layout)
        rng = self.np_random
        if layout is None:
            layout = [rng.uniform(*WALL_X_RANGE), rng.uniform(*DOOR_Y_RANGE)]
        layout = np.asarray(layout, dtype=np.float64)
        if layout.shape != (2,) or not np.all(np.isfinite(layout)):
            raise ValueError(f"Wall layout must be (wall_x, door_y), got {layout!r}")
        self.layout = layout
        if state is None or goal is None:
            start = np.array([rng.uniform(*START_X), rng.uniform(*Y_RANGE)])
            end = np.array([rng.uniform(*GOAL_X), rng.uniform(*Y_RANGE)])
            if rng.random() < 0.5:
                start, end = end, start
            state = start if state is None else state
            goal = end if goal is None else goal
        self.set_state(state)
        self.goal_state = np.asarray(goal, dtype=np.float64).copy()
        if self.goal_state.shape != (2,):
            raise ValueError(f"Wall goal must be (x, y), got {goal!r}")
        return self.observe(), self._info()

    def step(self, action: np.ndarray):
        a = np.clip(check_action(action, 2), -1.0, 1.0)
        delta = self.config.step_size * a / self.config.substeps
        p = self._pos.copy()
        for _ in range(self.config.substeps):
            for axis in (0, 1):
                q = p.copy()
                q[axis] += delta[axis]
                if not self.blocked(q):
                    p = q
        self._pos = p
        info = self._info()
        return self.observe(), -info["position_error"], False, False, info

    def observe(self) -> dict:
        """The current observation (as reset and step return it), without stepping."""
        return {"pixels": self.render_at(self.config.resolution), "proprio": self._pos.astype(np.float32)}

    def _info(self) -> dict:
        err = float(np.linalg.norm(self.goal_state - self._pos))
        return {"state": self.get_state(), "position_error": err, "success": err < SUCCESS_DISTANCE}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.render_at(self.config.resolution)

    def render_at(self, resolution: int, draw_goal: bool = False) -> np.ndarray:
        return render_wall(self._pos, self.layout, resolution, self.goal_state if draw_goal else None)


def _coverage_1d(edges: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Fraction of each pixel interval [edges[i], edges[i+1]] inside [lo, hi]."""
    return np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0, None) / (edges[1] - edges[0])


def render_wall(pos: np.ndarray, layout: np.ndarray, resolution: int, goal: np.ndarray | None = None) -> np.ndarray:
    """White background, black walls (exact area coverage per pixel), red Gaussian dot; RGB uint8."""
    edges = np.linspace(0.0, CANVAS, resolution + 1)
    centres = (edges[:-1] + edges[1:]) / 2
    inner = _coverage_1d(edges, BORDER, CANVAS - BORDER)
    free = np.outer(inner, inner)  # rows = y, cols = x
    wall_x, door_y = layout
    wall_cols = _coverage_1d(edges, wall_x - WALL_HALF_WIDTH, wall_x + WALL_HALF_WIDTH)
    door_rows = _coverage_1d(edges, door_y - DOOR_HALF_HEIGHT, door_y + DOOR_HALF_HEIGHT)
    free = free * (1 - np.outer(1 - door_rows, wall_cols))
    img = np.repeat((free * 255.0)[..., None], 3, axis=2)
    d2 = (centres[None, :] - pos[0]) ** 2 + (centres[:, None] - pos[1]) ** 2
    dot = np.exp(-d2 / (2 * DOT_SIGMA**2))[..., None]
    img = img * (1 - dot) + np.array(DOT_COLOR, dtype=np.float64) * dot
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if goal is not None:
        k = resolution / CANVAS
        cv2.circle(out, (int(goal[0] * k), int(goal[1] * k)), max(2, int(2 * DOT_SIGMA * k)), (0, 160, 0), 1,
                   cv2.LINE_AA)
    return out
