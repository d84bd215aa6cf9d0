"""MPC-CEM, the DINO-WM baseline: the cross-entropy method over normalised action chunks on the same world model.

At every MPC step: sample action sequences from N(mean, std^2) (sample 0 is the mean itself, as in DINO-WM), clip to
the action bounds, roll each out open loop from the real history (one batched predict call per model step), score
the terminal latent by MSE(z[:visual_dim], z_g), refit mean and std to the top-k, repeat; execute the mean's first
step. The next step starts from the mean shifted by one step (std back to init_std). No video plan is used.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from gvpwm_ros.planning.base import History, Planner, PlanningProblem, PlanResult
from gvpwm_ros.planning.common import (action_bounds, check_problem, check_step, device_and_dtype, encode_frames,
                                       encode_history, goal_cost, rollout)
from gvpwm_ros.planning.config import CEMConfig
from gvpwm_ros.world_model.base import LatentWorldModel


def planning_horizon(horizon: int | None, remaining: int) -> int:
    """The configured horizon capped at the T - t steps left (None: all of them)."""
    return remaining if horizon is None else min(horizon, remaining)


def shift_plan(previous: torch.Tensor | None, steps: int, n: int, fill: torch.Tensor) -> torch.Tensor:
    """Warm start: drop the `steps` executed rows of `previous`, keep at most n rows, pad the tail with `fill`."""
    kept = previous[steps : steps + n] if previous is not None else fill[:0]
    return torch.cat([kept, fill.expand(n - len(kept), -1)])


class CEMPlanner(Planner):
    """Receding-horizon CEM (DINO-WM's planner): terminal goal cost only, K model steps executed per solve."""

    name = "cem"

    def __init__(self, world_model: LatentWorldModel, config: CEMConfig | None = None) -> None:
        self.world_model = world_model
        self.config = config or CEMConfig()
        self.device, self.dtype = device_and_dtype(world_model)
        self.low, self.high = action_bounds(world_model, self.device, self.dtype)
        # Padding for new tail steps: zero (the data's mean action) where the bounds allow it.
        zero = torch.zeros(1, world_model.action_dim, device=self.device, dtype=self.dtype)
        self.fill = zero.clamp(self.low, self.high)
        self.horizon: int | None = None

    def reset(self, problem: PlanningProblem) -> None:
        check_problem(problem, needs_video=False)
        self.horizon = int(problem.horizon)
        self.z_goal = encode_frames(self.world_model, np.asarray(problem.goal_image)[None], self.device, self.dtype)[0]
        self.generator = torch.Generator(device=self.device).manual_seed(self.config.seed)
        self.mean: torch.Tensor | None = None  # (n, A) the last solve's mean, a_{solved_at ..}
        self.solved_at: int | None = None

    def plan(self, history: History, step: int) -> PlanResult:
        if not isinstance(history, History):
            raise TypeError(f"plan() takes a History (observations only), got {type(history).__name__}")
        check_step(step, self.horizon)
        t0 = time.perf_counter()
        info: dict = {"step": step}
        ahead = None if self.solved_at is None else step - self.solved_at
        if ahead is None or ahead < 0 or ahead >= min(self.config.K, len(self.mean)):
            info.update(self._solve(history, step))
            ahead = 0
        else:
            info.update(replanned=False, iterations=0)
        info["solve_time_s"] = time.perf_counter() - t0
        with torch.no_grad():
            raw = self.world_model.denormalize_actions(self.mean[ahead])
        return PlanResult(actions=raw.cpu().numpy().reshape(self.world_model.frameskip, -1), info=info)

    @torch.no_grad()
    def _solve(self, history: History, step: int) -> dict:
        cfg, wm = self.config, self.world_model
        n = planning_horizon(cfg.horizon, self.horizon - step)
        z_hist, a_hist = encode_history(wm, history, self.device, self.dtype)
        shift = 0 if self.solved_at is None else step - self.solved_at
        mean = shift_plan(self.mean if shift >= 0 else None, max(shift, 0), n, self.fill)
        std = torch.full_like(mean, cfg.init_std)
        for _ in range(cfg.iterations):
            noise = torch.randn((cfg.samples, n, wm.action_dim), generator=self.generator, device=self.device,
                                dtype=self.dtype)
            noise[0] = 0.0  # sample 0 is the mean itself
            samples = (mean + std * noise).clamp(self.low, self.high)  # (S, n, A)
            z_final = rollout(wm, z_hist, a_hist, samples)[:, -1]  # (S, D)
            costs = goal_cost(z_final[:, : wm.visual_dim], self.z_goal)
            elite = samples[costs.topk(cfg.topk, largest=False).indices]  # (k, n, A)
            mean, std = elite.mean(0), elite.std(0)
        z_mean = rollout(wm, z_hist, a_hist, mean[None])[0, -1]
        self.mean, self.solved_at = mean, step
        return {"cost_goal": float(goal_cost(z_mean[: wm.visual_dim], self.z_goal)),
                "cost_goal_best_sample": float(costs.min()), "planning_horizon": n, "replanned": True,
                "iterations": cfg.iterations}
