"""How far does each video source move the encoded plan from the feasible one? Blur and corruptions, in pose units.

GVP-WM never sees a video source's pixels, only E_phi of its frames: the plan it grounds is the sequence of encoded
video latents. This bench encodes the aligned plan of every source for the first N tasks of a set and reads the
pose back with the shipped probe (the MLP `gvpwm wm-eval` fits on frozen train-split latents), against the expert
states the oracle frames show. It reports, over the interior frames (the first and last are the start observation
and goal, kept sharp by every source):
  - the probe's agent and block position errors (units) and block angle error (degrees), median and p90;
  - the visual latent MSE to the oracle's latent of the same frame, and that MSE in units of one model step of
    oracle motion (the mean MSE between consecutive oracle latents): how many steps of motion the source's shift
    amounts to in the space the planner's video loss measures.
With `--runs SOURCE=RUN.jsonl` (repeatable; several runs of a source are averaged per task), it also asks whether
a source's per-task error explains that run's failures: the success rate on the tasks whose median error (of the
first pose entry: the agent, or Wall's dot) is below the set's median against those above it, and the Pearson r.
The oracle row is the probe's own error, the floor of the other rows. The corruptions edit the states they render,
so their rows mix the intended edit with the encoder's error; the blur rows are the encoder's error alone (the
blurred frames show the expert's motion).

    python bench/video_latent_error.py --tasks 50 --out results/bench/video_latent_error.json \
        --runs mb10=RUN.jsonl    # optional: an eval run's records, to set each task's error beside its outcome
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.world_model.evaluate import load_probe, pose_errors
from gvpwm_ros.world_model.model import load_checkpoint
from gvpwm_ros.video.sources import SOURCES, make_video_plan

CHECKPOINTS = Path(__file__).resolve().parents[1] / "gvpwm_ros" / "checkpoints"


def correlate(spec: str, task_ids: list[str], per_task: dict[str, list[float]]) -> dict:
    """Success of a run's tasks against its source's per-task median error: split at the median, and Pearson r."""
    source, sep, paths = spec.partition("=")
    if not sep or source not in per_task:
        raise ValueError(f"--runs wants SOURCE=RUN.jsonl[,RUN.jsonl] with SOURCE one of {', '.join(per_task)}, "
                         f"got {spec!r}")
    wins: dict[str, list[float]] = {}
    for path in paths.split(","):
        for line in Path(path).read_text().splitlines():
            record = json.loads(line)
            wins.setdefault(record["task_id"], []).append(float(record["success"]))
    keep = [i for i, t in enumerate(task_ids) if t in wins]
    if len(keep) < 4:
        raise ValueError(f"{paths}: only {len(keep)} of the {len(task_ids)} tasks have records")
    err = np.array([per_task[source][i] for i in keep])
    success = np.array([np.mean(wins[task_ids[i]]) for i in keep])
    low = err <= np.median(err)
    out = {"source": source, "runs": paths.split(","), "tasks": len(keep),
           "median_error": round(float(np.median(err)), 2),
           "success_error_below_median": round(float(success[low].mean()), 3),
           "success_error_above_median": round(float(success[~low].mean()), 3),
           "pearson_r": round(float(np.corrcoef(err, success)[0, 1]), 3) if success.std() > 0 else None}
    print("  ".join(f"{key} {val}" for key, val in out.items() if key != "runs"), flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="pusht", choices=("pusht", "wall"))
    parser.add_argument("--horizon", type=int, default=25)
    parser.add_argument("--tasks", type=int, default=50, help="first N tasks of the set")
    parser.add_argument("--sources", nargs="+", default=None, help="default: every source of the env")
    parser.add_argument("--world-model", default=None, help="default: the shipped checkpoint of the env")
    parser.add_argument("--probe", default=None, help="default: the shipped probe of the env")
    parser.add_argument("--runs", action="append", default=[], metavar="SOURCE=RUN.jsonl",
                        help="eval run records to correlate with the source's per-task error (repeatable)")
    parser.add_argument("--out", help="JSON file for the figures")
    args = parser.parse_args()
    torch.set_num_threads(1)
    wm_path = Path(args.world_model or CHECKPOINTS / f"{args.env}_wm.pt")
    wm, _ = load_checkpoint(wm_path)
    wm.eval()
    probe = load_probe(Path(args.probe or CHECKPOINTS / f"{args.env}_probe.pt"))
    tasks = load_taskset(args.env, args.horizon, verify=0)[0][: args.tasks]
    sources = args.sources or [s for s, spec in SOURCES.items() if args.env in spec.envs]

    per_source: dict[str, dict[str, list]] = {s: {"pose": [], "mse": []} for s in sources}
    step_mse, true_states = [], []
    with torch.no_grad():
        for task in tqdm(tasks, desc="tasks"):
            k = task.frameskip
            states = task.replay(64)[1][::k][1:-1]  # the interior model-step frames' expert states
            true_states.append(states)
            oracle = wm.encode_visual(torch.from_numpy(make_video_plan(task, "oracle", 64, k).frames))
            step_mse.append(float((oracle[1:] - oracle[:-1]).pow(2).mean()))
            for source in sources:
                z = oracle if source == "oracle" else \
                    wm.encode_visual(torch.from_numpy(make_video_plan(task, source, 64, k).frames))
                per_source[source]["pose"].append(probe(z[1:-1]).numpy())
                per_source[source]["mse"].append(float((z[1:-1] - oracle[1:-1]).pow(2).mean()))
    states = np.concatenate(true_states)
    step = float(np.mean(step_mse))
    rows, per_task = [], {}
    for source in sources:
        errors = pose_errors(args.env, np.concatenate(per_source[source]["pose"]), states)
        first = next(iter(errors))
        per_task[source] = [float(np.median(pose_errors(args.env, pose, s)[first]))
                            for pose, s in zip(per_source[source]["pose"], true_states)]
        mse = float(np.mean(per_source[source]["mse"]))
        row = {"source": source, "latent_mse_to_oracle": round(mse, 5), "in_model_steps": round(mse / step, 2)}
        for name, v in errors.items():
            row[f"{name}_median"] = round(float(np.median(v)), 2)
            row[f"{name}_p90"] = round(float(np.percentile(v, 90)), 2)
        rows.append(row)
        print("  ".join(f"{key} {val}" for key, val in row.items()), flush=True)
    print(f"one model step of oracle motion: latent MSE {step:.5f}")
    correlations = [correlate(spec, [t.task_id for t in tasks], per_task) for spec in args.runs]
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({
            "env": args.env, "horizon": args.horizon, "tasks": [t.task_id for t in tasks],
            "world_model": str(wm_path), "one_step_latent_mse": round(step, 5), "rows": rows,
            "correlations": correlations, "per_task_median_error": per_task}, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
