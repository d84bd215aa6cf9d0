"""MPC-GD, the DINO-WM baseline: gradient descent on the action sequence through world-model rollouts (shooting).

Only actions are decision variables; the latents follow from rolling them out from the real history, so the
dynamics hold by construction and the gradient of the terminal goal cost MSE(z_T[:visual_dim], z_g) flows back
through every predict call. Actions are bounded by the same tanh map as GVP-WM (a = mid + half * tanh(u), u = 0 the
middle). Receding horizon: K model steps executed per solve, the next solve warm-started from u shifted by one step.
"""

from __future__ import annotations

import torch

from gvpwm_ros.planning.base import History
from gvpwm_ros.planning.common import encode_history, goal_cost, rollout, squash
from gvpwm_ros.planning.config import GDConfig
from gvpwm_ros.planning.shooting import ShootingPlanner
from gvpwm_ros.world_model.base import LatentWorldModel


class GDPlanner(ShootingPlanner):
    """Receding-horizon gradient-based shooting; Adam (default) or SGD on the tanh pre-activations u (the plan rows)."""

    name = "gd"

    def __init__(self, world_model: LatentWorldModel, config: GDConfig | None = None) -> None:
        super().__init__(world_model, config or GDConfig())
        self.fill = torch.zeros(1, world_model.action_dim, device=self.device, dtype=self.dtype)  # u = 0: the middle

    def _chunk(self, row: torch.Tensor) -> torch.Tensor:
        return squash(row, self.low, self.high)

    def _solve(self, history: History, warm: torch.Tensor) -> tuple[torch.Tensor, dict]:
        cfg, wm = self.config, self.world_model
        z_hist, a_hist = encode_history(wm, history, self.device, self.dtype)
        u = warm.clone().requires_grad_(True)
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
        return u.detach(), {"cost_goal": cost, "iterations": cfg.steps}
