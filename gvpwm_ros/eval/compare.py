"""Which eval runs to pool over planner seeds, and which to compare task by task (gvpwm_ros/eval/stats.py).

Seeds pooled: runs of one configuration (setting, preset, ablation, checkpoint, overrides) on the same tasks that
differ only in the planner seed, and whose tags say they belong together: TAG with TAG_seed1, TAG_seed2, ... (the
untagged run with seed1, seed2, ...), as docs/reproduce.md names them. The tag keeps apart two runs of one seed that
the code between them changed (a new summation order acts as a new seed).

Paired: GVP-WM against each baseline on the same tasks (the issue's targets compare them), and a world-model
variant against the shipped default at the same planner seed. GVP-WM's seeds against a baseline: per task, the
share of seeds that solved it against the baseline's (a single run: 0 or 1), tested with the task as the unit
(stats.task_difference).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from gvpwm_ros.eval.runner import checkpoint_digest, load_records
from gvpwm_ros.eval.stats import paired_outcomes, task_difference, wilson_interval

BASELINES = ("unipi", "mpc_cem", "mpc_gd")


@dataclass(frozen=True)
class Run:
    """One run of a split (results/eval/<split>): its spec (the command's settings) and its episode records."""

    name: str
    spec: dict
    records: tuple[dict, ...]

    @cached_property
    def outcomes(self) -> dict[str, bool]:
        return {r["task_id"]: bool(r["success"]) for r in self.records}

    @cached_property
    def checkpoint(self) -> str:
        """The sha256 prefix(es) of the checkpoint(s) the records name ("" for runs from before the stamps)."""
        return ", ".join(sorted({v for r in self.records for v in (r.get("models") or {}).values()}))

    @property
    def seed(self) -> int:
        return int(self.spec.get("overrides", {}).get("seed", 0))

    @property
    def family(self) -> str:
        """The tag without its seed suffix ("h256_s17_seed2" -> "h256_s17", "seed1" -> "")."""
        return re.sub(r"(^|_)seed\d+$", "", self.spec.get("tag", ""))

    def setting(self, with_seed: bool) -> tuple:
        """What two runs must share to be compared: everything the spec sets, the seed optionally."""
        s = self.spec
        overrides = {k: v for k, v in s.get("overrides", {}).items() if with_seed or k != "seed"}
        return (s["env"], s["horizon"], s["method"], s["source"], s.get("severity"), s.get("ablation"),
                s.get("preset"), json.dumps(overrides, sort_keys=True), s.get("video_seed", 0), s.get("look", "default"))


def load_runs(split_dir: Path) -> list[Run]:
    """Every run of a split (its committed table with the working runs over it, gvpwm_ros.eval.archive)."""
    from gvpwm_ros.eval.archive import merged

    return [Run(r.name, r.spec, tuple(r.records)) for r in merged(split_dir).values()]


def _preset(run: Run) -> str:
    return run.spec.get("preset") or "paper"


def _successes(run: Run) -> int:
    return sum(run.outcomes.values())


def pool_seeds(runs: list[Run]) -> list[dict]:
    """One row per configuration run with two or more planner seeds on the same tasks: the pooled success and its
    95 % Wilson interval (episodes of different seeds on one task are not independent, so the interval is a
    little narrower than the truth; it is still far more honest than one run's count)."""
    rows = []
    for members in seed_families(runs):
        first = members[0].spec
        k = sum(_successes(r) for r in members)
        n = sum(len(r.records) for r in members)
        lo, hi = wilson_interval(k, n)
        row = {"env": first["env"], "horizon": first["horizon"], "method": first["method"],
               "preset": _preset(members[0]), "source": first["source"], "tag": members[0].family,
               "checkpoint": members[0].checkpoint, "seeds": [r.seed for r in members],
               "runs": [r.name for r in members], "per_seed": [_successes(r) for r in members],
               "tasks": len(members[0].records), "episodes": n, "successes": k, "success": round(k / n, 4),
               "ci95": [round(lo, 4), round(hi, 4)],
               "plan_s_mean": round(sum(x["plan_s"] for r in members for x in r.records) / n, 2)}
        for field in ("severity", "ablation"):
            if first.get(field) is not None:
                row[field] = first[field]
        overrides = {k: v for k, v in first.get("overrides", {}).items() if k != "seed"}
        if overrides:
            row["overrides"] = overrides
        rows.append(row)
    return sorted(rows, key=lambda r: (r["env"], r["horizon"], r["method"], r["source"], r["preset"], r["tag"],
                                       r["checkpoint"]))


def seed_families(runs: list[Run]) -> list[list[Run]]:
    """Runs of one configuration, tag family and checkpoint on the same tasks that differ only in the planner seed,
    two or more, ordered by seed (one run per seed: a seed run twice counts by its first name)."""
    groups: dict[tuple, dict[int, Run]] = {}
    for run in sorted(runs, key=lambda r: r.name):
        key = (*run.setting(with_seed=False), run.family, run.checkpoint, tuple(sorted(run.outcomes)))
        groups.setdefault(key, {}).setdefault(run.seed, run)
    return [[by_seed[k] for k in sorted(by_seed)] for by_seed in groups.values() if len(by_seed) >= 2]


def _pair_row(kind: str, a: Run, b: Run) -> dict:
    p = paired_outcomes(a.outcomes, b.outcomes)
    row = {"kind": kind, "env": a.spec["env"], "horizon": a.spec["horizon"], "source": a.spec["source"],
           "a": a.name, "b": b.name, "a_method": a.spec["method"], "a_preset": _preset(a),
           "b_method": b.spec["method"], "b_preset": _preset(b), "tasks": p.tasks,
           "a_successes": p.both + p.a_only, "b_successes": p.both + p.b_only, "both": p.both, "a_only": p.a_only,
           "b_only": p.b_only, "neither": p.neither, "p_value": round(p.p_value, 4)}
    if a.spec.get("severity") is not None:
        row["severity"] = a.spec["severity"]
    return row


def _baseline_of(a: Run, b: Run) -> bool:
    """Whether baseline run b is what GVP-WM run a is compared with: its env and horizon, and UniPi on the same
    video source and severity, MPC-CEM and MPC-GD (which see no video) against GVP-WM's oracle run."""
    same = ((a.spec["env"], a.spec["horizon"], a.spec.get("look", "default"))
            == (b.spec["env"], b.spec["horizon"], b.spec.get("look", "default")))
    if b.spec["method"] == "unipi":
        same &= ((a.spec["source"], a.spec.get("severity"), a.spec.get("video_seed", 0))
                 == (b.spec["source"], b.spec.get("severity"), b.spec.get("video_seed", 0)))
    else:
        same &= a.spec["source"] == "oracle"
    return same and bool(set(a.outcomes) & set(b.outcomes))


def _untagged(runs: list[Run]) -> list[Run]:
    return [r for r in runs if not r.spec.get("tag") and not r.spec.get("ablation")]


def paired_against_baselines(runs: list[Run]) -> list[dict]:
    """Each untagged GVP-WM run (no ablation) against each untagged baseline run (_baseline_of)."""
    plain = _untagged(runs)
    return [_pair_row("baseline", a, b) for a in plain if a.spec["method"] == "gvpwm"
            for b in plain if b.spec["method"] in BASELINES and _baseline_of(a, b)]


def seeds_against_baselines(runs: list[Run]) -> list[dict]:
    """The untagged GVP-WM run with its seeds (seed1, seed2, ...: its seed_families entry) against each baseline it
    is paired with: per task, the share of its seeds that solved it minus the baseline's success, and
    stats.task_difference of those (mean, 95 % interval over tasks, sign-flip p). Ahead and behind count the tasks
    where the share is above or below the baseline's."""
    plain = _untagged(runs)
    rows = []
    for seeds in seed_families(runs):
        a = seeds[0]
        if a.spec["method"] != "gvpwm" or a.spec.get("tag") or a.spec.get("ablation"):  # an untagged run's family
            continue
        for b in (r for r in plain if r.spec["method"] in BASELINES and _baseline_of(a, r)):
            tasks = sorted(set(b.outcomes) & set(a.outcomes))  # a family's runs share their tasks
            share = {t: sum(r.outcomes[t] for r in seeds) / len(seeds) for t in tasks}
            diffs = [share[t] - b.outcomes[t] for t in tasks]
            test = task_difference(diffs)
            row = {"env": a.spec["env"], "horizon": a.spec["horizon"], "source": a.spec["source"],
                   "a": a.name, "b": b.name, "a_method": "gvpwm", "a_preset": _preset(a),
                   "b_method": b.spec["method"], "b_preset": _preset(b), "seeds": [r.seed for r in seeds],
                   "tasks": len(tasks), "a_successes": sum(r.outcomes[t] for r in seeds for t in tasks),
                   "a_episodes": len(tasks) * len(seeds), "b_successes": sum(b.outcomes[t] for t in tasks),
                   "tasks_a_ahead": sum(x > 0 for x in diffs), "tasks_b_ahead": sum(x < 0 for x in diffs),
                   "difference": round(test["difference"], 4), "ci95": [round(x, 4) for x in test["ci95"]],
                   "p_value": round(test["p_value"], 4)}
            if a.spec.get("severity") is not None:
                row["severity"] = a.spec["severity"]
            rows.append(row)
    return rows


def default_checkpoints(envs: set[str]) -> dict[str, str]:
    """env -> the sha256 prefix of its shipped default world model (the one a run without --world-model loads)."""
    from gvpwm_ros.planning.factory import default_checkpoint

    out = {}
    for env in sorted(envs):
        path = Path(default_checkpoint(env, "wm"))
        if path.exists():
            out[env] = checkpoint_digest(path)
    return out


def paired_against_default_model(runs: list[Run], defaults: dict[str, str]) -> list[dict]:
    """Each run on another world model than the shipped default against the default's run of the same
    configuration and planner seed (the same tasks): which model plans better, with the seed held fixed."""
    by_setting: dict[tuple, list[Run]] = {}
    for run in runs:
        if run.spec["method"] != "unipi":
            by_setting.setdefault(run.setting(with_seed=True), []).append(run)
    rows = []
    for group in by_setting.values():
        reference = [r for r in group if r.checkpoint == defaults.get(r.spec["env"])]
        if not reference:
            continue
        ref = max(reference, key=lambda r: (len(r.records), -len(r.spec.get("tag", ""))))  # the fullest run
        for run in group:
            if run.checkpoint and run.checkpoint != ref.checkpoint and set(run.outcomes) & set(ref.outcomes):
                rows.append(_pair_row("world_model", run, ref))
    return sorted(rows, key=lambda r: (r["env"], r["horizon"], r["source"], r["a"]))



def generated_against_baselines(runs: list[Run]) -> list[dict]:
    """GVP-WM on generated plans (its untagged runs, one per generation seed) against UniPi on the same plans (its
    runs of the same seeds) and MPC-CEM (no video), the task as the unit: per task, the share of A's generation
    seeds that solved it minus B's share, tested with stats.task_difference."""
    plain = [r for r in _untagged(runs) if r.spec.get("preset", "paper") in ("tuned", "paper")]
    rows = []
    for env, horizon in sorted({(r.spec["env"], r.spec["horizon"]) for r in plain}):
        def family(method: str, source: str, preset: str | None = None) -> dict[int, Run]:
            found: dict[int, Run] = {}
            for r in sorted(plain, key=lambda r: r.name):
                s = r.spec
                if ((s["env"], s["horizon"], s["method"], s["source"]) == (env, horizon, method, source)
                        and (preset is None or s.get("preset") == preset) and not s.get("overrides", {}).get("seed")):
                    found.setdefault(s.get("video_seed", 0), r)
            return found

        a = family("gvpwm", "generated", "tuned")
        if not a:
            continue
        for b_method, b in (("unipi", family("unipi", "generated")), ("mpc_cem", family("mpc_cem", "none"))):
            if b_method == "unipi":
                b = {k: v for k, v in b.items() if k in a}
            if not b:
                continue
            tasks = sorted(set.intersection(*(set(r.outcomes) for r in (*a.values(), *b.values()))))
            if not tasks:
                continue
            share_a = {t: sum(r.outcomes[t] for r in a.values()) / len(a) for t in tasks}
            share_b = {t: sum(r.outcomes[t] for r in b.values()) / len(b) for t in tasks}
            test = task_difference([share_a[t] - share_b[t] for t in tasks])
            rows.append({"env": env, "horizon": horizon, "a": sorted(r.name for r in a.values()),
                         "b": sorted(r.name for r in b.values()), "b_method": b_method,
                         "video_seeds": sorted(a), "tasks": len(tasks),
                         "a_successes": sum(r.outcomes[t] for r in a.values() for t in tasks),
                         "a_episodes": len(tasks) * len(a),
                         "b_successes": sum(r.outcomes[t] for r in b.values() for t in tasks),
                         "b_episodes": len(tasks) * len(b),
                         "tasks_a_ahead": sum(share_a[t] > share_b[t] for t in tasks),
                         "tasks_b_ahead": sum(share_a[t] < share_b[t] for t in tasks),
                         "difference": round(test["difference"], 4), "ci95": [round(x, 4) for x in test["ci95"]],
                         "p_value": round(test["p_value"], 4)})
    return rows
