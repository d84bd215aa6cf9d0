"""Planner speed on CPU with a world model of realistic size and random weights.

The stand-in world model mirrors gvpwm_ros/world_model/predictor.py (residual MLP over H = 3 frames of a 36-d latent:
32 visual + 4 proprio, 10-d action chunks, hidden 512) with a trivial encoder, so the numbers measure the planners,
not the weights. Reports, for torch threads 1 and 2:
  - GVP-WM's inner step (one ALM primal step: L_rho gradient and Adam, the dual updates amortised) at n = 25, 13
    and 1 remaining steps, next to the predictor's own forward + input gradient at that batch (what no planner can
    avoid);
  - a whole Push-T T = 25 episode for GVP-WM (25 MPC steps, shrinking remaining horizon, refinement on), CEM
    (DINO-WM's 300 / 30 / 30, horizon 5) and GD (GDConfig defaults);
and writes them to results/bench/planner_speed.json.

    .venv/bin/python bench/planner_speed.py            # everything (a few minutes on 2 cores)
    .venv/bin/python bench/planner_speed.py --quick    # 5 of the 25 MPC steps per episode, extrapolated
    .venv/bin/python bench/planner_speed.py --compile  # GVP-WM with GVPWMConfig.compile (torch.compile)

Load averages before and after each block go into the file: on a shared machine the numbers are upper bounds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from gvpwm_ros.planning import CEMConfig, CEMPlanner, GDConfig, GDPlanner, GVPWMConfig, GVPWMPlanner, History
from gvpwm_ros.planning import PlanningProblem
from gvpwm_ros.planning.common import rollout

RES, T = 64, 25


class StandInWorldModel(nn.Module):
    """LatentWorldModel with the predictor's size and shape and random weights."""

    def __init__(self, visual_dim=32, proprio_dim=4, frameskip=5, history=3, hidden=512, layers=3, seed=0):
        super().__init__()
        torch.manual_seed(seed)
        self.history, self.frameskip, self.action_dim = history, frameskip, 2 * frameskip
        self.visual_dim, self.latent_dim = visual_dim, visual_dim + proprio_dim
        self.register_buffer("action_low", -3.0 * torch.ones(self.action_dim))
        self.register_buffer("action_high", 3.0 * torch.ones(self.action_dim))
        self.pool = nn.Linear(3 * 8 * 8, visual_dim)  # encoder stand-in: 8x8 average pool + linear
        d_in = history * (self.latent_dim + self.action_dim)
        self.inp = nn.Linear(d_in, hidden)
        self.blocks = nn.ModuleList(nn.ModuleDict(
            {"norm": nn.LayerNorm(hidden), "fc1": nn.Linear(hidden, hidden), "fc2": nn.Linear(hidden, hidden)})
            for _ in range(layers))
        self.norm, self.out = nn.LayerNorm(hidden), nn.Linear(hidden, self.latent_dim)

    def encode(self, pixels, proprio=None):
        x = pixels.float().div(255).permute(0, 3, 1, 2)
        x = nn.functional.adaptive_avg_pool2d(x, 8).flatten(1)
        z = torch.tanh(self.pool(x))
        return z if proprio is None else torch.cat([z, proprio.float()], dim=-1)

    def predict(self, z_hist, a_hist):
        rel = z_hist - z_hist[..., -1:, :]
        x = torch.cat([rel[..., :-1, :].flatten(-2), z_hist[..., -1, :], a_hist.flatten(-2)], dim=-1)
        h = self.inp(x)
        for b in self.blocks:
            h = h + b["fc2"](nn.functional.gelu(b["fc1"](b["norm"](h))))
        return z_hist[..., -1, :] + 0.1 * self.out(self.norm(h))

    def normalize_actions(self, raw):
        return raw.reshape(*raw.shape[:-2], self.action_dim) / 0.2

    def denormalize_actions(self, chunk):
        return (chunk * 0.2).reshape(*chunk.shape[:-1], self.frameskip, 2)


def fake_task(rng):
    frames = rng.integers(0, 256, (T + 1, RES, RES, 3), dtype=np.uint8)
    return PlanningProblem(goal_image=frames[-1], horizon=T, video_plan=frames)


def fake_history(rng, step, H=3):
    h = min(step + 1, H)
    return History(pixels=rng.integers(0, 256, (h, RES, RES, 3), dtype=np.uint8),
                   proprio=rng.normal(size=(h, 4)), actions=rng.normal(scale=0.2, size=(h - 1, 5, 2)))


def time_inner_step(model, n, reps, compile=False):
    """ms per ALM primal step with n decision steps (a whole solve without refinement, per step: dual updates
    included), and the predictor's forward + input gradient alone at that batch, best of 3 (the machine is shared).
    With compile, the solve's L_rho gradient is GVPWMConfig.compile's (its compile is not timed)."""
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n + 1, RES, RES, 3), dtype=np.uint8)
    cfg = GVPWMConfig(refine=False, compile=compile)
    planner = GVPWMPlanner(model, cfg)
    zw = torch.randn(n, 3, model.latent_dim, requires_grad=True)
    aw = torch.randn(n, 3, model.action_dim, requires_grad=True)
    solve, predictor = float("inf"), float("inf")
    for _ in range(3):
        planner.reset(PlanningProblem(goal_image=frames[-1], horizon=n, video_plan=frames))
        t0 = time.perf_counter()
        planner.plan(fake_history(rng, 0), 0)
        solve = min(solve, (time.perf_counter() - t0) / (cfg.I_alm * cfg.O_alm) * 1e3)
        t0 = time.perf_counter()
        for _ in range(reps):
            torch.autograd.grad(model.predict(zw, aw).sum(), [zw, aw])
        predictor = min(predictor, (time.perf_counter() - t0) / reps * 1e3)
    return {"inner_step_ms": solve, "predictor_fwd_grad_ms": predictor}


def time_rollouts(model, batches=(300, 500), n=5, reps=30):
    """ms per open-loop n-step rollout of B action sequences (CEM's 300 samples, the refinement's 500), eager and
    through torch.compile: the large-batch half of planning, which --compile leaves eager."""
    g = torch.Generator().manual_seed(0)
    z_hist, a_hist = torch.rand(3, model.latent_dim, generator=g), torch.rand(2, model.action_dim, generator=g)

    def roll(actions):
        return rollout(model, z_hist, a_hist, actions)

    compiled, out = torch.compile(roll, dynamic=False), {}
    for batch in batches:
        actions = torch.randn(batch, n, model.action_dim, generator=g)
        row = {}
        with torch.no_grad():
            for name, fn in (("eager_ms", roll), ("compiled_ms", compiled)):
                for _ in range(3):  # warm-up (and the compile)
                    fn(actions)
                t0 = time.perf_counter()
                for _ in range(reps):
                    fn(actions)
                row[name] = (time.perf_counter() - t0) / reps * 1e3
        out[batch] = row
    return out


def time_episode(planner, rng, steps):
    """Seconds for reset + the given MPC steps of one T = 25 episode, and the per-step infos."""
    problem = fake_task(rng)
    t0 = time.perf_counter()
    planner.reset(problem)
    infos = [planner.plan(fake_history(rng, t), t).info for t in steps]
    return time.perf_counter() - t0, infos


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 of the 25 MPC steps per episode, extrapolated")
    parser.add_argument("--layers", type=int, default=3, help="residual blocks of the stand-in predictor")
    parser.add_argument("--hidden", type=int, default=512, help="width of the stand-in predictor")
    parser.add_argument("--model", choices=("standin", "worldmodel"), default="standin",
                        help="worldmodel: gvpwm_ros.world_model.WorldModel(WorldModelConfig(hidden, layers)), random")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--compile", action="store_true",
                        help="GVP-WM with GVPWMConfig.compile (the compile itself is reported, not timed in)")
    parser.add_argument("--out", default="results/bench/planner_speed.json")
    args = parser.parse_args()
    steps = list(range(0, T, 5)) if args.quick else list(range(T))
    if args.model == "standin":
        model = StandInWorldModel(hidden=args.hidden, layers=args.layers).eval()
    else:
        from gvpwm_ros.world_model.config import WorldModelConfig
        from gvpwm_ros.world_model.model import WorldModel

        torch.manual_seed(0)
        model = WorldModel(WorldModelConfig(resolution=RES, hidden=args.hidden, layers=args.layers)).eval()
        model.requires_grad_(False)
    out = Path(args.out)
    # One entry per thread count; a later run with other --threads adds to (or replaces entries of) the same file.
    results = json.loads(out.read_text()) if out.exists() else {"threads": {}}
    results.update(machine={"cpu_count": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__},
                   world_model={"model": args.model, "latent_dim": 36, "visual_dim": 32, "action_dim": 10, "history": 3,
                                "hidden": args.hidden, "layers": args.layers,
                                "parameters": sum(p.numel() for p in model.parameters())})
    for threads in args.threads:
        torch.set_num_threads(threads)
        r: dict = {"quick": args.quick, "episode_steps_timed": steps, "load_avg_before": os.getloadavg(),
                   "compile": args.compile,
                   "inner_step": {n: time_inner_step(model, n, reps=100, compile=args.compile) for n in (25, 13, 1)}}
        for n, v in r["inner_step"].items():
            print(f"threads {threads}  n={n:2d}: GVP-WM inner step {v['inner_step_ms']:.2f} ms "
                  f"(predictor fwd+grad alone {v['predictor_fwd_grad_ms']:.2f} ms)", flush=True)
        if args.compile:
            r["rollout"] = time_rollouts(model)
            for batch, v in r["rollout"].items():
                print(f"threads {threads}  {batch} x 5-step rollout: eager {v['eager_ms']:.1f} ms, "
                      f"compiled {v['compiled_ms']:.1f} ms", flush=True)
        gvpwm = GVPWMPlanner(model, GVPWMConfig(compile=args.compile))
        if args.compile:
            r["gvpwm_compile_s"] = gvpwm.compile_s
            # The inner-step planners compiled the same programs (refine is not in the gradient): reused here.
            print(f"threads {threads}  GVP-WM compiled in {gvpwm.compile_s:.1f} s "
                  f"({'in use' if gvpwm.compiled else 'FAILED: eager'})", flush=True)
        for name, planner in (("gvpwm", gvpwm), ("cem", CEMPlanner(model, CEMConfig())),
                              ("gd", GDPlanner(model, GDConfig()))):
            seconds, infos = time_episode(planner, np.random.default_rng(0), steps)
            solve = [i["solve_time_s"] for i in infos]
            episode = seconds
            if args.quick:  # per-step cost grows with the remaining horizon n = T - t for GVP-WM, not for CEM / GD
                timed, full = (sum(T - t for t in steps), T * (T + 1) / 2) if name == "gvpwm" else (len(steps), T)
                episode = seconds / timed * full
            entry = {"episode_s": episode, "solve_s_per_step": dict(zip(steps, solve))}
            if name == "gvpwm":
                iters = sum(i["iterations"] for i in infos)
                refine = sum(i.get("refine_time_s", 0.0) for i in infos)
                entry.update(iterations=iters, refine_s=refine,
                             ms_per_iteration_incl_duals=(seconds - refine) / iters * 1e3)
            r[name] = entry
            print(f"threads {threads}  {name}: {episode:.1f} s/episode" + (
                f" ({entry['ms_per_iteration_incl_duals']:.2f} ms per ALM step incl. dual updates, "
                f"{entry['refine_s']:.1f} s refinement)" if name == "gvpwm" else ""), flush=True)
        r["load_avg_after"] = os.getloadavg()
        results["threads"][str(threads)] = r
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=1))
        print(f"wrote {out}", flush=True)


if __name__ == "__main__":
    main()
