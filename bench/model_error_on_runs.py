"""How wrong is the world model along the trajectories a planner actually drove, next to the expert's?

A planner exploits its model: it picks actions whose *predicted* outcome is good, and where the model errs in its
favour it errs most. This replays each episode of an evaluation run (the executed actions are in its JSONL record)
and the task's expert actions in the simulator, encodes the true frames, and reads the block position back with the
checkpoint's probe from 1-step and 5-step open-loop predictions along both. Large errors on the planner's side only
mean distribution shift: the model was not trained where the planner goes.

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
def block_errors(wm: WorldModel, probe, task: Task, actions: np.ndarray, n_steps: int) -> np.ndarray:
    """Probe block-position error (env units) of every n-step open-loop prediction from the true H-frame history."""
    k, H = wm.frameskip, wm.history
    ep = replay_episode(task, actions, wm.cfg.resolution)
    pixels, proprio, states = ep["obs"], ep["proprio"], ep["state"]
    idx = np.arange(0, len(pixels), k)
    z = wm.encode(torch.from_numpy(pixels[idx]), torch.from_numpy(proprio[idx]).float())
    a = wm.normalize_actions(torch.from_numpy(np.asarray(actions, np.float32).reshape(-1, k, 2)))
    errors = []
    for t in range(H - 1, len(idx) - n_steps):
        pred = wm.rollout(z[None, t - H + 1 : t + 1], a[None, t - H + 1 : t], a[None, t : t + n_steps])[0, -1]
        block = probe(pred[None, : wm.visual_dim])[0, 2:4].numpy()
        errors.append(np.linalg.norm(block - states[idx[t + n_steps], 2:4]))
    return np.asarray(errors)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", help="an evaluation run's JSONL (Push-T)")
    parser.add_argument("--world-model", default=str(CHECKPOINTS / "pusht_wm.pt"))
    parser.add_argument("--probe", default=str(CHECKPOINTS / "pusht_probe.pt"))
    parser.add_argument("--out", help="JSON file for the per-episode figures")
    args = parser.parse_args()
    torch.set_num_threads(1)
    wm, _ = load_checkpoint(args.world_model)
    probe = load_probe(Path(args.probe))
    records = [json.loads(line) for line in Path(args.run).read_text().splitlines() if line.strip()]
    if not records or records[0]["env"] != "pusht":
        raise SystemExit(f"{args.run}: expected Push-T episode records")
    tasks = {t.task_id: t for t in load_taskset("pusht", int(records[0]["horizon"]), verify=0)[0]}
    rows = []
    print(f"{'task':>8} {'ok':>5} | planner 1-step med/max  5-step med/max  |a| | expert 1-step med/max  5-step med/max  |a|")
    for r in records:
        task = tasks[r["task_id"]]
        row = {"task_id": r["task_id"], "success": r["success"]}
        for who, actions in (("planner", np.asarray(r["actions"])), ("expert", np.asarray(task.actions))):
            e1, e5 = block_errors(wm, probe, task, actions, 1), block_errors(wm, probe, task, actions, 5)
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
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"run": args.run, "world_model": args.world_model, "summary": summary,
                                              "episodes": rows}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
