"""Evaluation: a two-task end-to-end run of a real planner on a real (small, untrained) world model, the report."""

import hashlib
import inspect
import json
import subprocess

import pytest
import torch

from gvpwm_ros.eval.episode import run_episode
from gvpwm_ros.eval.report import write_report
from gvpwm_ros.eval.runner import EvalSpec, code_version, load_records, model_version, run_eval
from gvpwm_ros.planning.base import Planner
from gvpwm_ros.planning.factory import make_planner
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.model import WorldModel, save_checkpoint

CHEAP = {"I_alm": 2, "O_alm": 2, "C": 8}


@pytest.fixture(scope="module")
def wm_path(tmp_path_factory):
    torch.manual_seed(0)
    cfg = WorldModelConfig(keypoints=4, encoder_channels=16, hidden=32, layers=1)
    path = tmp_path_factory.mktemp("wm") / "wm.pt"
    save_checkpoint(WorldModel(cfg), path)
    return str(path)


def test_two_task_end_to_end_eval_and_report(tmp_path, wm_path):
    spec = EvalSpec(env="pusht", horizon=25, method="gvpwm", source="oracle", n=2, world_model=wm_path,
                    overrides={**CHEAP, "compile": False})  # the tuned preset (the default) compiles; not here
    path = run_eval(spec, tmp_path, workers=1, progress=False)
    assert path == tmp_path / "val" / "runs" / "pusht_T25_gvpwm_oracle.jsonl"
    records = load_records(path)
    assert [r["task_id"] for r in records] == ["pusht_T25_2525000", "pusht_T25_2525001"] or len(records) == 2
    for r in records:
        assert len(r["actions"]) == 125 and isinstance(r["success"], bool)
        assert r["plan_s"] > 0 and 0.0 <= r["coverage"] <= 1.0 and r["method"] == "gvpwm"
        assert r["code"] == code_version()  # the code that made it
        assert r["models"] == {"world_model": hashlib.sha256(open(wm_path, "rb").read()).hexdigest()[:16]}
        assert r["machine"]["gflops"] > 0 and r["machine"]["threads"] == 1  # the speed it planned at
        assert r["machine"]["episode_steal"] is None or 0.0 <= r["machine"]["episode_steal"] <= 1.0
    # Resumable: a second run adds nothing.
    run_eval(spec, tmp_path, workers=1, progress=False)
    assert len(load_records(path)) == 2
    run_eval(EvalSpec(env="pusht", horizon=25, method="mpc_cem", source="none", n=1, world_model=wm_path,
                      overrides={"samples": 16, "topk": 4, "iterations": 2}), tmp_path, workers=1, progress=False)
    paper = EvalSpec(env="pusht", horizon=25, method="gvpwm", source="oracle", n=1, world_model=wm_path,
                     overrides=CHEAP, preset="paper")
    assert paper.name == "pusht_T25_gvpwm_oracle_paper"
    assert load_records(run_eval(paper, tmp_path, workers=1, progress=False))[0]["preset"] == "paper"
    summary, report = write_report(tmp_path / "val")
    rows = json.loads(summary.read_text())
    keys = {"env", "horizon", "method", "source", "episodes", "success", "plan_s_mean"}
    assert all(keys <= set(r) for r in rows) and {r["method"] for r in rows} == {"gvpwm", "mpc_cem"}
    text = report.read_text()
    assert "Table 1" in text and "GVP-WM (oracle)" in text and "(n=2)" in text
    assert "results/eval/val/records.jsonl.gz" in text and "# Evaluation report: val tasks" in text
    # The paper's configuration is a row of its own, never pooled with the tuned default.
    gvpwm = sorted((r.get("preset", "paper"), r["episodes"]) for r in rows if r["method"] == "gvpwm")
    assert gvpwm == [("paper", 1), ("tuned", 2)] and "GVP-WM paper (oracle)" in text
    assert (tmp_path / "val" / "success_vs_horizon.png").exists()
    # Every row names the commits its episodes were made with.
    commit = code_version()["commit"]
    assert all(r["code_commits"] == ([commit[:10]] if commit else []) for r in rows)
    # ... and the checkpoint its planner loaded.
    assert all(r["models"] == [f"world_model {records[0]['models']['world_model']}"] for r in rows)
    assert records[0]["models"]["world_model"] in text
    assert all(r["worker_gflops_median"] > 0 for r in rows) and "worker GFLOP/s" in text
    # Every rate carries its interval, and GVP-WM meets the baseline it was run beside task by task.
    assert all(0.0 <= r["success_ci95"][0] <= r["success"] <= r["success_ci95"][1] <= 1.0 for r in rows)
    compared = json.loads((tmp_path / "val" / "comparisons.json").read_text())
    pairs = {(p["a"], p["b"]): p for p in compared["paired_baselines"]}
    assert pairs[("pusht_T25_gvpwm_oracle", "pusht_T25_mpc_cem_none")]["tasks"] == 1
    assert "## Seeds pooled" in text and "## Paired comparisons on the same tasks" in text
    # The committed table alone rebuilds the report byte for byte, and a resumed run redoes nothing it holds.
    built = {p.name: p.read_bytes() for p in (tmp_path / "val").iterdir() if p.is_file()}
    for working in (tmp_path / "val" / "runs").iterdir():
        working.unlink()
    write_report(tmp_path / "val")
    assert {p.name: p.read_bytes() for p in (tmp_path / "val").iterdir() if p.is_file()} == built
    run_eval(spec, tmp_path, workers=1, progress=False)
    assert not load_records(path)  # both tasks are in the table: nothing new in the working file
    # Episodes made with another checkpoint than the one the setting loads now are run again and replace the old.
    other = tmp_path / "other_wm.pt"
    torch.manual_seed(1)
    save_checkpoint(WorldModel(WorldModelConfig(keypoints=4, encoder_channels=16, hidden=32, layers=1)), other)
    path.unlink()
    (tmp_path / "val" / "runs" / "pusht_T25_gvpwm_oracle.spec.json").unlink()
    moved = EvalSpec(**{**spec.__dict__, "world_model": str(other)})
    assert moved.name == spec.name
    rerun = load_records(run_eval(moved, tmp_path, workers=1, progress=False))
    assert len(rerun) == 2 and {r["models"]["world_model"] for r in rerun} == {model_version(moved)["world_model"]}
    assert not load_records(run_eval(moved, tmp_path, workers=1, progress=False))[2:]  # and only once
    from gvpwm_ros.eval.archive import load_archive

    assert all("actions" not in r for run in load_archive(tmp_path / "val").values() for r in run.records)


def test_a_compiled_gvpwm_run_says_it_was_compiled(tmp_path, wm_path):
    spec = EvalSpec(env="pusht", horizon=25, method="gvpwm", source="oracle", n=1, world_model=wm_path,
                    overrides={**CHEAP, "compile": True}, tag="compiled")
    (record,) = load_records(run_eval(spec, tmp_path, workers=1, progress=False))
    assert record["compiled"] is True and record["compile_s"] > 0  # the compile is outside plan_s, and told
    assert "compiled" not in load_records(run_eval(EvalSpec(env="pusht", horizon=25, method="gvpwm", n=1,
                                                            world_model=wm_path, overrides=CHEAP, preset="paper"),
                                                   tmp_path,
                                                   workers=1, progress=False))[0]


def test_model_version_names_the_checkpoint_each_method_loads(wm_path):
    from gvpwm_ros.planning.factory import default_checkpoint

    shipped = hashlib.sha256(default_checkpoint("pusht", "wm").read_bytes()).hexdigest()[:16]
    assert model_version(EvalSpec(method="mpc_cem", source="none")) == {"world_model": shipped}
    assert model_version(EvalSpec(world_model=wm_path)) != {"world_model": shipped}
    idm = hashlib.sha256(default_checkpoint("pusht", "idm").read_bytes()).hexdigest()[:16]
    assert model_version(EvalSpec(method="unipi")) == {"idm": idm}


def test_code_version_names_the_commit_and_uncommitted_library_changes(tmp_path):
    assert code_version(tmp_path) == {"commit": None, "dirty": None}  # not a git checkout
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    (tmp_path / "gvpwm_ros").mkdir()
    (tmp_path / "gvpwm_ros" / "a.py").write_text("x = 1\n")
    for args in (["init", "-q"], ["add", "."], ["commit", "-qm", "a"]):
        subprocess.run(git + args, check=True)
    head = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    assert code_version(tmp_path) == {"commit": head, "dirty": False}
    (tmp_path / "notes.md").write_text("outside the library\n")  # untracked, outside gvpwm_ros/: still clean
    assert code_version(tmp_path)["dirty"] is False
    (tmp_path / "gvpwm_ros" / "a.py").write_text("x = 2\n")
    assert code_version(tmp_path) == {"commit": head, "dirty": True}


def test_in_process_episode_is_deterministic(wm_path):
    from gvpwm_ros.data.tasks import load_taskset

    task = load_taskset("pusht", 25, verify=0)[0][0]
    a = run_episode(task, make_planner("gvpwm", "pusht", 25, world_model=wm_path, overrides=CHEAP), "oracle")
    b = run_episode(task, make_planner("gvpwm", "pusht", 25, world_model=wm_path, overrides=CHEAP), "oracle")
    assert a["actions"] == b["actions"] and a["final_state"] == b["final_state"]


def test_planners_never_receive_the_simulator():
    for cls in Planner.__subclasses__():
        params = list(inspect.signature(cls.plan).parameters)
        assert params == ["self", "history", "step"], (cls, params)
        assert list(inspect.signature(cls.reset).parameters) == ["self", "problem"], cls


def test_bad_settings_are_rejected(wm_path):
    with pytest.raises(ValueError, match="unknown method"):
        EvalSpec(method="ppo")
    with pytest.raises(ValueError, match="source none"):
        EvalSpec(method="mpc_cem", source="oracle")
    with pytest.raises(ValueError, match="unknown preset 'best'"):
        EvalSpec(preset="best")
    assert EvalSpec(method="mpc_cem", source="none").preset == "paper"  # the baselines' one configuration
    with pytest.raises(ValueError, match="unknown task split 'train'"):
        EvalSpec(split="train")
    with pytest.raises(ValueError, match="unknown GVP-WM preset"):
        make_planner("mpc_cem", "pusht", 25, world_model=wm_path, preset="best")
    with pytest.raises(ValueError, match="unknown GVPWMConfig parameter"):
        make_planner("gvpwm", "pusht", 25, world_model=wm_path, overrides={"lambda_x": 1})
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        make_planner("gvpwm", "pusht", 25, world_model="/tmp/nope.pt")


def test_report_table4_keeps_each_presets_ablations_apart():
    from gvpwm_ros.eval.report import render_report

    def row(method, success, preset=None, source="oracle"):
        r = {"env": "pusht", "horizon": 25, "method": method, "source": source, "episodes": 20, "success": success,
             "plan_s_mean": 10.0, "position_error_median": 5.0}
        return {**r, "preset": preset} if preset else r

    rows = [row("gvpwm", 0.1), row("no_refinement", 0.05), {**row("gvpwm", 0.62, "tuned"), "episodes": 50,
                                                            "success_first_20": 0.8},
            row("no_refinement", 0.7, "tuned"), row("open_loop", 0.3, "tuned", source="mb10")]
    table4 = render_report(rows).split("## Table 4")[1].split("\n\n")[1].splitlines()[2:]
    assert table4 == ["| no_refinement | 0.70 (n=20) |  |  |  |", "| open_loop |  |  | 0.30 (n=20) |  |",
                      "| GVP-WM | 0.80 (n=20; 0.62 on n=50) |  |  |  |",
                      "| no_refinement paper | 0.05 (n=20) |  |  |  |", "| GVP-WM paper | 0.10 (n=20) |  |  |  |"]


def test_report_table1_gives_the_rate_over_seeds_beside_the_untagged_run():
    from gvpwm_ros.eval.report import render_report

    rows = [{"env": "pusht", "horizon": 25, "method": "gvpwm", "source": "oracle", "preset": "tuned", "episodes": 50,
             "success": 0.92, "plan_s_mean": 3.6, "position_error_median": 5.0}]
    pooled = {"env": "pusht", "horizon": 25, "method": "gvpwm", "source": "oracle", "preset": "tuned", "tag": "",
              "seeds": [0, 1, 2], "success": 0.8812}
    others = [{**pooled, "tag": "eager", "success": 0.5},  # another family
              {**pooled, "seeds": [1, 2], "success": 0.1},  # without the untagged run
              {**pooled, "overrides": {"lambda_v": 1.0}, "success": 0.2}]
    table1 = render_report(rows, pooled=[*others, pooled]).split("## Table 1")[1]
    assert "| GVP-WM (oracle) | 0.92 (0.88 over 3 seeds) |" in table1
    assert "| GVP-WM (oracle) | 0.92 |" in render_report(rows, pooled=others).split("## Table 1")[1]


def test_a_missing_checkpoint_fails_before_the_run_leaves_a_spec(tmp_path):
    spec = EvalSpec(env="pusht", horizon=25, method="mpc_cem", source="none", n=1,
                    world_model=str(tmp_path / "absent.pt"))
    with pytest.raises(FileNotFoundError):
        run_eval(spec, tmp_path, workers=1, progress=False)
    assert not list((tmp_path / "val" / "runs").glob("*"))


def test_merged_runs_come_in_the_tables_order_whatever_is_new(tmp_path):
    """A new working run sorts among the table's runs by name, as write_archive stores them: the report built
    beside the working files is the one the table alone rebuilds."""
    from gvpwm_ros.eval.archive import StoredRun, merged, write_archive

    write_archive(tmp_path, {"b_run": StoredRun("b_run", {}, [{"task_id": "t1"}])})
    runs = merged(tmp_path, {"a_run": StoredRun("a_run", {}, [{"task_id": "t1"}])})
    assert list(runs) == ["a_run", "b_run"]


def test_report_table5_puts_each_look_beside_the_own_one_and_keeps_looks_out_of_table1():
    from gvpwm_ros.eval.report import render_report

    def row(success, look=None, tag=""):
        r = {"env": "pusht", "horizon": 25, "method": "gvpwm", "source": "oracle", "preset": "tuned",
             "episodes": 50, "success": success, "success_ci95": [success - 0.1, success + 0.05],
             "plan_s_mean": 3.0, "position_error_median": 5.0}
        return {**r, **({"look": look} if look else {}), **({"tag": tag} if tag else {})}

    rows = [row(0.9), row(0.3, "lab"), row(0.8, tag="anylook"), row(0.72, "lab", "anylook"), row(0.5, "night")]
    report = render_report(rows)
    assert "| GVP-WM (oracle) | 0.90 |" in report.split("## Table 1")[1].split("## Table 2")[0]
    table5 = report.split("## Table 5")[1].split("\n\n")[2].splitlines()[2:]
    assert table5 == [
        "| Push-T T=25 | GVP-WM | oracle | shipped | 0.90 (0.80 to 0.95) | 0.30 (0.20 to 0.35) [0.33] | "
        "0.50 (0.40 to 0.55) [0.56] |",
        "| Push-T T=25 | GVP-WM | oracle | anylook | 0.80 (0.70 to 0.85) | 0.72 (0.62 to 0.77) [0.90] |  |"]
    header = report.split("## Table 5")[1].split("\n\n")[2].splitlines()[0]
    assert "studio" not in header and "workshop" not in header  # a column only for a look that was run
    assert "## Other runs" not in report  # the tagged world model's runs are in Table 5, not among the variants
