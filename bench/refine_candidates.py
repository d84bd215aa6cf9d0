"""Does the world model rank the sampling refinement's candidates the way the simulator would, near the end?

In the last MPC steps of a Push-T episode the refinement rolls each of its C candidates out over the whole remaining
horizon (refine_horizon >= n) and keeps the one whose predicted final latent is nearest the goal image's. This runs
GVP-WM on some tasks and, at the MPC step with --remaining model steps left, executes every candidate in a copy of
the simulator from the episode's real state, then scores it with the published test (joint agent and block position
error, block angle error). It reports, per task: the rank correlation (Spearman) of the model's cost with the real
position error; the real errors of A* (candidate 0) and of the pick; the real success share over all candidates
and over the model's best ten; and the mean |action| (normalised) of A* and of the pick. The episode itself goes on
as the planner planned it, and its end is reported too.

With --ensemble, further world models on the same frozen encoder (so the same latent space, goal and history)
roll the same candidates out from the same real history and cost them against the same target. The pick by the
members' mean cost and by their largest cost (pessimistic: a candidate must look good to every model) is scored in
the simulator beside the planner's own: does averaging models cut the refinement's exploitation of one model's
errors?

With --tracking, the same candidates are also ranked by how closely their whole rollout follows the video plan
(the mean MSE to the video's latents over the rollout's steps, its last step against the refinement's own target)
and by that plus the terminal cost, each scaled by its median; those picks are scored in the simulator too.

With --proximity B1,B2,..., each candidate's cost (over its median) gets B times its squared distance from A* (over
that distance's median) added, a prior against the far candidates whose low cost is more likely the model's error;
with --shrink F1,F2,..., the executed head is A* + F (pick - A*), executed in the simulator as well.

With --probe PATH (a probe saved by gvpwm wm-eval, e.g. gvpwm_ros/checkpoints/pusht_probe.pt), the candidates are
also ranked by the success test's own measure read from latents: the probe's agent and block pose of the predicted
final latent against the probe's pose of the goal image's latent, as max(position error / 20, angle error / 20 deg)
(< 1 is the published success). And two rankings with perfect dynamics, from each candidate's real final frame
encoded: the latent goal cost (the refinement's own measure) and the probe's. Those say how much of the gap
between the pick and the best candidate is the model's dynamics and how much the measure it ranks by. It also
reports how far the probe's pose of the predicted final latent, and of the real final frame's latent, is from the
real final state, for the agent, the block and the block's angle.

    .venv/bin/python bench/refine_candidates.py --tasks 38,2,15,3,4 --remaining 5,2 \
        --overrides '{"compile": true}' --out results/bench/refine_candidates_T25.json
    .venv/bin/python bench/refine_candidates.py --tasks 0,1,2 --remaining 5,3 --overrides '{"compile": true}' \
        --ensemble gvpwm_ros/checkpoints/pusht_wm_v4_blur.pt,gvpwm_ros/checkpoints/pusht_wm_h256.pt
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.planner_rollouts import captured_refinements, replay_episode
from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.envs import pusht_geometry as geo
from gvpwm_ros.eval.episode import run_episode
from gvpwm_ros.planning.common import encode_frames, goal_cost, pose_margin, rollout
from gvpwm_ros.planning.factory import checkpoint_path, make_planner
from gvpwm_ros.planning.gvpwm import load_ensemble
from gvpwm_ros.world_model.evaluate import load_probe


def ranks(x: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(x)).astype(np.float64)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(ranks(a), ranks(b))[0, 1])


def medoid(heads: torch.Tensor, members: np.ndarray) -> int:
    """The member (an index into heads) nearest all the others: the least squared distance to them, summed."""
    x = heads[torch.as_tensor(members)].flatten(1)
    return int(members[int(torch.cdist(x, x).pow(2).sum(1).argmin())])


def real_outcomes(task, state: np.ndarray, chunks: np.ndarray,
                  frames_at: int = 0) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C, 3) position error, angle error (deg) and success of executing each candidate's raw (h, k, 2) actions;
    with frames_at = R also the (C, R, R, 3) final frames and the (C, 7) final states."""
    goal, out, frames, finals = np.asarray(task.goal_state), [], [], []
    env = task.make_env(16)  # physics only: the resolution is the rendered observation's
    for candidate in chunks:
        env.set_state(state)
        for action in candidate.reshape(-1, 2):
            env.step(action)
        s = env.get_state()
        position, angle = geo.pusht_errors(s, goal)
        out.append((position, np.degrees(angle), geo.pusht_success(s, goal)))
        if frames_at:
            frames.append(env.render_at(frames_at))
            finals.append(s)
    out = np.asarray(out, dtype=np.float64)
    return (out, np.stack(frames), np.stack(finals)) if frames_at else out


def tracking_costs(z: torch.Tensor, cands: dict) -> np.ndarray:
    """(C,) the mean over the rollout's h steps (z: (C, h, W)) of the MSE to the video's latents (the terminal step
    against the refinement's own target): a ranking by the whole remaining path instead of by its end alone."""
    h = z.shape[1]
    path = torch.cat([cands["sub"].video_target[: h - 1], cands["target"][None]])  # (h, W)
    return goal_cost(z, path).mean(-1).numpy()


def episode_refinements(task, planner, remaining: list[int]) -> tuple[dict, dict[int, dict]]:
    """Run one evaluation episode; return its record and, per analysed MPC step, the refinement's candidates."""
    with captured_refinements(planner, lambda step: task.horizon - step in remaining) as captured:
        record = run_episode(task, planner, resolution=planner.world_model.cfg.resolution)
    return record, captured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--horizon", type=int, default=25)
    parser.add_argument("--tasks", default="0,1,2", help="task indices in the shipped Push-T task set")
    parser.add_argument("--remaining", default="5", help="model steps left at the analysed MPC steps (comma list)")
    parser.add_argument("--preset", default="tuned")
    parser.add_argument("--overrides", default="{}", help="GVPWMConfig fields as JSON, e.g. '{\"compile\": true}'")
    parser.add_argument("--ensemble", default="",
                        help="comma list of further world-model checkpoints on the planner's frozen encoder")
    parser.add_argument("--tracking", action="store_true",
                        help="also score the pick by the mean MSE to the video's latents over the rollout")
    parser.add_argument("--proximity", default="", help="comma list of weights B of the distance from A* (see above)")
    parser.add_argument("--shrink", default="", help="comma list of factors F towards A* (see above)")
    parser.add_argument("--probe", default="",
                        help="a wm-eval probe of the planner's encoder, a path or a shipped name (see above)")
    parser.add_argument("--world-model", default="", help="the planner's checkpoint (default: the shipped one)")
    parser.add_argument("--out", help="JSON file for the figures")
    args = parser.parse_args()
    torch.set_num_threads(1)
    remaining = sorted({int(x) for x in args.remaining.split(",")}, reverse=True)
    tasks = load_taskset("pusht", args.horizon, verify=0)[0]
    planner = make_planner("gvpwm", "pusht", args.horizon, world_model=args.world_model or None, preset=args.preset,
                           overrides=json.loads(args.overrides))
    h_max = planner.config.refine_horizon or args.horizon
    if not planner.config.refine or max(remaining) > h_max:
        raise SystemExit(f"--remaining must be <= the refinement horizon ({h_max}) with the refinement on")
    wm, rows = planner.world_model, []
    probe = load_probe(checkpoint_path(args.probe)).eval() if args.probe else None
    members = load_ensemble(wm, tuple(filter(None, args.ensemble.split(","))))  # checked to share wm's latents
    for i in (int(x) for x in args.tasks.split(",")):
        task = tasks[i]
        record, captured = episode_refinements(task, planner, remaining)
        # The env state at each analysed step: the episode's executed actions replayed (the env is deterministic).
        states = replay_episode(task, np.asarray(record["actions"]), 16)["state"]
        for step, cands in sorted(captured.items()):
            n = task.horizon - step
            with torch.no_grad():
                chunks = wm.denormalize_actions(cands["heads"]).numpy()
            if probe is None:
                real = real_outcomes(task, states[step * task.frameskip], chunks)
            else:
                real, finals, end_states = real_outcomes(task, states[step * task.frameskip], chunks,
                                                         wm.cfg.resolution)
            cost = cands["costs"].numpy()
            order = np.argsort(cost)
            best, top = int(order[0]), order[:10]
            norm = cands["heads"].abs().mean(dim=(1, 2)).numpy()
            row = {"task": i, "task_id": task.task_id, "remaining": n, "candidates": len(cost),
                   "spearman_cost_vs_real_error": spearman(cost, real[:, 0]),
                   "astar_real": real[0].tolist(), "pick_real": real[best].tolist(), "pick_index": best,
                   "top10_real_error_median": float(np.median(real[top, 0])),
                   "real_success_share_all": float(real[:, 2].mean()),
                   "real_success_share_top10": float(real[top, 2].mean()),
                   "mean_abs_action_astar": float(norm[0]), "mean_abs_action_pick": float(norm[best])}
            for k in (5, 10, 20):  # other rules for the pick, scored in the simulator
                row[f"medoid{k}_real"] = real[medoid(cands["heads"], order[:k])].tolist()
                row[f"top{k}_real_success_share"] = float(real[order[:k], 2].mean())
            if args.tracking or probe is not None:  # the planner's own rollout of the candidates, once
                sub, target = cands["sub"], cands["target"]
                with torch.no_grad():
                    z = rollout(wm, sub.z_hist, sub.a_hist, cands["heads"], planner.config.refine_precision)
                z = z[..., : planner.W]  # (C, h, W)
            if args.tracking:
                if planner.config.alignment != "mse":
                    raise SystemExit("--tracking compares latents with the video's: needs alignment='mse'")
                track = tracking_costs(z, cands)
                row["tracking_real"] = real[int(track.argmin())].tolist()
                row["tracking_spearman"] = spearman(track, real[:, 0])
                blend = cost / np.median(cost) + track / np.median(track)  # each scaled by its typical value
                row["blend_real"] = real[int(blend.argmin())].tolist()
            if args.proximity or args.shrink:
                heads = cands["heads"]
                dist = (heads - heads[0]).pow(2).flatten(1).sum(1).numpy()
                scale = np.median(dist[1:])
                for b in (float(x) for x in filter(None, args.proximity.split(","))):
                    ranked = cost / np.median(cost) + b * dist / scale
                    row[f"proximity{b:g}_real"] = real[int(ranked.argmin())].tolist()
                factors = [float(x) for x in filter(None, args.shrink.split(","))]
                if factors:
                    shrunk = torch.stack([heads[0] + f * (heads[best] - heads[0]) for f in factors])
                    with torch.no_grad():
                        outs = real_outcomes(task, states[step * task.frameskip],
                                             wm.denormalize_actions(shrunk).numpy())
                    for f, out in zip(factors, outs):
                        row[f"shrink{f:g}_real"] = out.tolist()
            if probe is not None:
                z_end = z[:, -1]
                with torch.no_grad():
                    z_true = encode_frames(wm, finals, planner.device, planner.dtype)[:, : planner.W]
                    measures = {"probe": pose_margin(probe, z_end, target).numpy(),
                                "true_latent": goal_cost(z_true, target).numpy(),
                                "true_probe": pose_margin(probe, z_true, target).numpy()}
                for key, m in measures.items():
                    row[f"{key}_real"] = real[int(m.argmin())].tolist()
                    row[f"{key}_spearman"] = spearman(m, real[:, 0])
                row["probe_says_success_share"] = float((measures["probe"] < 1).mean())
                # Where the model's final pose is wrong: the probe's pose of the predicted and of the real final
                # latent against the real final state, per part (median over the candidates, and for the pick).
                with torch.no_grad():
                    pred, seen = probe(z_end.float()).numpy(), probe(z_true.float()).numpy()
                for name, pose in (("predicted", pred), ("encoded", seen)):
                    agent = np.linalg.norm(pose[:, :2] - end_states[:, :2], axis=1)
                    block = np.linalg.norm(pose[:, 2:4] - end_states[:, 2:4], axis=1)
                    turn = np.arctan2(pose[:, 5], pose[:, 4]) - end_states[:, 4]
                    angle = np.degrees(np.abs(np.arctan2(np.sin(turn), np.cos(turn))))
                    row[f"{name}_pose_error_median"] = [float(np.median(x)) for x in (agent, block, angle)]
                    row[f"{name}_pose_error_pick"] = [float(x[best]) for x in (agent, block, angle)]
            if members:
                if planner.config.refine_cost != "goal":
                    raise SystemExit("--ensemble compares terminal goal costs: needs refine_cost='goal'")
                with torch.no_grad():  # each member costs the candidates as the planner's refinement would
                    others = [planner._candidate_costs(m, cands["sub"], cands["heads"], cands["target"]).numpy()
                              for m in members]
                every = np.stack([cost, *others])
                for rule, combined in (("mean", every.mean(0)), ("max", every.max(0))):
                    row[f"ensemble_{rule}_real"] = real[int(combined.argmin())].tolist()
                    row[f"ensemble_{rule}_spearman"] = spearman(combined, real[:, 0])
                row["member_pick_real"] = [real[int(c.argmin())].tolist() for c in every[1:]]
                row["member_spearman"] = [spearman(c, real[:, 0]) for c in every[1:]]
            rows.append(row)
            print(f"task {i:2d} n={n}: spearman {row['spearman_cost_vs_real_error']:+.2f}; real error A* "
                  f"{real[0, 0]:5.1f} ({real[0, 1]:4.1f} deg), pick {real[best, 0]:5.1f} ({real[best, 1]:4.1f} "
                  f"deg); top-10 median {row['top10_real_error_median']:5.1f}; real success share all "
                  f"{row['real_success_share_all']:.2f}, top-10 {row['real_success_share_top10']:.2f}; |a| A* "
                  f"{norm[0]:.2f}, pick {norm[best]:.2f}; medoid of the best 10: {row['medoid10_real'][0]:5.1f}"
                  + (f"; ensemble mean pick {row['ensemble_mean_real'][0]:5.1f}, max pick "
                     f"{row['ensemble_max_real'][0]:5.1f}" if members else ""), flush=True)
        end = {"task": i, "end": True, "success": record["success"], "position_error": record["position_error"]}
        rows.append(end)
        print(f"task {i:2d} episode end: success {end['success']}, position error {end['position_error']:.1f}")
    states = [r for r in rows if "pick_real" in r]
    summary = {"states": len(states), "astar_real_success": float(np.mean([r["astar_real"][2] for r in states])),
               "pick_real_success": float(np.mean([r["pick_real"][2] for r in states]))}
    for k in (5, 10, 20):
        summary[f"medoid{k}_real_success"] = float(np.mean([r[f"medoid{k}_real"][2] for r in states]))
        summary[f"top{k}_real_success_share"] = float(np.mean([r[f"top{k}_real_success_share"] for r in states]))
    if args.probe:
        for key in ("predicted_pose_error_median", "predicted_pose_error_pick", "encoded_pose_error_median",
                    "encoded_pose_error_pick"):  # agent units, block units, block angle deg: medians over states
            summary[key] = np.median([r[key] for r in states], axis=0).tolist()
    if args.tracking:
        for key in ("tracking", "blend"):
            summary[f"{key}_real_success"] = float(np.mean([r[f"{key}_real"][2] for r in states]))
    for key in sorted({k[:-5] for r in states for k in r if k.startswith(("proximity", "shrink", "probe", "true_"))
                       and k.endswith("_real")}):
        summary[f"{key}_real_success"] = float(np.mean([r[f"{key}_real"][2] for r in states]))
    if members:
        for rule in ("mean", "max"):
            summary[f"ensemble_{rule}_real_success"] = float(np.mean([r[f"ensemble_{rule}_real"][2] for r in states]))
            summary[f"ensemble_{rule}_spearman_median"] = float(np.median([r[f"ensemble_{rule}_spearman"]
                                                                           for r in states]))
        summary["member_pick_real_success"] = np.mean([r["member_pick_real"] for r in states], axis=0)[:, 2].tolist()
        summary["member_spearman_median"] = np.median([r["member_spearman"] for r in states], axis=0).tolist()
        summary["ensemble"] = args.ensemble.split(",")
    print("over the analysed states, success if the rest ran open loop:", json.dumps(summary))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"preset": args.preset, "world_model": args.world_model or "shipped",
                                              "summary": summary, "overrides": json.loads(args.overrides),
                                              "horizon": args.horizon, "rows": rows}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
