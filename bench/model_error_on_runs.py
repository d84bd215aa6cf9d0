"""How wrong is the world model along the trajectories a planner actually drove, next to the expert's?

A planner exploits its model: it picks actions whose *predicted* outcome is good, and where the model errs in its
favour it errs most. This replays each episode of an evaluation run (the executed actions are in its JSONL record)
and the task's expert actions in the simulator, encodes the true frames, and reads the block position back with the
checkpoint's probe from 1-step and 5-step open-loop predictions along both. Large errors on the planner's side only
mean distribution shift: the model was not trained where the planner goes.

Contact: windows where the real block moves more than --moving units over the n steps are the pushes. On those the
bench also reports the displacement gain, sum(p . d) / sum(d . d) of the predicted block displacement p (the probe on
the prediction minus the probe on the true current frame) against the real one d: below 1 the model expects a push
to move the block less than it does, so a planner that trusts it pushes too far.

    python bench/model_error_on_runs.py results/eval/runs/pusht_T25_gvpwm_oracle_mse_alignment.jsonl \
        --out results/bench/model_error_pusht_T25_mse.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gvpwm_ros.data.planner_rollouts import replay_episode
from gvpwm_ros.data.tasks import Task, load_taskset
from gvpwm_ros.world_model.evaluate import load_probe
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint

CHECKPOINTS = Path(__file__).resolve().parents[1] / "gvpwm_ros" / "checkpoints"


@torch.no_grad()
def block_errors(wm: WorldModel, probe, task: Task, actions: np.ndarray, n_steps: int) -> dict[str, np.ndarray]:
    """Probe block-position error (env units) of every n-step open-loop prediction from the true H-frame history,
    with the real and the predicted block displacement over those n steps ((N, 2) each)."""
    k, H = wm.frameskip, wm.history
    ep = replay_episode(task, actions, wm.cfg.resolution)
    pixels, proprio, states = ep["obs"], ep["proprio"], ep["state"]
    idx = np.arange(0, len(pixels), k)
    z = wm.encode(torch.from_numpy(pixels[idx]), torch.from_numpy(proprio[idx]).float())
    now = probe(z[:, : wm.visual_dim])[:, 2:4].numpy()
    a = wm.normalize_actions(torch.from_numpy(np.asarray(actions, np.float32).reshape(-1, k, 2)))
    errors, real, predicted = [], [], []
    for t in range(H - 1, len(idx) - n_steps):
        pred = wm.rollout(z[None, t - H + 1 : t + 1], a[None, t - H + 1 : t], a[None, t : t + n_steps])[0, -1]
        block = probe(pred[None, : wm.visual_dim])[0, 2:4].numpy()
        errors.append(np.linalg.norm(block - states[idx[t + n_steps], 2:4]))
        real.append(states[idx[t + n_steps], 2:4] - states[idx[t], 2:4])
        predicted.append(block - now[t])
    return {"error": np.asarray(errors), "real": np.asarray(real).reshape(-1, 2),
            "predicted": np.asarray(predicted).reshape(-1, 2)}


def contact_figures(steps: list[dict], moving: float) -> dict:
    """Pooled over episodes: the share of windows in which the block moved more than `moving` units, the median
    error on those and on the others, and the displacement gain on the moving ones (module docstring)."""
    err = np.concatenate([s["error"] for s in steps])
    real = np.concatenate([s["real"] for s in steps])
    pred = np.concatenate([s["predicted"] for s in steps])
    push = np.linalg.norm(real, axis=1) > moving
    out = {"windows": int(len(err)), "moving_share": float(push.mean()),
           "error_still_median": float(np.median(err[~push])) if (~push).any() else float("nan")}
    if push.any():
        d, p = real[push], pred[push]
        out.update(error_moving_median=float(np.median(err[push])),
                   displacement_gain=float((p * d).sum() / (d * d).sum()),
                   real_displacement_median=float(np.median(np.linalg.norm(d, axis=1))))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", help="an evaluation run's JSONL (Push-T)")
    parser.add_argument("--world-model", default=str(CHECKPOINTS / "pusht_wm.pt"))
    parser.add_argument("--probe", default=str(CHECKPOINTS / "pusht_probe.pt"))
    parser.add_argument("--out", help="JSON file for the per-episode figures")
    parser.add_argument("--moving", type=float, default=2.0,
                        help="block displacement (env units) over a window above which it counts as a push")
    parser.add_argument("--n", type=int, default=0, help="only the run's first n episodes (0: all)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    wm, _ = load_checkpoint(args.world_model)
    probe = load_probe(Path(args.probe))
    records = [json.loads(line) for line in Path(args.run).read_text().splitlines() if line.strip()]
    records = records[: args.n] if args.n else records
    if not records or records[0]["env"] != "pusht":
        raise SystemExit(f"{args.run}: expected Push-T episode records")
    tasks = {t.task_id: t for t in load_taskset("pusht", int(records[0]["horizon"]), verify=0)[0]}
    rows, contact = [], {"planner": {1: [], 5: []}, "expert": {1: [], 5: []}}
    print(f"{'task':>8} {'ok':>5} | planner 1-step med/max  5-step med/max  |a| | expert 1-step med/max  5-step med/max  |a|")
    for r in records:
        task = tasks[r["task_id"]]
        row = {"task_id": r["task_id"], "success": r["success"]}
        for who, actions in (("planner", np.asarray(r["actions"])), ("expert", np.asarray(task.actions))):
            s1, s5 = block_errors(wm, probe, task, actions, 1), block_errors(wm, probe, task, actions, 5)
            contact[who][1].append(s1)
            contact[who][5].append(s5)
            e1, e5 = s1["error"], s5["error"]
            row[who] = {"step1_median": float(np.median(e1)), "step1_max": float(e1.max()),
                        "step5_median": float(np.median(e5)), "step5_max": float(e5.max()),
                        "mean_abs_action": float(np.abs(actions).mean())}
        p, x = row["planner"], row["expert"]
        print(f"{r['task_id'][-8:]:>8} {str(r['success']):>5} | {p['step1_median']:6.1f} {p['step1_max']:6.1f}  "
              f"{p['step5_median']:6.1f} {p['step5_max']:6.1f}  {p['mean_abs_action']:.3f} | {x['step1_median']:6.1f} "
              f"{x['step1_max']:6.1f}  {x['step5_median']:6.1f} {x['step5_max']:6.1f}  {x['mean_abs_action']:.3f}",
              flush=True)
        rows.append(row)
    summary = {who: {key: float(np.median([row[who][key] for row in rows])) for key in rows[0][who]}
               for who in ("planner", "expert")}
    print("median over episodes:", json.dumps(summary))
    pushes = {who: {f"step{n}": contact_figures(contact[who][n], args.moving) for n in (1, 5)} for who in contact}
    print(f"pushes (block moved > {args.moving} units):", json.dumps(pushes))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"run": args.run, "world_model": args.world_model, "summary": summary,
                                              "moving": args.moving, "pushes": pushes, "episodes": rows}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
