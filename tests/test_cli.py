"""The gvpwm command frame (gvpwm_ros.cli), with stand-in verbs, and the real verbs' contract."""

from __future__ import annotations

import argparse
import subprocess
import sys
import types

import pytest

from gvpwm_ros import cli


def _verb(name: str, behaviour):
    module = types.ModuleType(f"gvpwm_ros.cli.{name}")
    module.HELP = f"the {name} verb"
    module.add_arguments = lambda parser: parser.add_argument("--value", default="x")
    module.main = behaviour
    return module


@pytest.fixture
def fake_verbs(monkeypatch):
    """VERBS = (ok, fails, missing); 'missing' has no module, so importing it would fail."""
    calls = []

    def ok(args):
        calls.append(args.value)
        return 5

    def fails(args):
        raise ValueError(f"bad value {args.value!r}")

    monkeypatch.setitem(sys.modules, "gvpwm_ros.cli.ok", _verb("ok", ok))
    monkeypatch.setitem(sys.modules, "gvpwm_ros.cli.fails", _verb("fails", fails))
    monkeypatch.setattr(cli, "VERBS", ("ok", "fails", "missing"))
    return calls


def test_chosen_verb_runs_alone_and_returns_its_code(fake_verbs):
    assert cli.main(["ok", "--value", "7"]) == 5  # 'missing' is never imported
    assert fake_verbs == ["7"]


def test_verb_errors_become_a_message_and_exit_code_2(fake_verbs, capsys):
    assert cli.main(["fails", "--value", "q"]) == 2
    err = capsys.readouterr().err
    assert err == "gvpwm fails: error: bad value 'q'\n"


def test_help_lists_every_verb(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "gvpwm_ros.cli.ok", _verb("ok", lambda args: 0))
    monkeypatch.setattr(cli, "VERBS", ("ok",))
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    assert "the ok verb" in capsys.readouterr().out


def test_unknown_verb_is_a_usage_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "gvpwm_ros.cli.ok", _verb("ok", lambda args: 0))
    monkeypatch.setattr(cli, "VERBS", ("ok",))
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["nope"])
    assert exit_info.value.code == 2


@pytest.mark.parametrize("verb", cli.VERBS)
def test_each_verb_module_follows_the_convention(verb):
    module = cli._load(verb)
    assert isinstance(module.HELP, str) and module.HELP and "\n" not in module.HELP
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    assert callable(module.main)


def test_help_imports_neither_torch_nor_rclpy():
    """Verb modules keep heavy imports inside main: gvpwm --help stays fast."""
    code = (
        "import sys, gvpwm_ros.cli as c; c.build_parser(); "
        "print(sorted(m for m in ('torch', 'rclpy') if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_step_budgets_reach_the_training_configs(monkeypatch, tmp_path):
    """--predictor-steps / --ae-steps (train) and --max-steps (distill-encoder) end up in the configs that run."""
    import gvpwm_ros.world_model.blur_robust as blur_robust
    import gvpwm_ros.world_model.plots as plots
    import gvpwm_ros.world_model.train as train_module
    from gvpwm_ros.cli import distill_encoder, train

    seen = {}
    monkeypatch.setattr(train_module, "train", lambda cfg: seen.setdefault("train", cfg) and tmp_path / "model.pt")
    monkeypatch.setattr(plots, "plot_run", lambda out, val: [])
    monkeypatch.setattr(blur_robust, "distill", lambda cfg: seen.setdefault("distill", cfg) and tmp_path / "model.pt")
    for module, argv in ((train, ["--env", "pusht", "--data", "d", "--val", "v", "--out", "o",
                                  "--predictor-steps", "12150", "--ae-steps", "30"]),
                         (distill_encoder, ["--checkpoint", "c.pt", "--data", "d", "--val", "v", "--out", "o",
                                            "--minutes", "600", "--max-steps", "900"])):
        parser = argparse.ArgumentParser()
        module.add_arguments(parser)
        assert module.main(parser.parse_args(argv)) == 0
    assert (seen["train"].predictor_steps, seen["train"].ae_steps) == (12150, 30)
    assert (seen["distill"].max_steps, seen["distill"].minutes) == (900, 600.0)
