#!/usr/bin/env python3
"""When a candidate world model becomes the shipped default, make its eval runs the default's.

The runs made on the old default move to ARCHIVE/runs. Their report is `gvpwm eval report --out ARCHIVE`,
which sessions 9 and 12 made by hand for v2 and v3. Every world-model run of the env moves: GVP-WM,
its ablations, MPC-CEM and MPC-GD, whatever their tag, because all of them were made before the switch. UniPi's runs
stay, since they load the inverse-dynamics model and that does not change. The candidate's runs, tagged TAG or
TAG_<rest>, come back as the default's: tag "" or <rest> (with --new-tag NEW: NEW or NEW_<rest>, so that a
candidate's compiled-preset runs, tagged compiled_X, come back as the default's `compiled` ones), world_model None,
each record with `retagged_from` naming the archived original. A candidate run whose records name another checkpoint than CHECKPOINT (the new default, by
sha256) stops the script before anything moves.

    .venv/bin/python scripts/promote_candidate.py --env pusht --tag v4blur --archive results/eval/v4_model \
        --checkpoint gvpwm_ros/checkpoints/pusht_wm.pt [--dry-run]
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from gvpwm_ros.eval.runner import EvalSpec, checkpoint_digest

ROOT = Path(__file__).resolve().parent.parent


def read_records(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def candidate_tag(tag: str, prefix: str, new: str = "") -> str | None:
    """The default's tag for a candidate run's tag ("v4blur" -> "", "v4blur_seed1" -> "seed1"; with new
    "compiled": "compiled", "compiled_seed1"); None: not one."""
    if tag == prefix:
        return new
    if not tag.startswith(prefix + "_"):
        return None
    rest = tag[len(prefix) + 1:]
    return f"{new}_{rest}" if new else rest


def plan(runs: Path, env: str, prefix: str, sha16: str, new: str = "") -> tuple[list[str], list[tuple[str, dict]]]:
    """(names of the runs to archive, [(archived name, the default's spec)] for the candidate's runs)."""
    archive, promote = [], []
    for spec_path in sorted(runs.glob("*.spec.json")):
        spec = json.loads(spec_path.read_text())
        if spec["env"] != env or spec["method"] == "unipi":
            continue
        name = spec_path.name[: -len(".spec.json")]
        archive.append(name)
        new_tag = candidate_tag(spec.get("tag", ""), prefix, new)
        if new_tag is None:
            continue
        shas = {(r.get("models") or {}).get("world_model") for r in read_records(runs / f"{name}.jsonl")}
        if shas != {sha16}:
            raise SystemExit(f"{name}: its records name world models {sorted(map(str, shas))}, not {sha16}")
        promote.append((name, {**spec, "world_model": None, "tag": new_tag}))
    return archive, promote


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", required=True, choices=("pusht", "wall"))
    p.add_argument("--tag", required=True, help="the candidate runs' tag (their tags are TAG or TAG_<rest>)")
    p.add_argument("--new-tag", default="", help="the promoted runs' tag prefix (default: none, TAG -> untagged)")
    p.add_argument("--archive", required=True, type=Path, help="folder for the old default's runs (ARCHIVE/runs)")
    p.add_argument("--checkpoint", required=True, type=Path, help="the new default (the candidate's bytes)")
    p.add_argument("--runs", type=Path, default=ROOT / "results" / "eval" / "runs")
    p.add_argument("--dry-run", action="store_true", help="print what would move, move nothing")
    args = p.parse_args()

    sha16 = checkpoint_digest(args.checkpoint)
    archive, promote = plan(args.runs, args.env, args.tag, sha16, args.new_tag)
    dest = args.archive / "runs"
    clashes = [n for n in archive if (dest / f"{n}.jsonl").exists()]
    if clashes:
        raise SystemExit(f"already archived in {dest}: {', '.join(clashes)}")
    for name in archive:
        print(f"archive  {name}")
    for name, spec in promote:
        print(f"promote  {name} -> {EvalSpec(**spec).name}")
    if args.dry_run:
        return
    dest.mkdir(parents=True, exist_ok=True)
    for name in archive:
        for suffix in (".jsonl", ".spec.json"):
            shutil.move(args.runs / f"{name}{suffix}", dest / f"{name}{suffix}")
    origin = f"{args.archive.name}/runs"  # as the archive names it: results/eval/<archive>/runs
    for name, spec in promote:
        new = EvalSpec(**spec).name
        records = read_records(dest / f"{name}.jsonl")
        for r in records:
            r.update(tag=spec["tag"], setting=new, retagged_from=f"{origin}/{name}")
        (args.runs / f"{new}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
        (args.runs / f"{new}.spec.json").write_text(json.dumps(spec, indent=1))
    print(f"{len(archive)} runs archived in {dest}, {len(promote)} promoted")


if __name__ == "__main__":
    main()
