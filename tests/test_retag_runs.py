"""scripts/retag_runs.py: when a preset's value changes, the old runs leave the untagged names and the runs made
with the new value as an override take them, each record saying where it came from."""

import importlib.util
import json
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from gvpwm_ros.eval.runner import EvalSpec, load_records

_spec = importlib.util.spec_from_file_location(
    "retag_runs", Path(__file__).resolve().parents[1] / "scripts" / "retag_runs.py")
retag = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(retag)

ARGS = ("--preset", "tuned", "--field", "compile", "--old", "false", "--new", "true", "--old-tag", "eager",
        "--new-tag", "compiled", "--recorded", "compiled")


def _run(runs: Path, compiled: bool, **spec) -> str:
    s = EvalSpec(**spec)
    extra = {"compiled": True} if compiled else {}  # eager records never carried the key
    records = [{"task_id": f"t{i}", "success": i == 0, "tag": s.tag, "setting": s.name, **extra} for i in range(2)]
    (runs / f"{s.name}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    (runs / f"{s.name}.spec.json").write_text(json.dumps(asdict(s), indent=1))
    return s.name


def _main(monkeypatch, runs: Path, *extra: str) -> None:
    monkeypatch.setattr(sys, "argv", ["retag_runs.py", *ARGS, "--runs", str(runs), *extra])
    retag.main()


@pytest.fixture
def runs(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    T = {"preset": "tuned"}
    _run(runs, False, **T)
    _run(runs, False, **T, overrides={"seed": 1}, tag="seed1")
    _run(runs, False, **T, tag="retime")
    _run(runs, False, **T, ablation="open_loop")
    _run(runs, False, **T, world_model="c.pt", tag="cand")
    _run(runs, True, **T, overrides={"compile": True}, tag="compiled")
    _run(runs, True, **T, overrides={"compile": True, "seed": 1}, tag="compiled_seed1")
    _run(runs, True, **T, overrides={"compile": True}, world_model="c.pt", tag="compiled_cand")
    _run(runs, False)  # the paper preset: untouched
    _run(runs, False, method="mpc_cem", source="none")  # no preset: untouched
    return runs


def _specs(runs: Path) -> dict[str, dict]:
    return {p.name[: -len(".spec.json")]: json.loads(p.read_text()) for p in runs.glob("*.spec.json")}


def test_old_runs_become_eager_and_compiled_ones_the_default(runs, monkeypatch):
    before = {n: load_records(runs / f"{n}.jsonl") for n in _specs(runs)}
    _main(monkeypatch, runs)
    specs = _specs(runs)
    base = "pusht_T25_gvpwm_oracle_tuned"
    assert sorted(specs) == sorted([
        base, f"{base}_seed1", f"{base}_eager", f"{base}_eager_seed1", f"{base}_retime", f"{base}_open_loop_eager",
        f"{base}_cand", f"{base}_compiled_cand", "pusht_T25_gvpwm_oracle", "pusht_T25_mpc_cem_none"])
    # The default's names now hold the compiled runs, with compile no longer an override.
    assert specs[base]["overrides"] == {} and specs[f"{base}_seed1"]["overrides"] == {"seed": 1}
    assert load_records(runs / f"{base}.jsonl") == [
        {**r, "tag": "", "setting": base, "retagged_from": f"{base}_compiled"} for r in before[f"{base}_compiled"]]
    # The eager runs say so, by tag where they were the default's, by their overrides everywhere.
    assert specs[f"{base}_eager_seed1"] == {**specs[f"{base}_seed1"], "overrides": {"seed": 1, "compile": False},
                                            "tag": "eager_seed1"}
    assert specs[f"{base}_retime"]["overrides"] == {"compile": False} and specs[f"{base}_retime"]["tag"] == "retime"
    assert [r["retagged_from"] for r in load_records(runs / f"{base}_eager.jsonl")] == [base, base]
    # A candidate world model's runs keep their tags.
    assert specs[f"{base}_cand"]["overrides"] == {"compile": False}
    assert specs[f"{base}_compiled_cand"]["overrides"] == {"compile": True}
    # The paper preset and the baselines are untouched; every record is still there.
    assert load_records(runs / "pusht_T25_gvpwm_oracle.jsonl") == before["pusht_T25_gvpwm_oracle"]
    assert sum(len(load_records(runs / f"{n}.jsonl")) for n in specs) == 2 * len(before)
    # Run again: nothing left to move (the eager runs carry the field, the compiled ones no longer have the tag).
    _main(monkeypatch, runs)
    assert _specs(runs) == specs


def test_records_that_contradict_the_new_spec_stop_it_before_anything_moves(runs, monkeypatch):
    name = "pusht_T25_gvpwm_oracle_tuned_compiled"
    records = load_records(runs / f"{name}.jsonl")
    records[1].pop("compiled")  # an episode that fell back to the eager gradient
    (runs / f"{name}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    before = _specs(runs)
    with pytest.raises(SystemExit, match=f"{name}: records say compiled"):
        _main(monkeypatch, runs)
    assert _specs(runs) == before


def test_a_taken_name_stops_it(runs, monkeypatch):
    _run(runs, False, preset="tuned", overrides={"compile": False}, tag="eager")  # already there
    before = _specs(runs)
    with pytest.raises(SystemExit, match="two runs at pusht_T25_gvpwm_oracle_tuned_eager"):
        _main(monkeypatch, runs)
    assert _specs(runs) == before


def test_dry_run_changes_nothing(runs, monkeypatch, capsys):
    before = _specs(runs)
    _main(monkeypatch, runs, "--dry-run")
    assert _specs(runs) == before and "-> pusht_T25_gvpwm_oracle_tuned_eager " in capsys.readouterr().out
