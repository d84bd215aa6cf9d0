"""Scripted Wall data policies: an expert that crosses the door in a set number of steps, and random motion."""

from __future__ import annotations

import numpy as np

from gvpwm_ros.envs.wall import WALL_HALF_WIDTH


class WallExpert:
    """Goes to the door, through it, then to the goal, along waypoints, at the speed that takes `steps` env steps.

    Reads the layout and goal from the true state (data collection, not planning). With `steps=None` it moves at a
    random constant speed. Small Gaussian noise keeps the data from being a single straight path.
    """

    def __init__(self, rng: np.random.Generator, layout: np.ndarray, goal: np.ndarray, steps: int | None = None,
                 noise: float = 0.05) -> None:
        self.rng = rng
        self.layout = np.asarray(layout, dtype=np.float64)
        self.goal = np.asarray(goal, dtype=np.float64)
        self.steps = steps
        self.noise = noise
        self._waypoints: list[np.ndarray] = []
        self._speed = 0.0

    def reset(self, state: np.ndarray) -> None:
        wall_x, door_y = self.layout
        side = np.sign(state[0] - wall_x)
        before = np.array([wall_x + side * (WALL_HALF_WIDTH + 3.0), door_y + self.rng.uniform(-1.0, 1.0)])
        after = np.array([wall_x - side * (WALL_HALF_WIDTH + 3.0), door_y + self.rng.uniform(-1.0, 1.0)])
        crosses = np.sign(self.goal[0] - wall_x) != side
        self._waypoints = [before, after, self.goal] if crosses else [self.goal]
        path = np.concatenate([[state], self._waypoints])
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        if self.steps is None:
            self._speed = float(self.rng.uniform(0.3, 1.0))
        else:  # finish a little early so the noise cannot leave it short of the goal
            self._speed = float(np.clip(length / (2.0 * 0.9 * self.steps), 0.05, 1.0))

    def act(self, state: np.ndarray) -> np.ndarray:
        while len(self._waypoints) > 1 and np.linalg.norm(self._waypoints[0] - state) < 1.0:
            self._waypoints.pop(0)
        delta = (self._waypoints[0] - state) / 2.0  # actions move 2 pixels per unit
        norm = float(np.linalg.norm(delta))
        action = delta if norm <= self._speed else delta * self._speed / norm
        return np.clip(action + self.rng.normal(0.0, self.noise, size=2), -1.0, 1.0)


class WallRandomWalk:
    """Random motion: a persistent random direction that changes every 5-20 steps, random speed."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._left = 0
        self._action = np.zeros(2)

    def reset(self, state: np.ndarray) -> None:
        self._left = 0

    def act(self, state: np.ndarray) -> np.ndarray:
        if self._left <= 0:
            self._left = int(self.rng.integers(5, 21))
            angle = self.rng.uniform(-np.pi, np.pi)
            self._action = self.rng.uniform(0.2, 1.0) * np.array([np.cos(angle), np.sin(angle)])
        self._left -= 1
        return np.clip(self._action + self.rng.normal(0.0, 0.1, size=2), -1.0, 1.0)
