"""Evaluation on generated video plans: generation seeds as runs of their own, pooled in the report's rows, the
pre-generated files read instead of generating (and refused when they were made otherwise), and GVP-WM against
UniPi and MPC-CEM over the generation seeds with the task as the unit."""

from __future__ import annotations

import json

import pytest

from gvpwm_ros.eval import compare
from gvpwm_ros.eval.report import write_report
from gvpwm_ros.eval.runner import EvalSpec, checkpoint_digest, load_records, run_eval
from test_eval import CHEAP, wm_path  # noqa: F401 (wm_path: a fixture)
from test_video_generator import one_thread, tiny_ckpt  # noqa: F401 (fixtures)


def _spec(wm_path, tiny_ckpt, **changes) -> EvalSpec:
    settings = dict(env="pusht", horizon=25, method="gvpwm", source="generated", n=1, world_model=wm_path,
                    generator=tiny_ckpt, tag="tiny", overrides={**CHEAP, "compile": False})
    return EvalSpec(**{**settings, **changes})


def test_generation_seeds_are_runs_of_their_own_and_pool_in_the_report(tmp_path, wm_path, tiny_ckpt):
    runs = [run_eval(_spec(wm_path, tiny_ckpt, video_seed=k), tmp_path, workers=1, progress=False) for k in (0, 1)]
    assert [p.stem for p in runs] == ["pusht_T25_gvpwm_generated_tiny", "pusht_T25_gvpwm_generated_v1_tiny"]
    first, second = (load_records(p)[0] for p in runs)
    assert (first["video_seed"], second["video_seed"]) == (0, 1)
    assert first["models"]["video_generator"] == checkpoint_digest(tiny_ckpt)
    summary, report = write_report(tmp_path / "val")
    (row,) = [r for r in json.loads(summary.read_text()) if r["source"] == "generated"]
    assert row["video_seeds"] == [0, 1] and row["episodes"] == 2


def test_pregenerated_plans_are_read_and_checked(tmp_path, wm_path, tiny_ckpt):
    from gvpwm_ros.video.generator.pregenerate import pregenerate

    plans = tmp_path / "plans"
    pregenerate("pusht", 25, plans, split="val", seed=1, generator=tiny_ckpt, n=1, progress=False)
    (record,) = load_records(run_eval(_spec(wm_path, tiny_ckpt, video_seed=1, plans=str(plans), tag="files"),
                                      tmp_path, workers=1, progress=False))
    online = load_records(run_eval(_spec(wm_path, tiny_ckpt, video_seed=1), tmp_path, workers=1, progress=False))[0]
    assert record["video_seed"] == 1 and len(record["actions"]) == len(online["actions"])
    with pytest.raises(ValueError, match="seed 1, not 2"):
        run_eval(_spec(wm_path, tiny_ckpt, video_seed=2, plans=str(plans), tag="files"), tmp_path, workers=1,
                 progress=False)
    with pytest.raises(ValueError, match="split 'val', not 'test'"):
        run_eval(_spec(wm_path, tiny_ckpt, video_seed=1, plans=str(plans), tag="files", split="test"), tmp_path,
                 workers=1, progress=False)


def test_bad_generated_settings_are_rejected(wm_path, tiny_ckpt):
    with pytest.raises(ValueError, match="apply to --source generated only"):
        _spec(wm_path, tiny_ckpt, source="oracle")
    with pytest.raises(ValueError, match="needs a --tag"):
        _spec(wm_path, tiny_ckpt, tag="")
    with pytest.raises(ValueError, match="video_seed must be >= 0"):
        _spec(wm_path, tiny_ckpt, video_seed=-1)


def _run(method: str, source: str, outcomes: list[bool], video_seed: int = 0, **spec) -> compare.Run:
    name = f"pusht_T25_{method}_{source}" + (f"_v{video_seed}" if video_seed else "")
    full = {"env": "pusht", "horizon": 25, "method": method, "source": source, "video_seed": video_seed,
            "preset": "tuned" if method == "gvpwm" else "paper", **spec}
    records = tuple({"task_id": f"t{i}", "success": s} for i, s in enumerate(outcomes))
    return compare.Run(name, full, records)


def test_gvpwm_meets_unipi_on_the_same_generation_seeds_and_mpc_cem_task_by_task():
    gvpwm = [_run("gvpwm", "generated", [True, True, False, True], k) for k in (0, 1, 2)]
    unipi = [_run("unipi", "generated", [False, True, False, False], k) for k in (0, 1)]  # seeds 0 and 1 only
    cem = _run("mpc_cem", "none", [False, False, False, True])
    other = _run("gvpwm", "generated", [False] * 4, 0, tag="variant")  # a tagged variant stays out
    rows = {r["b_method"]: r for r in compare.generated_against_baselines([*gvpwm, *unipi, cem, other])}
    assert rows["unipi"]["video_seeds"] == [0, 1, 2] and rows["unipi"]["b_episodes"] == 8
    assert rows["unipi"]["a_successes"] == 9 and rows["unipi"]["b_successes"] == 2
    assert rows["unipi"]["tasks_a_ahead"] == 2 and rows["unipi"]["tasks_b_ahead"] == 0
    assert rows["unipi"]["difference"] == pytest.approx((1 + 0 + 0 + 1) / 4)
    assert rows["mpc_cem"]["b_successes"] == 1 and rows["mpc_cem"]["difference"] == pytest.approx(0.5)
    # UniPi on generation seed 1 pairs with GVP-WM's seed 1 only, never with its seed 0.
    pairs = [(p["a"], p["b"]) for p in compare.paired_against_baselines([*gvpwm, *unipi])]
    assert ("pusht_T25_gvpwm_generated_v1", "pusht_T25_unipi_generated") not in pairs
    assert ("pusht_T25_gvpwm_generated_v1", "pusht_T25_unipi_generated_v1") in pairs
