"""Intervals and paired tests (gvpwm_ros/eval/stats.py); which eval runs get pooled or paired (eval/compare.py)."""

import json

import pytest

from gvpwm_ros.eval.compare import (load_runs, paired_against_baselines, paired_against_default_model,
                                    pool_seeds, seeds_against_baselines)
from gvpwm_ros.eval.report import plot_intervals, seed_list
from gvpwm_ros.eval.stats import paired_outcomes, sign_test_p, task_difference, wilson_interval


def test_wilson_interval_against_hand_computed_values():
    # 8/10: centre (0.8 + z^2/20) / (1 + z^2/10) = 0.71675, half-width 0.22658.
    assert wilson_interval(8, 10) == pytest.approx((0.49016, 0.94332), abs=1e-5)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-5)  # no collapse to a point at 0/n
    lo, hi = wilson_interval(40, 50)
    assert (1 - hi, 1 - lo) == pytest.approx(wilson_interval(10, 50))  # symmetric in success and failure
    assert wilson_interval(50, 50)[1] == 1.0 and wilson_interval(50, 50)[0] < 1.0
    for bad in ((1, 0), (-1, 5), (6, 5)):
        with pytest.raises(ValueError):
            wilson_interval(*bad)


def test_sign_test_is_the_exact_two_sided_binomial_tail():
    assert sign_test_p(0, 5) == pytest.approx(2 / 32)
    assert sign_test_p(9, 1) == pytest.approx(2 * (1 + 10) / 1024)  # symmetric in its arguments
    assert sign_test_p(1, 9) == sign_test_p(9, 1)
    assert sign_test_p(3, 3) == 1.0 and sign_test_p(0, 0) == 1.0
    with pytest.raises(ValueError):
        sign_test_p(-1, 2)


def test_paired_outcomes_count_shared_tasks_only():
    a = {"t0": True, "t1": True, "t2": False, "t3": False, "only_a": True}
    b = {"t0": True, "t1": False, "t2": True, "t3": False, "only_b": False}
    p = paired_outcomes(a, b)
    assert (p.tasks, p.both, p.a_only, p.b_only, p.neither) == (4, 1, 1, 1, 1)
    assert p.p_value == 1.0
    with pytest.raises(ValueError, match="share no task"):
        paired_outcomes({"x": True}, {"y": True})


def _write_run(runs, name, spec, successes, model="aaaa", plan_s=2.0):
    full = {"env": "pusht", "horizon": 25, "method": "gvpwm", "source": "oracle", "severity": None,
            "ablation": None, "preset": "tuned", "n": len(successes), "world_model": None, "idm": None,
            "overrides": {}, "tag": "", "resolution": 64, **spec}
    (runs / f"{name}.spec.json").write_text(json.dumps(full))
    kind = "idm" if full["method"] == "unipi" else "world_model"
    lines = [json.dumps({"task_id": f"t{i}", "success": s, "plan_s": plan_s, "models": {kind: model}})
             for i, s in enumerate(successes)]
    (runs / f"{name}.jsonl").write_text("\n".join(lines) + "\n")


def test_seeds_pool_and_runs_pair_on_the_same_tasks(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    _write_run(runs, "gvpwm", {}, [True, True, False, True])
    _write_run(runs, "gvpwm_seed1", {"overrides": {"seed": 1}, "tag": "seed1"}, [True, False, False, True])
    _write_run(runs, "gvpwm_again", {"tag": "again"}, [False] * 4)  # another family: pooled apart, with its seed 1
    _write_run(runs, "again_seed1", {"overrides": {"seed": 1}, "tag": "again_seed1"}, [True] * 4)
    _write_run(runs, "gvpwm_lv", {"overrides": {"lambda_v": 1.0}, "tag": "lv"}, [False] * 4)  # other settings
    _write_run(runs, "small", {"overrides": {"seed": 1}, "tag": "small_seed1"}, [True, True], model="bbbb")
    _write_run(runs, "unipi", {"method": "unipi", "preset": None}, [True, False, True, False], model="idm0")
    _write_run(runs, "unipi_mb10", {"method": "unipi", "preset": None, "source": "mb10"}, [False] * 4,
               model="idm0")
    _write_run(runs, "cem", {"method": "mpc_cem", "preset": None, "source": "none"}, [False, False],
               model="aaaa")
    loaded = load_runs(runs.parent)
    assert len(loaded) == 9

    pooled, again = pool_seeds(loaded)  # ordered by tag: "" first
    assert again["runs"] == ["gvpwm_again", "again_seed1"] and again["per_seed"] == [0, 4]
    assert again["tag"] == "again"
    assert pooled["runs"] == ["gvpwm", "gvpwm_seed1"] and pooled["seeds"] == [0, 1]
    assert (pooled["successes"], pooled["episodes"], pooled["per_seed"]) == (5, 8, [3, 2])
    assert pooled["ci95"] == pytest.approx(wilson_interval(5, 8), abs=1e-4) and pooled["plan_s_mean"] == 2.0
    [figure] = plot_intervals([pooled, again], tmp_path)
    assert figure.name == "success_intervals.png" and figure.stat().st_size > 0
    assert plot_intervals([], tmp_path) == []

    pairs = {(r["a"], r["b"]): r for r in paired_against_baselines(loaded)}
    assert set(pairs) == {("gvpwm", "unipi"), ("gvpwm", "cem")}  # same source for UniPi; oracle against CEM
    uni = pairs[("gvpwm", "unipi")]
    assert (uni["tasks"], uni["both"], uni["a_only"], uni["b_only"], uni["neither"]) == (4, 1, 2, 1, 0)
    assert pairs[("gvpwm", "cem")]["tasks"] == 2  # CEM ran the first two tasks only

    [variant] = paired_against_default_model(loaded, {"pusht": "aaaa"})
    assert (variant["a"], variant["b"]) == ("small", "gvpwm_seed1")  # the default's run at the same seed
    assert (variant["tasks"], variant["a_only"], variant["b_only"]) == (2, 1, 0)
    assert paired_against_default_model(loaded, {"pusht": "none of them"}) == []


def test_seeds_against_a_baseline_count_tasks_by_the_share_of_seeds_that_solved_them(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    # Five tasks; GVP-WM's three seeds solve 3/3, 2/3, 1/3, 0/3 and 3/3 of them, UniPi tasks 1, 2 and 4.
    _write_run(runs, "gvpwm", {}, [True, True, False, False, True])
    _write_run(runs, "gvpwm_seed1", {"overrides": {"seed": 1}, "tag": "seed1"}, [True, True, True, False, True])
    _write_run(runs, "gvpwm_seed2", {"overrides": {"seed": 2}, "tag": "seed2"}, [True, False, False, False, True])
    _write_run(runs, "gvpwm_other", {"overrides": {"seed": 3}, "tag": "other_seed3"}, [False] * 5)  # another family
    _write_run(runs, "gvpwm_mb10", {"source": "mb10"}, [True] * 5)  # one seed only: no row
    _write_run(runs, "unipi", {"method": "unipi", "preset": None}, [False, True, True, False, True], model="idm0")
    _write_run(runs, "unipi_mb10", {"method": "unipi", "preset": None, "source": "mb10"}, [False] * 5,
               model="idm0")
    [row] = seeds_against_baselines(load_runs(runs.parent))
    assert (row["a"], row["b"], row["seeds"], row["tasks"]) == ("gvpwm", "unipi", [0, 1, 2], 5)
    assert (row["a_successes"], row["a_episodes"], row["b_successes"]) == (9, 15, 3)
    # Task 0: 1 > 0, ahead; task 1: 2/3 < 1 and task 2: 1/3 < 1, behind; task 3: 0 = 0 and task 4: 1 = 1, level.
    assert (row["tasks_a_ahead"], row["tasks_b_ahead"]) == (1, 2)
    assert row["difference"] == pytest.approx((1 - 1 / 3 - 2 / 3) / 5, abs=1e-4)  # 9/15 against 3/5: level
    assert row["p_value"] == pytest.approx(task_difference([1, -1 / 3, -2 / 3, 0, 0])["p_value"], abs=1e-4)


def test_task_difference_against_exact_values():
    # Six tasks all +1: the sign-flip p is the chance that six fair signs all agree, 2 / 64.
    six = task_difference([1.0] * 6)
    assert six["difference"] == 1.0 and six["ci95"] == [1.0, 1.0]
    assert six["p_value"] == pytest.approx(2 / 64, abs=0.003)
    level = task_difference([0.5, -0.5, 0.0, 0.0])
    assert level["difference"] == 0.0 and level["p_value"] == 1.0 and level["ci95"][0] <= 0 <= level["ci95"][1]
    assert task_difference([0.0, 0.0])["p_value"] == 1.0
    assert task_difference([0.2, -0.1, 0.4]) == task_difference([0.2, -0.1, 0.4])  # seeded
    with pytest.raises(ValueError, match="non-empty"):
        task_difference([])


def test_seed_list_shortens_runs_of_consecutive_seeds():
    assert seed_list([0, 1, 2, 5, 7, 8]) == "0 to 2, 5, 7, 8"
    assert seed_list(list(range(23))) == "0 to 22" and seed_list([3]) == "3" and seed_list([]) == ""
    assert seed_list([4, 2, 3, 9]) == "2 to 4, 9"  # in order whatever the input's
