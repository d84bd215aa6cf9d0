"""World model: shapes and contracts planners rely on, checkpoints, and a tiny end-to-end training run."""

import dataclasses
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


def test_proprio_readout_is_a_least_squares_fit_kept_by_checkpoints(tmp_path):
    from gvpwm_ros.world_model.model import fit_proprio_readout

    m = small_model()
    assert m.readout_dim == 0
    with pytest.raises(ValueError, match="no proprio readout"):
        m.proprio_position(torch.zeros(1, m.visual_dim))
    g = torch.Generator().manual_seed(0)
    visual = torch.rand(500, m.visual_dim, generator=g) * 2 - 1
    weight, bias = torch.randn(2, m.visual_dim, generator=g), torch.tensor([0.3, -0.2])
    proprio = torch.cat([visual @ weight.T + bias, torch.randn(500, 2, generator=g)], dim=1)  # position, velocity
    assert fit_proprio_readout(m, visual, proprio) < 1e-5
    torch.testing.assert_close(m.proprio_position(visual[:5]), proprio[:5, :2], atol=1e-4, rtol=0)
    save_checkpoint(m, tmp_path / "m.pt")
    loaded, _ = load_checkpoint(tmp_path / "m.pt")
    assert loaded.readout_dim == 2
    torch.testing.assert_close(loaded.proprio_position(visual[:5]), m.proprio_position(visual[:5]))
    m.proprio_readout = None  # checkpoints made before the readout load without one
    save_checkpoint(m, tmp_path / "old.pt")
    assert load_checkpoint(tmp_path / "old.pt")[0].readout_dim == 0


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


def test_bf16_is_picked_only_on_cpus_with_bfloat16_units():
    from gvpwm_ros.world_model.train import TrainConfig, cpu_has_bf16

    assert cpu_has_bf16("processor : 0\nflags : fpu sse2 avx2 avx512f avx512_bf16 amx_tile\n")
    assert cpu_has_bf16("flags : fpu amx_bf16 amx_tile")
    assert not cpu_has_bf16("flags : fpu sse2 avx2 avx512f avx512bw")  # an AMD EPYC of these machines: emulated
    assert TrainConfig().bf16 is cpu_has_bf16()  # None resolves to this CPU's answer
    assert TrainConfig(bf16=True).bf16 is True and TrainConfig(bf16=False).bf16 is False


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
    assert {r["stage"] for r in records} == {"ae", "predictor", "proprio_readout"} and model.readout_dim == 2
    assert all(np.isfinite(r["loss"] if "loss" in r else r["rms"]) for r in records)
    paths = plot_run(tmp_path / "run", str(tmp_path / "val"))
    assert all(p.exists() and p.stat().st_size > 1000 for p in paths)
    # Resume: a finished run trains nothing more and keeps its checkpoint.
    before = ckpt.stat().st_mtime_ns
    train(cfg)
    assert ckpt.stat().st_mtime_ns == before

    # A fresh predictor on the frozen encoder (stage 1 skipped): the encoder is bit-identical, the predictor new.
    again = dataclasses.replace(cfg, out=str(tmp_path / "again"), encoder_from=str(ckpt), model={"dropout": 0.1},
                                window_stride=5)
    model2, meta2 = load_checkpoint(train(again))
    assert meta2["train"]["encoder_from"] == str(ckpt) and model2.cfg.dropout == 0.1
    assert all(torch.equal(a, b) for a, b in zip(model.encoder.state_dict().values(),
                                                  model2.encoder.state_dict().values()))
    assert not all(torch.equal(a, b) for a, b in zip(model.predictor.state_dict().values(),
                                                      model2.predictor.state_dict().values()))
    stages = {json.loads(x)["stage"] for x in (tmp_path / "again" / "log.jsonl").read_text().splitlines()}
    assert stages == {"predictor", "proprio_readout"} and model2.readout_dim == 2
    with pytest.raises(ValueError, match="only predictor fields"):
        train(dataclasses.replace(again, out=str(tmp_path / "bad"), model={"keypoints": 8}))

    # Fine-tuning (predictor_from) starts from the source's predictor: at learning rate 0 it stays bit-identical,
    # at the default rate it moves; its architecture cannot change, and it needs encoder_from.
    tune = dataclasses.replace(again, out=str(tmp_path / "tune0"), encoder_from=str(ckpt), predictor_from=True,
                               model={}, predictor_lr=0.0, predictor_steps=2, pose_loss_weight=1.0)
    model3, meta3 = load_checkpoint(train(tune))
    assert meta3["train"]["predictor_from"] == str(ckpt)
    # Its starting point is logged on the same windows (at rate 0 the last step's val loss is the start's).
    tune_log = [json.loads(x) for x in (tmp_path / "tune0" / "log.jsonl").read_text().splitlines()]
    start, last = tune_log[0], [r for r in tune_log if r["stage"] == "predictor"][-1]
    assert start["stage"] == "predictor_start" and start["val_loss"] == pytest.approx(last["val_loss"], rel=1e-6)
    assert all(torch.equal(a, b) for a, b in zip(model.predictor.state_dict().values(),
                                                  model3.predictor.state_dict().values()))
    model4, _ = load_checkpoint(train(dataclasses.replace(tune, out=str(tmp_path / "tune"), predictor_lr=5e-4)))
    assert not all(torch.equal(a, b) for a, b in zip(model.predictor.state_dict().values(),
                                                      model4.predictor.state_dict().values()))
    with pytest.raises(ValueError, match="cannot change"):
        train(dataclasses.replace(tune, out=str(tmp_path / "bad2"), model={"hidden": 64}))
    with pytest.raises(ValueError, match="needs encoder_from"):
        dataclasses.replace(tune, encoder_from="")

    # A second dataset mixed into every predictor batch (e.g. planner rollouts): its held-out episodes are logged.
    collect(CollectConfig(env="pusht", split="test", episodes=10, steps=80, workers=1, resolution=32, shard_size=10),
            tmp_path / "extra", progress=False)
    mixed = dataclasses.replace(again, out=str(tmp_path / "mixed"), extra_data=str(tmp_path / "extra"),
                                extra_fraction=0.5, pose_loss_weight=2.0)
    train(mixed)
    logs = [json.loads(x) for x in (tmp_path / "mixed" / "log.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["val_extra"]) for r in logs if r["stage"] == "predictor")
    collect(CollectConfig(env="pusht", split="test", episodes=1, steps=80, workers=1, resolution=64),
            tmp_path / "extra64", progress=False)
    with pytest.raises(ValueError, match="64 px"):
        train(dataclasses.replace(mixed, out=str(tmp_path / "bad64"), extra_data=str(tmp_path / "extra64")))
    with pytest.raises(ValueError, match="extra_fraction"):
        dataclasses.replace(mixed, extra_fraction=1.0)
    assert mixed.extra_data == [str(tmp_path / "extra")]  # one folder as a string, or a list (one per round)
    # Selected on the extra data's held-out episodes instead (a fine-tune aimed at them): the checkpoint kept is
    # the logged step with the lowest val_extra, and its best_val is that loss, not the val set's.
    on_extra = dataclasses.replace(mixed, out=str(tmp_path / "on_extra"), select="val_extra", rollout=2,
                                   predictor_steps=1000, predictor_minutes=0.0)
    _, meta5 = load_checkpoint(train(on_extra))
    logs = [json.loads(x) for x in (tmp_path / "on_extra" / "log.jsonl").read_text().splitlines()]
    pred = [r for r in logs if r["stage"] == "predictor"]
    kept = min(pred, key=lambda r: r["val_extra"])
    assert [r["step"] for r in pred] == [500, 1000] and meta5["train"]["predictor_step"] == kept["step"]
    assert meta5["train"]["best_val"] == pytest.approx(kept["val_extra"]) != pytest.approx(kept["val_loss"])
    with pytest.raises(ValueError, match="needs extra_data"):
        dataclasses.replace(again, select="val_extra")
    with pytest.raises(ValueError, match="select"):
        dataclasses.replace(mixed, select="train")
    with pytest.raises(ValueError, match="rollout"):
        dataclasses.replace(mixed, rollout=0)

    # A step budget: exactly that many predictor steps, however fast the machine (a tiny time budget is ignored).
    stepped = dataclasses.replace(again, out=str(tmp_path / "stepped"), predictor_minutes=1e-6, predictor_steps=7)
    _, meta3 = load_checkpoint(train(stepped))
    logs = [json.loads(x) for x in (tmp_path / "stepped" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in logs if r["stage"] == "predictor"] == [7]
    assert meta3["train"]["predictor_steps_run"] == 7 and meta3["train"]["predictor_step"] == 7
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="predictor_steps"):
            dataclasses.replace(stepped, predictor_steps=bad)

    # Several training folders with disjoint episodes (collect --first-episode): all their windows are used.
    collect(CollectConfig(env="pusht", split="train", episodes=1, first_episode=2, steps=80, workers=1,
                          resolution=32), tmp_path / "train_more", progress=False)
    two = dataclasses.replace(again, out=str(tmp_path / "two"), data=[str(tmp_path / "train"),
                                                                     str(tmp_path / "train_more")])
    load_checkpoint(train(two))
    assert dataclasses.replace(again, data=[str(tmp_path / "train")]).data == str(tmp_path / "train")


def test_extra_data_is_held_out_by_seed_so_branches_go_with_their_episode():
    from gvpwm_ros.data.dataset import _from_arrays
    from gvpwm_ros.world_model.train import TrainConfig, _extra_windows

    # Five episodes of 11 frames; the 2nd and 3rd share seed 19 (a planner episode and one of its branches).
    seeds = np.array([10, 19, 19, 23, 39])
    E, L = len(seeds), 11
    arrays = {"lengths": np.full(E, L), "proprio": np.zeros((E * L, 4), np.float32),
              "state": np.zeros((E * L, 7)), "action": np.zeros((E * L, 2), np.float32), "seeds": seeds,
              "kinds": np.array(["planner", "planner", "branch", "planner", "planner"]), "layouts": np.zeros((E, 0))}
    data = _from_arrays({"env": "pusht", "resolution": 64}, arrays, None)
    w = _extra_windows(TrainConfig(), data, torch.zeros(E * L, 3), n=3, k=5)  # one window per episode
    assert list(data.episode_of(w["val"])) == [1, 2, 4] and list(data.episode_of(w["starts"])) == [0, 3]
    arrays["seeds"] = np.array([10, 11, 12, 13, 14])  # none ends in 9: nothing to hold out, validate on all
    w = _extra_windows(TrainConfig(), _from_arrays({"env": "pusht", "resolution": 64}, arrays, None),
                       torch.zeros(E * L, 3), n=3, k=5)
    assert len(w["val"]) == len(w["starts"]) == E


def test_only_the_frames_a_window_reads_are_encoded_for_branch_like_episodes():
    """A refinement branch is 36 frames (2 model steps of history, 5 ahead): its one 8-frame window at frame skip 5
    reads every fifth frame, so the other 28 need no encoding (4.5x less for 21,600 branches)."""
    from gvpwm_ros.data.dataset import _from_arrays
    from gvpwm_ros.world_model.train import window_frames

    E, L = 3, 36
    arrays = {"lengths": np.full(E, L), "proprio": np.zeros((E * L, 4), np.float32),
              "state": np.zeros((E * L, 7)), "action": np.zeros((E * L, 2), np.float32), "seeds": np.arange(E),
              "kinds": np.array(["branch"] * E), "layouts": np.zeros((E, 0))}
    data = _from_arrays({"env": "pusht", "resolution": 64}, arrays, None)
    frames = window_frames(data.window_starts(8, 5), 8, 5)
    assert list(frames) == [e * L + 5 * j for e in range(E) for j in range(8)]
    # A longer episode (a planner's, 126 frames) has windows at every env step: all its frames are read.
    assert len(window_frames(np.arange(126 - 35), 8, 5)) == 126


def test_pose_targets_are_bounded_and_a_linear_head_reads_rigid_keypoints_exactly():
    """Why the head is linear: keypoints fixed on a rigid body give its position and cos/sin angle linearly."""
    from gvpwm_ros.world_model.pose_head import PoseHead, pose_targets

    rng = np.random.default_rng(0)
    n = 400
    state = np.zeros((n, 7))
    state[:, :4] = rng.uniform(0, 512, (n, 4))
    state[:, 4] = rng.uniform(-np.pi, np.pi, n)
    targets = pose_targets(state, "pusht")
    assert targets.shape == (n, 6) and np.abs(targets).max() <= 1.0 + 1e-6
    np.testing.assert_allclose(targets[:, 4] ** 2 + targets[:, 5] ** 2, 1.0, rtol=1e-5)
    assert pose_targets(np.full((3, 2), 32.5), "wall", np.full((3, 2), 32.0)).shape == (3, 4)
    with pytest.raises(ValueError, match="layout"):
        pose_targets(np.full((3, 2), 32.5), "wall")
    with pytest.raises(ValueError, match="env"):
        pose_targets(state, "cartpole")
    # Keypoints: the agent, and three fixed points on the block rotated by its angle (image coordinates in [-1, 1]).
    body = np.array([[0.0, 0.1], [0.1, -0.05], [-0.1, -0.05]])
    c, s = np.cos(state[:, 4]), np.sin(state[:, 4])
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    centre = state[:, 2:4] / 256 - 1
    points = centre[:, None] + np.einsum("nij,kj->nki", rot, body)
    keypoints = np.concatenate([(state[:, None, :2] / 256 - 1), points], axis=1)  # (n, 4, 2)
    design = np.concatenate([keypoints.reshape(n, -1), np.ones((n, 1))], axis=1)  # rank 7 of 9: 3 rigid dof + c, s
    solution = torch.tensor(np.linalg.lstsq(design, targets, rcond=None)[0], dtype=torch.float32)
    head = PoseHead(4, 6)
    head.linear.weight.data, head.linear.bias.data = solution[:-1].T.contiguous(), solution[-1].contiguous()
    with torch.no_grad():
        err = float((head(torch.tensor(keypoints, dtype=torch.float32)) - torch.from_numpy(targets)).abs().max())
    assert err < 1e-4, err


def test_pose_target_shapes_keypoints_in_training(tmp_path):
    """Stage 1 logs both losses, the pose term falls, and pose_weight 0 leaves reconstruction alone in the loss."""
    from gvpwm_ros.world_model.train import TrainConfig, train

    for split in ("train", "val"):
        collect(CollectConfig(env="pusht", split=split, episodes=2, steps=80, workers=1, resolution=32),
                tmp_path / split, progress=False)
    common = dict(data=str(tmp_path / "train"), val=str(tmp_path / "val"), ae_batch=32, predictor_batch=16,
                  rollout=2, threads=1, predictor_minutes=0.01,
                  model={"keypoints": 4, "encoder_channels": 16, "hidden": 32, "layers": 1})
    for weight in (1.0, 0.0):
        out = tmp_path / f"run{weight}"
        train(TrainConfig(out=str(out), ae_steps=40, pose_weight=weight, **common))  # steps, not minutes: any host
        records = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines() if '"ae"' in x]
        assert all({"recon", "pose"} <= set(r) for r in records)
        if weight:
            assert records[0]["step"] == 1 and records[-1]["step"] == 40
            assert records[-1]["pose"] < records[0]["pose"]
            assert abs(records[-1]["loss"] - records[-1]["recon"] - records[-1]["pose"]) < 1e-4
        else:
            assert all(abs(r["loss"] - r["recon"]) < 1e-6 for r in records)


def test_wall_pose_targets_carry_each_frames_episode_layout(tmp_path):
    from gvpwm_ros.data.dataset import load_dataset
    from gvpwm_ros.envs.wall import CANVAS
    from gvpwm_ros.world_model.pose_head import frame_pose_targets

    collect(CollectConfig(env="wall", split="train", episodes=3, steps=20, workers=1, resolution=32),
            tmp_path / "wall", progress=False)
    data = load_dataset(tmp_path / "wall")
    frames = np.arange(len(data.obs))
    targets = frame_pose_targets(data, frames)
    episode = np.repeat(np.arange(len(data.episode_start)), data.episode_length)
    np.testing.assert_allclose((targets[:, 2:] + 1) * CANVAS / 2, data.layouts[episode], atol=1e-4)
    np.testing.assert_allclose((targets[:, :2] + 1) * CANVAS / 2, data.state[:, :2], atol=1e-4)


def test_wm_eval_horizons_fit_the_episodes():
    """Wall's 120-step episodes hold 22 model steps after a 3-frame history: the longest horizon is replaced."""
    from gvpwm_ros.world_model.evaluate import rollout_horizons

    assert rollout_horizons(401, 3, 5) == (1, 5, 10, 25)
    assert rollout_horizons(121, 3, 5) == (1, 5, 10, 22)
    assert rollout_horizons(126, 3, 5) == (1, 5, 10, 23)
    with pytest.raises(ValueError, match="history"):
        rollout_horizons(10, 3, 5)


def test_latent_table_encodes_only_the_frames_asked_for(tmp_path):
    from gvpwm_ros.data.dataset import load_dataset
    from gvpwm_ros.world_model.train import TrainConfig, latent_table

    collect(CollectConfig(env="pusht", episodes=3, steps=30, shard_size=2, workers=1, resolution=32), tmp_path,
            progress=False)
    model = small_model().eval()
    full = latent_table(model, load_dataset(tmp_path), "full")
    frames = np.array([0, 5, 30, 31, 62, 90])  # across both shards
    part = latent_table(model, load_dataset(tmp_path, with_obs=False), "part", frames=frames)
    V = model.visual_dim
    np.testing.assert_allclose(part[frames], full[frames], atol=1e-6)
    rest = np.setdiff1d(np.arange(len(full)), frames)
    assert np.isnan(part[rest, :V]).all() and np.array_equal(part[:, V:], full[:, V:])
    with pytest.raises(ValueError, match="window_stride"):
        TrainConfig(window_stride=0)


def test_learning_rate_follows_the_wall_clock_budget():
    from gvpwm_ros.world_model.train import Budget, _cosine

    assert _cosine(0, 0.0, 1e-3) == pytest.approx(1e-5)  # warm-up
    assert _cosine(5000, 0.0, 1e-3) == pytest.approx(1e-3)
    assert _cosine(5000, 0.5, 1e-3) == pytest.approx(5e-4)
    assert _cosine(49, 0.5, 1e-3) == pytest.approx(5e-4)  # still warming up: the budget does not matter yet
    # However many steps fit, the rate reaches 0 only when the budget is spent.
    assert _cosine(10**6, 0.9, 1e-3) > 0 and _cosine(200, 1.0, 1e-3) == pytest.approx(0.0, abs=1e-12)
    # A step budget ignores time; a time budget ignores steps.
    assert Budget(60.0, 1000).progress(250, 1e9) == 0.25 and not Budget(60.0, 1000).done(999, 1e9)
    assert Budget(60.0, 0).progress(10**9, 30.0) == 0.5 and Budget(60.0, 0).done(1, 60.0)


def test_pose_map_is_a_least_squares_fit_and_weighs_the_rollout_loss():
    from gvpwm_ros.world_model.train import TrainConfig, pose_map_from_latents, rollout_loss

    g = torch.Generator().manual_seed(0)
    z = torch.rand(200, 8, generator=g)
    true = torch.randn(8, 3, generator=g)
    m = pose_map_from_latents(z, z @ true + 0.5)  # the bias is absorbed, the map recovered
    torch.testing.assert_close(m, true, atol=1e-4, rtol=1e-4)

    model = WorldModel(WorldModelConfig(keypoints=4, hidden=16, layers=1))
    cfg = TrainConfig(rollout=2, rollout_discount=1.0, proprio_loss_weight=0.0, pose_loss_weight=3.0)
    zs = torch.rand(5, 5, model.cfg.latent_dim, generator=g)
    a = torch.rand(5, 4, model.cfg.action_dim, generator=g)
    pose_map = torch.randn(model.visual_dim, 2, generator=g)
    plain, _ = rollout_loss(model, zs, a, cfg)
    weighted, info = rollout_loss(model, zs, a, cfg, pose_map)
    with torch.no_grad():
        pred = model.rollout(zs[:, :3], a[:, :2], a[:, 2:])[..., : model.visual_dim]
        diff = pred - zs[:, 3:, : model.visual_dim]
        expected = (diff ** 2).mean() + 3.0 * ((diff @ pose_map) ** 2).mean()
    torch.testing.assert_close(plain, (diff ** 2).mean())
    torch.testing.assert_close(weighted, expected)
    assert len(info["mse_per_step"]) == 2
    with pytest.raises(ValueError, match="pose_loss_weight"):
        TrainConfig(pose_loss_weight=-1.0)


def test_wm_eval_end_to_end_on_tiny_data(tmp_path):
    """`gvpwm wm-eval` on tiny folders: the probe's frames come from a train folder loaded without its frames (one
    shard at a time, so a folder larger than memory works), and every figure the manifests quote is there."""
    from gvpwm_ros.world_model.evaluate import EvalConfig, evaluate

    collect(CollectConfig(env="pusht", split="train", episodes=3, steps=60, shard_size=1, workers=1), tmp_path / "tr",
            progress=False)
    collect(CollectConfig(env="pusht", split="test", episodes=2, steps=60, expert_fraction=1.0, workers=1),
            tmp_path / "te", progress=False)
    cfg = EvalConfig(checkpoint="tiny", train=str(tmp_path / "tr"), heldout=str(tmp_path / "te"), probe_frames=100,
                     probe_steps=20, windows=8, threads=1)
    result = evaluate(cfg, model=small_model())
    assert result["heldout_frames"] == 2 * 61 and set(result["frozen_probe"]) >= {"block_position", "agent_position"}
    assert result["rollout"] and all("probe_on_prediction" in r for r in result["rollout"].values())
    with pytest.raises(ValueError, match="same split"):
        evaluate(dataclasses.replace(cfg, train=cfg.heldout), model=small_model())


def test_wm_eval_reuses_a_saved_probe(tmp_path):
    """--probe scores a model with a probe saved by an earlier wm-eval (a predictor on a frozen encoder needs no
    new probe): the same figures as the run that fitted it, rollout windows included; a probe of another
    latent size is refused."""
    from gvpwm_ros.world_model.evaluate import EvalConfig, evaluate

    collect(CollectConfig(env="pusht", split="train", episodes=2, steps=60, workers=1), tmp_path / "tr",
            progress=False)
    collect(CollectConfig(env="pusht", split="test", episodes=2, steps=60, expert_fraction=1.0, workers=1),
            tmp_path / "te", progress=False)
    cfg = EvalConfig(checkpoint="tiny", train=str(tmp_path / "tr"), heldout=str(tmp_path / "te"), probe_frames=80,
                     probe_steps=20, windows=8, threads=1)
    fitted = evaluate(cfg, model=small_model(), probe_out=tmp_path / "probe.pt")
    reused = evaluate(dataclasses.replace(cfg, probe=str(tmp_path / "probe.pt")), model=small_model())
    assert reused["frozen_probe"] == fitted["frozen_probe"] and reused["rollout"] == fitted["rollout"]
    assert reused["eval_config"]["probe"] == str(tmp_path / "probe.pt")
    with pytest.raises(ValueError, match="another encoder"):  # 5 keypoints: a 10-entry visual latent, not 8
        other = WorldModel(dataclasses.replace(small_model().cfg, keypoints=5))
        evaluate(dataclasses.replace(cfg, probe=str(tmp_path / "probe.pt")), model=other)


def test_an_interrupted_predictor_run_resumes_to_the_same_model(tmp_path, monkeypatch):
    """Stage 2 saves what it continues from (weights, Adam, batch stream, clock); a resumed run ends bit-identical to
    an uninterrupted one, reuses the cached latents, and refuses a resume under other settings."""
    import gvpwm_ros.world_model.train as train_module
    from gvpwm_ros.world_model.train import TrainConfig, train

    for split in ("train", "val"):
        collect(CollectConfig(env="pusht", split=split, episodes=2, steps=80, workers=1, resolution=32),
                tmp_path / split, progress=False)
    base = TrainConfig(data=str(tmp_path / "train"), val=str(tmp_path / "val"), ae_steps=3, predictor_steps=12,
                       ae_batch=16, predictor_batch=16, rollout=3, threads=1, checkpoint_every_s=-1.0,
                       model={"keypoints": 4, "encoder_channels": 16, "hidden": 32, "layers": 1})
    whole, _ = load_checkpoint(train(dataclasses.replace(base, out=str(tmp_path / "whole"))))

    real_loss, calls = train_module.rollout_loss, []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 7:
            raise KeyboardInterrupt
        return real_loss(*args, **kwargs)

    cut = dataclasses.replace(base, out=str(tmp_path / "cut"))
    monkeypatch.setattr(train_module, "rollout_loss", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(cut)
    monkeypatch.setattr(train_module, "rollout_loss", real_loss)
    run = tmp_path / "cut"
    assert (run / "predictor_resume.pt").exists() and (run / "latents.pt").exists()
    with pytest.raises(ValueError, match="other settings"):
        train(dataclasses.replace(cut, predictor_lr=1e-3))
    encoded = []
    monkeypatch.setattr(train_module, "latent_table", lambda *a, **k: encoded.append(1))
    # How often it saves may change (threads too, which changes float sums: not bit-identical, so not here).
    resumed, meta = load_checkpoint(train(dataclasses.replace(cut, checkpoint_every_s=1e9)))
    assert not encoded and not (run / "predictor_resume.pt").exists()
    assert all(torch.equal(a, b) for a, b in zip(whole.predictor.state_dict().values(),
                                                  resumed.predictor.state_dict().values()))
    logs = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in logs if r["stage"] == "predictor_resumed"] == [6]
    assert meta["train"]["predictor_steps_run"] == 12
