"""MPC-GD, the DINO-WM baseline: gradient descent on the action sequence through world-model rollouts (shooting).

Only actions are decision variables; the latents follow from rolling them out from the real history, so the
dynamics hold by construction and the gradient of the terminal goal cost MSE(z_T[:visual_dim], z_g) flows back
through every predict call. Actions are bounded by the same tanh map as GVP-WM (a = mid + half * tanh(u), u = 0 the
middle). Receding horizon: K model steps executed per solve, the next solve warm-started from u shifted by one step.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from gvpwm_ros.planning.base import History, Planner, PlanningProblem, PlanResult
from gvpwm_ros.planning.cem import planning_horizon, shift_plan
from gvpwm_ros.planning.common import (action_bounds, check_problem, check_step, device_and_dtype, encode_frames,
                                       encode_history, goal_cost, rollout, squash)
from gvpwm_ros.planning.config import GDConfig
from gvpwm_ros.world_model.base import LatentWorldModel


class GDPlanner(Planner):
    """Receding-horizon gradient-based shooting; Adam (default) or SGD on the tanh pre-activations u."""

    name = "gd"

    def __init__(self, world_model: LatentWorldModel, config: GDConfig | None = None) -> None:
        self.world_model = world_model
        self.config = config or GDConfig()
        self.device, self.dtype = device_and_dtype(world_model)
        self.low, self.high = action_bounds(world_model, self.device, self.dtype)
        self.fill = torch.zeros(1, world_model.action_dim, device=self.device, dtype=self.dtype)  # u = 0: the middle
        self.horizon: int | None = None

    def reset(self, problem: PlanningProblem) -> None:
        check_problem(problem, needs_video=False)
        self.horizon = int(problem.horizon)
        self.z_goal = encode_frames(self.world_model, np.asarray(problem.goal_image)[None], self.device, self.dtype)[0]
        self.u: torch.Tensor | None = None  # (n, A) the last solve's pre-activations, u_{solved_at ..}
        self.solved_at: int | None = None

    def plan(self, history: History, step: int) -> PlanResult:
        if not isinstance(history, History):
            raise TypeError(f"plan() takes a History (observations only), got {type(history).__name__}")
        check_step(step, self.horizon)
        t0 = time.perf_counter()
        info: dict = {"step": step}
        ahead = None if self.solved_at is None else step - self.solved_at
        if ahead is None or ahead < 0 or ahead >= min(self.config.K, len(self.u)):
            info.update(self._solve(history, step))
            ahead = 0
        else:
            info.update(replanned=False, iterations=0)
        info["solve_time_s"] = time.perf_counter() - t0
        with torch.no_grad():
            raw = self.world_model.denormalize_actions(squash(self.u[ahead], self.low, self.high))
        return PlanResult(actions=raw.cpu().numpy().reshape(self.world_model.frameskip, -1), info=info)

    def _solve(self, history: History, step: int) -> dict:
        cfg, wm = self.config, self.world_model
        n = planning_horizon(cfg.horizon, self.horizon - step)
        z_hist, a_hist = encode_history(wm, history, self.device, self.dtype)
        shift = 0 if self.solved_at is None else step - self.solved_at
        u = shift_plan(self.u if shift >= 0 else None, max(shift, 0), n, self.fill).clone().requires_grad_(True)
        if cfg.optimizer == "adam":
            optimizer = torch.optim.Adam([u], lr=cfg.lr)
        else:
            optimizer = torch.optim.SGD([u], lr=cfg.lr)

        def terminal_cost() -> torch.Tensor:
            z_final = rollout(wm, z_hist, a_hist, squash(u, self.low, self.high)[None])[0, -1]
            return goal_cost(z_final[: wm.visual_dim], self.z_goal)

        for _ in range(cfg.steps):
            (u.grad,) = torch.autograd.grad(terminal_cost(), u)  # gradients for u only, none for the model's weights
            optimizer.step()
        with torch.no_grad():
            cost = float(terminal_cost())
        self.u, self.solved_at = u.detach(), step
        return {"cost_goal": cost, "planning_horizon": n, "replanned": True, "iterations": cfg.steps}
