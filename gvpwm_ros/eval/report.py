"""`gvpwm eval report`: a split's runs -> results/eval/<split>/summary.json and REPORT.md (the paper's tables, plots).

The runs are the split's committed table (gvpwm_ros/eval/archive.py) with the working runs folded in; everything
written is made from the table alone, so it rebuilds byte for byte from a fresh clone.

Table 1: success by method and video source over Push-T T 25/50/80 and Wall T 25/50. Table 2: planning time per
episode. Table 3: motion blur (MB-3/5/10) and the synthetic failure modes at Push-T T=25. Table 4: the Appendix B
ablations. A cell is empty where that setting was not run; each cell says how many episodes it holds. Then the
uncertainty (gvpwm_ros/eval/compare.py, also in comparisons.json): planner seeds pooled with 95 % intervals, and
paired tests of GVP-WM against the baselines and of world-model variants against the default, task by task.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from gvpwm_ros.envs.pusht_looks import LOOKS
from gvpwm_ros.eval import compare
from gvpwm_ros.eval.archive import ARCHIVE, fold
from gvpwm_ros.eval.stats import wilson_interval

SETTINGS = [("pusht", 25), ("pusht", 50), ("pusht", 80), ("wall", 25), ("wall", 50)]
METHOD_NAMES = {"mpc_cem": "MPC-CEM", "mpc_gd": "MPC-GD", "unipi": "UniPi", "gvpwm": "GVP-WM"}
FIRST = 20
"""Ablations and variants run on a task set's first FIRST tasks; longer runs also report their success there."""
SOURCE_ORDER = ["none", "oracle", "mb3", "mb5", "mb10", "teleport", "bilocation", "morph", "rigid_violation"]


def summarise(runs: list[compare.Run]) -> list[dict]:
    """Flat rows {env, horizon, method, source, episodes, success, plan_s_mean} (+ severity, tag, extra figures)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for run in sorted(runs, key=lambda r: r.name):
        for r in run.records:
            key = (r["env"], r["horizon"], r["method"], r["source"], r.get("severity"), r.get("tag", ""),
                   _preset(r), r.get("look", "default"))
            groups[key].append(r)
    rows = []
    for (env, horizon, method, source, severity, tag, preset, look), rs in sorted(groups.items(),
                                                                                   key=lambda kv: str(kv[0])):
        row = {"env": env, "horizon": horizon, "method": method, "source": source, "episodes": len(rs),
               "success": round(float(np.mean([r["success"] for r in rs])), 4),
               "plan_s_mean": round(float(np.mean([r["plan_s"] for r in rs])), 2),
               "position_error_median": round(float(np.median([r["position_error"] for r in rs])), 2)}
        row["success_ci95"] = [round(x, 4) for x in wilson_interval(sum(bool(r["success"]) for r in rs), len(rs))]
        if len(rs) > FIRST:  # what the shorter runs on the first tasks (ablations, variants) compare with
            first = sorted(rs, key=lambda r: r["task_id"])[:FIRST]
            row[f"success_first_{FIRST}"] = round(float(np.mean([r["success"] for r in first])), 4)
        if severity is not None:
            row["severity"] = severity
        if tag:
            row["tag"] = tag
        if preset != "paper":
            row["preset"] = preset
        if look != "default":
            row["look"] = look
        if source == "generated":  # the generation seeds pooled in this row
            row["video_seeds"] = sorted({r.get("video_seed", 0) for r in rs})
        stamps = [r.get("code") or {} for r in rs]  # gvpwm_ros.eval.runner.code_version, absent on older runs
        row["code_commits"] = sorted({c["commit"][:10] for c in stamps if c.get("commit")})
        models = {f"{k} {v}" for r in rs for k, v in (r.get("models") or {}).items()}  # runner.model_version
        row["models"] = sorted(models)
        speeds = [r["machine"]["gflops"] for r in rs if r.get("machine")]  # eval.machine, absent on older runs
        if speeds:
            row["worker_gflops_median"] = round(float(np.median(speeds)), 1)
        steals = [r["machine"]["episode_steal"] for r in rs if (r.get("machine") or {}).get("episode_steal") is not None]
        if steals:
            row["episode_steal_mean"] = round(float(np.mean(steals)), 3)
        if any(c.get("dirty") for c in stamps):
            row["episodes_uncommitted_code"] = sum(bool(c.get("dirty")) for c in stamps)
        if env == "pusht":
            row["angle_error_deg_median"] = round(float(np.median([r["angle_error_deg"] for r in rs])), 2)
            row["coverage_mean"] = round(float(np.mean([r["coverage"] for r in rs])), 3)
        rows.append(row)
    return rows


def _cell(rows: list[dict], key: str = "success", preset: str = "paper", first: bool = False, **match) -> str:
    """One table cell; with first=True a longer run's success is given on the first FIRST tasks too (Table 4:
    the ablations ran there, and the tasks differ in difficulty)."""
    hits = [r for r in rows if all(r.get(k) == v for k, v in match.items()) and not r.get("tag")
            and "severity" not in r and "look" not in r and _preset(r) == preset]
    if not hits:
        return ""
    r = hits[0]
    value = f"{r[key]:.2f}" if key == "success" else f"{r[key]:.1f}"
    if first and key == "success" and f"success_first_{FIRST}" in r:
        return f"{r[f'success_first_{FIRST}']:.2f} (n={FIRST}; {value} on n={r['episodes']})"
    return value if r["episodes"] == 50 else f"{value} (n={r['episodes']})"


def _preset(r: dict) -> str:
    """The GVP-WM preset of a record or summary row (records and rows of the paper's configuration carry none)."""
    return r.get("preset", "paper")


def _display(method: str, preset: str = "paper") -> str:
    """A method's name in the tables. GVP-WM runs on its default, the tuned preset (planning.config.tuned_config);
    GVP-WM on the paper's Appendix C values is its own row, "GVP-WM paper"."""
    name = METHOD_NAMES.get(method, method)
    if method in ("mpc_cem", "mpc_gd", "unipi"):
        return name
    return name if preset == "tuned" else f"{name} {preset}"


def _table(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def _with_seeds(cell: str, pooled: list[dict], **match) -> str:
    """A Table 1 cell with the untagged run's seed family pooled (compare.pool_seeds' row with seed 0 in it), so
    that a lucky or unlucky seed 0 is read beside the rate: "0.92 (0.88 over 23 seeds)"."""
    hits = [p for p in pooled if all(p.get(k) == v for k, v in match.items()) and p["tag"] == "" and 0 in p["seeds"]
            and not any(p.get(k) for k in ("severity", "ablation", "overrides"))]
    return f"{cell} ({hits[0]['success']:.2f} over {len(hits[0]['seeds'])} seeds)" if cell and hits else cell


def render_report(rows: list[dict], split: str = "val", pooled: list[dict] | None = None) -> str:
    """The report's markdown for one task split; `pooled` (compare.pool_seeds' rows) adds the rate over planner
    seeds to Table 1's cells that have them."""
    cols = [f"{'Push-T' if e == 'pusht' else 'Wall'} T={t}" for e, t in SETTINGS]
    use = ("the validation split: every choice of preset, model or option is made here" if split == "val" else
           "the test split: for reporting only, never for a choice")
    out = [f"# Evaluation report: {split} tasks", "",
           f"Success on the {split} task sets (gvpwm_ros/tasksets/{split}; {use}), 50 tasks per setting unless n= "
           "says otherwise, same world model for every world-model planner outside the tagged variants (the "
           "code-versions table names each run's checkpoint). GVP-WM is the tuned preset unless marked paper. "
           f"Made by `gvpwm eval report --split {split}` from results/eval/{split}/{ARCHIVE}. In Tables 3 and 4, where "
           f"shorter runs used a set's first {FIRST} tasks, a cell \"a (n={FIRST}; b on n=50)\" gives a longer run's "
           f"success a on those {FIRST} tasks and b on all of its own. In Table 1, \"a (b over k seeds)\" is the "
           "untagged run's success a and the rate b pooled over it and its k - 1 seedK runs.", "",
           "## Table 1: success rate", ""]
    body = []
    for method in ("mpc_cem", "mpc_gd"):
        body.append([METHOD_NAMES[method]] + [_cell(rows, env=e, horizon=t, method=method, source="none")
                                              for e, t in SETTINGS])
    for method, preset in (("unipi", "paper"), ("gvpwm", "tuned"), ("gvpwm", "paper")):
        for source in ("oracle", "generated", "mb10", "teleport", "bilocation", "morph", "rigid_violation"):
            cells = [_with_seeds(_cell(rows, env=e, horizon=t, method=method, source=source, preset=preset),
                                 pooled or [], env=e, horizon=t, method=method, source=source, preset=preset)
                     for e, t in SETTINGS]
            if any(cells):
                body.append([f"{_display(method, preset)} ({source})"] + cells)
    out += [_table(["Method"] + cols, body), "", "## Table 2: planning time per episode (s, these 2 CPU cores)", ""]
    body = []
    for method, source, preset in (("mpc_cem", "none", "paper"), ("mpc_gd", "none", "paper"),
                                   ("gvpwm", "oracle", "tuned"), ("gvpwm", "oracle", "paper"),
                                   ("unipi", "oracle", "paper")):
        body.append([_display(method, preset)] + [_cell(rows, "plan_s_mean", env=e, horizon=t, method=method,
                                                        source=source, preset=preset) for e, t in SETTINGS])
    out += [_table(["Method"] + cols, body), "", "## Table 3: degraded video plans, Push-T T=25", ""]
    sources = [s for s in SOURCE_ORDER if s != "none"]
    body = [[_display(m, p)] + [_cell(rows, env="pusht", horizon=25, method=m, source=s, preset=p, first=True)
                                 for s in sources]
            for m, p in (("gvpwm", "tuned"), ("gvpwm", "paper"), ("unipi", "paper"))]
    out += [_table(["Method"] + sources, body), "", "## Table 4: ablations of GVP-WM, Push-T T=25", ""]
    ablations = sorted({r["method"] for r in rows if r["method"] not in METHOD_NAMES})
    body = []
    for preset in ("tuned", "paper"):  # each preset's ablations next to the preset itself
        for method in (*ablations, "gvpwm"):
            cells = [_cell(rows, env="pusht", horizon=25, method=method, source=s, preset=preset, first=True)
                     for s in ("oracle", "generated", "mb10", "none")]
            if any(cells):
                body.append([_display(method, preset)] + cells)
    out += [_table(["Variant", "oracle", "generated", "mb10", "none"], body), ""]
    out += _looks_table(rows)
    in_looks = _look_groups(rows)  # their rows are in Table 5
    variants = [r for r in rows if (r.get("tag") or "severity" in r) and (
        r["env"], r["horizon"], r["method"], _preset(r), r["source"], r.get("tag", "")) not in in_looks]
    if variants:
        out += ["## Other runs (tagged variants, severities)", ""]
        body = [[r["env"], str(r["horizon"]), _display(r["method"], _preset(r)), r["source"],
                 str(r.get("severity", "")), r.get("tag", ""),
                 str(r["episodes"]), f"{r['success']:.2f}", "{:.2f} to {:.2f}".format(*r["success_ci95"]),
                 f"{r['position_error_median']:.1f}", f"{r.get('angle_error_deg_median', float('nan')):.1f}",
                 f"{r['plan_s_mean']:.1f}"] for r in variants]
        out += [_table(["env", "T", "method", "source", "severity", "tag", "episodes", "success", "95 % interval",
                        "median position error", "median angle error (deg)", "plan s / episode"], body), ""]
    stamped = [r for r in rows if r.get("code_commits")]
    if stamped:
        out += ["## Code versions", "",
                "The commit each run's episodes were made with (runs from before records were stamped carry none). "
                "Episodes made with uncommitted changes in "
                "gvpwm_ros/ are counted: such a run may not reproduce from its commit. The checkpoint column names the "
                "checkpoint the planner loaded (runs from before checkpoints were stamped carry none). The last "
                "two columns are the median speed of the run's workers at their start (gvpwm_ros/eval/machine.py: "
                "a one-thread 500 x 512 x 512 product; 49 to 124 GFLOP/s seen here) and the "
                "mean share of the CPU time the host took (steal) during its episodes; the oldest runs carry "
                "neither. Planning times compare only between runs at similar speeds and steal.", ""]
        body = [[r["env"], str(r["horizon"]), _display(r["method"], _preset(r)),
                 r["source"] + (f" (look {r['look']})" if "look" in r else ""),
                 str(r.get("severity", "")), r.get("tag", ""), str(r["episodes"]), ", ".join(r["code_commits"]),
                 str(r.get("episodes_uncommitted_code", 0)), ", ".join(r["models"]),
                 str(r.get("worker_gflops_median", "")), str(r.get("episode_steal_mean", ""))] for r in stamped]
        out += [_table(["env", "T", "method", "source", "severity", "tag", "episodes", "commits",
                        "episodes with uncommitted code", "checkpoint sha256 (first 16)", "worker GFLOP/s",
                        "steal"], body), ""]
    return "\n".join(out)


def _look_groups(rows: list[dict]) -> dict[tuple, dict[str, dict]]:
    """(env, T, method, preset, source, tag) -> look -> row, for the configurations run in a look other than the
    own one (their own-look row included)."""
    keys = {(r["env"], r["horizon"], r["method"], _preset(r), r["source"], r.get("tag", "")) for r in rows
            if "look" in r}
    groups: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        key = (r["env"], r["horizon"], r["method"], _preset(r), r["source"], r.get("tag", ""))
        if key in keys and "severity" not in r:
            groups.setdefault(key, {})[r.get("look", "default")] = r
    return groups


def _looks_table(rows: list[dict]) -> list[str]:
    """Table 5: one configuration per row, its success in each camera look (envs/pusht_looks.py) with the 95 %
    interval, and each other look's success as a share of the own look's; a column for each look run."""
    groups = _look_groups(rows)
    if not groups:
        return []
    out = ["## Table 5: another camera (the same tasks drawn in other looks)", "",
           "Success per camera look (gvpwm_ros/envs/pusht_looks.py; studio and workshop are the looks choices are made "
           "on, lab and night are held out of training and choices), the 95 % interval and, in brackets, the share of the own "
           "(default) look's success. A tag names the world model (docs/models.md); untagged is the shipped one.", ""]
    looks = [look for look in LOOKS if look == "default" or any(look in g for g in groups.values())]
    body = []
    for (env, horizon, method, preset, source, tag), by_look in sorted(groups.items(), key=lambda kv: str(kv[0])):
        own = by_look.get("default")
        cells = []
        for look in looks:
            r = by_look.get(look)
            if r is None:
                cells.append("")
                continue
            cell = "{:.2f} ({:.2f} to {:.2f}".format(r["success"], *r["success_ci95"])
            cell += f", n={r['episodes']})" if r["episodes"] != 50 else ")"
            if look != "default" and own and own["success"] > 0:
                cell += f" [{r['success'] / own['success']:.2f}]"
            cells.append(cell)
        body.append([f"{'Push-T' if env == 'pusht' else 'Wall'} T={horizon}", _display(method, preset), source,
                     tag or "shipped"] + cells)
    return out + [_table(["setting", "method", "source", "world model"] + looks, body), ""]


def seed_list(seeds: list[int]) -> str:
    """Planner seeds as a reader scans them: runs of three or more consecutive seeds as "a to b" ([0, 1, 2, 5, 7, 8]
    -> "0 to 2, 5, 7, 8")."""
    parts, i = [], 0
    seeds = sorted(seeds)
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        parts += [f"{seeds[i]} to {seeds[j]}"] if j - i >= 2 else [str(k) for k in seeds[i : j + 1]]
        i = j + 1
    return ", ".join(parts)


def _p(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def render_comparisons(pooled: list[dict], baselines: list[dict], models: list[dict],
                       seeded: list[dict] | None = None, generated: list[dict] | None = None) -> str:
    """The report's sections on uncertainty (compare.py's rows): seeds pooled with intervals, and the paired tests."""
    def table(header: list[str], body: list[list[str]]) -> str:
        return _table(header, body) if body else "(none among these runs)"

    out = ["## Seeds pooled (95 % intervals)", "",
           "Runs of one configuration on the same tasks that differ only in the planner seed, pooled. The interval is "
           "Wilson's for the pooled rate. A task's episodes under different seeds are not independent, so it is a "
           "little narrower than the truth. Two configurations whose intervals overlap widely are not told apart "
           "by these runs.", ""]
    method = [" ".join(filter(None, (_display(r["method"], r["preset"]), r.get("ablation")))) for r in pooled]
    body = [[r["env"], str(r["horizon"]), name, r["source"], str(r.get("severity", "")),
             json.dumps(r["overrides"]) if r.get("overrides") else "",
             r["tag"], r["checkpoint"], seed_list(r["seeds"]),
             " / ".join(f"{k}/{r['tasks']}" for k in r["per_seed"]),
             f"{r['success']:.2f}", f"{r['ci95'][0]:.2f} to {r['ci95'][1]:.2f}", f"{r['plan_s_mean']:.1f}"]
            for r, name in zip(pooled, method)]
    out += [table(["env", "T", "method", "source", "severity", "overrides", "tag", "checkpoint", "seeds",
                   "solved per seed", "pooled success", "95 % interval", "plan s / episode"], body)]
    out += ["", "## Paired comparisons on the same tasks", "",
            "A only and B only count the tasks one run solved and the other did not; p is McNemar's exact two-sided "
            "test on those tasks (the tasks both or neither solved say nothing about which is better). p above "
            "0.05: the two runs are not told apart on these tasks. GVP-WM's untagged runs against each baseline's "
            "(UniPi on the same video source; MPC-CEM and MPC-GD, which see no video, against GVP-WM's oracle run):",
            ""]

    def rows(pairs: list[dict]) -> list[list[str]]:
        return [[r["env"], str(r["horizon"]), r["source"], str(r.get("severity", "")),
                 f"{_display(r['a_method'], r['a_preset'])} ({r['a']})",
                 f"{_display(r['b_method'], r['b_preset'])} ({r['b']})", str(r["tasks"]), str(r["a_successes"]),
                 str(r["b_successes"]), str(r["a_only"]), str(r["b_only"]), _p(r["p_value"])] for r in pairs]

    header = ["env", "T", "source", "severity", "A", "B", "tasks", "A solved", "B solved", "A only", "B only", "p"]
    out += [table(header, rows(baselines))]
    out += ["", "The same with GVP-WM's planner seeds (the untagged run and its seedK runs), the task as the unit: "
            "per task, the share of A's seeds that solved it minus B's success; the mean of those (A - B) with its "
            "95 % bootstrap interval over tasks, and p of the sign-flip test. A ahead and B ahead count the tasks "
            "where the share is above or below. (Pooling the seeds' discordant pairs into one McNemar test would "
            "count a deterministic baseline's result on a task once per seed, and give too small a p.)", ""]
    out += [table(["env", "T", "source", "severity", "A", "seeds", "B", "tasks", "A solved", "B solved",
                   "A ahead", "B ahead", "A - B", "95 % interval", "p"],
                  [[r["env"], str(r["horizon"]), r["source"], str(r.get("severity", "")),
                    f"{_display(r['a_method'], r['a_preset'])} ({r['a']})", seed_list(r["seeds"]),
                    f"{_display(r['b_method'], r['b_preset'])} ({r['b']})", str(r["tasks"]),
                    f"{r['a_successes']}/{r['a_episodes']}", f"{r['b_successes']}/{r['tasks']}",
                    str(r["tasks_a_ahead"]), str(r["tasks_b_ahead"]), f"{r['difference']:+.3f}",
                    f"{r['ci95'][0]:+.3f} to {r['ci95'][1]:+.3f}", _p(r["p_value"])] for r in seeded or []])]
    if generated:
        out += ["", "On generated video plans (source generated, the video generator trained here), over the generation "
                "seeds: GVP-WM against UniPi on the same plans and against MPC-CEM (no video), the task as the unit "
                "as above (per task, the share of A's generation seeds that solved it minus B's share).", ""]
        out += [table(["env", "T", "generation seeds", "B", "tasks", "A solved", "B solved", "A ahead", "B ahead",
                       "A - B", "95 % interval", "p"],
                      [[r["env"], str(r["horizon"]), seed_list(r["video_seeds"]), METHOD_NAMES[r["b_method"]],
                        str(r["tasks"]), f"{r['a_successes']}/{r['a_episodes']}",
                        f"{r['b_successes']}/{r['b_episodes']}", str(r["tasks_a_ahead"]), str(r["tasks_b_ahead"]),
                        f"{r['difference']:+.3f}", f"{r['ci95'][0]:+.3f} to {r['ci95'][1]:+.3f}", _p(r["p_value"])]
                       for r in generated])]
    out += ["", "World-model variants against the shipped default, with the same planner seed and settings:", ""]
    out += [table(header, rows(models))]
    return "\n".join(out) + "\n"


def plot_report(rows: list[dict], out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    plain = [r for r in rows if not r.get("tag") and "severity" not in r and "look" not in r]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, env in zip(axes, ("pusht", "wall")):
        for method, source, preset in (("gvpwm", "oracle", "tuned"), ("gvpwm", "oracle", "paper"),
                                       ("mpc_cem", "none", "paper"), ("mpc_gd", "none", "paper"),
                                       ("unipi", "oracle", "paper")):
            pts = sorted((r["horizon"], r["success"]) for r in plain if r["env"] == env and r["method"] == method
                         and r["source"] == source and _preset(r) == preset)
            if pts:
                ax.plot(*zip(*pts), marker="o", label=f"{_display(method, preset)} ({source})")
        ax.set(title="Push-T" if env == "pusht" else "Wall", xlabel="horizon T", ylabel="success", ylim=(-0.02, 1.02))
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "success_vs_horizon.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.6))
    for method, preset in (("gvpwm", "tuned"), ("gvpwm", "paper"), ("unipi", "paper")):
        pts = [(k, r["success"]) for k, s in ((0, "oracle"), (3, "mb3"), (5, "mb5"), (10, "mb10")) for r in plain
               if r["env"] == "pusht" and r["horizon"] == 25 and r["method"] == method and r["source"] == s
               and _preset(r) == preset]
        if pts:
            ax.plot(*zip(*sorted(pts)), marker="o", label=_display(method, preset))
    ax.set(title="Push-T T=25 under motion blur", xlabel="blur k (0 = oracle)", ylabel="success", ylim=(-0.02, 1.02))
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "success_vs_blur.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    labels, values = [], []
    for r in plain:
        if r["method"] in METHOD_NAMES and r["source"] in ("oracle", "none"):
            labels.append(f"{_display(r['method'], _preset(r))}\n{r['env']} T={r['horizon']}")
            values.append(r["plan_s_mean"])
    if values:
        ax.barh(range(len(values)), values)
        ax.set_yticks(range(len(values)), labels, fontsize=6)
    ax.set(title="planning time per episode", xlabel="seconds")
    fig.tight_layout()
    paths.append(out_dir / "planning_time.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def plot_intervals(pooled: list[dict], out_dir: Path) -> list[Path]:
    """Pooled success with its 95 % interval per configuration (compare.pool_seeds): which differences are noise."""
    if not pooled:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 1.2 + 0.32 * len(pooled)))
    y = np.arange(len(pooled))[::-1]
    mid = np.array([r["success"] for r in pooled])
    lo, hi = (np.array([r["ci95"][i] for r in pooled]) for i in (0, 1))
    ax.errorbar(mid, y, xerr=[mid - lo, hi - mid], fmt="o", capsize=3)
    labels = [f"{'Push-T' if r['env'] == 'pusht' else 'Wall'} T={r['horizon']} {r['source']}, "
              f"{_display(r['method'], r['preset'])}, "
              f"{r['tag'] or 'untagged'}"
              + (f" {json.dumps(r['overrides'])}" if r.get("overrides") and not r["tag"] else "")
              + f" ({len(r['seeds'])} seeds)"
              for r in pooled]
    ax.set_yticks(y, labels, fontsize=7)
    ax.set(title="success pooled over planner seeds (95 % interval)", xlabel="success", xlim=(-0.02, 1.02))
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    path = out_dir / "success_intervals.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def render_quality(split_dir: Path) -> str:
    """The plan-quality table (`gvpwm video quality`: OUT/SPLIT/video_quality.json) and the sample plans beside it;
    empty when the split has none."""
    path = split_dir / "video_quality.json"
    if not path.exists():
        return ""
    from gvpwm_ros.video.quality import DETECTORS

    table = json.loads(path.read_text())
    out = ["## Plan quality", "",
           "What the video plans get wrong, read from their pixels at the model step (`gvpwm video quality`, "
           "gvpwm_ros/video/quality.py): the mean absolute error of the first and last frames against o_0 and o_g "
           "(grey levels), and the share of plans each detector flags (agent missing in a frame, bilocation, "
           "teleportation, morphological drift of the block, rigid-body violation). The oracle shows what the "
           "detectors say of the expert's own plans; the corruptions, that they fire.", ""]
    body = []
    for key, entry in table.items():
        for source, r in entry["sources"].items():
            seeds = f" (seeds {seed_list(r['seeds'])})" if source == "generated" else ""
            body.append([f"{'Push-T' if entry['env'] == 'pusht' else 'Wall'} T={entry['horizon']}", source + seeds,
                         str(r["plans"]), f"{r['start_error_mean']:.1f}", f"{r['goal_error_mean']:.1f}"]
                        + [f"{r[f'{d}_plans']:.2f}" for d in DETECTORS])
    out += [_table(["setting", "source", "plans", "start error", "goal error", *DETECTORS], body), ""]
    strips = sorted(split_dir.glob("plans_*.png"))
    if strips:
        out += ["Sample plans, oracle above generated, three tasks each, start to goal:", ""]
        out += [f"![{p.stem}]({p.name})" for p in strips] + [""]
    return "\n".join(out) + "\n"


def comparisons(runs: list[compare.Run]) -> dict:
    """Seeds pooled and the paired tests over a split's runs (gvpwm_ros/eval/compare.py)."""
    defaults = compare.default_checkpoints({r.spec["env"] for r in runs})
    return {"seeds_pooled": compare.pool_seeds(runs), "paired_baselines": compare.paired_against_baselines(runs),
            "seeds_against_baselines": compare.seeds_against_baselines(runs),
            "generated_against_baselines": compare.generated_against_baselines(runs),
            "paired_world_models": compare.paired_against_default_model(runs, defaults),
            "default_world_models": defaults}


def write_report(split_dir: Path) -> tuple[Path, Path]:
    """Fold the split's working runs into its table, then write summary.json, comparisons.json, REPORT.md and the
    plots beside it from the table alone."""
    split_dir = Path(split_dir)
    runs = [compare.Run(r.name, r.spec, tuple(r.records)) for r in fold(split_dir).values()]
    rows = summarise(runs)
    if not rows:
        raise FileNotFoundError(f"no runs under {split_dir}: run `gvpwm eval run --split {split_dir.name}` first")
    summary = split_dir / "summary.json"
    summary.write_text(json.dumps(rows, indent=1) + "\n")
    report = split_dir / "REPORT.md"
    compared = comparisons(runs)
    (split_dir / "comparisons.json").write_text(json.dumps(compared, indent=1) + "\n")
    figures = plot_report(rows, split_dir) + plot_intervals(compared["seeds_pooled"], split_dir)
    uncertainty = render_comparisons(compared["seeds_pooled"], compared["paired_baselines"],
                                     compared["paired_world_models"], compared["seeds_against_baselines"],
                                     compared["generated_against_baselines"])
    plots = "\n".join(f"![{p.stem}]({p.name})" for p in figures)
    text = (render_report(rows, split_dir.name, compared["seeds_pooled"]) + "\n" + render_quality(split_dir)
            + uncertainty + "\n## Plots\n\n" + plots + "\n")
    report.write_text(text)
    return summary, report
