"""MPC-CEM, the DINO-WM baseline: the cross-entropy method over normalised action chunks on the same world model.

At every MPC step: sample action sequences from N(mean, std^2) (sample 0 is the mean itself, as in DINO-WM), clip to
the action bounds, roll each out open loop from the real history (one batched predict call per model step), score
the terminal latent by MSE(z[:visual_dim], z_g), refit mean and std to the top-k, repeat; execute the mean's first
step. The next step starts from the mean shifted by one step (std back to init_std). No video plan is used.
"""

from __future__ import annotations

import torch

from gvpwm_ros.planning.base import History
from gvpwm_ros.planning.common import encode_history, goal_cost, rollout
from gvpwm_ros.planning.config import CEMConfig
from gvpwm_ros.planning.shooting import ShootingPlanner
from gvpwm_ros.world_model.base import LatentWorldModel


class CEMPlanner(ShootingPlanner):
    """Receding-horizon CEM (DINO-WM's planner): terminal goal cost only, K model steps executed per solve.

    Plan rows are the normalised action chunks themselves (the CEM mean)."""

    name = "cem"

    def __init__(self, world_model: LatentWorldModel, config: CEMConfig | None = None) -> None:
        super().__init__(world_model, config or CEMConfig())
        # Padding for new tail steps: zero (the data's mean action) where the bounds allow it.
        zero = torch.zeros(1, world_model.action_dim, device=self.device, dtype=self.dtype)
        self.fill = zero.clamp(self.low, self.high)

    def reset(self, problem) -> None:
        super().reset(problem)
        self.generator = torch.Generator(device=self.device).manual_seed(self.config.seed)

    def _chunk(self, row: torch.Tensor) -> torch.Tensor:
        return row

    @torch.no_grad()
    def _solve(self, history: History, warm: torch.Tensor) -> tuple[torch.Tensor, dict]:
        cfg, wm = self.config, self.world_model
        z_hist, a_hist = encode_history(wm, history, self.device, self.dtype)
        mean, n = warm, len(warm)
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
        return mean, {"cost_goal": float(goal_cost(z_mean[: wm.visual_dim], self.z_goal)),
                      "cost_goal_best_sample": float(costs.min()), "iterations": cfg.iterations}
