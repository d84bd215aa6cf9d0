"""The weight average of fine-tunes (gvpwm_ros.world_model.average, `gvpwm wm-average`)."""

import pytest
import torch

from gvpwm_ros.cli import main as gvpwm
from gvpwm_ros.world_model.average import average_world_models
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.model import WorldModel, fit_proprio_readout, load_checkpoint, save_checkpoint

torch.set_num_threads(1)
STATS = {"action_mean": [0.1, -0.1], "action_std": [0.5, 0.25], "action_p01": [-0.9, -0.5], "action_p99": [0.9, 0.5]}


def base_model(hidden: int = 32) -> WorldModel:
    torch.manual_seed(0)
    cfg = WorldModelConfig(resolution=32, keypoints=4, encoder_channels=16, hidden=hidden, layers=1, action_stats=STATS,
                           proprio_stats={"proprio_mean": [256, 256, 0, 0], "proprio_std": [100, 100, 50, 50]})
    return WorldModel(cfg)


def fine_tune(model: WorldModel, seed: int) -> WorldModel:
    """A 'fine-tune': the same encoder and decoder, the predictor's weights moved by seeded noise."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.predictor.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g))
    return model


def with_readout(model: WorldModel, seed: int) -> WorldModel:
    g = torch.Generator().manual_seed(seed)
    visual = torch.rand(50, model.visual_dim, generator=g)
    fit_proprio_readout(model, visual, torch.randn(50, 4, generator=g))
    return model


def test_the_predictor_is_the_weighted_mean_on_the_first_ones_encoder_and_readout(tmp_path):
    a, b = with_readout(fine_tune(base_model(), 1), 1), with_readout(fine_tune(base_model(), 2), 2)
    save_checkpoint(a, tmp_path / "a.pt")
    save_checkpoint(b, tmp_path / "b.pt")
    model, meta = average_world_models([tmp_path / "a.pt", tmp_path / "b.pt"], [3, 1])
    assert meta["average"]["weights"] == [0.75, 0.25]
    for name, p in model.predictor.state_dict().items():
        torch.testing.assert_close(p, 0.75 * a.predictor.state_dict()[name] + 0.25 * b.predictor.state_dict()[name])
    assert torch.equal(model.proprio_readout.weight, a.proprio_readout.weight)
    assert all(torch.equal(p, a.encoder.state_dict()[k]) for k, p in model.encoder.state_dict().items())
    # Uniform by default; the average of a model with itself is the model.
    same, _ = average_world_models([tmp_path / "a.pt", tmp_path / "a.pt"])
    z, act = torch.rand(2, 3, a.latent_dim), torch.rand(2, 3, a.action_dim)
    torch.testing.assert_close(same.predict(z, act), a.predict(z, act))


def test_ingredients_that_do_not_share_one_model_are_refused(tmp_path):
    save_checkpoint(fine_tune(base_model(), 1), tmp_path / "a.pt")
    other = base_model()
    torch.manual_seed(5)
    other.encoder = WorldModel(other.cfg).encoder  # another encoder: another latent space
    save_checkpoint(other, tmp_path / "enc.pt")
    save_checkpoint(base_model(hidden=16), tmp_path / "cfg.pt")
    with pytest.raises(ValueError, match="encoder differs"):
        average_world_models([tmp_path / "a.pt", tmp_path / "enc.pt"])
    with pytest.raises(ValueError, match=r"config differs .*hidden"):
        average_world_models([tmp_path / "a.pt", tmp_path / "cfg.pt"])
    with pytest.raises(ValueError, match="at least two"):
        average_world_models([tmp_path / "a.pt"])
    with pytest.raises(ValueError, match="positive numbers"):
        average_world_models([tmp_path / "a.pt", tmp_path / "a.pt"], [1.0, -1.0])
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        average_world_models([tmp_path / "a.pt", tmp_path / "missing.pt"])


def test_the_command_writes_a_loadable_checkpoint_and_reports_bad_input(tmp_path, capsys):
    save_checkpoint(fine_tune(base_model(), 1), tmp_path / "a.pt")
    save_checkpoint(fine_tune(base_model(), 2), tmp_path / "b.pt")
    assert gvpwm(["wm-average", str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--out", str(tmp_path / "s.pt")]) == 0
    model, meta = load_checkpoint(tmp_path / "s.pt")
    assert meta["average"]["weights"] == [0.5, 0.5] and "(0.500)" in capsys.readouterr().out
    assert gvpwm(["wm-average", str(tmp_path / "a.pt"), "--out", str(tmp_path / "t.pt")]) == 2
    assert "at least two" in capsys.readouterr().err and not (tmp_path / "t.pt").exists()
