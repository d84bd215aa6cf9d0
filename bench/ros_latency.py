"""The node graph's loop timings: observation-to-action latency in lockstep, and real time with GVP-WM at T = 25.

Runs the real graph (gvpwm launch: sim_node, video_node, planner_node, recorder, each its own process) on one
Push-T T = 25 task with the oracle plan and GVP-WM, records it, and reads the numbers back from the bag
(gvpwm_ros.ros.analyze):

  - lockstep: latency p50 / p95 (observation stamped -> command taken up by sim_node), the solve time, and the
    share of the loop spent outside the solve (transport, conversion, encoding; target < 5 %), also over the whole
    step cycle (which adds sim_node's physics and rendering);
  - realtime: the simulator's real-time factor (simulated / wall seconds, target >= 1), the age of the command each
    model step executed, how many env steps held an old action (a solve longer than the 0.5 s model step), with the
    paper's GVP-WM settings and with a budget configuration (--budget-overrides) whose solve fits the model step.

    .venv/bin/python bench/ros_latency.py --checkpoint gvpwm_ros/checkpoints/pusht_wm.pt
    .venv/bin/python bench/ros_latency.py --random-model     # no checkpoint yet: the shipped architecture, random
    .venv/bin/python bench/ros_latency.py --preset tuned --prepare pusht:25 --runs lockstep,realtime \
        --out results/bench/ros_latency.json     # the committed figures: the tuned preset, compiled

--random-model builds WorldModel(WorldModelConfig()) (the shipped size: 16 keypoints, 512 x 4 predictor) with
random weights: the timings are those of the real model, the actions meaningless. Writes results/bench/ros_latency.json
(and .md). The machine's load average goes into the file: on a shared machine the numbers are upper bounds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def random_model(path: Path) -> Path:
    import torch

    from gvpwm_ros.world_model.config import WorldModelConfig
    from gvpwm_ros.world_model.model import WorldModel, save_checkpoint

    torch.manual_seed(0)
    model = WorldModel(WorldModelConfig(env="pusht"))
    with torch.no_grad():  # the predictor's last layer starts at zero; perturb so the solve has gradients to follow
        for p in model.predictor.parameters():
            p.add_(0.02 * torch.randn_like(p))
    save_checkpoint(model, path)
    return path


def run_graph(name: str, mode: str, overrides: str, checkpoint: Path, args, work: Path) -> dict:
    """One launch of the graph on the task; the episode's numbers from its bag."""
    from gvpwm_ros.ros.analyze import analyze
    from gvpwm_ros.ros.launch import Launch, parse_config

    nodes = {
        "sim_node": {"env": "pusht", "horizon": args.horizon, "task_index": args.task_index, "mode": mode,
                     "episodes": 1, "exit_when_done": True},
        "video_node": {"source": "oracle"},
        "planner_node": {"method": "gvpwm", "world_model": str(checkpoint), "planner_overrides": overrides,
                         "preset": args.preset, "torch_threads": args.threads, "prepare": args.prepare},
    }
    import yaml

    config = parse_config(yaml.safe_dump({"nodes": nodes}))
    config.record = str(work / f"bag_{name}")
    log = work / f"{name}.log"
    t0 = time.monotonic()
    with log.open("w") as out:
        code = Launch(config, out=out).run()
    wall = time.monotonic() - t0
    if code != 0:
        raise SystemExit(f"{name}: the graph exited with {code}; see {log}")
    summary = analyze(config.record, work / f"analysis_{name}", video=False, plots=False)["episodes"][0]
    keep = ("success", "steps_executed", "action_commands", "stale_commands", "held_actions", "planning_time_s",
            "solve_s", "latency_s", "latency_first_step_s", "outside_solve_share", "cycle_s",
            "outside_solve_share_of_cycle", "real_time_factor", "command_age_steps", "steps_without_command",
            "per_step")
    return {"mode": mode, "overrides": json.loads(overrides), **{k: summary[k] for k in keep}, "launch_wall_s": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=ROOT / "gvpwm_ros" / "checkpoints" / "pusht_wm.pt")
    parser.add_argument("--random-model", action="store_true", help="the shipped architecture with random weights")
    parser.add_argument("--horizon", type=int, default=25)
    parser.add_argument("--task-index", type=int, default=0)
    parser.add_argument("--preset", default="paper", choices=("paper", "tuned"),
                        help="GVP-WM preset the overrides of every run start from (planner_node's preset)")
    parser.add_argument("--overrides", default="{}", help="GVP-WM config overrides (JSON) on the preset")
    parser.add_argument("--threads", type=int, default=1, help="planner_node torch_threads")
    parser.add_argument("--prepare", default="", help="planner_node prepare (env:horizon): build the planner, and "
                        "compile it with --overrides '{\"compile\": true}', before the episode starts")
    parser.add_argument("--budget-overrides", default='{"I_alm": 5, "O_alm": 4, "C": 64}',
                        help="GVP-WM overrides of the extra real-time run whose solve should fit a 0.5 s model step")
    parser.add_argument("--runs", default="lockstep,realtime,realtime_budget")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "ros_latency.json")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="ros_latency-"))
    if args.random_model:
        checkpoint, kind = random_model(work / "pusht_wm_random.pt"), "random weights, shipped architecture"
    elif args.checkpoint.exists():
        checkpoint, kind = args.checkpoint, "checkpoint"
    else:
        sys.exit(f"{args.checkpoint} not found: pass --checkpoint, or --random-model for the shipped architecture "
                 "with random weights")
    result = {
        "what": "gvpwm launch, Push-T, oracle video plan, GVP-WM; numbers from the recorded bag",
        "world_model": {"path": str(checkpoint), "kind": kind}, "horizon": args.horizon,
        "task_index": args.task_index, "preset": args.preset, "overrides": json.loads(args.overrides),
        "torch_threads": args.threads,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "load_avg_before": os.getloadavg()},
        "work_dir": str(work), "modes": {},
    }
    runs = {"lockstep": ("lockstep", args.overrides), "realtime": ("realtime", args.overrides),
            "realtime_budget": ("realtime", args.budget_overrides)}
    for name in args.runs.split(","):
        print(f"ros_latency: {name} ...", flush=True)
        result["modes"][name] = run_graph(name, *runs[name], checkpoint, args, work)
        print(json.dumps({k: v for k, v in result["modes"][name].items() if k != "per_step"}, indent=1), flush=True)
    result["machine"]["load_avg_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    args.out.with_suffix(".md").write_text(report(result))
    print(report(result))
    print(f"wrote {args.out}")


def report(r: dict) -> str:
    preset = r.get("preset", "paper")  # files written before --preset existed ran the paper's
    lines = [f"# ROS loop timings ({r['world_model']['kind']}: {r['world_model']['path']})", "",
             f"Push-T T={r['horizon']}, task {r['task_index']}, oracle plan, GVP-WM preset {preset}, "
             f"overrides {r['overrides']}, "
             f"torch threads {r['torch_threads']}; load average before {r['machine']['load_avg_before'][0]:.1f} on "
             f"{r['machine']['cpu_count']} cores.", ""]
    lock = r["modes"].get("lockstep")
    if lock:
        lat, share = lock["latency_s"], lock["outside_solve_share"]
        lines += ["## Lockstep", "",
                  f"- observation -> action latency (steps 1..T-1): p50 {lat['p50'] * 1e3:.1f} ms, "
                  f"p95 {lat['p95'] * 1e3:.1f} ms; first step {lock['latency_first_step_s']:.2f} s (planner warm-up)",
                  f"- solve: p50 {lock['solve_s']['p50'] * 1e3:.1f} ms; planning time {lock['planning_time_s']:.1f} s",
                  f"- outside the solve: {100 * share['aggregate']:.2f}% of the latency (per step p50 "
                  f"{100 * share['p50']:.2f}%, p95 {100 * share['p95']:.2f}%); of the whole step cycle "
                  f"{100 * (lock['outside_solve_share_of_cycle'] or 0):.2f}% (target < 5%)", ""]
    for name in ("realtime", "realtime_budget"):
        rt = r["modes"].get(name)
        if not rt:
            continue
        age = rt["command_age_steps"]
        lines += [f"## Real time ({name}: GVP-WM preset {preset}, overrides {rt['overrides'] or 'none'})", "",
                  f"- real-time factor of the simulator {rt['real_time_factor']:.3f} (target >= 1); "
                  f"{rt['steps_executed']} model steps",
                  f"- solve p50 {rt['solve_s'].get('p50', 0):.2f} s, p95 {rt['solve_s'].get('p95', 0):.2f} s against a "
                  f"model step of 0.5 s",
                  f"- commands: {rt['action_commands']} sent, {rt['stale_commands']} dropped as stale; "
                  f"{rt['held_actions']} of {rt['steps_executed'] * 5} env steps held an action; "
                  f"{rt['steps_without_command']} model steps before the first command",
                  f"- age of the command executed in a step: p50 {age.get('p50', float('nan')):.1f}, max "
                  f"{age.get('max', float('nan')):.0f} model steps", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
