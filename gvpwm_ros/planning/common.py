"""What GVP-WM, CEM and GD share: tensors from the world model, the observed history, rollouts and the goal cost.

All three plan in the world model's normalised action-chunk space from the real history window (the last H latents
and H - 1 executed actions), and score a plan by the terminal goal cost MSE(z_T[:visual_dim], z_g).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

from gvpwm_ros.planning.base import History, PlanningProblem
from gvpwm_ros.world_model.base import LatentWorldModel


def device_and_dtype(world_model: LatentWorldModel) -> tuple[torch.device, torch.dtype]:
    """Where the world model lives: its first parameter (or buffer) if it is an nn.Module, else CPU float32."""
    if isinstance(world_model, nn.Module):
        for tensor in (*world_model.parameters(), *world_model.buffers()):
            if tensor.is_floating_point():
                return tensor.device, tensor.dtype
    return torch.device("cpu"), torch.float32


def action_bounds(world_model: LatentWorldModel, device, dtype,
                  limit: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(action_dim,) lower and upper bounds of the normalised actions, checked to be a non-empty box.

    The world model's bounds come from its training data (1st-99th percentiles). `limit` narrows them to raw env
    actions within [-limit, limit] per dimension: a planner free to use the data's extremes drives the model
    where its training data is thin (on Push-T the planner's largest actions were twice the expert's largest)."""
    low = torch.as_tensor(world_model.action_low, device=device, dtype=dtype).reshape(-1)
    high = torch.as_tensor(world_model.action_high, device=device, dtype=dtype).reshape(-1)
    if limit is not None:  # > 0, checked by the planner configs
        k = world_model.frameskip
        env_dim = low.numel() // k
        raw = torch.full((k, env_dim), float(limit))
        lim_hi = world_model.normalize_actions(raw).to(device=device, dtype=dtype).reshape(-1)
        lim_lo = world_model.normalize_actions(-raw).to(device=device, dtype=dtype).reshape(-1)
        low, high = torch.maximum(low, lim_lo), torch.minimum(high, lim_hi)
    if low.shape != (world_model.action_dim,) or high.shape != low.shape or not bool((low < high).all()):
        raise ValueError(f"world model action bounds must be (action_dim,) with low < high, got {low} and {high}")
    return low, high


def squash(u: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """Smooth bounds: a = mid + half * tanh(u), so u = 0 is the middle of [low, high] and a never leaves it."""
    return torch.addcmul((high + low) / 2, (high - low) / 2, torch.tanh(u))


def goal_cost(z_visual: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
    """L_goal: MSE over the visual entries, (..., visual_dim) against (visual_dim,) -> (...)."""
    return (z_visual - z_goal).pow(2).mean(-1)


def check_frames(frames: np.ndarray, what: str) -> None:
    """Frames must be a non-empty (N, R, R, 3) uint8 array; NaN/inf or floats are refused with a clear message."""
    if not isinstance(frames, np.ndarray):
        raise ValueError(f"{what} must be a numpy array, got {type(frames).__name__}")
    if frames.size == 0:
        raise ValueError(f"{what} is empty (shape {frames.shape})")
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[1] != frames.shape[2]:
        raise ValueError(f"{what} must be (N, R, R, 3) frames, got shape {frames.shape}")
    if np.issubdtype(frames.dtype, np.floating) and not np.isfinite(frames).all():
        raise ValueError(f"{what} contains NaN or inf values")
    if frames.dtype != np.uint8:
        raise ValueError(f"{what} must be uint8 frames, got dtype {frames.dtype}")


def check_problem(problem: PlanningProblem, needs_video: bool) -> None:
    """Horizon, goal image and (if the planner uses it) the video plan of T + 1 frames."""
    if not isinstance(problem.horizon, (int, np.integer)) or problem.horizon < 1:
        raise ValueError(f"problem.horizon must be a positive int, got {problem.horizon!r}")
    check_frames(np.asarray(problem.goal_image)[None], "problem.goal_image")
    if not needs_video:
        return
    if problem.video_plan is None:
        raise ValueError("this planner configuration needs problem.video_plan (T + 1 frames), got None")
    check_frames(problem.video_plan, "problem.video_plan")
    if len(problem.video_plan) != problem.horizon + 1:
        raise ValueError(f"problem.video_plan must have T + 1 = {problem.horizon + 1} frames (start to goal, one per "
                         f"model step), got {len(problem.video_plan)}")


def check_step(step: int, horizon: int | None) -> None:
    if horizon is None:
        raise ValueError("plan() called before reset(problem)")
    if not 0 <= step < horizon:
        raise ValueError(f"step must be in [0, T) = [0, {horizon}), got {step}")


@torch.no_grad()
def encode_frames(world_model: LatentWorldModel, frames: np.ndarray, device, dtype) -> torch.Tensor:
    """(N, R, R, 3) uint8 images -> (N, visual_dim) visual latents (goals and video plans carry no proprio)."""
    pixels = torch.from_numpy(np.ascontiguousarray(frames)).to(device)
    return world_model.encode(pixels).to(dtype)[:, : world_model.visual_dim]


@torch.no_grad()
def encode_history(world_model: LatentWorldModel, history: History, device, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """The real window the predictor conditions on: (H, latent_dim) z_{t-H+1..t} and (H-1, action_dim) a_{t-H+1..t-1}.

    With fewer than H frames (the first steps of an episode), the oldest frame is repeated and the missing actions
    are zeros in normalised space (the data's mean action, close to standing still): "the agent waited there".
    """
    H = world_model.history
    pixels, proprio = history.pixels[-H:], history.proprio[-H:]
    p = torch.from_numpy(np.ascontiguousarray(pixels)).to(device)
    has_proprio = world_model.latent_dim > world_model.visual_dim
    q = torch.as_tensor(np.asarray(proprio), device=device, dtype=dtype) if has_proprio else None
    z = world_model.encode(p, q).to(dtype)  # (h, latent_dim), h <= H
    z_hist = torch.cat([z[:1].expand(H - len(z), -1), z])
    a_hist = torch.zeros(H - 1, world_model.action_dim, device=device, dtype=dtype)
    n_act = min(len(history.actions), H - 1)
    if n_act > 0:
        raw = torch.as_tensor(np.asarray(history.actions[-n_act:]), device=device, dtype=dtype)
        a_hist[H - 1 - n_act :] = world_model.normalize_actions(raw).to(dtype)
    return z_hist, a_hist


class Adam:
    """Adam (Kingma & Ba) on one flat leaf tensor, in place: the same update as torch.optim.Adam (tests check it).

    GVP-WM takes ~15,000 of these per episode; torch.optim.Adam's Python bookkeeping costs ~0.3 ms a step on these
    CPUs, about 10% of a whole inner step with a realistic predictor, against ~20 us for these four tensor ops.
    """

    def __init__(self, x: torch.Tensor, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.x, self.lr, (self.beta1, self.beta2), self.eps = x, lr, betas, eps
        self.m, self.v, self.k = torch.zeros_like(x), torch.zeros_like(x), 0  # moments, step count

    @torch.no_grad()
    def step(self, grad: torch.Tensor) -> None:
        self.k += 1
        self.m.lerp_(grad, 1 - self.beta1)
        self.v.mul_(self.beta2).addcmul_(grad, grad, value=1 - self.beta2)
        denom = (self.v / (1 - self.beta2**self.k)).sqrt_().add_(self.eps)
        self.x.addcdiv_(self.m, denom, value=-self.lr / (1 - self.beta1**self.k))


def rollout(world_model: LatentWorldModel, z_hist: torch.Tensor, a_hist: torch.Tensor,
            actions: torch.Tensor) -> torch.Tensor:
    """Open-loop rollout of B action sequences from the real history: one batched predict call per model step.

    z_hist (H, D), a_hist (H-1, A), actions (B, n, A) -> (B, n, D) latents z_{t+1..t+n}, in z_hist's dtype.
    Differentiable (GD uses it with gradients; CEM and the refinement call it under no_grad).
    """
    B, n, _ = actions.shape
    H = world_model.history
    a_all = torch.cat([a_hist.expand(B, -1, -1), actions], dim=1)  # (B, H-1+n, A)
    zs = list(z_hist.expand(B, -1, -1).unbind(1))  # H tensors (B, D)
    for k in range(n):
        nxt = world_model.predict(torch.stack(zs[-H:], dim=1), a_all[:, k : k + H])
        zs.append(nxt.to(z_hist.dtype))
    return torch.stack(zs[H:], dim=1)
