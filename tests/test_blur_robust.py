"""The blur-robust encoder: its training windows are the video sources' MB-k, and distillation makes blurred
frames encode closer to their sharp frames while leaving the rest of the world model as it was."""

import copy
import json

import numpy as np
import pytest
import torch

from gvpwm_ros.data.collect import CollectConfig, collect
from gvpwm_ros.video.blur import motion_blur
from gvpwm_ros.world_model.blur_robust import (BlurDistillConfig, FrameWindows, distill, distill_loss,
                                                validate)
from gvpwm_ros.world_model.config import WorldModelConfig
from gvpwm_ros.world_model.model import WorldModel, load_checkpoint, save_checkpoint

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("blur")
    for split in ("train", "val"):
        collect(CollectConfig(env="pusht", split=split, episodes=2, steps=60, workers=1, resolution=32),
                root / split, progress=False)
    torch.manual_seed(0)
    cfg = WorldModelConfig(resolution=32, keypoints=4, encoder_channels=16, hidden=32, layers=1,
                           action_stats={"action_mean": [0.0, 0.0], "action_std": [1.0, 1.0]})
    teacher = WorldModel(cfg)
    with torch.no_grad():  # peaked heatmaps: keypoints that follow the image, as a trained encoder's do
        teacher.encoder.log_temperature.fill_(3.0)
    save_checkpoint(teacher, root / "teacher.pt", {"note": "teacher"})
    return root


def test_windows_are_the_video_sources_motion_blur(setup):
    windows = FrameWindows([str(setup / "train")], episodes=2)
    assert len(windows.lengths) == 2 and windows.obs.shape[1:] == (32, 32, 3)
    start, length = int(windows.starts[1]), int(windows.lengths[1])
    episode = windows.obs[start : start + length]
    for k in (1, 3, 10):
        x, centres = windows.sample(np.random.default_rng(3), 40, 12, 0.0, k=k)
        blurred = motion_blur(episode, k, keep_endpoints=False)
        for frame, c in zip(x, centres):
            if start <= c < start + length:
                assert np.array_equal(frame, blurred[c - start])
    x, centres = windows.sample(np.random.default_rng(0), 200, 12, 0.5)
    sharp = np.array([np.array_equal(f, windows.obs[c]) for f, c in zip(x, centres)])
    assert 0.35 < sharp.mean() < 0.75  # the sharp share, plus a few static windows that blur to themselves


def test_distill_brings_blurred_latents_to_the_sharp_ones_and_keeps_the_rest(setup):
    # Validated on its own training episodes: two tiny episodes teach the fit, not generalisation.
    cfg = BlurDistillConfig(checkpoint=str(setup / "teacher.pt"), data=[str(setup / "train")],
                            val=str(setup / "train"), out=str(setup / "run"), minutes=5.0, max_steps=120,
                            lr=1e-4, batch=16, val_windows=100, eval_every=40)
    ckpt = distill(cfg)
    teacher, _ = load_checkpoint(setup / "teacher.pt")
    student, meta = load_checkpoint(ckpt)
    info = meta["blur_distill"]
    assert info["steps"] == 120 and "blur" in meta["note"]
    after, before = info["val_after"], info["val_before"]
    assert before["mb10"]["student"] == pytest.approx(before["mb10"]["teacher"])  # starts as the teacher
    assert after["mb10"]["student"] < 0.85 * after["mb10"]["teacher"]  # measured 0.73
    assert after["mb1"]["teacher"] == 0.0
    for name in ("predictor", "decoder"):
        for a, b in zip(getattr(teacher, name).state_dict().values(), getattr(student, name).state_dict().values()):
            assert torch.equal(a, b)
    assert any(not torch.equal(a, b) for a, b in zip(teacher.encoder.state_dict().values(),
                                                      student.encoder.state_dict().values()))
    again = validate(student.encoder.eval(), teacher, FrameWindows([str(setup / "train")], 50), cfg)
    assert again["mb10"]["student"] == pytest.approx(after["mb10"]["student"], rel=1e-5)
    log = [json.loads(x) for x in (setup / "run" / "log.jsonl").read_text().splitlines()]
    assert len(log) == 120 and "val" in log[39] and np.isfinite([r["loss"] for r in log]).all()


def test_distill_loss_pairs_blurred_inputs_with_sharp_targets(setup):
    teacher, _ = load_checkpoint(setup / "teacher.pt")
    windows = FrameWindows([str(setup / "train")], episodes=2)
    x, centres = windows.sample(np.random.default_rng(0), 16, 12, 0.0, k=10)
    assert distill_loss(teacher.encoder, teacher, windows.obs[centres], windows.obs[centres]).item() == 0.0
    student = copy.deepcopy(teacher.encoder).train().requires_grad_(True)
    opt = torch.optim.Adam(student.parameters(), lr=1e-4)
    first = distill_loss(student, teacher, x, windows.obs[centres])
    assert first.item() > 0.0  # a blurred frame encodes elsewhere than its sharp one
    for _ in range(60):
        loss = distill_loss(student, teacher, x, windows.obs[centres])
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.2 * first.item()  # one batch is fitted (measured 0.08)


@pytest.mark.parametrize("bad", [{"data": []}, {"max_window": 1}, {"sharp_fraction": 1.0}, {"minutes": 0},
                                 {"max_steps": -1}, {"batch": 0}])
def test_config_rejects_bad_values(bad):
    kwargs = {"checkpoint": "x.pt", "data": ["d"], "val": "v", "out": "o", **bad}
    with pytest.raises(ValueError, match="BlurDistillConfig"):
        BlurDistillConfig(**kwargs)


def test_data_of_another_env_is_a_clear_error(setup, tmp_path):
    collect(CollectConfig(env="wall", split="train", episodes=1, steps=20, workers=1, resolution=32),
            tmp_path / "wall", progress=False)
    with pytest.raises(ValueError, match="wall data, but the world model is a pusht model"):
        FrameWindows([str(tmp_path / "wall")], episodes=1, env="pusht")
    assert len(FrameWindows([str(tmp_path / "wall")], episodes=1).lengths) == 1  # no env given: not checked


def test_missing_checkpoint_is_a_clear_error(setup, tmp_path):
    cfg = BlurDistillConfig(checkpoint=str(tmp_path / "none.pt"), data=[str(setup / "train")],
                            val=str(setup / "val"), out=str(tmp_path / "run"), max_steps=1)
    with pytest.raises(FileNotFoundError, match="none.pt"):
        distill(cfg)


def test_windows_in_a_look_are_the_stored_states_redrawn(setup):
    from gvpwm_ros.envs.pusht import render_pusht
    from gvpwm_ros.envs.pusht_looks import LOOKS

    windows = FrameWindows([str(setup / "train")], episodes=2)
    look = LOOKS["studio"]  # no goal region: the frame is the state's alone
    x, centres = windows.sample(np.random.default_rng(0), 8, 12, 0.0, k=1, look=look)
    for frame, c in zip(x, centres):
        drawn = render_pusht(windows.states[c], 32, look=look).astype(int)
        assert np.abs(frame.astype(int) - drawn).mean() < 4  # the same scene (camera noise aside)
        assert np.abs(frame.astype(int) - windows.obs[c]).mean() > 20  # not the stored own-look frame
    x, _ = windows.sample(np.random.default_rng(1), 100, 12, 0.0, look_fraction=0.0)
    assert x.shape == (100, 32, 32, 3)


def test_a_future_goal_region_is_where_the_block_goes_later_in_the_episode(setup):
    import dataclasses

    from gvpwm_ros.envs.pusht import render_pusht
    from gvpwm_ros.envs.pusht_looks import LOOKS
    from gvpwm_ros.world_model.blur_robust import FUTURE_GOAL_STEPS

    windows = FrameWindows([str(setup / "train")], episodes=2)
    start, length = int(windows.starts[0]), int(windows.lengths[0])
    rng = np.random.default_rng(0)
    for i in (0, length // 2, length - 1):
        pose = windows.future_block_pose(rng, start, length, i)
        later = windows.states[start + i : start + min(length, i + FUTURE_GOAL_STEPS + 1), 2:5]
        assert any(np.array_equal(pose, p) for p in later)
    assert np.array_equal(windows.future_block_pose(rng, start, length, length - 1), windows.states[start + length - 1, 2:5])
    look = dataclasses.replace(LOOKS["workshop"], blur_sigma=0.0, noise_std=0.0)  # a filled goal region
    x, centres = windows.sample(np.random.default_rng(1), 12, 12, 0.0, k=1, look=look, future_goal_fraction=1.0)
    for frame, c in zip(x, centres):
        e = int(np.searchsorted(windows.starts, c, side="right")) - 1
        end = int(windows.starts[e] + windows.lengths[e])
        candidates = [render_pusht(windows.states[c], 32, look=look, goal_region=windows.states[j, 2:5])
                      for j in range(c, min(end, c + FUTURE_GOAL_STEPS + 1))]
        assert any(np.array_equal(frame, drawn) for drawn in candidates)  # a future pose of the same episode


def test_distill_with_looks_brings_another_cameras_latents_to_the_own_looks(setup):
    cfg = BlurDistillConfig(checkpoint=str(setup / "teacher.pt"), data=[str(setup / "train")],
                            val=str(setup / "train"), out=str(setup / "run_looks"), minutes=5.0, max_steps=150,
                            lr=3e-4, batch=16, val_windows=100, eval_every=50, look_fraction=1.0)
    _, meta = load_checkpoint(distill(cfg))
    info = meta["blur_distill"]
    assert "looks" in meta["note"] and info["config"]["look_fraction"] == 1.0
    before, after = info["val_before"]["look_studio"], info["val_after"]["look_studio"]
    assert before["student"] == pytest.approx(before["teacher"])
    assert after["student"] < 0.8 * after["teacher"]


def test_looks_are_push_t_only(tmp_path):
    cfg = WorldModelConfig(env="wall", resolution=32, keypoints=4, encoder_channels=16, hidden=32, layers=1,
                           action_stats={"action_mean": [0.0, 0.0], "action_std": [1.0, 1.0]})
    save_checkpoint(WorldModel(cfg), tmp_path / "wall.pt", {"note": "wall"})
    collect(CollectConfig(env="wall", split="train", episodes=1, steps=20, workers=1, resolution=32),
            tmp_path / "data", progress=False)
    with pytest.raises(ValueError, match="look_fraction applies to Push-T models"):
        distill(BlurDistillConfig(checkpoint=str(tmp_path / "wall.pt"), data=[str(tmp_path / "data")],
                                  val=str(tmp_path / "data"), out=str(tmp_path / "run"), max_steps=1,
                                  look_fraction=0.5))


def test_an_adapter_draws_in_the_own_looks_colours_and_round_trips(setup, tmp_path):
    import dataclasses

    from gvpwm_ros.world_model.appearance import OWN_COLOURS
    from gvpwm_ros.world_model.keypoints import KeypointEncoder

    teacher, _ = load_checkpoint(setup / "teacher.pt")
    cfg = dataclasses.replace(teacher.cfg, appearance_adapter=8)
    encoder = KeypointEncoder(cfg)
    encoder.load_state_dict(teacher.encoder.state_dict(), strict=False)  # all but the new adapter
    frames = torch.from_numpy(FrameWindows([str(setup / "train")], episodes=2).obs[:6])
    with torch.no_grad():
        redrawn = encoder.adapter(frames.permute(0, 3, 1, 2).float() / 255)
    colours = torch.tensor(OWN_COLOURS, dtype=torch.float32) / 255
    lo, hi = colours.min(0).values[None, :, None, None], colours.max(0).values[None, :, None, None]
    assert redrawn.shape == (6, 3, 32, 32) and bool(((redrawn >= lo - 1e-6) & (redrawn <= hi + 1e-6)).all())
    teacher.cfg, teacher.encoder = cfg, encoder
    save_checkpoint(teacher, tmp_path / "adapted.pt", {"note": "adapted"})
    loaded, _ = load_checkpoint(tmp_path / "adapted.pt")
    assert loaded.cfg.appearance_adapter == 8 and loaded.encoder.adapter is not None
    with torch.no_grad():
        assert torch.equal(loaded.encode_visual(frames), teacher.encode_visual(frames))


def test_an_adapter_learns_to_redraw_another_look_and_leaves_the_encoder(setup):
    from gvpwm_ros.envs.pusht_looks import LOOKS
    from gvpwm_ros.world_model.appearance import AppearanceAdapter

    cfg = BlurDistillConfig(checkpoint=str(setup / "teacher.pt"), data=[str(setup / "train")],
                            val=str(setup / "train"), out=str(setup / "run_adapter"), minutes=5.0, max_steps=100,
                            lr=5e-3, batch=16, val_windows=50, eval_every=100, look_fraction=1.0, adapter=8)
    student, meta = load_checkpoint(distill(cfg))
    teacher, _ = load_checkpoint(setup / "teacher.pt")
    assert "appearance adapter" in meta["note"] and student.cfg.appearance_adapter == 8
    assert "look_studio" in meta["blur_distill"]["val_after"]
    windows = FrameWindows([str(setup / "train")], episodes=2)
    x, _, own = windows.sample(np.random.default_rng(9), 32, 12, 0.0, k=1, look=LOOKS["studio"], with_own=True)
    x, own = (torch.from_numpy(a).permute(0, 3, 1, 2).float() / 255 for a in (x, own))
    torch.manual_seed(cfg.seed)
    fresh = AppearanceAdapter(8)  # where training started
    with torch.no_grad():
        before, after = ((adapter(x) - own).pow(2).mean() for adapter in (fresh, student.encoder.adapter))
    assert after < 0.8 * before  # towards the own look's frame (measured 0.63 after these 100 steps)
    trunk = {k: v for k, v in student.encoder.state_dict().items() if not k.startswith("adapter.")}
    for k, v in teacher.encoder.state_dict().items():
        assert torch.equal(trunk[k], v)  # only the adapter learned


def test_a_run_goes_on_from_a_previous_adapter_and_refuses_a_mismatched_one(setup, tmp_path):
    def run(out: str, lr: float = 5e-3, **kw) -> tuple[WorldModel, dict]:
        cfg = BlurDistillConfig(checkpoint=str(setup / "teacher.pt"), data=[str(setup / "train")],
                                val=str(setup / "train"), out=str(tmp_path / out), minutes=5.0, lr=lr, batch=8,
                                val_windows=20, eval_every=1000, look_fraction=1.0, **kw)
        return load_checkpoint(distill(cfg))

    first, _ = run("first", adapter=8, max_steps=20)
    fresh, _ = run("fresh", adapter=8, max_steps=1, lr=1e-12)  # one step that moves nothing: a new adapter
    again, meta = run("again", adapter=8, max_steps=1, lr=1e-12, init=str(tmp_path / "first" / "model.pt"))
    assert meta["blur_distill"]["config"]["init"].endswith("first/model.pt")
    x = torch.from_numpy(FrameWindows([str(setup / "train")], episodes=2).obs[:8])
    with torch.no_grad():
        z_first, z_fresh, z_again = (m.encode_visual(x) for m in (first, fresh, again))
    assert torch.allclose(z_again, z_first, atol=1e-5)  # it started where the first run ended
    assert not torch.allclose(z_fresh, z_first, atol=1e-3)
    with pytest.raises(ValueError, match="adapter of width 8, but this run trains one of width 4"):
        run("wider", adapter=4, max_steps=1, init=str(tmp_path / "first" / "model.pt"))
    with pytest.raises(ValueError, match="fine-tunes the encoder"):
        run("encoder", max_steps=1, init=str(tmp_path / "first" / "model.pt"))
    other = copy.deepcopy(first)
    with torch.no_grad():
        other.encoder.log_temperature.add_(1.0)  # the adapter now sits in front of another encoder
    save_checkpoint(other, tmp_path / "other.pt", {"note": "other trunk"})
    with pytest.raises(ValueError, match="another encoder"):
        run("other", adapter=8, max_steps=1, init=str(tmp_path / "other.pt"))
