"""GVP-WM (Algorithm 1): ground a video plan in the world model by video-guided latent collocation, solved with
the augmented Lagrangian method, executed by receding-horizon MPC with sampling refinement.

At MPC step t (n = T - t steps remain) the decision variables are the latents Z = z_{t+1..T} and the actions
A = a_{t..T-1}; the real window z_{t-H+1..t}, a_{t-H+1..t-1} is fixed. The problem (Eq. cons_prob, Eq. auglag) is

    min  lambda_v sum_{tau=t+1}^{T-1} L_vid(z_tau, z_vid_tau) + lambda_g L_goal(z_T, z_g) + lambda_r sum_tau ||a_tau||^2
         + sum_{tau=t}^{T-1} (lambda_tau . c_tau + rho / 2 ||c_tau||^2),
    c_tau = z_{tau+1} - f(z_{tau-H+1..tau}, a_{tau-H+1..tau}),

with video and goal costs on the visual part of the latent (goal images and video plans show no proprioception)
and c_tau on the whole latent. All n constraints are evaluated by one predict call: the H-frame windows of
[real history | Z] are unfolded into a batch (no loop over time).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from gvpwm_ros.planning.base import History, Planner, PlanningProblem, PlanResult
from gvpwm_ros.planning.common import (Adam, action_bounds, check_problem, check_step, device_and_dtype, encode_frames,
                                       encode_history, goal_cost, rollout, squash)
from gvpwm_ros.planning.config import GVPWMConfig
from gvpwm_ros.world_model.base import LatentWorldModel

log = logging.getLogger(__name__)


@dataclass
class Subproblem:
    """The constants of one MPC step's collocation problem (n = T - t decision steps)."""

    z_hist: torch.Tensor
    """(H, latent_dim) real latents z_{t-H+1..t}; the last row is z_t = E(s_t)."""
    a_hist: torch.Tensor
    """(H - 1, action_dim) executed normalised actions a_{t-H+1..t-1}."""
    video_target: torch.Tensor
    """(n - 1, V) video_target(z_vid_{t+1..T-1}): what L_vid compares the visual parts z_{t+1..T-1}[:V] with."""
    z_goal: torch.Tensor
    """(V,) z_g = E(o_g), the goal image's visual latent (V = visual_dim)."""


def video_target(z_vid: torch.Tensor, alignment: str) -> torch.Tensor:
    """phi(z_vid) = z_vid / ||z_vid|| for the cosine loss (computed once per task), z_vid itself for MSE."""
    return F.normalize(z_vid, dim=-1) if alignment == "cosine" else z_vid


def video_cost(z_mid: torch.Tensor, target: torch.Tensor, alignment: str) -> torch.Tensor:
    """L_vid of (..., m, V) visual latents z_{t+1..T-1} against the (m, V) video targets -> (...): the cosine loss
    sum ||phi(z) - phi(z_vid)||^2, or the per-frame MSE summed over frames."""
    if alignment == "cosine":
        return (F.normalize(z_mid, dim=-1) - target).pow(2).sum((-2, -1))
    return (z_mid - target).pow(2).mean(-1).sum(-1)


def constraint_violations(world_model: LatentWorldModel, sub: Subproblem, Z: torch.Tensor,
                          actions: torch.Tensor) -> torch.Tensor:
    """c_tau = z_{tau+1} - f(z_{tau-H+1..tau}, a_{tau-H+1..tau}) for tau = t..T-1, (n, latent_dim), in one predict call
    on the unfolded H-frame windows of [real history | Z] and [real actions | A]."""
    H = world_model.history
    z_all = torch.cat([sub.z_hist, Z])  # (H + n, D): z_{t-H+1..T}
    a_all = torch.cat([sub.a_hist, actions])  # (H - 1 + n, A): a_{t-H+1..T-1}
    z_win = z_all[:-1].unfold(0, H, 1).transpose(1, 2)  # (n, H, D): row tau - t is z_{tau-H+1..tau}
    a_win = a_all.unfold(0, H, 1).transpose(1, 2)  # (n, H, A)
    return Z - world_model.predict(z_win, a_win)


def augmented_lagrangian_terms(world_model: LatentWorldModel, config: GVPWMConfig, sub: Subproblem, Z: torch.Tensor,
                               actions: torch.Tensor, lam: torch.Tensor, rho: float) -> dict[str, torch.Tensor]:
    """Every term of L_rho (Eq. auglag) at (Z, A): Z (n, latent_dim) = z_{t+1..T}, actions (n, action_dim) = a_{t..T-1}
    (bounded, normalised), lam (n, latent_dim) = lambda_{t..T-1}. The costs compare the visual part, the first
    V = len(z_goal) latent entries.

    Returns the unweighted L_vid, L_goal, L_act = sum ||a||^2; the weighted cost_video, cost_goal, cost_action and
    their sum cost_total (C~); dyn_multiplier = sum lambda . c, dyn_penalty = rho / 2 sum ||c||^2; lagrangian; and
    the violations c (n, latent_dim).
    """
    V = sub.z_goal.shape[-1]
    c = constraint_violations(world_model, sub, Z, actions)

    # z_{t+1..T-1}, the frames the video guides (the start is real, the end is the goal's)
    L_vid = video_cost(Z[:-1, :V], sub.video_target, config.alignment)
    L_goal = goal_cost(Z[-1, :V], sub.z_goal)
    L_act = actions.pow(2).sum()

    lambda_v = config.lambda_v if config.video_loss else 0.0
    terms = {"L_vid": L_vid, "L_goal": L_goal, "L_act": L_act, "cost_video": lambda_v * L_vid,
             "cost_goal": config.lambda_g * L_goal, "cost_action": config.lambda_r * L_act,
             "dyn_multiplier": (lam * c).sum(), "dyn_penalty": 0.5 * rho * c.pow(2).sum(), "c": c}
    terms["cost_total"] = terms["cost_video"] + terms["cost_goal"] + terms["cost_action"]
    terms["lagrangian"] = terms["cost_total"] + terms["dyn_multiplier"] + terms["dyn_penalty"]
    return terms


class LagrangianGradient:
    """dL_rho/dx at the flat leaf x = [Z | U]: torch.func.grad of the reference L_rho (augmented_lagrangian_terms),
    run eagerly, or with compile (GVPWMConfig.compile) through torch.compile.

    Why compile: a solve takes 100-625 gradients per MPC step on 1-25 windows, where the eager gradient is bound by the
    overhead of its ~100 small ops (a width-256 predictor's batch-1 forward and input gradient: ~1 ms), not by
    arithmetic. Inductor fuses the forward and backward into a few C++ kernels around the matmuls.

    Three programs serve every horizon: n >= 3 remaining steps with n symbolic, and n = 2 and n = 1 (PyTorch
    specialises sizes 0 and 1: the video targets have n - 1 rows). warmup() compiles all three, so no MPC step
    waits on a compiler. rho goes in as a tensor: a Python float would be a constant of the program, and every
    outer iteration's rho a recompile.
    """

    def __init__(self, world_model: LatentWorldModel, config: GVPWMConfig, actions_of, compile: bool = False) -> None:
        import torch._dynamo

        # Compiled programs are cached per code object (torch.func's wrapper, shared by every planner in the
        # process) with at most recompile_limit entries, past which PyTorch runs eagerly (with a warning): this
        # takes 3 per planner.
        torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
        self.world_model, self.config, self.actions_of = world_model, config, actions_of
        self.D, self.A = world_model.latent_dim, world_model.action_dim
        self.device, self.dtype = device_and_dtype(world_model)
        self._grad = torch.func.grad(self._lagrangian)
        if compile:
            self._grad = torch.compile(self._grad)

    def _lagrangian(self, x: torch.Tensor, z_hist: torch.Tensor, a_hist: torch.Tensor, targets: torch.Tensor,
                    z_goal: torch.Tensor, lam: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
        n = lam.shape[0]
        Z, actions = x[: n * self.D].view(n, self.D), self.actions_of(x[n * self.D :].view(n, self.A))
        sub = Subproblem(z_hist, a_hist, targets, z_goal)
        return augmented_lagrangian_terms(self.world_model, self.config, sub, Z, actions, lam, rho)["lagrangian"]

    def __call__(self, sub: Subproblem, x: torch.Tensor, lam: torch.Tensor, rho: float) -> torch.Tensor:
        """dL_rho/dx at the flat leaf x = [Z | U] (n (latent_dim + action_dim),)."""
        return self._grad(*self._inputs(sub, x, lam, rho))

    @staticmethod
    def _inputs(sub: Subproblem, x: torch.Tensor, lam: torch.Tensor, rho: float) -> tuple[torch.Tensor, ...]:
        rho_t = torch.tensor(rho, dtype=x.dtype, device=x.device)
        return x.detach(), sub.z_hist, sub.a_hist, sub.video_target, sub.z_goal, lam, rho_t

    def warmup(self) -> None:
        """Compile the three programs on zero inputs (n = 3, 2, 1)."""
        H, V = self.world_model.history, self.world_model.visual_dim
        like = {"device": self.device, "dtype": self.dtype}
        for n in (3, 2, 1):
            sub = Subproblem(torch.zeros(H, self.D, **like), torch.zeros(H - 1, self.A, **like),
                             torch.zeros(n - 1, V, **like), torch.zeros(V, **like))
            inputs = self._inputs(sub, torch.zeros(n * (self.D + self.A), **like), torch.zeros(n, self.D, **like), 1.0)
            if n == 3:  # only the horizon's dimension is symbolic (the history, latent and action sizes are fixed)
                for i in (0, 3, 5):  # x, the video targets, lambda
                    torch._dynamo.maybe_mark_dynamic(inputs[i], 0)
            self._grad(*inputs)


def dual_update(lam: torch.Tensor, c: torch.Tensor, rho: float, gamma: float,
                rho_max: float) -> tuple[torch.Tensor, float]:
    """End of an outer iteration: lambda <- lambda + rho * c (with that iteration's rho); then
    rho <- min(gamma rho, rho_max)."""
    return lam + rho * c.detach(), min(gamma * rho, rho_max)


class GVPWMPlanner(Planner):
    """Algorithm 1 behind the Planner interface: reset(problem) encodes the goal and the video plan once;
    plan(history, step) solves the collocation problem from the real state and returns the next chunk's raw actions.

    Warm start: the solution is kept per absolute time step, so the next solve starts from it with the executed step
    dropped (the horizon shrinks to the fixed end T). Multipliers, rho and Adam's state are fresh at every MPC step
    (Algorithm 1 re-initialises the duals there; Adam's moments, scaled to the last solve's rho_max penalty, would make
    the first steps at rho_0 far too small); within a solve Adam's state is kept across the outer iterations, which are
    one continuation of the same problem (a reset would restart Adam's bias-corrected full-size first steps).
    """

    name = "gvpwm"

    def __init__(self, world_model: LatentWorldModel, config: GVPWMConfig | None = None) -> None:
        self.world_model = world_model
        self.config = config or GVPWMConfig()
        self.device, self.dtype = device_and_dtype(world_model)
        self.low, self.high = action_bounds(world_model, self.device, self.dtype, self.config.action_limit)
        self.horizon: int | None = None
        self.solution: dict | None = None
        """The last solve: step, Z (n, D), actions (n, A) = A* (bounded), executed (n, A) = the refined sequence."""
        self.gradient = LagrangianGradient(world_model, self.config, self.actions_of)
        """The L_rho gradient the solver uses: the compiled one (config.compile, where compiling works), else eager."""
        self.compiled: LagrangianGradient | None = None
        """The compiled L_rho gradient (config.compile, where compiling works); None: the eager one is in use."""
        self.compile_s = 0.0
        """Seconds spent compiling it, here at construction (0 without config.compile)."""
        self.last_refinement: dict | None = None
        """The last refinement's candidates: heads (C, h, A) bounded normalised actions, their costs (C,), the
        Subproblem they were rolled out from and the terminal target (visual_dim,)."""
        if self.config.compile:
            self._compile()

    def _compile(self) -> None:
        t0 = time.perf_counter()
        try:
            compiled = LagrangianGradient(self.world_model, self.config, self.actions_of, compile=True)
            compiled.warmup()
        except Exception as err:  # no C++ compiler, an unsupported op, ...: the eager gradient is the same function
            log.warning("GVP-WM: torch.compile of the L_rho gradient failed (%s: %s); using the eager gradient",
                        type(err).__name__, str(err).splitlines()[0] if str(err) else "")
        else:
            self.compiled = self.gradient = compiled
        self.compile_s = time.perf_counter() - t0

    # ----------------------------------------------------------------------------------------------------- task
    def reset(self, problem: PlanningProblem) -> None:
        cfg = self.config
        check_problem(problem, needs_video=cfg.uses_video)
        wm, T = self.world_model, int(problem.horizon)
        D, A = wm.latent_dim, wm.action_dim
        self.horizon = T
        self.z_goal = self._visual(np.asarray(problem.goal_image)[None])[0]
        self.z_vid = None
        if problem.video_plan is not None and cfg.uses_video:
            self.z_vid = self._visual(problem.video_plan)  # (T+1, visual_dim)
            self.video_targets = video_target(self.z_vid, cfg.alignment)
        else:  # no video: L_vid is weighted 0 here (uses_video), zero targets keep the loss code uniform
            self.video_targets = torch.zeros(T + 1, wm.visual_dim, device=self.device, dtype=self.dtype)
        self.generator = torch.Generator(device=self.device).manual_seed(cfg.seed)
        # Primal variables per absolute time: Zs[i] = z_{i+1} (i < T), Us[i] = u_i, the unconstrained a_i (tanh)
        # or a_i itself (clip). Initialised at the first plan(), which knows the current latent (static prior).
        self.Zs = torch.zeros(T, D, device=self.device, dtype=self.dtype)
        self.Us = torch.zeros(T, A, device=self.device, dtype=self.dtype)
        if cfg.action_param == "clip":  # the same start as tanh(0): the middle of the bounds
            self.Us[:] = (self.low + self.high) / 2
        self.initialised = False
        self.solved_at: int | None = None
        self.executed: torch.Tensor | None = None  # (T, A) actions to execute per absolute step, from the last solve
        self.solution = None
        self.last_refinement = None

    def _visual(self, frames: np.ndarray) -> torch.Tensor:
        """(N, visual_dim) the visual latents of images that come without proprioception (goal, video plan)."""
        return encode_frames(self.world_model, frames, self.device, self.dtype)

    def actions_of(self, U: torch.Tensor) -> torch.Tensor:
        """Bounded normalised actions of the decision variables (tanh map, or the clipped values themselves)."""
        return squash(U, self.low, self.high) if self.config.action_param == "tanh" else U

    def warm_start(self, step: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The (Z, A) the solve at `step` starts from: z_{step+1..T} and a_{step..T-1} (bounded)."""
        return self.Zs[step:].clone(), self.actions_of(self.Us[step:])

    # ----------------------------------------------------------------------------------------------------- step
    def plan(self, history: History, step: int) -> PlanResult:
        if not isinstance(history, History):
            raise TypeError(f"plan() takes a History (observations only), got {type(history).__name__}")
        check_step(step, self.horizon)
        t0 = time.perf_counter()
        info: dict = {"step": step, "horizon_remaining": self.horizon - step}
        if self._needs_solve(step):
            sub = self._subproblem(history, step)
            if not self.initialised:
                self._initialise(sub.z_hist[-1], step)
            info.update(self._solve(sub, step))
        else:  # open loop, or inside a K > 1 chunk: the stored plan
            info.update(replanned=False, iterations=0)
        chunk = self.executed[step]
        info["solve_time_s"] = time.perf_counter() - t0
        with torch.no_grad():
            raw = self.world_model.denormalize_actions(chunk)
        return PlanResult(actions=raw.detach().cpu().numpy().reshape(self.world_model.frameskip, -1), info=info)

    def _needs_solve(self, step: int) -> bool:
        cfg = self.config
        if self.solved_at is None or step < self.solved_at:
            return True
        return cfg.mpc and step - self.solved_at >= cfg.K

    def _subproblem(self, history: History, step: int) -> Subproblem:
        z_hist, a_hist = encode_history(self.world_model, history, self.device, self.dtype)
        # A copy of the task's targets, at storage offset 0: a slice's offset would be in a compiled gradient's
        # guards (a recompile per MPC step); copied here once per step, not at each of its Adam steps.
        return Subproblem(z_hist, a_hist, self.video_targets[step + 1 : self.horizon].clone(), self.z_goal)

    def _initialise(self, z_t: torch.Tensor, step: int) -> None:
        """Primal initialisation (Algorithm 1 line 3): Z's visual part from the video plan (or, ablated, the current
        visual latent plus noise), its proprio part a static prior at the current state; A = 0 (u = 0)."""
        cfg, V = self.config, self.world_model.visual_dim
        self.Zs[step:] = z_t
        if cfg.video_init or not cfg.collocation:  # fixed waypoints (no collocation) are the video latents too
            self.Zs[step:, :V] = self.z_vid[step + 1 :]
        elif cfg.random_init_std > 0:
            shape = self.Zs[step:, :V].shape
            noise = torch.randn(shape, generator=self.generator, device=self.device, dtype=self.dtype)
            self.Zs[step:, :V] += cfg.random_init_std * noise
        self.initialised = True

    def _solve(self, sub: Subproblem, step: int) -> dict:
        """The ALM loops of Algorithm 1 (lines 6-17) from the warm start, then the sampling refinement (line 18)."""
        cfg, wm = self.config, self.world_model
        n, D, A, V = self.horizon - step, wm.latent_dim, wm.action_dim, wm.visual_dim
        # One flat leaf x = [Z | U]: one Adam tensor, one gradient call. Frozen entries get a zero gradient, which
        # leaves Adam's moments and thus the entries at exactly their start (no collocation: Z's visual part).
        x = torch.cat([self.Zs[step:].reshape(-1), self.Us[step:].reshape(-1)]).requires_grad_(True)
        free = None
        if not cfg.collocation:
            free_Z = torch.ones(n, D, device=self.device, dtype=self.dtype)
            free_Z[:, :V] = 0.0
            free = torch.cat([free_Z.reshape(-1), torch.ones(n * A, device=self.device, dtype=self.dtype)])
        optimizer = Adam(x, lr=cfg.lr)
        lam = torch.zeros(n, D, device=self.device, dtype=self.dtype)
        rho = cfg.rho_0

        def variables() -> tuple[torch.Tensor, torch.Tensor]:
            return x[: n * D].view(n, D), self.actions_of(x[n * D :].view(n, A))

        for _ in range(cfg.O_alm):
            for _ in range(cfg.I_alm):
                # Gradients for x only: the world model's weights are constants here (no weight gradients computed).
                grad = self.gradient(sub, x, lam, rho)
                optimizer.step(grad if free is None else grad.mul_(free))
                if cfg.action_param == "clip":  # projected gradient step
                    with torch.no_grad():
                        x[n * D :].view(n, A).clamp_(self.low, self.high)
            with torch.no_grad():
                c = constraint_violations(wm, sub, *variables())
            lam, rho = dual_update(lam, c, rho, cfg.gamma, cfg.rho_max)

        with torch.no_grad():
            Z, actions = variables()
            terms = augmented_lagrangian_terms(wm, cfg, sub, Z, actions, lam, rho)
            self.Zs[step:] = Z
            self.Us[step:] = x[n * D :].view(n, A)
            info = {k: float(terms[k]) for k in ("cost_total", "cost_video", "cost_goal", "cost_action", "lagrangian")}
            info.update(dynamics_violation=float(terms["c"].norm(dim=-1).mean()), rho=rho, replanned=True,
                        iterations=cfg.O_alm * cfg.I_alm)
            executed = actions.clone()
            if cfg.refine:
                t0 = time.perf_counter()
                executed, refine_info = self._refine(sub, Z, actions)
                info.update(refine_info, refine_time_s=time.perf_counter() - t0)
        if self.executed is None:
            self.executed = torch.zeros(self.horizon, A, device=self.device, dtype=self.dtype)
        self.executed[step:] = executed
        self.solved_at = step
        self.solution = {"step": step, "Z": Z.clone(), "actions": actions.clone(), "executed": executed.clone()}
        return info

    @torch.no_grad()
    def _refine(self, sub: Subproblem, Z: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """Sampling refinement: C candidates, A* and C - 1 draws of N(A*, sigma^2 I) clipped to the bounds, rolled out
        open loop from the real history; the lowest terminal cost wins (never worse than A* in the model). Over the
        whole remaining horizon the cost is the goal cost; with a refine_horizon h shorter than the remaining
        horizon, only the first h actions are perturbed and rolled out, and the terminal target is the solve's own
        latent plan z*_{t+h} instead of the goal."""
        cfg, wm = self.config, self.world_model
        n, V = actions.shape[0], wm.visual_dim
        h = n if cfg.refine_horizon is None else min(cfg.refine_horizon, n)
        head = actions[:h]
        noise = torch.randn((cfg.C - 1, *head.shape), generator=self.generator, device=self.device, dtype=self.dtype)
        heads = torch.cat([head[None], (head + math.sqrt(cfg.sigma2) * noise).clamp(self.low, self.high)])
        target = sub.z_goal if h == n else Z[h - 1, :V]
        costs = goal_cost(rollout(wm, sub.z_hist, sub.a_hist, heads)[:, -1, :V], target)  # (C,)
        best = int(costs.argmin())
        refined = torch.cat([heads[best], actions[h:]])
        # for analysis and data collection (data.planner_rollouts): the candidates, their costs and their origin
        self.last_refinement = {"heads": heads, "costs": costs, "sub": sub, "target": target}
        return refined, {"refine_index": best, "refine_cost": float(costs[best]), "refine_cost_astar": float(costs[0]),
                         "refine_horizon": h}
