"""Planner configurations: GVP-WM (the paper's names and Push-T defaults), its ablations, and the CEM / GD baselines.

GVPWMConfig follows the paper's Appendix C ("Configuration") and the switches of Appendix B (ablations);
CEMConfig and GDConfig follow DINO-WM's planners (../shared/notes/reference-setups.md). Every field is validated
in __post_init__, which raises ValueError naming the bad value.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

ACTION_PARAMS = ("tanh", "clip")
ALIGNMENTS = ("cosine", "mse")
REFINE_COSTS = ("goal", "total", "pose")
REFINE_CARRY = ("none", "candidate", "centre")
TOPK_RULES = ("mean", "medoid")
ENSEMBLE_RULES = ("max", "mean")
PRECISIONS = ("float32", "bfloat16")
"""Rollout matmul precisions (planning.common.rollout): "bfloat16" autocasts the predictor, the latents stay float32."""
GD_OPTIMIZERS = ("adam", "sgd")


def _check_positive(cfg: object, *names: str) -> None:
    for name in names:
        if not getattr(cfg, name) > 0:
            raise ValueError(f"{type(cfg).__name__}.{name} must be > 0, got {getattr(cfg, name)!r}")


def _check_non_negative(cfg: object, *names: str) -> None:
    for name in names:
        if not getattr(cfg, name) >= 0:
            raise ValueError(f"{type(cfg).__name__}.{name} must be >= 0, got {getattr(cfg, name)!r}")


def _check_action_limit(cfg: object) -> None:
    limit = getattr(cfg, "action_limit")
    if limit is not None and not (isinstance(limit, (int, float)) and limit > 0):
        raise ValueError(f"{type(cfg).__name__}.action_limit must be > 0 (raw env action units) or None, got {limit!r}")


def _check_choice(cfg: object, name: str, choices: tuple[str, ...]) -> None:
    if getattr(cfg, name) not in choices:
        raise ValueError(f"{type(cfg).__name__}.{name} must be one of {choices}, got {getattr(cfg, name)!r}")


@dataclass
class GVPWMConfig:
    """Video-guided latent collocation solved by the augmented Lagrangian method (Alg. 1); Push-T T=25 defaults."""

    # Cost weights (Eq. cons_prob).
    lambda_v: float = 1.0
    """lambda_v: weight of the video alignment loss L_vid summed over tau = t+1 .. T-1."""
    lambda_g: float = 10.0
    """lambda_g: weight of the terminal goal loss L_goal = MSE(z_T, z_g) on the visual part."""
    lambda_r: float = 0.05
    """lambda_r: weight of the action regulariser sum_t ||a_t||^2 (normalised actions)."""

    # Augmented Lagrangian (Eq. auglag) and its primal solver.
    I_alm: int = 25
    """I_ALM: inner (primal, Adam) iterations per outer (dual) step."""
    O_alm: int = 25
    """O_ALM: outer iterations; each ends with lambda += rho * c and rho = min(gamma * rho, rho_max)."""
    rho_0: float = 1.0
    """rho_0: initial penalty on the dynamics violations, reset at every MPC step with lambda = 0."""
    gamma: float = 1.9
    """gamma: geometric penalty growth per outer iteration (> 1)."""
    rho_max: float = 1e4
    """rho_max: penalty cap (not given in the paper). rho_0 = 1 and gamma = 1.9 reach it after 15 of the 25 outer
    steps, so the last 10 rely on the multipliers (the point of ALM) rather than on an ever stiffer penalty. Higher
    caps do not help with a fixed-step Adam: its steady-state jitter on Z, times rho, drowns the goal gradient. On
    the toy models of tests/ (lr 0.03, 625 steps, no refinement), 1e5 left a 5x larger open-loop terminal error
    than 1e4, and 1e3 a 1-8x larger one (weaker enforcement of the dynamics)."""
    lr: float = 0.03
    """eta: Adam learning rate on (Z, A). The paper tuned eta in {0.01, 0.05, 0.1, 0.5, 1.0} and does not report the
    pick. With rho_max = 1e4, 0.03 gave the smallest open-loop terminal error on the test toys (latents and
    actions of order 1, like the keypoint latents in [-1, 1]): 0.1 left errors 10-90x larger (Adam's jitter times
    rho), 0.01 errors 1-10x larger (slower progress in 625 steps). Re-tune with the trained world model."""
    adam_betas: tuple[float, float] = (0.9, 0.999)
    """Adam's (beta1, beta2), the PyTorch defaults."""

    # Execution (Sec. 3.4).
    K: int = 1
    """K: model steps executed per MPC step (receding horizon)."""
    refine: bool = True
    """Sampling refinement: pick the best of C perturbations of A* by open-loop terminal goal cost (A* included)."""
    C: int = 500
    """C: refinement candidates (A* itself is candidate 0, so C - 1 are sampled)."""
    sigma2: float = 0.3
    """sigma^2: variance of the refinement noise N(A*, sigma^2 I), in normalised action units."""
    refine_cost: str = "goal"
    """What the refinement ranks the candidates' open-loop rollouts by: "goal", the terminal goal cost (the paper),
    or "total", the whole cost C~ (lambda_v L_vid along the rollout + lambda_g L_goal + lambda_r L_act). With a
    world model that is wrong off the data, the lowest terminal cost of 500 noisy candidates is often the one
    that exploits the model's errors most; "total" also asks the rollout to stay with the video. "pose" (Push-T):
    the published success test's margin, read from latents by a pose probe (refine_probe): max(joint agent and
    block position error / 20, block angle error / 20 deg) between the probe's poses of the rollout's final latent
    and of the target latent (< 1 is success). The latent MSE weighs the agent's and the block's keypoints as the
    encoder placed them; the test weighs position and angle as the task does. Push-T T=25, compiled preset:
    340/450 over nine seeds against 338/450 (paired p = 0.93), although at 100 end states scored in the simulator
    its pick would succeed in 68 against 63 (bench/refine_candidates.py --probe; results/eval/COMMANDS.md, session
    22). There, with perfect dynamics (the real final frames encoded), "goal" would rank to 86 of the 87 states
    any candidate solves: the measure is sound and the gap is the model's dynamics."""
    refine_probe: str = ""
    """The pose probe of refine_cost="pose": a probe saved by gvpwm wm-eval --save-probe for the world model's
    encoder (a path, or the name of a shipped one); "": the shipped probe of the world model's env
    (gvpwm_ros/checkpoints/pusht_probe.pt, fitted on the default's encoder). The probe was fitted offline on the
    training split's latents and states, as the encoder's pose head was; planning still sees only images."""
    refine_horizon: int | None = None
    """h: model steps the refinement rolls each candidate out; None: the whole remaining horizon (the paper). With
    h shorter than the remaining horizon the goal is out of a rollout's reach, so the candidates are ranked by how
    close their state after h steps comes to the solve's own latent plan z*_{t+h} (which the collocation made both
    goal-directed and close to feasible), and only their first h actions are perturbed (A*'s tail is kept). The
    point: the world model's open-loop error grows with the rollout length, and a long rollout's lowest terminal
    cost of C noisy candidates is often the one that exploits that error."""
    refine_precision: str = "float32"
    """Matmul precision of the refinement's C open-loop rollouts: "float32", or "bfloat16" (torch.autocast; the
    latents stay float32). The C = 500 rollouts are the one large-batch, compute-bound part of a solve, and these
    CPUs (AMX, AVX512-BF16) run them 1.8x faster in bfloat16. On the shipped Push-T model both precisions pick the
    same candidate (20 of 20 states, bench/refine_precision.py), and Push-T T=25 success is unchanged within a seed's
    spread (38 and 39 of 50), with 9-13 % less planning time. Off by default: a CPU without bfloat16 units emulates
    it, more slowly. The collocation's gradients stay float32: at batches of 1-25 bfloat16 is no faster here, and
    rho = 1e4 would magnify its rounding in the constraints."""
    refine_topk: int = 1
    """k: the refined head is the mean of the k lowest-cost candidates' heads; 1: the lowest-cost candidate itself
    (the paper). The lowest of C noisy model costs is partly the candidate whose noise the model misjudges most in
    its favour; the mean of the best k keeps the direction they share and averages their noise away."""
    refine_topk_rule: str = "mean"
    """How the k best heads make the executed one (refine_topk > 1): "mean", their average, or "medoid", the one of
    them nearest all the others (least summed squared distance), a candidate the model has rolled out itself.
    Push-T, compiled tuned preset with refine_topk = 10: T=25 361/450 over nine seeds against 338/450, but the
    six seeds run to check the first three found 241/300 against 235/300 (paired p = 0.56); T=50 35/50 against
    36/50, MB-5 37/50 against 36/50, MB-10 34/50 against 33/50 (results/eval/COMMANDS.md, session 21). Not told
    apart from the paper's single best, which the presets keep."""
    refine_carry: str = "none"
    """What the refinement keeps of the last MPC step's refined actions (shifted by the step executed since).
    The solve warm-starts from A*, not from the refined plan, so by default ("none") each step's refinement draws a
    fresh plan around the new A*. "candidate": the carried plan is ranked as one more candidate (index C), so a
    refined plan that still looks best in the model is kept rather than redrawn. "centre": also draw the C - 1
    perturbations around it instead of around A* (A* stays candidate 0), a sampling distribution warm-started
    across MPC steps. Push-T T=25, compiled preset, all 50 tasks: "candidate" 187/250 over five seeds against
    179/250 (paired p = 0.36), "centre" 264/350 over seven against 255/350 (p = 0.42); neither is told apart from "none"
    (results/eval/COMMANDS.md, session 21)."""
    refine_ensemble: tuple[str, ...] = ()
    """Further world models that also roll the refinement's candidates out: checkpoint paths, or the names of
    shipped ones (gvpwm_ros/checkpoints/<name>.pt, e.g. "pusht_wm_v4_blur"). Each must share the planner's frozen
    encoder and normalisation (the same latent space, goal and history), and costs every candidate as the planner's
    model does; refine_ensemble_rule combines the costs. The point: the lowest cost of C noisy candidates in one
    model is partly that model's error in the candidate's favour, and models trained apart err apart. Only the
    refinement uses them (the collocation keeps one model). Empty: the planner's model alone (the paper).
    Push-T T=25, the shipped default with pusht_wm_v4_blur and pusht_wm_h256 (one encoder), scored in the simulator
    at 100 end states (bench/refine_candidates.py --ensemble): the mean cost's pick would succeed in 66, the max's
    in 61, the default's own in 63; planning takes twice as long (8.0 against 4.0 s per episode). Not adopted
    (results/eval/COMMANDS.md, session 22)."""
    refine_ensemble_rule: str = "max"
    """How the planner's and the refine_ensemble models' costs rank a candidate: "max", the worst of them (a
    candidate must look good to every model), or "mean"."""
    commit_final: bool = False
    """Stop re-planning once the refinement's rollouts reach the end (remaining steps <= refine_horizon, where it
    ranks by the goal): the pick of that MPC step runs open loop to the end. Needs refine_horizon. Push-T T=25,
    compiled preset: 88/150 over three seeds against 103/150 (paired p = 0.028), so re-planning in the last steps
    helps more than it hurts, although half the failures lose the block there (bench/deviation_by_step.py)."""

    # Ablation switches (Appendix B).
    video_init: bool = True
    """Initialise Z's visual part from the video latents; off: a static prior at the current latent plus noise
    ("random latent state initialization")."""
    random_init_std: float = 0.1
    """Std of the Gaussian noise added to the static prior when video_init is off (0: deterministic copy)."""
    video_loss: bool = True
    """Include lambda_v * L_vid in the objective (off: lambda_v = 0)."""
    collocation: bool = True
    """Z is a decision variable; off: Z's visual part is fixed to the video latents and only the actions (and the
    proprio part, which no video shows) are optimised ("No Collocation")."""
    action_param: str = "tanh"
    """Bounded actions: "tanh" (a = mid + half * tanh(u), smooth) or "clip" (projected gradient: clip after each
    step, "Projected SGD")."""
    action_limit: float | None = None
    """Narrower action bounds: raw env actions within [-action_limit, action_limit] per dimension (Push-T: the PD
    target moves at most 100 * action_limit units per env step); None: the world model's data bounds. The expert
    pushes of the Push-T task sets stay within 0.45."""
    mpc: bool = True
    """Receding-horizon re-planning at every step; off: solve once at step 0, then execute the stored actions."""
    alignment: str = "cosine"
    """L_vid: "cosine" (||phi(z) - phi(z_vid)||^2 with phi(z) = z / ||z||: scale invariant) or "mse" (the mean
    squared error over the visual entries)."""
    robust_scale: float | None = None
    """s: a robust video loss (MSE alignment only). Each latent entry's squared error e to its video target (a
    keypoint's x or y, in [-1, 1] image coordinates) enters L_vid as s * log(1 + e / s) instead of e (Cauchy): the
    same near the video, while an entry the dynamics keep far from it (an agent drawn through the block, a
    teleported agent) pulls with a force that falls off as 1 / distance past sqrt(s). So a plan's infeasible parts
    stop dragging the solve while its feasible parts still guide it. None: the plain MSE. s = 0.006 puts the knee
    at about 20 Push-T units (sqrt(s) = 0.078 of the [-1, 1] range)."""

    align_proprio: bool = False
    """Also compare the latent's proprio position (Push-T: the agent; Wall: the dot) in L_vid and L_goal, read from
    the video frames and the goal image by the world model's proprio readout (a linear map fitted on the training
    observations). DINO-WM's goal objective is visual + proprio; with keypoint latents the agent is one or two of
    16 keypoints, so the visual MSE alone lets the agent stray ~50 units from the video's path (measured)."""
    seed: int = 0
    """Seeds the refinement noise and the random initialisation; re-applied at every reset (deterministic tasks)."""
    compile: bool = False
    """Run the solver's L_rho gradient through torch.compile (planning.gvpwm.CompiledGradient): the same function,
    fused into a few C++ kernels. At the shipped Push-T size, one thread: a solver step 2.2x faster at 25 remaining
    steps, 2.4x at 13, 3.3x at 1 (bench/planner_speed.py --compile); a tuned T=25 episode plans in 0.6 of the eager
    time. It needs a C++ compiler and
    compiles when the planner is built (25-40 s the first time, about 6 s from PyTorch's on-disk cache); where
    compiling fails, the planner logs why and keeps the eager gradient. Off in this dataclass (the eager solver
    starts at once and runs anywhere), on in the tuned preset since session 29. The rounding differs (gradients
    agree to ~1e-5 relative), and the solve amplifies rounding as it does any 1e-7 change of its input, so single
    episodes differ as they do between two CPUs.
    Over many episodes it also solves more: Push-T T=25, tuned preset, planner seeds 0 to 12, 580/650 compiled
    against 546/650 eager (paired p = 0.004). Both gradients are float32-accurate (within 1e-5 of a float64
    reference, bench/gradient_agreement.py), so why is not known; --set compile=false (eval) or planner_overrides
    {"compile": false} (planner_node) turns it off."""

    def __post_init__(self) -> None:
        for name in ("compile", "commit_final"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"GVPWMConfig.{name} must be True or False, got {getattr(self, name)!r}")
        _check_non_negative(self, "lambda_v", "lambda_g", "lambda_r", "random_init_std")
        _check_positive(self, "I_alm", "O_alm", "rho_0", "lr", "K", "C", "sigma2", "refine_topk")
        if self.refine_horizon is not None and not (isinstance(self.refine_horizon, int) and self.refine_horizon > 0):
            raise ValueError(f"GVPWMConfig.refine_horizon must be a positive int or None, got {self.refine_horizon!r}")
        _check_action_limit(self)
        if self.commit_final and (self.refine_horizon is None or not self.refine):
            raise ValueError("GVPWMConfig.commit_final needs the refinement with a refine_horizon (it commits to "
                             "the pick of the first MPC step whose rollouts reach the goal)")
        for name in ("I_alm", "O_alm", "K", "C", "refine_topk"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"GVPWMConfig.{name} must be an int, got {getattr(self, name)!r}")
        if self.refine_topk > self.C:
            raise ValueError(f"GVPWMConfig.refine_topk = {self.refine_topk} exceeds the C = {self.C} candidates")
        if not self.gamma >= 1.0:
            raise ValueError(f"GVPWMConfig.gamma must be >= 1 (a growing penalty), got {self.gamma!r}")
        if not self.rho_max >= self.rho_0:
            raise ValueError(f"GVPWMConfig.rho_max must be >= rho_0 = {self.rho_0}, got {self.rho_max!r}")
        if len(self.adam_betas) != 2 or not all(0.0 <= b < 1.0 for b in self.adam_betas):
            raise ValueError(f"GVPWMConfig.adam_betas must be two numbers in [0, 1), got {self.adam_betas!r}")
        _check_choice(self, "action_param", ACTION_PARAMS)
        _check_choice(self, "refine_cost", REFINE_COSTS)
        _check_choice(self, "refine_precision", PRECISIONS)
        _check_choice(self, "refine_carry", REFINE_CARRY)
        _check_choice(self, "refine_topk_rule", TOPK_RULES)
        _check_choice(self, "refine_ensemble_rule", ENSEMBLE_RULES)
        if not isinstance(self.refine_probe, str):
            raise ValueError(f"GVPWMConfig.refine_probe must be a path or a shipped name, got {self.refine_probe!r}")
        if not (isinstance(self.refine_ensemble, (list, tuple))
                and all(isinstance(x, str) and x for x in self.refine_ensemble)):
            raise ValueError("GVPWMConfig.refine_ensemble must be a list of checkpoint paths or shipped names, got "
                             f"{self.refine_ensemble!r}")
        self.refine_ensemble = tuple(self.refine_ensemble)  # a JSON list from --set or a ROS parameter
        _check_choice(self, "alignment", ALIGNMENTS)
        if self.robust_scale is not None:
            if not (isinstance(self.robust_scale, (int, float)) and self.robust_scale > 0):
                raise ValueError(f"GVPWMConfig.robust_scale must be > 0 or None, got {self.robust_scale!r}")
            if self.alignment != "mse":
                raise ValueError("GVPWMConfig.robust_scale applies to alignment='mse' only (the cosine loss "
                                 f"compares unit vectors), got alignment={self.alignment!r}")

    @property
    def uses_video(self) -> bool:
        """Whether the planner needs a video plan (any of initialisation, loss or fixed waypoints uses it)."""
        return self.video_init or (self.video_loss and self.lambda_v > 0) or not self.collocation


ABLATIONS: dict[str, dict] = {
    "no_video_guidance": {"video_init": False, "video_loss": False},
    "no_video_init": {"video_init": False},
    "no_video_loss": {"video_loss": False},
    "no_collocation": {"collocation": False},
    "projected_sgd": {"action_param": "clip"},
    "open_loop": {"mpc": False},
    "no_refinement": {"refine": False},
    "mse_alignment": {"alignment": "mse"},
}
"""Appendix B's ablations (Table ablation) as overrides of a GVPWMConfig: `with_ablation(cfg, name)`."""


def with_ablation(config: GVPWMConfig, name: str) -> GVPWMConfig:
    """A copy of `config` with ablation `name` (a key of ABLATIONS) applied."""
    if name not in ABLATIONS:
        raise ValueError(f"unknown ablation {name!r}: expected one of {', '.join(ABLATIONS)}")
    return dataclasses.replace(config, **ABLATIONS[name])


def paper_config(env: str, horizon: int) -> GVPWMConfig:
    """The paper's configuration for a setting (Appendix C): Push-T T=25 defaults; Push-T T >= 50: lambda_r = 0.1;
    Wall T <= 25: gamma = 1.5, longer Wall horizons as Push-T. Horizons between the paper's use the same rule."""
    if env not in ("pusht", "wall"):
        raise ValueError(f"env must be 'pusht' or 'wall', got {env!r}")
    if not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be a positive int, got {horizon!r}")
    if env == "pusht":
        return GVPWMConfig(lambda_r=0.1) if horizon >= 50 else GVPWMConfig()
    return GVPWMConfig(gamma=1.5) if horizon <= 25 else GVPWMConfig()


def tuned_config(env: str, horizon: int) -> GVPWMConfig:
    """Settings tuned for the shipped keypoint world models, measured on the first 20 T=25 tasks of each env with the
    oracle video (results/eval/COMMANDS.md has every run). Both envs depart from the paper in three ways:
    - MSE video alignment: the keypoint latent is coordinates in [-1, 1], so the cosine loss's scale invariance
      compares directions from the image centre, which says little (paper settings: 0/20; MSE: 4/20).
    - lambda_v = 1000: the video plan is followed closely and the world model supplies the actions that realise
      it (the dynamics stay hard constraints). Our model is twice as wrong off the expert's distribution as on it,
      and a planner that weighs the terminal goal strongly goes there and exploits it. At this budget lambda_v
      10: 3/20, 30: 6/20, 100: 9/20, 300: 11/20, 1000: 16/20, 3000: 14/20. A video that breaks physics is
      followed only as far as the dynamics allow, so weigh it less where plans are poor (Table 3 measures it).
    - I_alm = O_alm = 10 with gamma = 2.8 (rho reaches rho_max = 1e4 after 9 outer steps, as the paper's 1.9 does
      after 15 of 25): 100 Adam steps per MPC step instead of 625, about 20 s per episode instead of 100, with no
      loss of success (lambda_v 30: 6/20 with either budget).
    Wall, first 20 T=25 tasks: the paper's settings 17/20 in 142 s per episode; the paper's with 100 Adam steps
    14/20; these settings 20/20 in 24 s. lambda_r stays the paper's per setting.
    Push-T also ranks the refinement's candidates over refine_horizon = 5 model steps, against the solve's own
    latent plan z*_{t+5}, instead of by the terminal goal cost of a rollout over the whole remaining horizon: the
    Push-T model's block error grows to ~18 units over 25 open-loop steps, and the best-looking of 500 long
    rollouts is the one that exploits it. All 50 tasks: T=25 32/50 (34/50 with seed 1) in 10 s per episode,
    against 31/50 in 25 s; T=50 27/50 in 25 s, against 17/50 in 75 s. A planner seed alone moves a 50-task
    Push-T count by about 3, so at T=25 the gain is the time. Wall's model holds up over the whole horizon (50/50
    at T = 25 and 50 with the whole-horizon ranking), so Wall keeps the paper's refinement.
    These Push-T figures are on world model v2 (checkpoints/pusht_wm_v2.pt), on which the preset was fitted. With
    the same preset, v3 (a predictor trained on the planner's own rollouts as well) gives T=25 39/50 (seed 1:
    37/50), v4 (v3's recipe on 6,000 episodes, pusht_wm_v4.pt) 39, 41 and 40 of 50 on three planner seeds and T=50
    33/50, the default of sessions 14 to 18 (v4 with its encoder distilled for motion blur, pusht_wm_v4_blur.pt) 40
    and 40, T=50 31/50, the default of sessions 19 to 25 (that encoder with a width-256 predictor) 38, 38 and 33,
    T=50 34, 36 and 33 of 50, session 26's (that predictor fine-tuned on refinement branches) 43, 40 and 41, and
    the default since session 27 (the weight average of three such fine-tunes) 0.84 over thirteen seeds eager and
    0.89 over eighteen compiled (798/900), T=50 42/50. Averages with a fourth or fifth fine-tune were level
    (session 28).
    Since session 29 the preset also compiles the solver's gradient (compile = True; the eager runs are kept,
    tagged eager): Push-T T=25 plans in 0.6 of the eager time and solves more (580 against 546 of 650 over planner
    seeds 0 to 12, paired p = 0.004), 1013/1150 = 0.88 over 23 seeds; Wall 50/50 at T=25 and 50 either way."""
    config = paper_config(env, horizon)
    config = dataclasses.replace(config, alignment="mse", lambda_v=1000.0, I_alm=10, O_alm=10, gamma=2.8, compile=True)
    if env == "pusht":
        config = dataclasses.replace(config, refine_horizon=5)
    return config


PRESETS = {"paper": paper_config, "tuned": tuned_config}
"""Named GVP-WM configurations per (env, horizon): the paper's (Appendix C) and ours for the shipped world models."""


def check_preset(preset: str) -> None:
    """ValueError naming the choices unless `preset` is a key of PRESETS."""
    if preset not in PRESETS:
        raise ValueError(f"unknown GVP-WM preset {preset!r}: expected one of {', '.join(PRESETS)}")


def preset_config(preset: str, env: str, horizon: int) -> GVPWMConfig:
    """The GVP-WM configuration of a named preset (a key of PRESETS) for a setting."""
    check_preset(preset)
    return PRESETS[preset](env, horizon)


@dataclass
class CEMConfig:
    """MPC-CEM on the world model, after DINO-WM: Gaussian over normalised action chunks, refit to the top-k."""

    samples: int = 300
    """Candidate action sequences per iteration (DINO-WM: 300)."""
    topk: int = 30
    """Elites the mean and std are refit to (DINO-WM: 30)."""
    iterations: int = 30
    """CEM iterations per MPC step (DINO-WM: 30 for Push-T, 10 for Wall)."""
    horizon: int | None = 5
    """Planning horizon in model steps, capped at the remaining T - t (DINO-WM: 5); None: always the remaining T - t."""
    init_std: float = 1.0
    """Initial std of the sampling Gaussian in normalised action units, reset at every MPC step (DINO-WM: 1)."""
    K: int = 1
    """Model steps executed per MPC step."""
    action_limit: float | None = None
    """Raw action bound per dimension, as GVPWMConfig.action_limit; None: the world model's data bounds."""
    precision: str = "float32"
    """Matmul precision of the sample rollouts, as GVPWMConfig.refine_precision: "float32" or "bfloat16"."""
    seed: int = 0
    """Seeds the sampling; re-applied at every reset."""

    def __post_init__(self) -> None:
        _check_positive(self, "samples", "topk", "iterations", "init_std", "K")
        _check_action_limit(self)
        _check_choice(self, "precision", PRECISIONS)
        if not 2 <= self.topk <= self.samples:
            raise ValueError(f"CEMConfig.topk must be in [2, samples = {self.samples}] (the std of one elite is "
                             f"undefined), got {self.topk}")
        if self.horizon is not None and not self.horizon >= 1:
            raise ValueError(f"CEMConfig.horizon must be >= 1 or None, got {self.horizon!r}")


@dataclass
class GDConfig:
    """MPC-GD: gradient descent on the action sequence through world-model rollouts (shooting), after DINO-WM."""

    steps: int = 100
    """Gradient steps per MPC step. DINO-WM used 1000; 100 keeps a T=25 episode affordable on 2 CPU cores (each step
    back-propagates through a whole rollout) and, with Adam, is where the toy and Push-T losses flatten out."""
    lr: float = 0.1
    """Learning rate on the tanh pre-activations u. DINO-WM used lr 1 (plain gradient steps on unbounded normalised
    actions); Adam's steps are about lr per coordinate whatever the gradient's scale, so 0.1 (a tenth of tanh's
    linear range) is the comparable choice. With optimizer="sgd", DINO-WM's lr 1 is the reference."""
    optimizer: str = "adam"
    """"adam" (default: robust to the gradient's scale, which shrinks or explodes through long rollouts) or "sgd"
    (plain gradient descent, as DINO-WM)."""
    horizon: int | None = 5
    """Planning horizon in model steps, capped at the remaining T - t (DINO-WM: 5); None: always the remaining T - t."""
    K: int = 1
    """Model steps executed per MPC step."""
    action_limit: float | None = None
    """Raw action bound per dimension, as GVPWMConfig.action_limit; None: the world model's data bounds."""

    def __post_init__(self) -> None:
        _check_positive(self, "steps", "lr", "K")
        _check_action_limit(self)
        _check_choice(self, "optimizer", GD_OPTIMIZERS)
        if self.horizon is not None and not self.horizon >= 1:
            raise ValueError(f"GDConfig.horizon must be >= 1 or None, got {self.horizon!r}")
