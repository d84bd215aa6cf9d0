"""`gvpwm eval run|report|compare`: planners on the fixed task sets, the tables and plots of all runs, and two runs
set side by side task by task."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = ("evaluate planners on the fixed task sets (run), write summary.json, REPORT.md and plots (report), pair runs "
        "task by task (compare)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="<action>", required=True)
    r = sub.add_parser("run", help="run one setting (resumable: finished episodes are kept)")
    r.add_argument("--env", choices=("pusht", "wall"), required=True)
    r.add_argument("--horizon", type=int, required=True, help="T (a shipped task set: Push-T 25/50/80, Wall 25/50)")
    r.add_argument("--method", choices=("gvpwm", "mpc_cem", "mpc_gd", "unipi"), required=True)
    r.add_argument("--source", default="oracle", help="video source (oracle, mb3, mb5, mb10, teleport, "
                   "bilocation, morph, rigid_violation) or none")
    r.add_argument("--severity", type=float, default=None, help="severity of a synthetic corruption")
    r.add_argument("--ablation", default=None, help="GVP-WM ablation (no_video_guidance, no_video_init, ...)")
    r.add_argument("--preset", choices=("tuned", "paper"), default="tuned",
                   help="GVP-WM configuration: tuned for the shipped world models (default) or the paper's "
                        "Appendix C values")
    r.add_argument("--split", choices=("val", "test"), default="val",
                   help="task sets: val (default; every choice of preset, model or option is made here) or test "
                        "(for reporting only)")
    r.add_argument("--n", type=int, default=50, help="first n tasks of the set (default 50)")
    r.add_argument("--world-model", default=None, help="world-model checkpoint (default: shipped)")
    r.add_argument("--idm", default=None, help="inverse-dynamics checkpoint for unipi (default: shipped)")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="planner config override, JSON value (repeatable), e.g. --set I_alm=10")
    r.add_argument("--video-seed", type=int, default=0,
                   help="seed of the video source: the generation seed of --source generated (the paper's 0, 1, 2)")
    r.add_argument("--generator", default=None,
                   help="video generator checkpoint for --source generated (default: shipped; another needs --tag)")
    r.add_argument("--plans", default=None,
                   help="for --source generated: a folder from `gvpwm video generate` with the same seed and "
                        "generator, read instead of generating")
    r.add_argument("--look", default="default",
                   help="Push-T camera look of observations, goal and plan (default, studio, workshop, lab, night; "
                        "gvpwm_ros/envs/pusht_looks.py): the same tasks through another camera")
    r.add_argument("--tag", default="", help="suffix naming a variant (kept out of the main tables)")
    r.add_argument("--workers", type=int, default=2, help="parallel episodes: processes, or Ray actors")
    r.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process pool on this host (default); ray: one episode per Ray task")
    r.add_argument("--address", default=None,
                   help="with --backend ray: the cluster (auto, HOST:6379, ray://HOST:10001); default a local "
                        "instance on this host")
    r.add_argument("--cpus-per-task", type=float, default=1.0, help="with --backend ray: CPUs per actor (1)")
    r.add_argument("--gpus-per-task", type=float, default=0.0, help="with --backend ray: GPUs per actor (0)")
    r.add_argument("--out", type=Path, default=Path("results/eval"))
    p = sub.add_parser("report", help="fold a split's working runs into its table (OUT/SPLIT/records.jsonl.gz), then "
                                      "write summary.json, REPORT.md (with intervals and paired tests), "
                                      "comparisons.json and plots beside it from the table alone")
    p.add_argument("--split", choices=("val", "test"), default="val")
    p.add_argument("--out", type=Path, default=Path("results/eval"))
    c = sub.add_parser("compare", help="run A against each run B on their shared tasks: successes, the tasks only "
                                       "one solved, McNemar's exact p")
    c.add_argument("a", help="run A: a .jsonl file, or a run's name in the split")
    c.add_argument("b", nargs="+", help="runs B, the same way")
    c.add_argument("--split", choices=("val", "test"), default="val", help="the split whose runs names refer to")
    c.add_argument("--out", type=Path, default=Path("results/eval"))
    c.add_argument("--json", action="store_true", help="print one JSON object per pair instead of a table")


def run_records(name: str, split_dir: Path) -> list[dict]:
    """A run's records: a .jsonl file's, or those of the run of that name (as `gvpwm eval run` prints it) in the
    split's table and working runs."""
    from gvpwm_ros.eval.archive import merged
    from gvpwm_ros.eval.runner import load_records

    stem = name[: -len(".jsonl")] if name.endswith(".jsonl") else name
    working = split_dir / "runs" / f"{stem}.jsonl"
    run = merged(split_dir).get(stem)
    if Path(name).is_file():
        records = load_records(Path(name))
    elif run is not None:
        records = run.records
    elif working.is_file():  # a working file without its spec
        records = load_records(working)
    else:
        raise FileNotFoundError(f"no run {name!r}: neither a file nor a run of {split_dir}")
    if not records:
        raise ValueError(f"run {name!r} holds no episode")
    return records


def compare(a: str, bs: list[str], split_dir: Path) -> list[dict]:
    """Run A against each run B, task by task (gvpwm_ros.eval.stats.paired_outcomes)."""
    from gvpwm_ros.eval.stats import paired_outcomes

    def outcomes(name: str) -> dict[str, bool]:
        return {r["task_id"]: bool(r["success"]) for r in run_records(name, split_dir)}

    first = outcomes(a)
    rows = []
    for b in bs:
        p = paired_outcomes(first, outcomes(b))
        rows.append({"a": a, "b": b, "tasks": p.tasks, "a_successes": p.both + p.a_only,
                     "b_successes": p.both + p.b_only, "a_only": p.a_only, "b_only": p.b_only,
                     "p_value": round(p.p_value, 4)})
    return rows


def parse_overrides(pairs: list[str]) -> dict:
    """--set NAME=VALUE pairs as a dict; a VALUE that parses as JSON is taken as such, any other as a string."""
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise ValueError(f"--set expects NAME=VALUE, got {pair!r}")
        try:
            out[name] = json.loads(value)
        except json.JSONDecodeError:
            out[name] = value
    return out


def main(args: argparse.Namespace) -> int:
    if args.action == "compare":
        rows = compare(args.a, args.b, args.out / args.split)
        if args.json:
            for row in rows:
                print(json.dumps(row))
            return 0
        print(f"A = {args.a}")
        print("| B | tasks | A solved | B solved | only A | only B | p |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['b']} | {r['tasks']} | {r['a_successes']} | {r['b_successes']} | {r['a_only']} | "
                  f"{r['b_only']} | {r['p_value']:.3f} |")
        return 0
    if args.action == "report":
        from gvpwm_ros.eval.report import write_report

        summary, report = write_report(args.out / args.split)
        print(report.read_text())
        print(f"wrote {summary}, {report} and {summary.with_name('comparisons.json')}")
        return 0
    from gvpwm_ros.eval.runner import EvalSpec, run_eval, task_ids

    spec = EvalSpec(env=args.env, horizon=args.horizon, method=args.method, source=args.source,
                    severity=args.severity, ablation=args.ablation, n=args.n, world_model=args.world_model,
                    idm=args.idm, overrides=parse_overrides(args.set), tag=args.tag, preset=args.preset,
                    split=args.split, video_seed=args.video_seed, generator=args.generator, plans=args.plans,
                    look=args.look)
    ray_options = None
    if args.backend == "ray":
        from gvpwm_ros.eval.ray_backend import RayOptions

        ray_options = RayOptions(args.address, args.cpus_per_task, args.gpus_per_task)
    path = run_eval(spec, args.out, workers=args.workers, backend=args.backend, ray_options=ray_options)
    failed = path.with_suffix(".failed.jsonl")
    if failed.exists():
        print(f"{sum(1 for _ in failed.open())} episode(s) could not be run: {failed} (a re-run tries them again)")
    records = [r for r in run_records(spec.name, args.out / args.split) if r["task_id"] in task_ids(spec)]
    wins = sum(r["success"] for r in records)
    plan = sum(r["plan_s"] for r in records) / len(records)
    print(f"{spec.name}: success {wins}/{len(records)} = {wins / len(records):.2f}, planning {plan:.1f} s/episode")
    print(f"episodes: {path}")
    return 0
