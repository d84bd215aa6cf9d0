"""Every planner runs against the project's WorldModel (random weights, a tiny config): the protocol fits end to end."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gvpwm_ros.planning import (CEMConfig, CEMPlanner, GDConfig, GDPlanner, GVPWMConfig, GVPWMPlanner, History,
                                PlanningProblem)
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.model import WorldModel

torch.set_num_threads(1)


@pytest.mark.parametrize("make", [
    lambda wm: GVPWMPlanner(wm, GVPWMConfig(I_alm=3, O_alm=2, C=8)),
    lambda wm: CEMPlanner(wm, CEMConfig(samples=8, topk=2, iterations=2)),
    lambda wm: GDPlanner(wm, GDConfig(steps=2)),
])
def test_planners_run_on_the_world_model(make):
    torch.manual_seed(0)
    cfg = WorldModelConfig(resolution=16, keypoints=4, encoder_channels=16, hidden=32, layers=1)
    wm = WorldModel(cfg).eval()
    rng = np.random.default_rng(0)
    T = 3
    frames = rng.integers(0, 256, (T + 1, 16, 16, 3), dtype=np.uint8)
    planner = make(wm)
    planner.reset(PlanningProblem(goal_image=frames[-1], horizon=T, video_plan=frames))
    pixels, proprio, actions = [frames[0]], [rng.normal(size=4)], []
    for t in range(T):
        history = History(np.stack(pixels), np.stack(proprio), np.stack(actions) if actions else np.zeros((0, 5, 2)))
        result = planner.plan(history, t)
        assert result.actions.shape == (cfg.frameskip, 2) and np.isfinite(result.actions).all()
        pixels.append(frames[t + 1])
        proprio.append(rng.normal(size=4))
        actions.append(result.actions)
    assert all(p.grad is None for p in wm.parameters())

