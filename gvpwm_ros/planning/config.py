"""Planner configurations: GVP-WM (the paper's names and Push-T defaults), its ablations, and the CEM / GD baselines.

GVPWMConfig follows the paper's Appendix C ("Configuration") and the switches of Appendix B (ablations);
CEMConfig and GDConfig follow DINO-WM's planners (docs/reference-setups.md). Every field is validated
in __post_init__, which raises ValueError naming the bad value.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

ACTION_PARAMS = ("tanh", "clip")
ALIGNMENTS = ("cosine", "mse")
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
    """lambda_v: weight of the video alignment loss L_vid, summed over the frames tau = t+1 .. T-1 that the video
    plan guides."""
    lambda_g: float = 10.0
    """lambda_g: weight of the terminal goal loss L_goal = MSE(z_T, z_g), z_g = E(o_g) the goal image's latent. It
    compares the visual part only (a goal image has no proprioception)."""
    lambda_r: float = 0.05
    """lambda_r: weight of the action regulariser L_act = sum_tau ||a_tau||^2 over the planned actions
    a_t .. a_{T-1}, in the world model's normalised action units."""

    # Augmented Lagrangian (Eq. auglag) and its primal solver.
    I_alm: int = 25
    """I_ALM: inner (primal) iterations per outer iteration: Adam steps on the decision variables (Z, A) at fixed
    multipliers lambda and penalty rho."""
    O_alm: int = 25
    """O_ALM: outer (dual) iterations per MPC step; each ends with the dual update lambda += rho * c and the
    penalty update rho = min(gamma * rho, rho_max)."""
    rho_0: float = 1.0
    """rho_0: initial penalty weight on the dynamics violations c_tau in L_rho. rho and the multipliers lambda
    (to 0) are reset at every MPC step."""
    gamma: float = 1.9
    """gamma: geometric growth of the penalty per outer iteration, rho = min(gamma * rho, rho_max); must be >= 1
    (1 keeps rho at rho_0)."""
    rho_max: float = 1e4
    """rho_max: cap on the penalty rho (not given in the paper). rho_0 = 1 and gamma = 1.9 reach it after 15 of the
    25 outer iterations; the last ones then rely on the multipliers lambda rather than on a stiffer penalty."""
    lr: float = 0.03
    """eta: Adam's learning rate on (Z, A). The paper tuned eta in {0.01, 0.05, 0.1, 0.5, 1.0} without reporting
    the pick; 0.03 suits latents and actions of order 1, like the keypoint latents in [-1, 1]."""

    # Execution (Sec. 3.4).
    K: int = 1
    """K: model steps executed per MPC step before the next solve (receding horizon); the next solve starts from
    the last solution with the executed steps dropped."""
    refine: bool = True
    """Sampling refinement: execute the best of C perturbations of the solved actions A* (A* included), ranked by
    their open-loop rollouts in the world model."""
    C: int = 500
    """C: refinement candidates per MPC step: A* itself (candidate 0) and C - 1 draws of N(A*, sigma^2 I),
    clipped to the action bounds."""
    sigma2: float = 0.3
    """sigma^2: variance of the refinement noise N(A*, sigma^2 I), in the world model's normalised action units
    (per entry of an action chunk)."""
    refine_horizon: int | None = None
    """h: model steps the refinement rolls each candidate out; None: the whole remaining horizon, ranked by the
    terminal goal cost (the paper). A shorter h perturbs only the first h actions and ranks the candidates by how
    close their state after h steps comes to the solve's own latent plan z*_{t+h}."""

    # Ablation switches (Appendix B).
    video_init: bool = True
    """Initialise Z's visual part from the video latents; off: a static prior at the current latent plus noise
    ("random latent state initialization")."""
    random_init_std: float = 0.1
    """Std of the Gaussian noise added to the static prior of Z's visual part when video_init is off (0: a
    deterministic copy of the current latent)."""
    video_loss: bool = True
    """Include lambda_v * L_vid in the objective; off ("No Video Loss"): as if lambda_v = 0, the video still
    initialising Z unless video_init is off too."""
    collocation: bool = True
    """Z is a decision variable; off: Z's visual part is fixed to the video latents and only the actions (and the
    proprio part, which no video shows) are optimised ("No Collocation")."""
    action_param: str = "tanh"
    """How the actions are kept in bounds: "tanh" (a = mid + half * tanh(u), smooth) or "clip" (a projected
    gradient step: clip after each step, "Projected SGD")."""
    action_limit: float | None = None
    """Narrower action bounds: raw env actions within [-action_limit, action_limit] per dimension (Push-T: the PD
    target moves at most 100 * action_limit units per env step); None: the world model's data bounds."""
    mpc: bool = True
    """Receding-horizon re-planning (MPC) every K model steps; off ("open loop"): solve once at step 0, then
    execute the stored actions."""
    alignment: str = "cosine"
    """L_vid: "cosine" (||phi(z) - phi(z_vid)||^2 with phi(z) = z / ||z||, scale invariant, the paper's) or "mse"
    (the mean squared error over the visual entries)."""

    seed: int = 0
    """Seed of the planner's random generator (the refinement noise and the random initialisation), re-applied
    at every reset: a task's run is deterministic."""
    compile: bool = False
    """Run the solver's L_rho gradient as torch.compile of torch.func.grad of the reference L_rho
    (planning.gvpwm.LagrangianGradient, otherwise run eagerly): the same function, faster. It compiles when the planner is built (needs a
    C++ compiler; where compiling fails, the planner logs why and uses the eager gradient). The rounding differs
    slightly, so single episodes differ as they do between two CPUs."""

    def __post_init__(self) -> None:
        if not isinstance(self.compile, bool):
            raise ValueError(f"GVPWMConfig.compile must be True or False, got {self.compile!r}")
        _check_non_negative(self, "lambda_v", "lambda_g", "lambda_r", "random_init_std")
        _check_positive(self, "I_alm", "O_alm", "rho_0", "lr", "K", "C", "sigma2")
        if self.refine_horizon is not None and not (isinstance(self.refine_horizon, int) and self.refine_horizon > 0):
            raise ValueError(f"GVPWMConfig.refine_horizon must be a positive int or None, got {self.refine_horizon!r}")
        _check_action_limit(self)
        for name in ("I_alm", "O_alm", "K", "C"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"GVPWMConfig.{name} must be an int, got {getattr(self, name)!r}")
        if not self.gamma >= 1.0:
            raise ValueError(f"GVPWMConfig.gamma must be >= 1 (a growing penalty), got {self.gamma!r}")
        if not self.rho_max >= self.rho_0:
            raise ValueError(f"GVPWMConfig.rho_max must be >= rho_0 = {self.rho_0}, got {self.rho_max!r}")
        _check_choice(self, "action_param", ACTION_PARAMS)
        _check_choice(self, "alignment", ALIGNMENTS)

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
    """Settings tuned for the shipped keypoint world models, chosen on the validation task sets
    (gvpwm_ros/tasksets/val); details are in docs/findings.md. What they change from the paper's configuration:
    MSE video alignment: the keypoint latents are image coordinates in [-1, 1], where the cosine loss's scale
    invariance compares little more than directions from the image centre. lambda_v = 1000: the plan is followed
    closely and the world model supplies the actions that realise it, the dynamics staying hard constraints.
    I_alm = O_alm = 10 with gamma = 2.8: rho still reaches rho_max within the solve, as the paper's schedule does,
    with 100 Adam steps per MPC step instead of 625. compile = True: the compiled L_rho gradient. On Push-T the
    refinement also ranks its candidates over refine_horizon = 5 model steps against the solve's own latent plan
    z*_{t+5}, since the Push-T model's open-loop error grows with the rollout length; Wall keeps the paper's
    refinement. lambda_r stays the paper's per setting."""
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
    seed: int = 0
    """Seeds the sampling; re-applied at every reset."""

    def __post_init__(self) -> None:
        _check_positive(self, "samples", "topk", "iterations", "init_std", "K")
        _check_action_limit(self)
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
