"""`gvpwm eval compare`: two runs paired task by task, as the report's paired figures are made."""

import json

from gvpwm_ros import cli


def _write(path, outcomes: dict[str, bool]) -> None:
    path.write_text("".join(json.dumps({"task_id": t, "success": s, "plan_s": 1.0}) + "\n"
                            for t, s in outcomes.items()))


def test_compare_counts_the_discordant_tasks_and_gives_mcnemars_p(tmp_path, capsys):
    runs = tmp_path / "val" / "runs"
    runs.mkdir(parents=True)
    # A solves t0..t7, B solves t0, t1 and t8; t9 neither. Only A: 6, only B: 1 -> p = 2 * 8/128 = 0.125.
    _write(runs / "a.jsonl", {f"t{i}": i < 8 for i in range(10)})
    _write(runs / "b.jsonl", {f"t{i}": i in (0, 1, 8) for i in range(10)})
    # B2 ran only the first 4 tasks: compared on those.
    _write(runs / "b2.jsonl", {f"t{i}": True for i in range(4)})
    assert cli.main(["eval", "compare", "a", "b", str(runs / "b2.jsonl"), "--out", str(tmp_path), "--json"]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert rows[0] == {"a": "a", "b": "b", "tasks": 10, "a_successes": 8, "b_successes": 3, "a_only": 6,
                       "b_only": 1, "p_value": 0.125}
    assert (rows[1]["tasks"], rows[1]["a_only"], rows[1]["b_only"], rows[1]["p_value"]) == (4, 0, 0, 1.0)
    assert cli.main(["eval", "compare", "a", "b", "--out", str(tmp_path)]) == 0
    assert "| b | 10 | 8 | 3 | 6 | 1 | 0.125 |" in capsys.readouterr().out


def test_compare_names_a_missing_run_and_runs_without_shared_tasks(tmp_path, capsys):
    runs = tmp_path / "val" / "runs"
    runs.mkdir(parents=True)
    _write(runs / "a.jsonl", {"t0": True})
    _write(runs / "c.jsonl", {"t9": True})
    assert cli.main(["eval", "compare", "a", "nope", "--out", str(tmp_path)]) == 2
    assert "no run 'nope'" in capsys.readouterr().err
    assert cli.main(["eval", "compare", "a", "c", "--out", str(tmp_path)]) == 2
    assert "share no task" in capsys.readouterr().err
    (runs / "empty.jsonl").write_text("")
    assert cli.main(["eval", "compare", "empty", "a", "--out", str(tmp_path)]) == 2
    assert "holds no episode" in capsys.readouterr().err
