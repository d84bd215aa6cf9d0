"""The UniPi baseline: inverse-dynamics training, checkpoints, the planner and the train-idm verb, on tiny data."""

import argparse
import subprocess
import sys

import numpy as np
import pytest
import torch

from gvpwm_ros.cli import train_idm as verb
from gvpwm_ros.data.collect import CollectConfig, collect
from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.planning.base import History, PlanningProblem
from gvpwm_ros.planning.inverse_dynamics import IDMConfig, IDMTrainConfig, build_model, load_idm, save_idm, train_idm
from gvpwm_ros.planning.unipi import UniPiPlanner
from gvpwm_ros.video.sources import make_video_plan

torch.set_num_threads(1)
TINY = dict(channels=(8, 16, 16), hidden=32)


@pytest.fixture(scope="module")
def pusht_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("pusht")
    collect(CollectConfig(env="pusht", episodes=4, steps=60, workers=1), out, progress=False)
    return out


@pytest.fixture(scope="module")
def trained(pusht_dir, tmp_path_factory):
    ckpt = tmp_path_factory.mktemp("idm") / "idm.pt"
    tcfg = IDMTrainConfig(steps=80, batch_size=32, lr=1e-3, warmup_steps=0, val_every=40, checkpoint_every=40)
    model, log = train_idm(load_dataset(pusht_dir), IDMConfig(**TINY), tcfg, out=ckpt, progress=False)
    return model, log, ckpt


def test_training_reduces_the_loss(trained):
    _, log, ckpt = trained
    assert log["steps"] == 80 and log["windows"] == 3 * (61 - 5) and log["val_windows"] == 61 - 5  # 1 episode held out
    first, last = np.mean(log["train_loss"][:10]), np.mean(log["train_loss"][-10:])
    assert last < 0.8 * first
    (_, val0), (_, val_end) = log["val_loss"][0], log["val_loss"][-1]
    assert [s for s, _ in log["val_loss"]] == [0, 40, 80] and val_end < val0
    assert ckpt.exists()


def test_checkpoint_round_trip(trained, pusht_dir):
    model, log, ckpt = trained
    loaded = load_idm(ckpt)
    assert loaded.cfg == model.cfg and not loaded.training
    blob = torch.load(ckpt, weights_only=True)
    assert blob["train"]["step"] == 80 and blob["train"]["val_loss"] == pytest.approx(log["val_loss"][-1][1])
    data = load_dataset(pusht_dir)
    w = data.windows(data.window_starts(2, 5)[:4], num_frames=2, frameskip=5)
    obs, nxt = torch.from_numpy(w["obs"][:, 0]), torch.from_numpy(w["obs"][:, 1])
    with torch.no_grad():
        assert torch.equal(model(obs, nxt), loaded(obs, nxt))
    raw = torch.from_numpy(w["action"][:, 0].reshape(4, 5, 2))
    assert torch.allclose(loaded.denormalize_actions(loaded.normalize_actions(raw)), raw, atol=1e-5)


def test_float16_storage_halves_the_file_and_loads_as_float32(trained, pusht_dir, tmp_path):
    model, _, ckpt = trained
    half = save_idm(model, tmp_path / "half.pt", train={"step": 80}, half=True)
    assert half.stat().st_size < 0.6 * ckpt.stat().st_size
    loaded = load_idm(half)
    assert all(v.dtype == torch.float32 for v in loaded.state_dict().values())
    assert torch.equal(loaded.action_mean, model.action_mean)  # the normalisation stays float32 exactly
    data = load_dataset(pusht_dir)
    w = data.windows(data.window_starts(2, 5)[:8], num_frames=2, frameskip=5)
    obs, nxt = torch.from_numpy(w["obs"][:, 0]), torch.from_numpy(w["obs"][:, 1])
    with torch.no_grad():
        full, rounded = model(obs, nxt), loaded(obs, nxt)
    assert not torch.equal(full, rounded) and torch.allclose(full, rounded, atol=2e-2)
    assert torch.load(half, weights_only=True)["storage"] == "float16"


def test_missing_and_corrupt_checkpoints_name_the_file(tmp_path, pusht_dir):
    with pytest.raises(FileNotFoundError, match="absent.pt"):
        load_idm(tmp_path / "absent.pt")
    (tmp_path / "junk.pt").write_bytes(b"definitely not a checkpoint")
    with pytest.raises(ValueError, match="junk.pt: not a readable"):
        load_idm(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="other.pt: not a gvpwm-idm"):
        load_idm(tmp_path / "other.pt")
    path = save_idm(build_model(IDMConfig(**TINY), load_dataset(pusht_dir).stats), tmp_path / "cut.pt")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError, match="cut.pt"):
        load_idm(path)


def test_proprio_input(pusht_dir):
    stats = load_dataset(pusht_dir).stats
    model = build_model(IDMConfig(proprio_dim=4, **TINY), stats)
    frames = torch.zeros(2, 64, 64, 3, dtype=torch.uint8)
    assert model(frames, frames, torch.zeros(2, 4)).shape == (2, 10)
    with pytest.raises(ValueError, match="proprio"):
        model(frames, frames)


def test_unipi_planner_follows_a_video_plan(trained):
    _, _, ckpt = trained
    planner = UniPiPlanner.from_checkpoint(ckpt)
    task = load_taskset("pusht", 25, verify=0)[0][0]
    plan = make_video_plan(task, "oracle", resolution=64)
    planner.reset(PlanningProblem(task.goal_image(64), 25, plan.frames, task.task_id))
    env = task.make_env(64)
    history = History(plan.frames[:1], np.zeros((1, 4), np.float32))
    for step in range(2):
        result = planner.plan(history, step)
        assert result.actions.shape == (5, 2) and np.isfinite(result.actions).all()
        assert (np.abs(result.actions) <= 1.0).all() and result.info["solve_time_s"] >= 0
        for a in result.actions:
            obs, *_ = env.step(a)
        history = History(np.concatenate([history.pixels, obs["pixels"][None]]),
                          np.concatenate([history.proprio, obs["proprio"][None]]),
                          np.concatenate([history.actions, result.actions[None]]))
    with pytest.raises(ValueError, match="horizon"):
        planner.plan(history, 25)


def test_unipi_planner_refuses_problems_without_a_usable_video(trained):
    model = trained[0]
    planner = UniPiPlanner(model)
    goal = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(ValueError, match="before reset"):
        planner.plan(History(goal[None], np.zeros((1, 4))), 0)
    with pytest.raises(ValueError, match="has none"):
        planner.reset(PlanningProblem(goal, 25))
    with pytest.raises(ValueError, match="T \\+ 1"):
        planner.reset(PlanningProblem(goal, 25, np.zeros((10, 64, 64, 3), np.uint8)))
    with pytest.raises(ValueError, match="uint8"):
        planner.reset(PlanningProblem(goal, 25, np.zeros((26, 32, 32, 3), np.uint8)))


def test_train_idm_verb(pusht_dir, tmp_path):
    parser = argparse.ArgumentParser()
    verb.add_arguments(parser)
    out = tmp_path / "cli.pt"
    args = parser.parse_args(["--env", "pusht", "--data", str(pusht_dir), "--out", str(out), "--steps", "2",
                              "--batch-size", "4", "--device", "cpu"])
    assert verb.main(args) == 0 and load_idm(out).cfg.resolution == 64
    wrong = parser.parse_args(["--env", "wall", "--data", str(pusht_dir), "--out", str(out)])
    with pytest.raises(ValueError, match="holds pusht data, not wall"):
        verb.main(wrong)
    # Cheap to import: `gvpwm --help` imports every verb module.
    code = "import sys, gvpwm_ros.cli.train_idm as v; assert v.HELP; print('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout == "False\n"


def test_train_idm_streams_data_larger_than_its_frame_budget(pusht_dir, tmp_path):
    """Two folders whose frames exceed --frames-gb train from a shard pool (which needs --val); the model is the
    same kind of checkpoint."""
    later = tmp_path / "later"
    collect(CollectConfig(env="pusht", episodes=2, first_episode=4, steps=60, shard_size=1, workers=1), later,
            progress=False)
    parser = argparse.ArgumentParser()
    verb.add_arguments(parser)
    out = tmp_path / "stream.pt"
    base = ["--env", "pusht", "--data", str(pusht_dir), str(later), "--out", str(out), "--steps", "6",
            "--batch-size", "4", "--device", "cpu", "--frames-gb", "0.001", "--swap-every", "2"]
    with pytest.raises(ValueError, match="needs a validation folder"):
        verb.main(parser.parse_args(base))
    with pytest.raises(ValueError, match="share episodes"):
        verb.main(parser.parse_args(base[:4] + [str(pusht_dir)] + base[5:] + ["--val", str(later)]))
    assert verb.main(parser.parse_args(base + ["--val", str(later)])) == 0 and load_idm(out).cfg.frameskip == 5
    from gvpwm_ros.data.dataset import load_training_data
    from gvpwm_ros.data.shard_pool import ShardPool

    pool = ShardPool(load_training_data([str(pusht_dir), str(later)], with_obs=False), resident=1, swap_every=2)
    tcfg = IDMTrainConfig(steps=6, batch_size=4, warmup_steps=0, val_every=3, checkpoint_every=3)
    _, log = train_idm(pool, IDMConfig(**TINY), tcfg, val_data=load_dataset(later), progress=False)
    assert log["steps"] == 6 and log["shard_swaps"] == 2 and log["windows"] == 6 * (61 - 5)
    with pytest.raises(ValueError, match="needs a validation dataset"):
        train_idm(pool, IDMConfig(**TINY), tcfg, progress=False)
    with pytest.raises(ValueError, match="frame skip"):
        train_idm(pool, IDMConfig(frameskip=3, **TINY), tcfg, val_data=load_dataset(later), progress=False)
