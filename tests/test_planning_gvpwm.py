"""GVP-WM: the augmented Lagrangian's terms, the ALM updates, bounds, warm starts, and solves on toy linear models."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest
import torch

from gvpwm_ros.planning import (ABLATIONS, GVPWMConfig, GVPWMPlanner, History, PlanningProblem,
                                augmented_lagrangian_terms, dual_update, paper_config, with_ablation)
from gvpwm_ros.planning.common import Adam, encode_history, rollout, squash
from gvpwm_ros.planning import gvpwm as gvpwm_module
from gvpwm_ros.planning.gvpwm import Subproblem, lagrangian_gradient, video_target
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.model import WorldModel
from toy_models import HistoryMLPModel, ToySim, ToyWorldModel, frame, frames, pointmass, visual

torch.set_num_threads(1)

FAST = GVPWMConfig(I_alm=20, O_alm=12, C=64)  # converges on the toys in a fraction of the paper's 625 steps


def straight_video(start, goal, T):
    return frames([visual(np.asarray(start) + (np.asarray(goal) - np.asarray(start)) * i / T) for i in range(T + 1)])


def run_episode(planner, model, z0, goal_xy, T, video=None):
    planner.reset(PlanningProblem(goal_image=frame(visual(goal_xy)), horizon=T, video_plan=video))
    sim, infos = ToySim(model, z0), []
    for t in range(T):
        result = planner.plan(sim.history(), t)
        infos.append(result.info)
        sim.step(result.actions)
    return sim, infos


# ------------------------------------------------------------------------------------------- the loss, by hand
def tiny_problem():
    """D = 3 (visual 2 + proprio 1), A = 2, H = 2, n = 2 decision steps; z_{t+1} = z_t + B a_t."""
    model = ToyWorldModel(torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), visual_dim=2, history=2)
    sub = Subproblem(z_hist=torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), a_hist=torch.tensor([[0.0, 0.0]]),
                     video_target=video_target(torch.tensor([[3.0, 0.0]]), "cosine"), z_goal=torch.tensor([2.0, 3.0]))
    Z = torch.tensor([[1.0, 1.0, 0.0], [2.0, 1.0, 0.5]])
    actions = torch.tensor([[0.0, 1.0], [1.0, 0.5]])
    lam = torch.tensor([[1.0, 2.0, 3.0], [0.5, -1.0, 2.0]])
    return model, sub, Z, actions, lam


def test_augmented_lagrangian_terms_match_hand_computed_values():
    model, sub, Z, actions, lam = tiny_problem()
    terms = augmented_lagrangian_terms(model, GVPWMConfig(), sub, Z, actions, lam, rho=4.0)
    # c_t = z_{t+1} - (z_t + B a_t) = [1,1,0] - [1,1,0] = 0;  c_{t+1} = [2,1,.5] - ([1,1,0] + [1,.5,0]) = [0,-.5,.5]
    torch.testing.assert_close(terms["c"], torch.tensor([[0.0, 0.0, 0.0], [0.0, -0.5, 0.5]]))
    expected = {
        "L_vid": 2 - 2 * np.cos(np.pi / 4),  # ||phi([1,1]) - phi([3,0])||^2 = 2 - 2 cos 45 deg
        "L_goal": (0.0**2 + 2.0**2) / 2,  # MSE([2,1], [2,3])
        "L_act": 0 + 1 + 1 + 0.25,
        "dyn_multiplier": 0.5 * 0 + (-1) * (-0.5) + 2 * 0.5,
        "dyn_penalty": 4.0 / 2 * (0.25 + 0.25),
    }
    expected.update(cost_video=1.0 * expected["L_vid"], cost_goal=10.0 * expected["L_goal"],
                    cost_action=0.05 * expected["L_act"])
    expected["cost_total"] = expected["cost_video"] + expected["cost_goal"] + expected["cost_action"]
    expected["lagrangian"] = expected["cost_total"] + expected["dyn_multiplier"] + expected["dyn_penalty"]
    for key, value in expected.items():
        assert float(terms[key].detach()) == pytest.approx(value, rel=1e-6), key


def test_mse_alignment_and_switched_off_video_loss():
    model, sub, Z, actions, lam = tiny_problem()
    sub = dataclasses.replace(sub, video_target=video_target(torch.tensor([[3.0, 0.0]]), "mse"))
    terms = augmented_lagrangian_terms(model, GVPWMConfig(alignment="mse"), sub, Z, actions, lam, rho=4.0)
    assert float(terms["L_vid"]) == pytest.approx(((1 - 3) ** 2 + (1 - 0) ** 2) / 2)
    off = augmented_lagrangian_terms(model, GVPWMConfig(video_loss=False), sub, Z, actions, lam, rho=4.0)
    assert float(off["cost_video"]) == 0.0


def test_robust_video_loss_is_the_mse_near_the_video_and_saturates_far_from_it():
    model, sub, Z, actions, lam = tiny_problem()  # Z[0, :2] = [1, 1] against the video's [3, 0]: errors 4 and 1
    sub = dataclasses.replace(sub, video_target=video_target(torch.tensor([[3.0, 0.0]]), "mse"))
    s = 0.5
    terms = augmented_lagrangian_terms(model, GVPWMConfig(alignment="mse", robust_scale=s), sub, Z, actions, lam, 4.0)
    assert float(terms["L_vid"]) == pytest.approx((s * np.log(1 + 4 / s) + s * np.log(1 + 1 / s)) / 2)
    near = dataclasses.replace(sub, video_target=torch.tensor([[1.001, 0.999]]))
    plain, robust = (float(augmented_lagrangian_terms(model, GVPWMConfig(alignment="mse", robust_scale=r), near, Z,
                                                      actions, lam, 4.0)["L_vid"]) for r in (None, s))
    assert robust == pytest.approx(plain, rel=1e-5)


def test_robust_video_loss_lets_the_plan_ignore_an_unreachable_frame():
    """A straight video with one frame drawn off the feasible path (reaching it and coming back needs actions twice
    the bounds, as with a teleport or an agent drawn through the block): the plain MSE bends the neighbouring frames
    toward it, the robust loss keeps them on the video. (A frame many steps out of reach, drawn where Z starts,
    instead saturates the tanh actions toward it in the first low-penalty iterations: no loss undoes that.)"""
    model = pointmass()
    T, goal = 4, np.array([1.0, 1.0])
    path = [goal * i / T for i in range(T + 1)]
    shown = list(path)
    shown[2] = np.array([1.5, -1.0])  # 2.5 and 3.5 largest steps from frames 1 and 3
    problem = PlanningProblem(frame(visual(goal)), T, frames([visual(p) for p in shown]))
    cfg = dataclasses.replace(FAST, alignment="mse", lambda_v=10.0, lambda_g=0.1, lambda_r=0.005, refine=False)
    sim = ToySim(model, [0, 0, 3])
    off = {}
    for scale in (None, 0.05):
        planner = GVPWMPlanner(model, dataclasses.replace(cfg, robust_scale=scale))
        planner.reset(problem)
        planner.plan(sim.history(), 0)
        with torch.no_grad():
            z_hist, a_hist = encode_history(model, sim.history(), "cpu", torch.float32)
            plan = rollout(model, z_hist, a_hist, planner.solution["actions"][None])[0, :, :2].numpy()
        off[scale] = max(np.abs(plan[0] - path[1]).max(), np.abs(plan[2] - path[3]).max())
    assert off[0.05] < 0.15 and off[None] > 0.4, off  # measured: 0.07 and 0.58


def test_costs_compare_the_proprio_position_when_the_targets_carry_it():
    model, sub, Z, actions, lam = tiny_problem()  # latent [x, y | p]; Z[-1] = [2, 1, .5], Z[0] = [1, 1, 0]
    sub = dataclasses.replace(sub, video_target=torch.tensor([[3.0, 0.0, 2.0]]), z_goal=torch.tensor([2.0, 3.0, 1.5]))
    terms = augmented_lagrangian_terms(model, GVPWMConfig(alignment="mse"), sub, Z, actions, lam, rho=4.0)
    assert float(terms["L_goal"]) == pytest.approx((0.0**2 + 2.0**2 + 1.0**2) / 3)
    assert float(terms["L_vid"]) == pytest.approx(((1 - 3) ** 2 + (1 - 0) ** 2 + (0 - 2) ** 2) / 3)


class ReadoutToy(ToyWorldModel):
    """A toy with a proprio readout: the proprio position is read from the visual latent as 0.5 * x - y."""

    readout_dim = 1

    def proprio_position(self, z_visual: torch.Tensor) -> torch.Tensor:
        return 0.5 * z_visual[..., :1] - z_visual[..., 1:2]


def test_align_proprio_reads_the_position_from_the_goal_and_video_frames():
    model = ReadoutToy(torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, -1.0]]), visual_dim=2)
    video = frames([[0.0, 0.0], [0.5, 0.2], [1.0, 0.4]])
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, alignment="mse", align_proprio=True))
    planner.reset(PlanningProblem(goal_image=frame([1.0, 0.4]), horizon=2, video_plan=video))
    assert planner.W == 3
    torch.testing.assert_close(planner.z_goal, torch.tensor([1.0, 0.4, 0.1]), atol=1e-3, rtol=0)
    torch.testing.assert_close(planner.z_vid[:, 2], torch.tensor([0.0, 0.05, 0.1]), atol=1e-3, rtol=0)
    result = planner.plan(History(frame([0.0, 0.0])[None], np.zeros((1, 1)), np.zeros((0, 1, 2))), 0)
    assert np.isfinite(result.actions).all()
    with pytest.raises(ValueError, match="proprio readout"):  # a model without one
        GVPWMPlanner(ToyWorldModel(torch.eye(3, 2), visual_dim=2), GVPWMConfig(align_proprio=True)).reset(
            PlanningProblem(goal_image=frame([1.0, 0.4]), horizon=2, video_plan=video))


def test_cosine_alignment_is_invariant_to_the_video_latents_scale():
    model, sub, Z, actions, lam = tiny_problem()
    z_vid = torch.tensor([[3.0, 0.5]])
    for alignment, invariant in (("cosine", True), ("mse", False)):
        cfg = GVPWMConfig(alignment=alignment)
        costs = [float(augmented_lagrangian_terms(model, cfg, dataclasses.replace(
            sub, video_target=video_target(scale * z_vid, alignment)), Z, actions, lam, 1.0)["L_vid"])
            for scale in (1.0, 3.7, 0.2)]
        assert (max(costs) - min(costs) < 1e-6) == invariant, (alignment, costs)


def test_constraints_use_the_right_history_windows():
    """The unfolded batch equals predict on hand-built windows of [real history | Z], one tau at a time."""
    model = HistoryMLPModel(latent_dim=4, visual_dim=3, history=3)
    g = torch.Generator().manual_seed(1)
    n = 5
    sub = Subproblem(torch.randn(3, 4, generator=g), torch.randn(2, 2, generator=g),
                     torch.randn(n - 1, 3, generator=g), torch.randn(3, generator=g))
    Z, actions = torch.randn(n, 4, generator=g), torch.randn(n, 2, generator=g)
    calls = model.predict_calls
    c = augmented_lagrangian_terms(model, GVPWMConfig(), sub, Z, actions, torch.zeros(n, 4), 1.0)["c"]
    assert model.predict_calls == calls + 1  # one batched call for all n constraints
    z_all, a_all = torch.cat([sub.z_hist, Z]), torch.cat([sub.a_hist, actions])
    for k in range(n):  # tau = t + k: window z_{tau-2..tau}, a_{tau-2..tau}, target z_{tau+1} = Z[k]
        expected = Z[k] - model.step(z_all[k : k + 3][None], a_all[k : k + 3][None])[0]
        torch.testing.assert_close(c[k], expected)


def small_world_model() -> WorldModel:
    """A WorldModel with random predictor weights (its output layer starts at zero, LayerNorm at 1 and 0)."""
    torch.manual_seed(0)
    model = WorldModel(WorldModelConfig(resolution=16, keypoints=2, encoder_channels=16, hidden=16, layers=2,
                                        proprio_dim=2, frameskip=1)).eval()
    with torch.no_grad():
        for p in model.predictor.parameters():
            p.copy_(torch.randn_like(p) * 0.3)
    return model


@pytest.mark.parametrize("cfg", [GVPWMConfig(), GVPWMConfig(alignment="mse"), GVPWMConfig(video_loss=False),
                                 GVPWMConfig(alignment="mse", robust_scale=0.3),
                                 GVPWMConfig(lambda_v=3.0, lambda_g=0.5, lambda_r=0.2)])
@pytest.mark.parametrize("n", [1, 2, 4])
@pytest.mark.parametrize("W", [3, 4])  # the costs compare the visual part (3), or visual + proprio position (4)
@pytest.mark.parametrize("model", ["mlp_H2", "mlp_H3", "mlp_H4", "world_model"])
def test_closed_form_gradient_matches_autograd(cfg, n, W, model):
    """The solver's hot path (lagrangian_gradient) is the gradient of the reference augmented_lagrangian_terms, for
    models of history H = 2, 3, 4 (the unfolded windows overlap differently) and for the project's WorldModel."""
    if model == "world_model":
        model = small_world_model()
    else:
        model = HistoryMLPModel(latent_dim=6, visual_dim=4, history=int(model[-1]))
    H, D, A = model.history, model.latent_dim, model.action_dim
    g = torch.Generator().manual_seed(n)
    z_vid = torch.randn(n - 1, W, generator=g) * 2
    sub = Subproblem(torch.randn(H, D, generator=g), torch.randn(H - 1, A, generator=g),
                     video_target(z_vid, cfg.alignment), torch.randn(W, generator=g))
    x = torch.randn(n * (D + A), generator=g, dtype=torch.float32).requires_grad_(True)
    lam, rho = torch.randn(n, D, generator=g), 7.0
    low, high = -1.0 - torch.rand(A, generator=g), 0.5 + torch.rand(A, generator=g)

    def variables():
        return x[: n * D].view(n, D), squash(x[n * D :].view(n, A), low, high)

    L = augmented_lagrangian_terms(model, cfg, sub, *variables(), lam, rho)["lagrangian"]
    expected = torch.autograd.grad(L, x)[0]
    got = lagrangian_gradient(model, cfg, sub, *variables(), lam, rho, x)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("cfg", [GVPWMConfig(compile=True),
                                 GVPWMConfig(compile=True, alignment="mse", robust_scale=0.3, action_param="clip",
                                             lambda_v=3.0, lambda_g=0.5, lambda_r=0.2)])
def test_compiled_gradient_matches_the_eager_one(cfg):
    """config.compile: torch.compile of the reference L_rho's gradient equals the eager hot path at every horizon
    (n >= 3 through one program with n symbolic, n = 2 and 1 through their own), with no compile inside a solve."""
    model = small_world_model()
    planner = GVPWMPlanner(model, cfg)
    assert planner.compiled is not None and planner.compile_s > 0
    H, D, A, W = model.history, model.latent_dim, model.action_dim, model.visual_dim
    for n in (7, 4, 2, 1):
        g = torch.Generator().manual_seed(n)
        sub = Subproblem(torch.randn(H, D, generator=g), torch.randn(H - 1, A, generator=g),
                         video_target(torch.randn(n - 1, W, generator=g), cfg.alignment), torch.randn(W, generator=g))
        x = torch.randn(n * (D + A), generator=g).requires_grad_(True)
        lam, rho = torch.randn(n, D, generator=g), 7.0
        Z, actions = x[: n * D].view(n, D), planner.actions_of(x[n * D :].view(n, A))
        expected = lagrangian_gradient(model, cfg, sub, Z, actions, lam, rho, x)
        with torch._dynamo.config.patch(error_on_recompile=True):  # warmup() compiled every program a solve needs
            got = planner.compiled(sub, x, lam, rho)
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_compiled_planner_solves_the_toy_as_the_eager_one_does():
    model = pointmass(proprio=True)
    T, goal, video = 4, [1.2, -0.8], straight_video([0, 0], [1.2, -0.8], 4)
    runs = [run_episode(GVPWMPlanner(model, dataclasses.replace(FAST, compile=compile)), model, [0, 0, 3, 0, 0],
                        goal, T, video=video)[0] for compile in (False, True)]
    # Not to rounding: at rho -> rho_max the solve amplifies the ~1e-6 differences of a fused program's rounding,
    # here into ~1 % of an action (on Push-T the first A* moves as much under a 1e-7 change of the observed latent).
    np.testing.assert_allclose(np.stack(runs[1].actions), np.stack(runs[0].actions), atol=0.05)
    np.testing.assert_allclose(runs[1].z[:2].numpy(), goal, atol=2e-2)


def test_a_failed_compile_falls_back_to_the_eager_gradient(monkeypatch, caplog):
    def no_compiler(self, compared):
        raise RuntimeError("InvalidCxxCompiler: No working C++ compiler found")

    monkeypatch.setattr(gvpwm_module.CompiledGradient, "warmup", no_compiler)
    model = pointmass()
    with caplog.at_level("WARNING"):
        planner = GVPWMPlanner(model, dataclasses.replace(FAST, compile=True))
    assert planner.compiled is None
    assert "torch.compile of the L_rho gradient failed (RuntimeError: InvalidCxxCompiler" in caplog.text
    sim, _ = run_episode(planner, model, [0, 0, 3], [1, 1], T=3, video=straight_video([0, 0], [1, 1], 3))
    np.testing.assert_allclose(sim.z[:2].numpy(), [1, 1], atol=5e-2)


def test_adam_matches_torch_optim_adam():
    g = torch.Generator().manual_seed(0)
    target = torch.randn(10, generator=g)
    x_ours, x_ref = torch.zeros(10, requires_grad=True), torch.zeros(10, requires_grad=True)
    ours, ref = Adam(x_ours, lr=0.05, betas=(0.8, 0.99)), torch.optim.Adam([x_ref], lr=0.05, betas=(0.8, 0.99))
    for _ in range(30):
        ours.step(torch.autograd.grad(((x_ours - target) ** 4).sum(), x_ours)[0])
        (x_ref.grad,) = torch.autograd.grad(((x_ref - target) ** 4).sum(), x_ref)
        ref.step()
    torch.testing.assert_close(x_ours, x_ref)


def test_dual_and_penalty_updates():
    lam, c = torch.tensor([1.0, -1.0]), torch.tensor([0.5, 2.0])
    new_lam, rho = dual_update(lam, c, rho=2.0, gamma=1.9, rho_max=3.0)
    torch.testing.assert_close(new_lam, torch.tensor([2.0, 3.0]))  # lambda + rho c with the old rho
    assert rho == 3.0  # min(1.9 * 2, 3)
    assert dual_update(lam, c, rho=1.0, gamma=1.9, rho_max=1e4)[1] == pytest.approx(1.9)


def test_penalty_schedule_inside_a_solve():
    model = pointmass()
    cfg = dataclasses.replace(FAST, O_alm=3, I_alm=2, rho_0=1.0, gamma=2.0, rho_max=1e4, refine=False)
    planner = GVPWMPlanner(model, cfg)
    _, infos = run_episode(planner, model, [0, 0, 3], [1, 0], T=2, video=straight_video([0, 0], [1, 0], 2))
    assert infos[0]["rho"] == 8.0 and infos[0]["iterations"] == 6
    capped = GVPWMPlanner(model, dataclasses.replace(cfg, rho_max=5.0))
    _, infos = run_episode(capped, model, [0, 0, 3], [1, 0], T=2, video=straight_video([0, 0], [1, 0], 2))
    assert infos[0]["rho"] == 5.0


# ------------------------------------------------------------------------------------------- bounds and history
def test_tanh_map_is_affine_onto_the_bounds_with_zero_in_the_middle():
    low, high = torch.tensor([-1.0, -2.0]), torch.tensor([3.0, 2.0])
    torch.testing.assert_close(squash(torch.zeros(2), low, high), torch.tensor([1.0, 0.0]))
    u = torch.randn(1000, 2) * 10
    a = squash(u, low, high)
    assert bool(((a >= low) & (a <= high)).all())
    torch.testing.assert_close(a, (low + high) / 2 + (high - low) / 2 * torch.tanh(u))


@pytest.mark.parametrize("action_param", ["tanh", "clip"])
def test_executed_actions_stay_inside_asymmetric_bounds(action_param):
    B = torch.tensor([[0.5, 0.0], [0.0, 0.5], [0.0, 0.0]])
    model = ToyWorldModel(B, visual_dim=3, action_low=(-0.2, -1.0), action_high=(1.0, 0.3))
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, action_param=action_param))
    # A goal far outside the reachable set pushes every action into its bound.
    sim, infos = run_episode(planner, model, [0, 0, 3], [3.5, -3.5], T=3, video=straight_video([0, 0], [3.5, -3.5], 3))
    chunks = model.normalize_actions(torch.as_tensor(np.stack(sim.actions)))
    assert bool(((chunks >= model.action_low - 1e-6) & (chunks <= model.action_high + 1e-6)).all())
    assert bool((planner.solution["actions"] >= model.action_low - 1e-6).all())


@pytest.mark.parametrize("action_param", ["tanh", "clip"])
def test_action_limit_narrows_the_bounds_in_raw_units(action_param):
    B = torch.tensor([[0.5, 0.0], [0.0, 0.5], [0.0, 0.0]])
    model = ToyWorldModel(B, visual_dim=3, action_low=(-0.2, -1.0), action_high=(1.0, 0.3))
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, action_param=action_param, action_limit=0.8))
    sim, _ = run_episode(planner, model, [0, 0, 3], [3.5, -3.5], T=3, video=straight_video([0, 0], [3.5, -3.5], 3))
    raw = np.stack(sim.actions).reshape(-1, 2)
    # Raw bounds: the model's (-0.4, -2.0)..(2.0, 0.6) (action_scale 2) narrowed to +-0.8.
    assert raw[:, 0].min() >= -0.4 - 1e-5 and raw[:, 0].max() <= 0.8 + 1e-5
    assert raw[:, 1].min() >= -0.8 - 1e-5 and raw[:, 1].max() <= 0.6 + 1e-5
    assert raw[:, 0].max() > 0.7  # the far goal drives the action to the new bound


def test_first_step_history_repeats_the_frame_with_zero_actions():
    model = pointmass(proprio=True)
    one = History(pixels=frame(visual([1, 2]))[None], proprio=np.array([[1.0, 2.0]]), actions=np.zeros((0, 1, 2)))
    z_hist, a_hist = encode_history(model, one, "cpu", torch.float32)
    assert z_hist.shape == (3, 5) and a_hist.shape == (2, 2)
    torch.testing.assert_close(z_hist, torch.tensor([[1.0, 2.0, 3.0, 1.0, 2.0]]).expand(3, -1), atol=1e-3, rtol=0)
    assert bool((a_hist == 0).all())
    two = History(pixels=frames([visual([0, 0]), visual([1, 0])]), proprio=np.array([[0.0, 0], [1, 0]]),
                  actions=np.array([[[1.0, -1.0]]]))
    z_hist, a_hist = encode_history(model, two, "cpu", torch.float32)
    torch.testing.assert_close(z_hist[:2, 0], torch.tensor([0.0, 0.0]), atol=1e-3, rtol=0)
    torch.testing.assert_close(a_hist, torch.tensor([[0.0, 0.0], [0.5, -0.5]]))  # raw / action_scale 2


# ------------------------------------------------------------------------------------------- warm start, solves
def test_warm_start_is_the_solution_shifted_by_one_step():
    model = pointmass(proprio=True)
    planner = GVPWMPlanner(model, FAST)
    T = 4
    planner.reset(PlanningProblem(frame(visual([1.0, 1.0])), T, straight_video([0, 0], [1, 1], T)))
    sim = ToySim(model, [0, 0, 3, 0, 0])
    planner.plan(sim.history(), 0)
    solution = planner.solution
    assert solution["Z"].shape == (T, 5) and solution["actions"].shape == (T, 2)
    Z1, A1 = planner.warm_start(1)
    torch.testing.assert_close(Z1, solution["Z"][1:])
    torch.testing.assert_close(A1, solution["actions"][1:])


def test_initialisation_video_latents_and_static_proprio_prior():
    model = pointmass(proprio=True)
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, O_alm=1, I_alm=1, lr=1e-6, refine=False))
    T = 3
    video = straight_video([0, 0], [1.5, 0], T)
    planner.reset(PlanningProblem(frame(visual([1.5, 0])), T, video))
    sim = ToySim(model, [0, 0, 3, -0.5, 0.25])
    planner.plan(sim.history(), 0)
    Z, actions = planner.solution["Z"], planner.solution["actions"]
    torch.testing.assert_close(Z[:, :3], model.encode(torch.from_numpy(video[1:])), atol=1e-4, rtol=0)
    torch.testing.assert_close(Z[:, 3:], torch.tensor([-0.5, 0.25]).expand(T, -1), atol=1e-4, rtol=0)
    torch.testing.assert_close(actions, torch.zeros(T, 2), atol=1e-4, rtol=0)  # tanh(0): the middle of [-1, 1]


def test_gvpwm_reaches_an_exactly_reachable_goal_with_small_violation():
    model = pointmass(proprio=True)
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, lambda_r=0.0))
    T, goal = 4, [1.2, -0.8]
    sim, infos = run_episode(planner, model, [0, 0, 3, 0, 0], goal, T, video=straight_video([0, 0], goal, T))
    np.testing.assert_allclose(sim.z[:2].numpy(), goal, atol=2e-2)
    assert infos[0]["dynamics_violation"] < 2e-2  # mean ||c||, against steps of ~0.4 per model step
    assert all(i["refine_cost"] <= i["refine_cost_astar"] for i in infos)
    assert model.B.grad is None  # the planner differentiates w.r.t. (Z, A) only
    for key in ("cost_total", "cost_video", "cost_goal", "cost_action", "dynamics_violation", "solve_time_s",
                "iterations"):
        assert np.isfinite(infos[0][key]), key


def test_the_paper_configuration_solves_the_toy():
    """The full 25 x 25 ALM schedule with rho up to rho_max stays stable."""
    model = pointmass()
    T, goal = 3, [1.0, 0.5]
    planner = GVPWMPlanner(model, dataclasses.replace(paper_config("pusht", 25), C=64))
    sim, infos = run_episode(planner, model, [0, 0, 3], goal, T, video=straight_video([0, 0], goal, T))
    np.testing.assert_allclose(sim.z[:2].numpy(), goal, atol=2e-2)
    assert infos[0]["iterations"] == 625 and infos[0]["dynamics_violation"] < 1e-2


def test_video_guidance_shapes_the_path():
    """An L-shaped feasible video (right, then up; steps of 0.35 need a = 0.7, inside the bounds) with a small
    lambda_g: the plan follows the L; without video guidance the same problem gives the straight diagonal (least
    action)."""
    model = pointmass()
    T, corner, goal = 8, np.array([1.4, 0.0]), np.array([1.4, 1.4])
    path = [corner * i / 4 for i in range(5)] + [corner + (goal - corner) * i / 4 for i in range(1, 5)]
    video = frames([visual(p) for p in path])
    # lambda_v 10: position errors move phi([x, y, 3]) little; a small lambda_r makes the unguided optimum the diagonal.
    cfg = dataclasses.replace(FAST, lambda_v=10.0, lambda_g=0.1, lambda_r=0.005, refine=False)
    problem = PlanningProblem(frame(visual(goal)), T, video)
    sim = ToySim(model, [0, 0, 3])
    positions = {}
    for name, c in (("video", cfg), ("none", with_ablation(cfg, "no_video_guidance"))):
        planner = GVPWMPlanner(model, c)
        planner.reset(problem)
        planner.plan(sim.history(), 0)
        with torch.no_grad():  # the plan's own rollout (dynamics hold at the solution)
            z_hist, a_hist = encode_history(model, sim.history(), "cpu", torch.float32)
            positions[name] = rollout(model, z_hist, a_hist, planner.solution["actions"][None])[0, :, :2].numpy()
    # z_{1..T-1} are the video-guided frames (z_T answers to the weak goal term only)
    np.testing.assert_allclose(positions["video"][:-1], np.array(path[1:-1]), atol=0.05)
    assert np.abs(positions["none"][3] - corner).max() > 0.4  # the unguided plan cuts the corner


def test_refinement_keeps_a_star_as_candidate_zero():
    model = pointmass()
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, C=1))
    _, infos = run_episode(planner, model, [0, 0, 3], [1, 1], T=2, video=straight_video([0, 0], [1, 1], 2))
    assert all(i["refine_index"] == 0 and i["refine_cost"] == i["refine_cost_astar"] for i in infos)


@pytest.mark.parametrize("alignment", ["cosine", "mse"])
def test_total_cost_refinement_ranks_rollouts_by_the_whole_cost(alignment):
    model, sub, _, actions, _ = tiny_problem()
    cfg = GVPWMConfig(alignment=alignment, refine_cost="total", C=32, lambda_v=30.0, lambda_g=1.0)
    planner = GVPWMPlanner(model, cfg)
    planner.W, planner.generator = 2, torch.Generator().manual_seed(0)
    planner.low, planner.high = model.action_low, model.action_high
    chosen, info = planner._refine(sub, None, actions)  # Z* is only read with a short refine_horizon
    # The same candidates again (same seed), each scored by C~ of its own rollout (dynamics exact: c = 0).
    planner.generator = torch.Generator().manual_seed(0)
    noise = torch.randn((cfg.C - 1, *actions.shape), generator=planner.generator)
    candidates = torch.cat([actions[None], (actions + cfg.sigma2 ** 0.5 * noise).clamp(model.action_low, model.action_high)])
    totals = []
    for a in candidates:
        Z = rollout(model, sub.z_hist, sub.a_hist, a[None])[0]
        terms = augmented_lagrangian_terms(model, cfg, sub, Z, a, torch.zeros_like(Z), 1.0)
        totals.append(float(terms["cost_total"].detach()))
    best = int(np.argmin(totals))
    assert info["refine_index"] == best and info["refine_cost"] == pytest.approx(totals[best], rel=1e-5)
    assert info["refine_cost_astar"] == pytest.approx(totals[0], rel=1e-5)
    torch.testing.assert_close(chosen, candidates[best])
    # Ranked by the terminal goal cost alone (the paper), the pick differs on this problem.
    planner.config = dataclasses.replace(cfg, refine_cost="goal")
    planner.generator = torch.Generator().manual_seed(0)
    assert planner._refine(sub, None, actions)[1]["refine_index"] != best


def test_short_refine_horizon_tracks_the_solved_plan_and_keeps_the_tail():
    model, sub, Z, actions, _ = tiny_problem()  # n = 2 decision steps
    planner = GVPWMPlanner(model, GVPWMConfig(C=32, refine_horizon=1))
    planner.W, planner.generator = 2, torch.Generator().manual_seed(0)
    planner.low, planner.high = model.action_low, model.action_high
    chosen, info = planner._refine(sub, Z, actions)
    assert info["refine_horizon"] == 1
    torch.testing.assert_close(chosen[1:], actions[1:])  # A*'s tail, untouched
    # The same heads again: the pick is the one whose one-step state lands nearest z*_{t+1} = Z[0], not the goal.
    planner.generator = torch.Generator().manual_seed(0)
    noise = torch.randn((31, 1, 2), generator=planner.generator)
    heads = torch.cat([actions[None, :1], (actions[:1] + 0.3 ** 0.5 * noise).clamp(model.action_low, model.action_high)])
    z1 = rollout(model, sub.z_hist, sub.a_hist, heads)[:, 0, :2].detach()
    to_plan = (z1 - Z[0, :2]).pow(2).mean(-1)
    assert info["refine_index"] == int(to_plan.argmin())
    assert info["refine_cost"] == pytest.approx(float(to_plan.min()), rel=1e-6)
    assert info["refine_index"] != int((z1 - sub.z_goal).pow(2).mean(-1).argmin())  # the goal would pick another
    # A horizon at least the remaining one is the paper's refinement (terminal goal cost over the whole rollout).
    planner.config = GVPWMConfig(C=32, refine_horizon=5)
    planner.generator = torch.Generator().manual_seed(0)
    full = GVPWMPlanner(model, GVPWMConfig(C=32))
    full.W, full.generator, full.low, full.high = 2, torch.Generator().manual_seed(0), planner.low, planner.high
    torch.testing.assert_close(planner._refine(sub, Z, actions)[0], full._refine(sub, Z, actions)[0])


def test_carried_refinement_candidate_is_ranked_last_and_wins_only_on_cost():
    model, sub, Z, actions, _ = tiny_problem()  # n = 2, z_t = [1, 0], goal [2, 3]: no bounded plan reaches it
    planner = GVPWMPlanner(model, GVPWMConfig(C=4, refine_carry="candidate"))
    planner.W, planner.low, planner.high = 2, model.action_low, model.action_high
    planner.generator = torch.Generator().manual_seed(0)
    plain, plain_info = planner._refine(sub, Z, actions)
    # The same draws again (the carried candidate is appended, so the C - 1 noise draws are unchanged).
    noise = torch.randn((3, *actions.shape), generator=torch.Generator().manual_seed(0))
    heads = torch.cat([actions[None], (actions + 0.3 ** 0.5 * noise).clamp(model.action_low, model.action_high)])
    reach = torch.tensor([[0.5, 1.0], [0.5, 1.0]])  # ends at [2, 2], the nearest reachable point: cost 0.5
    far = torch.tensor([[-1.0, -1.0], [-1.0, -1.0]])  # ends at [-1, -2]: cost 17
    final = lambda a: sub.z_hist[-1, :2] + a.sum(0)  # z_{t+2} = z_t + a_t + a_{t+1} on the visual entries
    costs = [float((final(h) - sub.z_goal).pow(2).mean()) for h in heads]
    assert min(costs) > 0.5  # the precondition: no draw is as good as `reach`
    for carried, wins in ((reach, True), (far, False)):
        planner.generator = torch.Generator().manual_seed(0)
        chosen, info = planner._refine(sub, Z, actions, carried)
        assert info["refine_carried"] is wins
        if wins:
            assert info["refine_index"] == 4 and info["refine_cost"] == pytest.approx(0.5)
            torch.testing.assert_close(chosen, reach)
        else:
            assert info["refine_index"] == plain_info["refine_index"] == int(np.argmin(costs))
            torch.testing.assert_close(chosen, plain)


def test_centred_refinement_draws_around_the_carried_plan():
    model, sub, Z, actions, _ = tiny_problem()
    planner = GVPWMPlanner(model, GVPWMConfig(C=4, refine_carry="centre"))
    planner.W, planner.low, planner.high = 2, model.action_low, model.action_high
    planner.generator = torch.Generator().manual_seed(0)
    carried = torch.tensor([[0.5, 0.5], [-0.5, 0.0]])
    planner._refine(sub, Z, actions, carried)
    heads = planner.last_refinement["heads"]
    noise = torch.randn((3, *actions.shape), generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(heads[0], actions)  # A* is still candidate 0
    torch.testing.assert_close(heads[1:4], (carried + 0.3 ** 0.5 * noise).clamp(model.action_low, model.action_high))
    torch.testing.assert_close(heads[4], carried)  # and the carried plan itself the last one


def test_refine_carry_hands_the_last_refined_plan_shifted_to_the_next_refinement():
    model = pointmass()
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, C=8, refine_carry="candidate"))
    seen, original = [], planner._refine

    def spy(sub, Z, actions, carried=None):
        seen.append(None if carried is None else carried.clone())
        return original(sub, Z, actions, carried)

    planner._refine = spy
    planner.reset(PlanningProblem(goal_image=frame(visual([1, 1])), horizon=3,
                                  video_plan=straight_video([0, 0], [1, 1], 3)))
    sim, executed = ToySim(model, [0, 0, 3]), []
    for t in range(3):
        result = planner.plan(sim.history(), t)
        executed.append(planner.executed.clone())
        sim.step(result.actions)
    assert seen[0] is None  # nothing refined yet at the first step
    for t in (1, 2):
        torch.testing.assert_close(seen[t], executed[t - 1][t:])  # the previous step's refined tail


def test_commit_final_runs_the_first_goal_ranked_pick_open_loop():
    model = pointmass()
    cfg = dataclasses.replace(FAST, C=8, refine_horizon=2, commit_final=True)
    planner = GVPWMPlanner(model, cfg)
    planner.reset(PlanningProblem(goal_image=frame(visual([1, 1])), horizon=4,
                                  video_plan=straight_video([0, 0], [1, 1], 4)))
    sim, infos, chunks = ToySim(model, [0, 0, 3]), [], []
    for t in range(4):
        result = planner.plan(sim.history(), t)
        infos.append(result.info)
        chunks.append(result.actions)
        if t == 2:
            pick = planner.executed[3].clone()  # the pick's second step, ranked by the goal at n = 2
            candidates = planner.last_refinement
        sim.step(result.actions)
    # Re-planned while the rollouts stop short of the end (n = 4, 3: against z*), and at n = 2 (the goal); not at 1.
    assert [i["replanned"] for i in infos] == [True, True, True, False]
    assert [i.get("refine_horizon") for i in infos[:3]] == [2, 2, 2]
    assert candidates["heads"].shape == (8, 2, 2) and candidates["costs"].shape == (8,)
    with torch.no_grad():
        raw = model.denormalize_actions(pick).numpy().reshape(chunks[3].shape)
    np.testing.assert_allclose(chunks[3], raw)


def test_commit_final_needs_a_refine_horizon():
    with pytest.raises(ValueError, match="commit_final needs the refinement with a refine_horizon"):
        GVPWMConfig(commit_final=True)
    with pytest.raises(ValueError, match="commit_final"):
        GVPWMConfig(commit_final=True, refine_horizon=5, refine=False)


def test_top_k_refinement_executes_the_mean_of_the_k_best_heads():
    model, sub, Z, actions, _ = tiny_problem()
    picks = {}
    for k in (1, 4):
        planner = GVPWMPlanner(model, GVPWMConfig(C=32, refine_horizon=1, refine_topk=k))
        planner.W, planner.generator = 2, torch.Generator().manual_seed(0)
        planner.low, planner.high = model.action_low, model.action_high
        picks[k] = planner._refine(sub, Z, actions)
    # The same 32 heads as in the short-horizon test: rank them by hand, average the best 4.
    noise = torch.randn((31, 1, 2), generator=torch.Generator().manual_seed(0))
    heads = torch.cat([actions[None, :1], (actions[:1] + 0.3 ** 0.5 * noise).clamp(model.action_low, model.action_high)])
    z1 = rollout(model, sub.z_hist, sub.a_hist, heads)[:, 0, :2].detach()
    order = (z1 - Z[0, :2]).pow(2).mean(-1).argsort()
    torch.testing.assert_close(picks[1][0][:1], heads[order[0]])
    torch.testing.assert_close(picks[4][0][:1], heads[order[:4]].mean(0))
    torch.testing.assert_close(picks[4][0][1:], actions[1:])  # the tail stays A*'s
    # The medoid rule executes the one of the best 4 nearest the other three, and reports it.
    planner = GVPWMPlanner(model, GVPWMConfig(C=32, refine_horizon=1, refine_topk=4, refine_topk_rule="medoid"))
    planner.W, planner.generator = 2, torch.Generator().manual_seed(0)
    planner.low, planner.high = model.action_low, model.action_high
    chosen, info = planner._refine(sub, Z, actions)
    best4 = heads[order[:4]].flatten(1)
    spread = [float(sum((a - b).pow(2).sum() for b in best4)) for a in best4]
    medoid = int(order[int(np.argmin(spread))])
    assert info["refine_index"] == medoid
    torch.testing.assert_close(chosen[:1], heads[medoid])
    assert picks[4][1]["refine_index"] == picks[1][1]["refine_index"] == int(order[0])
    assert picks[4][1]["refine_topk"] == 4


def refine_random_problem(planner: GVPWMPlanner, model: WorldModel):
    """One refinement of `planner` on a random 3-step subproblem of small_world_model's sizes (W = 4, bounds +-1):
    (the subproblem, the refined actions, the info)."""
    H, D, A, n = model.history, model.latent_dim, model.action_dim, 3
    g = torch.Generator().manual_seed(1)
    sub = Subproblem(torch.randn(H, D, generator=g) * 0.5, torch.randn(H - 1, A, generator=g) * 0.5,
                     torch.zeros(n - 1, 4), torch.randn(4, generator=g) * 0.5)
    Z, actions = torch.randn(n, D, generator=g) * 0.5, torch.randn(n, A, generator=g).clamp(-1, 1) * 0.5
    planner.W, planner.generator = 4, torch.Generator().manual_seed(0)
    planner.low, planner.high = -torch.ones(A), torch.ones(A)
    return (sub, *planner._refine(sub, Z, actions))


def ensemble_pair(tmp_path):
    """small_world_model and a second model on the same encoder with other predictor weights, saved as checkpoints."""
    from gvpwm_ros.world_model.model import save_checkpoint

    model, other = small_world_model(), small_world_model()
    with torch.no_grad():
        for p in other.predictor.parameters():
            p.copy_(torch.randn_like(p) * 0.3)
    save_checkpoint(other, tmp_path / "member.pt")
    return model, tmp_path / "member.pt"


@pytest.mark.parametrize("rule", ["max", "mean"])
def test_ensemble_refinement_ranks_by_the_members_worst_or_mean_cost(tmp_path, rule):
    model, member_path = ensemble_pair(tmp_path)
    planner = GVPWMPlanner(model, GVPWMConfig(C=32, refine_ensemble=[str(member_path)], refine_ensemble_rule=rule))
    assert planner.config.refine_ensemble == (str(member_path),) and len(planner.ensemble) == 1
    member = planner.ensemble[0]
    sub, chosen, info = refine_random_problem(planner, model)
    heads = planner.last_refinement["heads"]
    by_hand = torch.stack([(rollout(m, sub.z_hist, sub.a_hist, heads)[:, -1, :4] - sub.z_goal).pow(2).mean(-1)
                           for m in (model, member)])
    assert not torch.allclose(by_hand[0], by_hand[1])  # the two models do disagree
    combined = by_hand.max(0).values if rule == "max" else by_hand.mean(0)
    torch.testing.assert_close(planner.last_refinement["costs"], combined)
    torch.testing.assert_close(planner.last_refinement["member_costs"][0], by_hand[1])
    assert info["refine_index"] == int(combined.argmin())
    torch.testing.assert_close(chosen, heads[int(combined.argmin())])


def test_ensemble_members_must_share_the_planners_latent_space(tmp_path):
    from gvpwm_ros.world_model.model import save_checkpoint

    model, _ = ensemble_pair(tmp_path)
    stranger = small_world_model()
    with torch.no_grad():
        next(stranger.encoder.parameters()).add_(0.1)
    save_checkpoint(stranger, tmp_path / "stranger.pt")
    with pytest.raises(ValueError, match="another encoder"):
        GVPWMPlanner(model, GVPWMConfig(refine_ensemble=[str(tmp_path / "stranger.pt")]))
    with pytest.raises(FileNotFoundError, match="nowhere.pt"):
        GVPWMPlanner(model, GVPWMConfig(refine_ensemble=[str(tmp_path / "nowhere.pt")]))
    with pytest.raises(ValueError, match="needs a WorldModel with an encoder"):
        GVPWMPlanner(pointmass(), GVPWMConfig(refine_ensemble=[str(tmp_path / "member.pt")]))


def test_ensemble_names_resolve_to_the_shipped_checkpoints():
    """The shipped Push-T default and pusht_wm_v4_blur share the frozen encoder, so they make an ensemble."""
    from gvpwm_ros.planning.factory import default_checkpoint
    from gvpwm_ros.world_model.model import load_checkpoint

    model, _ = load_checkpoint(default_checkpoint("pusht"))
    planner = GVPWMPlanner(model, GVPWMConfig(refine_ensemble=["pusht_wm_v4_blur"]))
    assert planner.ensemble[0].cfg.hidden == 512 and model.cfg.hidden == 256


class PoseIdentity(torch.nn.Module):
    """A 'probe' whose latent is the pose itself: agent xy, block xy, cos, sin of the block angle."""

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return z


def test_pose_margin_is_the_success_tests_margin():
    from gvpwm_ros.planning.common import pose_margin

    goal = torch.tensor([100.0, 100.0, 200.0, 200.0, 1.0, 0.0])
    rad = np.radians
    z = torch.tensor([[103.0, 104.0, 200.0, 200.0, np.cos(rad(10)), np.sin(rad(10))],  # 5 / 20, 10 / 20 deg
                      [100.0, 100.0, 230.0, 240.0, 1.0, 0.0],  # position 50 / 20
                      [100.0, 100.0, 200.0, 200.0, np.cos(rad(-170)), np.sin(rad(-170))]],  # wraps: 170 deg
                     dtype=torch.float32)
    torch.testing.assert_close(pose_margin(PoseIdentity(), z, goal), torch.tensor([0.5, 2.5, 8.5]))


def test_pose_refinement_ranks_by_the_probes_margin(tmp_path):
    from gvpwm_ros.planning.common import pose_margin
    from gvpwm_ros.world_model.evaluate import Probe, save_probe

    model = small_world_model()
    torch.manual_seed(3)
    save_probe(Probe(model.visual_dim, 6), tmp_path / "probe.pt")
    planner = GVPWMPlanner(model, GVPWMConfig(C=32, refine_cost="pose", refine_probe=str(tmp_path / "probe.pt")))
    sub, chosen, info = refine_random_problem(planner, model)
    heads = planner.last_refinement["heads"]
    with torch.no_grad():
        by_hand = pose_margin(planner.probe, rollout(model, sub.z_hist, sub.a_hist, heads)[:, -1, :4], sub.z_goal)
    torch.testing.assert_close(planner.last_refinement["costs"], by_hand)
    assert info["refine_index"] == int(by_hand.argmin()) and len(set(by_hand.tolist())) > 1
    torch.testing.assert_close(chosen, heads[int(by_hand.argmin())])


def test_pose_probe_is_checked_against_the_world_model(tmp_path):
    from gvpwm_ros.planning.factory import default_checkpoint
    from gvpwm_ros.world_model.evaluate import Probe, save_probe
    from gvpwm_ros.world_model.model import load_checkpoint

    model = small_world_model()
    save_probe(Probe(model.visual_dim + 1, 6), tmp_path / "wide.pt")
    with pytest.raises(ValueError, match="needs a Push-T probe"):
        GVPWMPlanner(model, GVPWMConfig(refine_cost="pose", refine_probe=str(tmp_path / "wide.pt")))
    with pytest.raises(FileNotFoundError, match="nowhere.pt"):
        GVPWMPlanner(model, GVPWMConfig(refine_cost="pose", refine_probe=str(tmp_path / "nowhere.pt")))
    with pytest.raises(ValueError, match="maps 32 latent entries"):  # "": the shipped Push-T probe, for 32 entries
        GVPWMPlanner(model, GVPWMConfig(refine_cost="pose"))
    shipped, _ = load_checkpoint(default_checkpoint("pusht"))
    assert GVPWMPlanner(shipped, GVPWMConfig(refine_cost="pose")).probe is not None


def test_runs_are_deterministic():
    model = pointmass()
    runs = [run_episode(GVPWMPlanner(model, FAST), model, [0, 0, 3], [1, 1], T=3,
                        video=straight_video([0, 0], [1, 1], 3))[0].actions for _ in range(2)]
    np.testing.assert_array_equal(np.stack(runs[0]), np.stack(runs[1]))


# ------------------------------------------------------------------------------------------- ablations, config
@pytest.mark.parametrize("name", sorted(ABLATIONS))
def test_ablation_presets_are_valid_and_run(name):
    cfg = with_ablation(dataclasses.replace(FAST, I_alm=5, O_alm=3, C=16), name)
    model = pointmass(proprio=True)
    video = None if name == "no_video_guidance" else straight_video([0, 0], [1, 1], 3)
    planner = GVPWMPlanner(model, cfg)
    calls = []
    planner.reset(PlanningProblem(frame(visual([1, 1])), 3, video))
    sim = ToySim(model, [0, 0, 3, 0, 0])
    for t in range(3):
        result = planner.plan(sim.history(), t)
        assert result.actions.shape == (1, 2) and np.isfinite(result.actions).all()
        calls.append(model.predict_calls)
        sim.step(result.actions)
        if name == "no_collocation":  # the visual waypoints stay the video's
            torch.testing.assert_close(planner.solution["Z"][:, :3], model.encode(torch.from_numpy(video[t + 1:])),
                                       atol=1e-4, rtol=0)
    if name == "open_loop":  # one solve at step 0, then the stored actions
        assert calls[0] == calls[1] == calls[2] and not result.info["replanned"]


def test_execute_k_steps_per_solve():
    model = pointmass()
    planner = GVPWMPlanner(model, dataclasses.replace(FAST, K=2, I_alm=5, O_alm=2, C=8))
    _, infos = run_episode(planner, model, [0, 0, 3], [1, 1], T=4, video=straight_video([0, 0], [1, 1], 4))
    assert [i["replanned"] for i in infos] == [True, False, True, False]


@pytest.mark.parametrize("field, value", [("lambda_v", -1.0), ("lambda_g", -0.1), ("I_alm", 0), ("O_alm", 2.5),
                                          ("rho_0", 0.0), ("gamma", 0.5), ("rho_max", 0.5), ("lr", 0.0), ("K", 0),
                                          ("C", 0), ("sigma2", -0.3), ("action_param", "sigmoid"),
                                          ("alignment", "l1"), ("adam_betas", (0.9, 1.5)),
                                          ("action_limit", 0.0), ("refine_cost", "video"),
                                          ("refine_horizon", 0), ("refine_horizon", 2.5),
                                          ("refine_topk", 0), ("refine_topk", 2.5), ("refine_topk", 501),
                                          ("robust_scale", 0.0), ("robust_scale", "big"),
                                          ("refine_precision", "float16"), ("compile", "yes"),
                                          ("refine_carry", True), ("commit_final", "no"),
                                          ("refine_topk_rule", "median"), ("refine_ensemble_rule", "min"),
                                          ("refine_ensemble", "pusht_wm_v4_blur"), ("refine_ensemble", [""]),
                                          ("refine_ensemble", 3), ("refine_probe", 3), ("refine_cost", "probe")])
def test_bad_config_values_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        GVPWMConfig(**{field: value})


def test_robust_scale_needs_the_mse_alignment():
    with pytest.raises(ValueError, match="robust_scale applies to alignment='mse' only"):
        GVPWMConfig(robust_scale=0.01)  # the default alignment is cosine
    GVPWMConfig(alignment="mse", robust_scale=0.01)


def test_paper_config_per_setting():
    assert paper_config("pusht", 25) == GVPWMConfig()
    assert paper_config("pusht", 50).lambda_r == paper_config("pusht", 80).lambda_r == 0.1
    assert paper_config("wall", 25).gamma == 1.5 and paper_config("wall", 50) == GVPWMConfig()
    cfg = GVPWMConfig()
    assert (cfg.lambda_v, cfg.lambda_g, cfg.lambda_r, cfg.I_alm, cfg.O_alm, cfg.rho_0, cfg.gamma, cfg.C, cfg.sigma2,
            cfg.K) == (1.0, 10.0, 0.05, 25, 25, 1.0, 1.9, 500, 0.3, 1)
    with pytest.raises(ValueError, match="ant"):
        paper_config("ant", 25)
    with pytest.raises(ValueError, match="no_such"):
        with_ablation(cfg, "no_such")


def test_tuned_preset_departs_from_the_paper_only_where_documented():
    from gvpwm_ros.planning.config import PRESETS, preset_config, tuned_config

    assert set(PRESETS) == {"paper", "tuned"} and preset_config("paper", "pusht", 50) == paper_config("pusht", 50)
    for env, T in (("pusht", 25), ("pusht", 50), ("pusht", 80), ("wall", 25), ("wall", 50)):
        tuned, paper = tuned_config(env, T), paper_config(env, T)
        changed = {f.name for f in dataclasses.fields(tuned) if getattr(tuned, f.name) != getattr(paper, f.name)}
        short_ranking = {"refine_horizon"} if env == "pusht" else set()  # Wall's model holds over the horizon
        assert changed == {"alignment", "lambda_v", "I_alm", "O_alm", "gamma", "compile"} | short_ranking, changed
        assert tuned.compile and not paper.compile  # the compiled gradient: same function, faster (session 29)
        assert tuned.refine_horizon == (5 if env == "pusht" else None) and paper.refine_horizon is None
        assert tuned.alignment == "mse" and tuned.lambda_v > paper.lambda_v and tuned.I_alm * tuned.O_alm == 100
        # The penalty still reaches rho_max within the solve, as the paper's schedule does.
        assert tuned.rho_0 * tuned.gamma ** (tuned.O_alm - 1) >= tuned.rho_max
    with pytest.raises(ValueError, match="unknown GVP-WM preset 'best'"):
        preset_config("best", "pusht", 25)


# ------------------------------------------------------------------------------------------- problem validation
@pytest.mark.parametrize("video, message", [
    (np.zeros((3, 8, 8, 3), np.uint8), "T \\+ 1 = 4"),  # T frames instead of T + 1
    (np.zeros((0, 8, 8, 3), np.uint8), "empty"),
    (np.full((4, 8, 8, 3), np.nan, np.float32), "NaN"),
    (np.zeros((4, 8, 8, 3), np.float32), "uint8"),
    (None, "video_plan"),
])
def test_bad_video_plans_raise(video, message):
    planner = GVPWMPlanner(pointmass(), FAST)
    with pytest.raises(ValueError, match=message):
        planner.reset(PlanningProblem(frame(visual([1, 1])), 3, video))


def test_plan_takes_only_a_history_and_a_step():
    assert list(inspect.signature(GVPWMPlanner.plan).parameters) == ["self", "history", "step"]
    assert list(inspect.signature(GVPWMPlanner.__init__).parameters) == ["self", "world_model", "config"]
    planner = GVPWMPlanner(pointmass(), FAST)
    planner.reset(PlanningProblem(frame(visual([1, 1])), 3, straight_video([0, 0], [1, 1], 3)))
    with pytest.raises(TypeError, match="History"):
        planner.plan(object(), 0)  # e.g. an env
    with pytest.raises(ValueError, match="step"):
        planner.plan(ToySim(pointmass(), [0, 0, 3]).history(), 3)
