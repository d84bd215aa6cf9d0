"""What MPC-CEM and MPC-GD share: receding-horizon shooting on actions alone, toward the goal image.

Both keep one plan (n rows of action parameters, one per model step from the step they solved at), execute K rows of
it, then solve again from the real history with the plan shifted by the executed rows as the warm start. They differ
only in how a solve improves the plan (`_solve`) and how a row becomes actions (`_chunk`).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from gvpwm_ros.planning.base import History, Planner, PlanningProblem, PlanResult
from gvpwm_ros.planning.common import action_bounds, check_problem, check_step, device_and_dtype, encode_frames
from gvpwm_ros.world_model.base import LatentWorldModel


def planning_horizon(horizon: int | None, remaining: int) -> int:
    """The configured horizon capped at the T - t steps left (None: all of them)."""
    return remaining if horizon is None else min(horizon, remaining)


def shift_plan(previous: torch.Tensor | None, steps: int, n: int, fill: torch.Tensor) -> torch.Tensor:
    """Warm start: drop the `steps` executed rows of `previous`, keep at most n rows, pad the tail with `fill`."""
    kept = previous[steps : steps + n] if previous is not None else fill[:0]
    return torch.cat([kept, fill.expand(n - len(kept), -1)])


class ShootingPlanner(Planner):
    """Receding-horizon bookkeeping; subclasses set `self.fill` and implement `_solve` and `_chunk`.

    The config needs `K` (model steps executed per solve), `horizon` (None: the remaining T - t) and
    `action_limit` (None: the world model's action bounds)."""

    def __init__(self, world_model: LatentWorldModel, config) -> None:
        self.world_model = world_model
        self.config = config
        self.device, self.dtype = device_and_dtype(world_model)
        self.low, self.high = action_bounds(world_model, self.device, self.dtype, config.action_limit)
        self.horizon: int | None = None

    def reset(self, problem: PlanningProblem) -> None:
        check_problem(problem, needs_video=False)
        self.horizon = int(problem.horizon)
        self.z_goal = encode_frames(self.world_model, np.asarray(problem.goal_image)[None], self.device, self.dtype)[0]
        self.plan_rows: torch.Tensor | None = None  # (n, A) the last solve's plan, rows for steps solved_at ..
        self.solved_at: int | None = None

    def plan(self, history: History, step: int) -> PlanResult:
        if not isinstance(history, History):
            raise TypeError(f"plan() takes a History (observations only), got {type(history).__name__}")
        check_step(step, self.horizon)
        t0 = time.perf_counter()
        info: dict = {"step": step}
        ahead = None if self.solved_at is None else step - self.solved_at
        if ahead is None or ahead < 0 or ahead >= min(self.config.K, len(self.plan_rows)):
            n = planning_horizon(self.config.horizon, self.horizon - step)
            shift = 0 if self.solved_at is None else step - self.solved_at
            warm = shift_plan(self.plan_rows if shift >= 0 else None, max(shift, 0), n, self.fill)
            self.plan_rows, extra = self._solve(history, warm)
            self.solved_at, ahead = step, 0
            info.update(planning_horizon=n, replanned=True, **extra)
        else:
            info.update(replanned=False, iterations=0)
        info["solve_time_s"] = time.perf_counter() - t0
        with torch.no_grad():
            raw = self.world_model.denormalize_actions(self._chunk(self.plan_rows[ahead]))
        return PlanResult(actions=raw.cpu().numpy().reshape(self.world_model.frameskip, -1), info=info)

    def _solve(self, history: History, warm: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Improve the warm-started (n, A) plan from the real history: (the new plan, info entries)."""
        raise NotImplementedError

    def _chunk(self, row: torch.Tensor) -> torch.Tensor:
        """One plan row -> the normalised action chunk it stands for."""
        raise NotImplementedError
