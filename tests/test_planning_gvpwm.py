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
from gvpwm_ros.planning.gvpwm import LagrangianGradient, Subproblem, video_target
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
                                 GVPWMConfig(lambda_v=3.0, lambda_g=0.5, lambda_r=0.2)])
@pytest.mark.parametrize("n", [1, 2, 4])
@pytest.mark.parametrize("model", ["mlp_H2", "mlp_H3", "mlp_H4", "world_model"])
def test_eager_gradient_matches_autograd(cfg, n, model):
    """The solver's eager gradient (torch.func.grad of the reference) is autograd's gradient of the reference
    augmented_lagrangian_terms, for models of history H = 2, 3, 4 (the unfolded windows overlap differently) and for
    the project's WorldModel."""
    if model == "world_model":
        model = small_world_model()
    else:
        model = HistoryMLPModel(latent_dim=6, visual_dim=4, history=int(model[-1]))
    H, D, A, W = model.history, model.latent_dim, model.action_dim, model.visual_dim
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
    got = LagrangianGradient(model, cfg, lambda u: squash(u, low, high))(sub, x, lam, rho)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("cfg", [GVPWMConfig(compile=True),
                                 GVPWMConfig(compile=True, alignment="mse", action_param="clip", lambda_v=3.0,
                                             lambda_g=0.5, lambda_r=0.2)])
def test_compiled_gradient_matches_the_reference(cfg):
    """config.compile: torch.compile of the reference L_rho's gradient equals autograd's at every horizon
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
        L = augmented_lagrangian_terms(model, cfg, sub, Z, actions, lam, rho)["lagrangian"]
        expected = torch.autograd.grad(L, x)[0]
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
    def no_compiler(self):
        raise RuntimeError("InvalidCxxCompiler: No working C++ compiler found")

    monkeypatch.setattr(gvpwm_module.LagrangianGradient, "warmup", no_compiler)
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


def test_short_refine_horizon_tracks_the_solved_plan_and_keeps_the_tail():
    model, sub, Z, actions, _ = tiny_problem()  # n = 2 decision steps
    planner = GVPWMPlanner(model, GVPWMConfig(C=32, refine_horizon=1))
    planner.generator = torch.Generator().manual_seed(0)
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
    full.generator, full.low, full.high = torch.Generator().manual_seed(0), planner.low, planner.high
    torch.testing.assert_close(planner._refine(sub, Z, actions)[0], full._refine(sub, Z, actions)[0])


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
                                          ("alignment", "l1"), ("action_limit", 0.0), ("refine_horizon", 0),
                                          ("refine_horizon", 2.5), ("C", 2.5), ("compile", "yes")])
def test_bad_config_values_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        GVPWMConfig(**{field: value})


def test_config_holds_the_papers_parameters_and_the_ablation_switches_only():
    assert [f.name for f in dataclasses.fields(GVPWMConfig)] == [
        "lambda_v", "lambda_g", "lambda_r", "I_alm", "O_alm", "rho_0", "gamma", "rho_max", "lr", "K", "refine", "C",
        "sigma2", "refine_horizon", "video_init", "random_init_std", "video_loss", "collocation", "action_param",
        "action_limit", "mpc", "alignment", "seed", "compile"]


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
        assert tuned.compile and not paper.compile  # the compiled gradient: the same function, faster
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
