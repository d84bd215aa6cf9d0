"""MPC-CEM and MPC-GD on toy linear models: they reach reachable goals, batch their rollouts, respect bounds."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest
import torch

from gvpwm_ros.planning import CEMConfig, CEMPlanner, GDConfig, GDPlanner, PlanningProblem
from gvpwm_ros.planning.shooting import planning_horizon, shift_plan
from toy_models import ToySim, ToyWorldModel, frame, pointmass, visual

torch.set_num_threads(1)


def run_episode(planner, model, z0, goal_xy, T):
    planner.reset(PlanningProblem(goal_image=frame(visual(goal_xy)), horizon=T))
    sim, infos = ToySim(model, z0), []
    for t in range(T):
        result = planner.plan(sim.history(), t)
        infos.append(result.info)
        sim.step(result.actions)
    return sim, infos


def test_cem_reaches_a_reachable_goal():
    model = pointmass(proprio=True)
    planner = CEMPlanner(model, CEMConfig(horizon=None))
    goal = [1.0, -0.6]
    sim, infos = run_episode(planner, model, [0, 0, 3, 0, 0], goal, T=3)
    np.testing.assert_allclose(sim.z[:2].numpy(), goal, atol=3e-2)
    assert infos[-1]["cost_goal"] < 1e-3


def test_cem_batches_rollouts_over_samples():
    """One predict call per model step for all samples: iterations * n calls, plus n for the final mean."""
    model = pointmass()
    cfg = CEMConfig(samples=50, topk=5, iterations=4, horizon=None)
    planner = CEMPlanner(model, cfg)
    planner.reset(PlanningProblem(frame(visual([1, 1])), 3))
    before = model.predict_calls
    info = planner.plan(ToySim(model, [0, 0, 3]).history(), 0).info
    assert model.predict_calls - before == cfg.iterations * 3 + 3
    assert info["planning_horizon"] == 3 and info["iterations"] == 4


def test_planning_horizon_is_capped_at_the_remaining_steps():
    assert planning_horizon(5, 25) == 5
    assert planning_horizon(5, 3) == 3
    assert planning_horizon(None, 7) == 7


def test_warm_start_shift_drops_executed_steps_and_pads():
    previous, fill = torch.arange(8.0).view(4, 2), torch.full((1, 2), -1.0)
    torch.testing.assert_close(shift_plan(previous, 1, 4, fill), torch.tensor([[2.0, 3], [4, 5], [6, 7], [-1, -1]]))
    torch.testing.assert_close(shift_plan(previous, 1, 2, fill), torch.tensor([[2.0, 3], [4, 5]]))
    torch.testing.assert_close(shift_plan(None, 0, 2, fill), fill.expand(2, -1))


def test_cem_warm_starts_from_the_shifted_mean():
    model = pointmass()
    planner = CEMPlanner(model, CEMConfig(samples=30, topk=5, iterations=2, horizon=None))
    planner.reset(PlanningProblem(frame(visual([1, 1])), 3))
    sim = ToySim(model, [0, 0, 3])
    planner.plan(sim.history(), 0)
    mean0 = planner.plan_rows.clone()
    planner.config = dataclasses.replace(planner.config, iterations=1, init_std=1e-9)
    planner.plan(sim.history(), 1)  # a tiny std: every sample is the shifted mean
    torch.testing.assert_close(planner.plan_rows, mean0[1:], atol=1e-6, rtol=0)


@pytest.mark.parametrize("make", [lambda m: CEMPlanner(m, CEMConfig(samples=64, topk=8, iterations=5)),
                                  lambda m: GDPlanner(m, GDConfig(steps=20))])
def test_actions_stay_inside_asymmetric_bounds(make):
    B = torch.tensor([[0.5, 0.0], [0.0, 0.5], [0.0, 0.0]])
    model = ToyWorldModel(B, visual_dim=3, action_low=(-0.2, -1.0), action_high=(1.0, 0.3))
    sim, _ = run_episode(make(model), model, [0, 0, 3], [3.5, -3.5], T=3)
    chunks = model.normalize_actions(torch.as_tensor(np.stack(sim.actions)))
    assert bool(((chunks >= model.action_low - 1e-6) & (chunks <= model.action_high + 1e-6)).all())


@pytest.mark.parametrize("make", [lambda m: CEMPlanner(m, CEMConfig(samples=64, topk=8, iterations=5, action_limit=0.8)),
                                  lambda m: GDPlanner(m, GDConfig(steps=20, action_limit=0.8))])
def test_action_limit_narrows_the_bounds_in_raw_units(make):
    B = torch.tensor([[0.5, 0.0], [0.0, 0.5], [0.0, 0.0]])
    model = ToyWorldModel(B, visual_dim=3, action_low=(-0.2, -1.0), action_high=(1.0, 0.3))
    sim, _ = run_episode(make(model), model, [0, 0, 3], [3.5, -3.5], T=3)
    raw = np.stack(sim.actions).reshape(-1, 2)
    # Raw bounds: the model's (-0.4, -2.0)..(2.0, 0.6) (action_scale 2) narrowed to +-0.8.
    assert raw[:, 0].min() >= -0.4 - 1e-5 and raw[:, 0].max() <= 0.8 + 1e-5
    assert raw[:, 1].min() >= -0.8 - 1e-5 and raw[:, 1].max() <= 0.6 + 1e-5
    assert raw[:, 0].max() > 0.7  # the far goal drives the action to the new bound


def test_gd_reaches_a_reachable_goal_without_touching_the_model_weights():
    model = pointmass(proprio=True)
    planner = GDPlanner(model, GDConfig(steps=100, horizon=None))
    goal = [1.0, -0.6]
    sim, infos = run_episode(planner, model, [0, 0, 3, 0, 0], goal, T=3)
    np.testing.assert_allclose(sim.z[:2].numpy(), goal, atol=3e-2)
    assert infos[0]["iterations"] == 100 and model.B.grad is None


def test_gd_with_sgd_runs():
    model = pointmass()
    planner = GDPlanner(model, GDConfig(steps=10, lr=1.0, optimizer="sgd"))
    sim, infos = run_episode(planner, model, [0, 0, 3], [0.5, 0.5], T=2)
    assert np.isfinite(np.stack(sim.actions)).all()


@pytest.mark.parametrize("planner_cls, cfg", [(CEMPlanner, CEMConfig(samples=16, topk=4, iterations=2, K=2)),
                                              (GDPlanner, GDConfig(steps=3, K=2))])
def test_execute_k_steps_per_solve(planner_cls, cfg):
    model = pointmass()
    _, infos = run_episode(planner_cls(model, cfg), model, [0, 0, 3], [1, 1], T=4)
    assert [i["replanned"] for i in infos] == [True, False, True, False]


@pytest.mark.parametrize("cls, field, value", [(CEMConfig, "samples", 0), (CEMConfig, "topk", 1),
                                               (CEMConfig, "topk", 400), (CEMConfig, "iterations", 0),
                                               (CEMConfig, "init_std", 0.0), (CEMConfig, "horizon", 0),
                                               (GDConfig, "steps", 0), (GDConfig, "lr", -1.0),
                                               (GDConfig, "optimizer", "lbfgs"), (GDConfig, "K", 0),
                                               (CEMConfig, "action_limit", 0.0), (GDConfig, "action_limit", -1.0)])
def test_bad_config_values_raise_naming_the_field(cls, field, value):
    with pytest.raises(ValueError, match=field):
        cls(**{field: value})


@pytest.mark.parametrize("cls", [CEMPlanner, GDPlanner])
def test_plan_takes_only_a_history_and_a_step(cls):
    assert list(inspect.signature(cls.plan).parameters) == ["self", "history", "step"]
    planner = cls(pointmass())
    planner.reset(PlanningProblem(frame(visual([1, 1])), 3))
    with pytest.raises(TypeError, match="History"):
        planner.plan(object(), 0)
