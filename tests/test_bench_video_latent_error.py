"""bench/video_latent_error.py's per-task link between a source's encoding error and a run's success."""

import importlib.util
import json
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "video_latent_error", Path(__file__).resolve().parents[1] / "bench" / "video_latent_error.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def _run(path: Path, success: dict[str, bool]) -> str:
    path.write_text("".join(json.dumps({"task_id": t, "success": s}) + "\n" for t, s in success.items()))
    return str(path)


def test_correlate_splits_at_the_median_and_averages_runs(tmp_path) -> None:
    tasks = ["a", "b", "c", "d", "e", "f"]
    per_task = {"mb10": [1.0, 2.0, 3.0, 10.0, 20.0, 30.0]}
    first = _run(tmp_path / "s0.jsonl", {"a": True, "b": True, "c": False, "d": False, "e": False, "f": False})
    second = _run(tmp_path / "s1.jsonl", {"a": True, "b": False, "c": True, "d": True, "e": False, "f": False})
    out = bench.correlate(f"mb10={first},{second}", tasks, per_task)
    assert out["tasks"] == 6 and out["median_error"] == pytest.approx(6.5)
    assert out["success_error_below_median"] == pytest.approx((1.0 + 0.5 + 0.5) / 3, abs=1e-3)  # rounded to 3 places
    assert out["success_error_above_median"] == pytest.approx((0.5 + 0.0 + 0.0) / 3, abs=1e-3)
    assert out["pearson_r"] < 0


def test_correlate_rejects_bad_specs(tmp_path) -> None:
    per_task = {"mb10": [1.0, 2.0, 3.0, 4.0]}
    with pytest.raises(ValueError, match="SOURCE=RUN"):
        bench.correlate("mb10", ["a", "b", "c", "d"], per_task)
    with pytest.raises(ValueError, match="SOURCE=RUN"):
        bench.correlate("mb5=x.jsonl", ["a", "b", "c", "d"], per_task)
    few = _run(tmp_path / "few.jsonl", {"a": True})
    with pytest.raises(ValueError, match="only 1 of the 4"):
        bench.correlate(f"mb10={few}", ["a", "b", "c", "d"], per_task)
