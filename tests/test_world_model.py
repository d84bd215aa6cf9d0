"""World model: shapes and contracts planners rely on, checkpoints, and a tiny end-to-end training run."""

import json

import numpy as np
import pytest
import torch

from gvpwm_ros.data.collect import CollectConfig, collect
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.keypoints import foreground_weights
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint, save_checkpoint

torch.set_num_threads(1)
STATS = {"action_mean": [0.1, -0.1], "action_std": [0.5, 0.25], "action_p01": [-0.9, -0.5], "action_p99": [0.9, 0.5]}


def small_model(**kw) -> WorldModel:
    torch.manual_seed(0)
    cfg = WorldModelConfig(resolution=32, keypoints=4, encoder_channels=16, hidden=32, layers=1, action_stats=STATS,
                           proprio_stats={"proprio_mean": [256, 256, 0, 0], "proprio_std": [100, 100, 50, 50]}, **kw)
    return WorldModel(cfg)


def test_encode_shapes_and_range():
    m = small_model()
    pixels = torch.randint(0, 256, (3, 32, 32, 3), dtype=torch.uint8)
    z = m.encode(pixels)
    assert z.shape == (3, 8) and z.abs().max() <= 1.0
    zp = m.encode(pixels, torch.tensor([[256.0, 356.0, 0.0, 50.0]] * 3))
    assert zp.shape == (3, 12) and torch.allclose(zp[0, 8:], torch.tensor([0.0, 1.0, 0.0, 1.0]))
    assert m.encode(torch.randint(0, 256, (2, 64, 64, 3), dtype=torch.uint8)).shape == (2, 8)  # resized
    with pytest.raises(ValueError, match="uint8"):
        m.encode(torch.rand(2, 32, 32, 3))


def test_predictor_starts_as_copy_last_and_rolls_out():
    m = small_model()
    z = torch.randn(5, 3, m.latent_dim)
    a = torch.randn(5, 3, m.action_dim)
    assert torch.equal(m.predict(z, a), z[:, -1])
    out = m.rollout(z, a[:, :2], torch.randn(5, 7, m.action_dim))
    assert out.shape == (5, 7, m.latent_dim)


def test_action_normalisation_and_bounds():
    m = small_model()
    raw = torch.tensor([[[0.6, 0.15]] * 5])
    chunk = m.normalize_actions(raw)
    assert chunk.shape == (1, 10) and torch.allclose(chunk[0, :2], torch.tensor([1.0, 1.0]))
    assert torch.allclose(m.denormalize_actions(chunk), raw)
    assert torch.allclose(m.action_low[:2], torch.tensor([-2.0, -1.6])) and m.action_low.shape == (10,)
    assert torch.allclose(m.action_high[:2], torch.tensor([1.6, 2.4]))


def test_checkpoint_round_trip_and_errors(tmp_path):
    m = small_model()
    path = tmp_path / "wm.pt"
    save_checkpoint(m, path, {"note": "x"})
    loaded, meta = load_checkpoint(path)
    assert meta == {"note": "x"} and loaded.cfg == m.cfg
    pixels = torch.randint(0, 256, (2, 32, 32, 3), dtype=torch.uint8)
    assert torch.equal(loaded.encode(pixels), m.encode(pixels))
    with pytest.raises(FileNotFoundError, match="nothere.pt"):
        load_checkpoint(tmp_path / "nothere.pt")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match="corrupt.pt"):
        load_checkpoint(bad)
    pickled = tmp_path / "module.pt"
    torch.save(m, pickled)  # a whole pickled module is refused (weights_only)
    with pytest.raises(ValueError, match="module.pt"):
        load_checkpoint(pickled)


def test_foreground_weights_single_out_the_agent():
    img = torch.ones(1, 3, 4, 4)
    img[0, :, 0, 0] = torch.tensor([119, 136, 153]) / 255  # block grey
    img[0, :, 1, 1] = torch.tensor([65, 105, 225]) / 255  # agent blue
    w = foreground_weights(img)[0, 0]
    assert w[2, 2] == 1 and w[0, 0] == 21 and w[1, 1] == 121


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="env"):
        WorldModelConfig(env="cartpole")
    with pytest.raises(ValueError, match="resolution"):
        WorldModelConfig(resolution=30)


def test_tiny_training_run_end_to_end(tmp_path):
    from gvpwm_ros.world_model.plots import plot_run
    from gvpwm_ros.world_model.train import TrainConfig, train

    for split in ("train", "val"):
        collect(CollectConfig(env="pusht", split=split, episodes=2, steps=80, workers=1, resolution=32),
                tmp_path / split, progress=False)
    cfg = TrainConfig(data=str(tmp_path / "train"), val=str(tmp_path / "val"), out=str(tmp_path / "run"),
                      ae_minutes=0.05, predictor_minutes=0.05, ae_batch=16, predictor_batch=16, rollout=3,
                      threads=1, model={"keypoints": 4, "encoder_channels": 16, "hidden": 32, "layers": 1})
    ckpt = train(cfg)
    model, meta = load_checkpoint(ckpt)
    assert model.cfg.resolution == 32 and meta["train"]["ae_done"]
    records = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert {r["stage"] for r in records} == {"ae", "predictor"}
    assert all(np.isfinite(r["loss"]) for r in records)
    paths = plot_run(tmp_path / "run", str(tmp_path / "val"))
    assert all(p.exists() and p.stat().st_size > 1000 for p in paths)
    # Resume: a finished run trains nothing more and keeps its checkpoint.
    before = ckpt.stat().st_mtime_ns
    train(cfg)
    assert ckpt.stat().st_mtime_ns == before
