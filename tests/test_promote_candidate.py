"""scripts/promote_candidate.py: the old default's runs are archived, the candidate's come back as the default's."""

import hashlib
import importlib.util
import json
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from gvpwm_ros.eval.runner import EvalSpec

_spec = importlib.util.spec_from_file_location(
    "promote_candidate", Path(__file__).resolve().parents[1] / "scripts" / "promote_candidate.py")
promote = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(promote)


def _run(runs: Path, sha: str | None, **spec) -> str:
    s = EvalSpec(**spec)
    records = [{"task_id": f"t{i}", "success": True, "tag": s.tag, "setting": s.name,
                "models": {"world_model": sha} if sha else {}} for i in range(2)]
    (runs / f"{s.name}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    (runs / f"{s.name}.spec.json").write_text(json.dumps(asdict(s), indent=1))
    return s.name


@pytest.fixture
def setup(tmp_path):
    ckpt = tmp_path / "wm.pt"
    ckpt.write_bytes(b"candidate")
    sha = hashlib.sha256(b"candidate").hexdigest()[:16]
    runs = tmp_path / "results" / "eval" / "runs"
    runs.mkdir(parents=True)
    names = {
        "old": _run(runs, "0ld", preset="tuned"),
        "old_cem": _run(runs, "0ld", method="mpc_cem", source="none"),
        "cand": _run(runs, sha, preset="tuned", world_model="c.pt", tag="v4blur"),
        "cand_seed1": _run(runs, sha, preset="tuned", world_model="c.pt", tag="v4blur_seed1"),
        "unipi": _run(runs, None, method="unipi"),
        "wall": _run(runs, "0ld", env="wall", preset="tuned"),
    }
    return tmp_path, runs, ckpt, names


def _main(monkeypatch, *argv):
    monkeypatch.setattr(sys, "argv", ["promote_candidate.py", *argv])
    promote.main()


def test_archives_the_old_default_and_retags_the_candidate(setup, monkeypatch):
    tmp, runs, ckpt, names = setup
    archive = tmp / "results" / "eval" / "v4_model"
    _main(monkeypatch, "--env", "pusht", "--tag", "v4blur", "--archive", str(archive), "--checkpoint", str(ckpt),
          "--runs", str(runs))
    kept = sorted(p.name[: -len(".jsonl")] for p in runs.glob("*.jsonl"))
    # The default's names again (tags "" and "seed1"), UniPi's and Wall's untouched.
    assert kept == sorted([names["old"], names["old"] + "_seed1", names["unipi"], names["wall"]])
    assert sorted(p.name for p in (archive / "runs").glob("*.jsonl")) == sorted(
        f"{names[k]}.jsonl" for k in ("old", "old_cem", "cand", "cand_seed1"))
    spec = json.loads((runs / f"{names['old']}.spec.json").read_text())
    assert spec["world_model"] is None and spec["tag"] == ""
    records = promote.read_records(runs / f"{names['old']}_seed1.jsonl")
    assert all(r["tag"] == "seed1" and r["setting"] == names["old"] + "_seed1"
               and r["retagged_from"] == f"v4_model/runs/{names['cand_seed1']}" for r in records)
    # Run again: the archive already holds those names, so nothing moves twice.
    with pytest.raises(SystemExit, match="already archived"):
        _main(monkeypatch, "--env", "pusht", "--tag", "v4blur", "--archive", str(archive), "--checkpoint",
              str(ckpt), "--runs", str(runs))


def test_a_candidate_run_of_another_checkpoint_stops_before_anything_moves(setup, monkeypatch):
    tmp, runs, ckpt, names = setup
    _run(runs, "0ther", preset="tuned", source="mb10", world_model="c.pt", tag="v4blur")
    before = sorted(p.name for p in runs.iterdir())
    with pytest.raises(SystemExit, match="0ther"):
        _main(monkeypatch, "--env", "pusht", "--tag", "v4blur", "--archive", str(tmp / "arch"), "--checkpoint",
              str(ckpt), "--runs", str(runs))
    assert sorted(p.name for p in runs.iterdir()) == before and not (tmp / "arch").exists()


def test_dry_run_moves_nothing(setup, monkeypatch, capsys):
    tmp, runs, ckpt, names = setup
    before = sorted(p.name for p in runs.iterdir())
    _main(monkeypatch, "--env", "pusht", "--tag", "v4blur", "--archive", str(tmp / "arch"), "--checkpoint",
          str(ckpt), "--runs", str(runs), "--dry-run")
    assert sorted(p.name for p in runs.iterdir()) == before
    assert f"promote  {names['cand']} -> {names['old']}" in capsys.readouterr().out


def test_new_tag_maps_the_candidates_tags_onto_the_defaults_tagged_runs(setup, monkeypatch):
    """--new-tag compiled: compiled_cand -> compiled, compiled_cand_seed3 -> compiled_seed3."""
    tmp, runs, ckpt, names = setup
    sha = hashlib.sha256(b"candidate").hexdigest()[:16]
    _run(runs, sha, preset="tuned", world_model="c.pt", tag="compiled_cand", overrides={"compile": True})
    _run(runs, sha, preset="tuned", world_model="c.pt", tag="compiled_cand_seed3", overrides={"compile": True})
    _main(monkeypatch, "--env", "pusht", "--tag", "compiled_cand", "--new-tag", "compiled", "--archive",
          str(tmp / "arch"), "--checkpoint", str(ckpt), "--runs", str(runs))
    for tag in ("compiled", "compiled_seed3"):
        name = EvalSpec(preset="tuned", tag=tag, overrides={"compile": True}).name
        spec = json.loads((runs / f"{name}.spec.json").read_text())
        assert spec["tag"] == tag and spec["world_model"] is None and spec["overrides"] == {"compile": True}
        assert all(r["tag"] == tag for r in promote.read_records(runs / f"{name}.jsonl"))
    # The v4blur-tagged runs are not this candidate's: archived, not promoted.
    assert not (runs / f"{names['cand']}.jsonl").exists() and (tmp / "arch" / "runs" / f"{names['cand']}.jsonl").exists()
    assert promote.candidate_tag("compiled_candidate", "compiled_cand", "compiled") is None
