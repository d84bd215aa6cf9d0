"""Every planner runs against the project's WorldModel (random weights, a tiny config): the protocol fits end to end."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gvpwm_ros.planning import (CEMConfig, CEMPlanner, GDConfig, GDPlanner, GVPWMConfig, GVPWMPlanner, History,
                                PlanningProblem)
from gvpwm_ros.planning.common import rollout
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.model import WorldModel

torch.set_num_threads(1)


@pytest.mark.parametrize("make", [
    lambda wm: GVPWMPlanner(wm, GVPWMConfig(I_alm=3, O_alm=2, C=8)),
    lambda wm: GVPWMPlanner(wm, GVPWMConfig(I_alm=3, O_alm=2, C=8, refine_precision="bfloat16")),
    lambda wm: CEMPlanner(wm, CEMConfig(samples=8, topk=2, iterations=2)),
    lambda wm: CEMPlanner(wm, CEMConfig(samples=8, topk=2, iterations=2, precision="bfloat16")),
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


def test_bfloat16_rollouts_follow_float32():
    """precision="bfloat16" (the refinement's and CEM's option) autocasts the predictor's products only: the
    latents come back float32 and differ from float32's by bfloat16's rounding of the predicted change."""
    torch.manual_seed(0)
    wm = WorldModel(WorldModelConfig(resolution=16, keypoints=4, encoder_channels=16, hidden=64, layers=2)).eval()
    with torch.no_grad():
        for p in wm.predictor.parameters():
            p.copy_(torch.randn_like(p) * 0.1)
        g = torch.Generator().manual_seed(0)
        z_hist, a_hist = torch.randn(3, wm.latent_dim, generator=g), torch.randn(2, wm.action_dim, generator=g)
        actions = torch.randn(64, 4, wm.action_dim, generator=g)
        full = rollout(wm, z_hist, a_hist, actions)
        half = rollout(wm, z_hist, a_hist, actions, precision="bfloat16")
    assert half.dtype == torch.float32 and half.shape == full.shape
    change = (full - z_hist[-1]).abs().mean()
    assert 0 < (half - full).abs().mean() < 0.02 * change  # rounded, but only at bfloat16's ~3 digits
    with pytest.raises(ValueError, match="precision"):
        rollout(wm, z_hist, a_hist, actions, precision="float16")
