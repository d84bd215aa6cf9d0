"""The one planner interface that GVP-WM, the baselines, the evaluation and planner_node share.

A planner is given a problem (goal image, horizon, optional video plan) and then, once per model step, the
observation history; it returns the next model step's raw env actions. It never receives a simulator: nothing in
this interface can reach the true state, so no planner can peek at it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


@dataclass
class PlanningProblem:
    """What a planner knows about a task."""

    goal_image: np.ndarray
    """(R, R, 3) uint8 goal observation."""
    horizon: int
    """T: model steps from the start observation to the goal."""
    video_plan: np.ndarray | None = None
    """(T + 1, R, R, 3) uint8 frames from start to goal, one per model step (align with gvpwm_ros.video first)."""
    task_id: str = ""


@dataclass
class History:
    """What happened so far, one entry per model step, oldest first (h >= 1 frames)."""

    pixels: np.ndarray
    """(h, R, R, 3) uint8 observations."""
    proprio: np.ndarray
    """(h, P) proprioception at those observations."""
    actions: np.ndarray = field(default_factory=lambda: np.zeros((0, 5, 2)))
    """(h - 1, frameskip, 2) raw env actions executed between consecutive observations."""

    def __post_init__(self) -> None:
        if self.pixels.ndim != 4 or self.pixels.shape[-1] != 3 or self.pixels.dtype != np.uint8:
            raise ValueError(f"History.pixels must be (h, R, R, 3) uint8, got {self.pixels.shape} {self.pixels.dtype}")
        if len(self.pixels) < 1 or len(self.proprio) != len(self.pixels):
            raise ValueError(f"History needs h >= 1 frames and as many proprio rows, got {len(self.pixels)} and "
                             f"{len(self.proprio)}")
        if len(self.actions) != len(self.pixels) - 1:
            raise ValueError(f"History needs h - 1 = {len(self.pixels) - 1} action chunks, got {len(self.actions)}")


@dataclass
class PlanResult:
    """The next model step's actions and what the solve did (PlannerStatus carries these)."""

    actions: np.ndarray
    """(frameskip, 2) raw env actions to execute now."""
    info: dict = field(default_factory=dict)
    """cost_total, cost_video, cost_goal, cost_action, dynamics_violation, solve_time_s, iterations (where they apply)."""


class Planner(ABC):
    """Receding-horizon planner: reset once per task, then plan once per model step."""

    name: str = "planner"

    @abstractmethod
    def reset(self, problem: PlanningProblem) -> None:
        """Start a new task (clears warm starts)."""

    @abstractmethod
    def plan(self, history: History, step: int) -> PlanResult:
        """Actions for model step `step` (0-based, < horizon) given the history up to now."""
