#!/usr/bin/env python3
"""When a preset's default changes, keep each eval run named for what it ran.

An untagged run is the preset's current default, and `gvpwm eval run` resumes a run by its name. So when a preset
changes (session 29: the tuned preset compiles the solver's gradient), the runs made before the change must leave
the untagged names, or a resumed run would pool two configurations, and runs made with the new setting as an
override come back as the untagged ones. For every GVP-WM run of PRESET (any env, source, ablation):
- runs whose spec lacks FIELD in its overrides ran the old value: they get FIELD=OLD written into their overrides,
  and the untagged one and those tagged seedK are retagged OLDTAG and OLDTAG_seedK;
- runs tagged NEWTAG or NEWTAG_<rest> whose overrides set FIELD to NEW become untagged or <rest>, with FIELD
  dropped from their overrides (it is the preset's now).
Runs on a candidate world model (spec world_model set) keep their tags and only gain FIELD=OLD where they lack it.
Every record says which value it ran with (its RECORDED key, e.g. `compiled`; absent means false): a run without
FIELD in its overrides whose records say NEW was made after the change and stays; any other run's records must
agree with its new spec. Records are rewritten with their new tag and setting and `retagged_from`. A target name
that is taken stops the script before anything moves.

    .venv/bin/python scripts/retag_runs.py --preset tuned --field compile --old false --new true \
        --old-tag eager --new-tag compiled --recorded compiled [--dry-run]
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from gvpwm_ros.eval.runner import EvalSpec, load_records

ROOT = Path(__file__).resolve().parent.parent
SEED_TAG = re.compile(r"^seed\d+$")


def new_spec(spec: dict, field: str, old, new, old_tag: str, new_tag: str) -> dict | None:
    """The spec a run gets, or None where it stays as it is."""
    if spec["method"] != "gvpwm":
        return None
    overrides, tag = dict(spec.get("overrides") or {}), spec.get("tag", "")
    candidate = bool(spec.get("world_model"))  # a candidate world model's run keeps its tag
    if field not in overrides:  # made with the old default
        overrides[field] = old
        if not candidate and (tag == "" or SEED_TAG.match(tag)):
            tag = f"{old_tag}_{tag}" if tag else old_tag
        return {**spec, "overrides": overrides, "tag": tag}
    if not candidate and overrides[field] == new and (tag == new_tag or tag.startswith(new_tag + "_")):
        del overrides[field]
        return {**spec, "overrides": overrides, "tag": tag[len(new_tag) + 1:]}
    return None


def plan(runs: Path, preset: str, field: str, old, new, old_tag: str, new_tag: str,
         recorded: str) -> list[tuple[str, dict, str]]:
    """[(run name, its new spec, its new name)], checked: records agree with the spec, no two runs end at one
    name."""
    moves = []
    for spec_path in sorted(runs.glob("*.spec.json")):
        spec = json.loads(spec_path.read_text())
        if spec.get("preset") != preset:
            continue
        name = spec_path.name[: -len(".spec.json")]
        seen = {r.get(recorded, False) or False for r in load_records(runs / f"{name}.jsonl")}
        if field not in (spec.get("overrides") or {}) and seen == {new}:
            continue  # made after the change: the preset's value
        spec_new = new_spec(spec, field, old, new, old_tag, new_tag)
        if spec_new is None:
            continue
        want = spec_new["overrides"].get(field, new)
        if seen != {want}:
            raise SystemExit(f"{name}: records say {recorded} = {sorted(map(str, seen))}, the run would say {want}")
        moves.append((name, spec_new, EvalSpec(**spec_new).name))
    targets = [t for _, _, t in moves]
    staying = {p.name[: -len(".spec.json")] for p in runs.glob("*.spec.json")} - {n for n, _, _ in moves}
    taken = sorted({t for t in targets if targets.count(t) > 1 or t in staying})
    if taken:
        raise SystemExit(f"retagging would put two runs at {', '.join(taken)}")
    return moves


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", required=True, choices=("paper", "tuned"))
    p.add_argument("--field", required=True, help="the GVPWMConfig field whose preset value changed")
    p.add_argument("--old", required=True, type=json.loads, help="its value before, as JSON (e.g. false)")
    p.add_argument("--new", required=True, type=json.loads, help="its value now, as JSON (e.g. true)")
    p.add_argument("--old-tag", required=True, help="tag for the untagged and seedK runs made before (e.g. eager)")
    p.add_argument("--new-tag", required=True, help="tag of the runs made with the new value as an override")
    p.add_argument("--recorded", required=True,
                   help="the record key that says which value an episode ran with (e.g. compiled; absent: false)")
    p.add_argument("--runs", type=Path, default=ROOT / "results" / "eval" / "runs")
    p.add_argument("--dry-run", action="store_true", help="print what would change, change nothing")
    args = p.parse_args()

    moves = plan(args.runs, args.preset, args.field, args.old, args.new, args.old_tag, args.new_tag, args.recorded)
    for name, spec, new in moves:
        print(f"{name} -> {new}  overrides {json.dumps(spec['overrides'])}")
    if args.dry_run:
        return
    # Read everything first, then remove the old names, then write: a chain of renames never overwrites a run.
    staged = []
    for name, spec, new in moves:
        records = load_records(args.runs / f"{name}.jsonl")
        for r in records:
            if new != name:
                r["retagged_from"] = r.get("retagged_from") or name
            r.update(tag=spec["tag"], setting=new)
        staged.append((new, spec, records))
    for name, _, _ in moves:
        for suffix in (".jsonl", ".spec.json"):
            (args.runs / f"{name}{suffix}").unlink()
    for new, spec, records in staged:
        (args.runs / f"{new}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
        (args.runs / f"{new}.spec.json").write_text(json.dumps(spec, indent=1))
    print(f"{len(moves)} runs rewritten")


if __name__ == "__main__":
    main()
