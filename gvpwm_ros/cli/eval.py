"""`gvpwm eval run|report`: planners on the fixed task sets, and the tables and plots of all runs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "evaluate planners on the fixed task sets (run), write summary.json, REPORT.md and plots (report)"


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
    r.add_argument("--preset", choices=("paper", "tuned"), default="paper",
                   help="GVP-WM configuration: the paper's (default) or tuned for the shipped world models")
    r.add_argument("--n", type=int, default=50, help="first n tasks of the set (default 50)")
    r.add_argument("--world-model", default=None, help="world-model checkpoint (default: shipped)")
    r.add_argument("--idm", default=None, help="inverse-dynamics checkpoint for unipi (default: shipped)")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="planner config override, JSON value (repeatable), e.g. --set I_alm=10")
    r.add_argument("--tag", default="", help="suffix naming a variant (kept out of the main tables)")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--out", type=Path, default=Path("results/eval"))
    p = sub.add_parser("report", help="summary.json, REPORT.md (with intervals and paired tests), "
                                      "comparisons.json and plots from every run under --out")
    p.add_argument("--out", type=Path, default=Path("results/eval"))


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
    if args.action == "report":
        from gvpwm_ros.eval.report import write_report

        summary, report = write_report(args.out)
        print(report.read_text())
        print(f"wrote {summary}, {report} and {summary.with_name('comparisons.json')}")
        return 0
    from gvpwm_ros.eval.runner import EvalSpec, load_records, run_eval

    spec = EvalSpec(env=args.env, horizon=args.horizon, method=args.method, source=args.source,
                    severity=args.severity, ablation=args.ablation, n=args.n, world_model=args.world_model,
                    idm=args.idm, overrides=parse_overrides(args.set), tag=args.tag, preset=args.preset)
    path = run_eval(spec, args.out, workers=args.workers)
    records = load_records(path)
    wins = sum(r["success"] for r in records)
    plan = sum(r["plan_s"] for r in records) / len(records)
    print(f"{spec.name}: success {wins}/{len(records)} = {wins / len(records):.2f}, planning {plan:.1f} s/episode")
    print(f"episodes: {path}")
    return 0
