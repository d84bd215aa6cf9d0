"""UniPi: execute a video plan directly with inverse dynamics (the paper's video-to-action baseline).

At model step t the planner asks the inverse-dynamics model which action chunk takes the current observation to
the plan's frame t + 1, and returns it, denormalised and clipped to the action box. It never checks feasibility:
a plan the robot cannot follow (blurred, teleporting, passing through the block) is followed as well as the
inverse-dynamics model can guess, which is what the comparison with GVP-WM measures.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.planning.base import History, Planner, PlanningProblem, PlanResult
from gvpwm_ros.planning.inverse_dynamics import InverseDynamicsModel, load_idm

ACTION_LOW, ACTION_HIGH = -1.0, 1.0  # both simulators' action box


class UniPiPlanner(Planner):
    """Video plan + inverse dynamics -> actions; needs `PlanningProblem.video_plan` (T + 1 frames)."""

    name = "unipi"

    def __init__(self, model: InverseDynamicsModel) -> None:
        self.model = model.eval()
        self._problem: PlanningProblem | None = None

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device = "cpu") -> "UniPiPlanner":
        return cls(load_idm(path, map_location=device))

    def reset(self, problem: PlanningProblem) -> None:
        plan = problem.video_plan
        if plan is None:
            raise ValueError("UniPi executes a video plan: the planning problem has none (make one with "
                             "gvpwm_ros.video.make_video_plan or load_video_plan)")
        r = self.model.cfg.resolution
        if plan.ndim != 4 or plan.shape[1:] != (r, r, 3) or plan.dtype != np.uint8:
            raise ValueError(f"video plan must be (T + 1, {r}, {r}, 3) uint8 frames for this model, got "
                             f"{plan.shape} {plan.dtype}")
        if len(plan) != problem.horizon + 1:
            raise ValueError(f"video plan has {len(plan)} frames, the horizon T = {problem.horizon} needs T + 1 "
                             "(align it with gvpwm_ros.video.temporal_align)")
        self._problem = problem

    def plan(self, history: History, step: int) -> PlanResult:
        if self._problem is None:
            raise ValueError("UniPiPlanner.plan called before reset(problem)")
        if not 0 <= step < self._problem.horizon:
            raise ValueError(f"step {step} outside the plan's horizon [0, {self._problem.horizon})")
        t0 = time.perf_counter()
        obs = history.pixels[-1]
        if obs.shape != self._problem.video_plan.shape[1:]:
            raise ValueError(f"observation {obs.shape} does not match the video plan's frames "
                             f"{self._problem.video_plan.shape[1:]}")
        model = self.model
        device = next(model.parameters()).device
        target = self._problem.video_plan[step + 1]
        p = model.cfg.proprio_dim
        if p and history.proprio.shape[-1] < p:
            raise ValueError(f"this model takes {p} proprio values, the history has {history.proprio.shape[-1]}")
        with torch.inference_mode():
            proprio = torch.as_tensor(np.asarray(history.proprio[-1:, :p]), dtype=torch.float32,
                                      device=device) if p else None
            chunk = model(torch.from_numpy(obs[None]).to(device), torch.from_numpy(target[None]).to(device), proprio)
            raw = model.denormalize_actions(chunk)[0].cpu().numpy().astype(np.float64)  # (frameskip, 2)
        actions = np.clip(raw, ACTION_LOW, ACTION_HIGH)
        return PlanResult(actions, {"solve_time_s": time.perf_counter() - t0})
