"""bench/model_error_on_runs.py's contact split: which windows count as pushes, and the displacement gain."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "model_error_on_runs", Path(__file__).resolve().parents[1] / "bench" / "model_error_on_runs.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def test_contact_figures_split_and_gain() -> None:
    # Two episodes: pushes of 10 and 4 units the model predicts at half length, and two windows where the block
    # stays put (moves 0.5 units, below the 2-unit threshold).
    real = [np.array([[10.0, 0.0], [0.5, 0.0]]), np.array([[0.0, 4.0], [0.0, 0.5]])]
    steps = [{"error": np.array([5.0, 1.0]), "real": real[0], "predicted": real[0] * 0.5},
             {"error": np.array([2.0, 3.0]), "real": real[1], "predicted": real[1] * 0.5}]
    out = bench.contact_figures(steps, moving=2.0)
    assert out["windows"] == 4
    assert out["moving_share"] == pytest.approx(0.5)
    assert out["displacement_gain"] == pytest.approx(0.5)
    assert out["error_moving_median"] == pytest.approx(3.5)  # errors 5 and 2
    assert out["error_still_median"] == pytest.approx(2.0)  # errors 1 and 3
    assert out["real_displacement_median"] == pytest.approx(7.0)


def test_contact_figures_without_pushes() -> None:
    steps = [{"error": np.array([1.0]), "real": np.zeros((1, 2)), "predicted": np.zeros((1, 2))}]
    out = bench.contact_figures(steps, moving=2.0)
    assert out["moving_share"] == 0.0 and "displacement_gain" not in out
