"""Datasets and task sets: the scripted policies, the on-disk format and its windows, splits, the shipped tasks."""

import json

import numpy as np
import pytest

from gvpwm_ros.data.collect import SPLIT_SEED_BASE, CollectConfig, collect, rollout_episode
from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.data.pusht_policies import PushTExpert, PushTExplorer
from gvpwm_ros.data.tasks import (SHIPPED, TASK_SEED_BASE, TASK_SPLITS, block_motion, expert_segment, load_taskset,
                                  make_taskset, save_taskset)
from gvpwm_ros.envs import make, pusht_geometry as geo


@pytest.fixture(scope="module")
def pusht_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("pusht")
    collect(CollectConfig(env="pusht", episodes=6, steps=60, shard_size=4, workers=1), out, progress=False)
    return out


def test_dataset_format_and_windows(pusht_data):
    data = load_dataset(pusht_data)
    meta = json.loads((pusht_data / "meta.json").read_text())
    assert meta["episodes"]["count"] == 6 and len(meta["shards"]) == 2
    assert data.obs.shape == (6 * 61, 64, 64, 3) and data.obs.dtype == np.uint8
    assert data.proprio.shape == (6 * 61, 4) and data.state.shape == (6 * 61, 7)
    assert list(data.seeds) == list(range(6))
    assert np.isnan(data.action[data.episode_start + data.episode_length - 1]).all()
    assert set(meta["stats"]) >= {"action_mean", "action_std", "action_min", "action_max", "proprio_mean"}
    # Windows: history 3 + 1 target frame at frame skip 5 = 4 frames spanning 15 env steps.
    starts = data.window_starts(num_frames=4, frameskip=5)
    assert len(starts) == 6 * (61 - 15)
    w = data.windows(starts[[0, 50]], num_frames=4, frameskip=5)
    assert w["obs"].shape == (2, 4, 64, 64, 3) and w["action"].shape == (2, 3, 10)
    t = starts[50]
    assert np.array_equal(w["state"][1, 2], data.state[t + 10])
    assert np.array_equal(w["action"][1, 1], data.action[t + 5:t + 10].reshape(-1))
    assert np.isfinite(w["action"]).all()


def test_loading_without_frames_reads_them_shard_by_shard(pusht_data):
    full, lean = load_dataset(pusht_data), load_dataset(pusht_data, with_obs=False)
    assert lean.obs is None and lean.num_frames == full.num_frames == len(full.obs)
    assert np.array_equal(lean.proprio, full.proprio) and np.array_equal(lean.episode_start, full.episode_start)
    blocks = list(lean.iter_obs())
    assert len(blocks) == 2 and np.array_equal(np.concatenate(blocks), full.obs)
    assert [b.shape for b in full.iter_obs()] == [full.obs.shape]
    with pytest.raises(ValueError, match="with_obs=True"):
        lean.select(("expert",))


def test_frames_match_states(pusht_data):
    data = load_dataset(pusht_data)
    env = make("pusht", resolution=64)
    env.reset(seed=0)
    env.set_state(data.state[17])
    assert np.array_equal(env.render(), data.obs[17])


def test_collect_resumes_and_refuses_other_settings(pusht_data):
    shard = pusht_data / "shard-00000.npz"
    mtime = shard.stat().st_mtime_ns
    collect(CollectConfig(env="pusht", episodes=6, steps=60, shard_size=4, workers=1), pusht_data, progress=False)
    assert shard.stat().st_mtime_ns == mtime  # kept, not rewritten
    with pytest.raises(ValueError, match="other settings"):
        collect(CollectConfig(env="pusht", episodes=7, steps=60, shard_size=4, workers=1), pusht_data, progress=False)


def test_wall_dataset_has_layouts(tmp_path):
    collect(CollectConfig(env="wall", episodes=4, steps=40, shard_size=4, workers=1, split="val"), tmp_path,
            progress=False)
    data = load_dataset(tmp_path)
    assert data.layouts.shape == (4, 2) and len(np.unique(data.layouts[:, 1])) == 4
    assert data.seeds.min() == SPLIT_SEED_BASE["val"]
    assert data.window_starts(4, 5).size > 0


def test_splits_and_task_seeds_are_disjoint():
    bases = sorted(SPLIT_SEED_BASE.values())
    assert all(b - a >= 1_000_000 for a, b in zip(bases, bases[1:]))
    assert SPLIT_SEED_BASE["test"] < TASK_SEED_BASE < SPLIT_SEED_BASE["test"] + 1_000_000


def test_bad_collect_settings_are_rejected():
    with pytest.raises(ValueError, match="unknown env"):
        CollectConfig(env="cartpole")
    with pytest.raises(ValueError, match="split"):
        CollectConfig(split="holdout")
    with pytest.raises(FileNotFoundError, match="meta.json"):
        load_dataset("/nonexistent/dataset")


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_expert_pushes_toward_its_target(seed):
    env = make("pusht", reward=False)
    env.reset(seed=seed)
    expert = PushTExpert(np.random.default_rng(seed))
    state = env.get_state()
    expert.reset(state)
    e0 = expert.errors(state)
    d0 = np.linalg.norm(e0[0]) + 50 * abs(e0[1])
    best = d0
    for _ in range(250):
        state = env.step(expert.act(state))[4]["state"]
        if expert.subgoals_reached:
            break
        e = expert.errors(state)
        best = min(best, np.linalg.norm(e[0]) + 50 * abs(e[1]))
    assert expert.subgoals_reached or best < 0.4 * d0


def test_explorer_moves_the_block_in_most_segments():
    moved = 0
    for seed in range(6):
        ep = rollout_episode("pusht", seed, 250, expert_fraction=0.0, resolution=16)
        assert ep["kind"] == "explore"
        for start in range(0, 250 - 125 + 1, 125):
            disp, rot = block_motion(ep["state"][start], ep["state"][start + 125])
            moved += disp > 5 or rot > np.deg2rad(5)
    assert moved >= 8  # of 12 segments of 125 env steps


def test_taskset_round_trip(tmp_path):
    tasks = make_taskset("pusht", horizon=4, n=3, progress=False)
    save_taskset(tasks, tmp_path / "pusht_T4.npz")
    loaded, meta = load_taskset("pusht", 4, directory=tmp_path, verify=3)
    assert meta["n"] == 3 and meta["difficulty"]["block_displacement"]["p50"] > 0
    frames, states = loaded[0].replay(resolution=32)
    assert frames.shape == (21, 32, 32, 3)
    assert np.array_equal(states[0], loaded[0].start_state) and np.allclose(states[-1], loaded[0].goal_state)
    assert np.array_equal(frames[-1], loaded[0].goal_image(32))


@pytest.mark.parametrize("split", ["val", "test"])
@pytest.mark.parametrize("env,horizon", [(e, t) for e, ts in SHIPPED.items() for t in ts])
def test_shipped_tasksets(env, horizon, split):
    tasks, meta = load_taskset(env, horizon, verify=2, split=split)  # replays two: the physics here matches
    assert len(tasks) == 50 and meta["horizon"] == horizon
    assert len({t.task_id for t in tasks}) == 50
    for t in tasks:
        assert t.actions.shape == (5 * horizon, 2)
        assert np.isfinite(t.actions).all() and np.abs(t.actions).max() <= 1.0
        if env == "pusht":
            disp, rot = block_motion(t.start_state, t.goal_state)
            assert disp >= 15 or rot >= np.deg2rad(10)  # every task moves the block
            assert not geo.pusht_success(t.start_state, t.goal_state)
        else:
            assert np.sign(t.start_state[0] - t.layout[0]) != np.sign(t.goal_state[0] - t.layout[0])


def test_shipped_tasksets_come_from_the_test_seed_range():
    tasks, _ = load_taskset("pusht", 25, verify=0)
    assert all(TASK_SEED_BASE <= t.seed < SPLIT_SEED_BASE["test"] + 1_000_000 for t in tasks)


@pytest.mark.parametrize("env,horizon", [(e, t) for e, ts in SHIPPED.items() for t in ts])
def test_validation_and_test_sets_share_no_seed_and_test_is_the_generators_own(env, horizon):
    val, _ = load_taskset(env, horizon, verify=0, split="val")
    test, meta = load_taskset(env, horizon, verify=0, split="test")
    assert meta["split"] == "test" and not {t.seed for t in val} & {t.seed for t in test}
    first = TASK_SPLITS["test"] + 1000 * horizon
    assert all(first <= t.seed < first + 1000 for t in test) and all(t.seed < first for t in val)
    # The test set is the generator's first suitable segments from its seed range, as the validation set is.
    assert expert_segment(env, horizon, 5, test[0].seed).task_id == test[0].task_id
    assert all(expert_segment(env, horizon, 5, s) is None for s in range(first, test[0].seed))


def test_an_unknown_split_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown task split 'train'"):
        load_taskset("pusht", 25, split="train")


def test_missing_taskset_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="gvpwm data tasks"):
        load_taskset("pusht", 33, directory=tmp_path)


def test_explorer_is_deterministic():
    a = PushTExplorer(np.random.default_rng(0))
    b = PushTExplorer(np.random.default_rng(0))
    s = np.array([100.0, 100.0, 250.0, 250.0, 0.0, 0.0, 0.0])
    assert all(np.array_equal(a.act(s), b.act(s)) for _ in range(30))


def test_concat_datasets_keeps_episodes_in_order(pusht_data, tmp_path):
    from gvpwm_ros.data.dataset import concat_datasets

    other = tmp_path / "other"
    collect(CollectConfig(env="pusht", split="val", episodes=2, steps=40, workers=1), other, progress=False)
    a, b = load_dataset(pusht_data), load_dataset(other)
    both = concat_datasets([load_dataset(pusht_data, with_obs=False), load_dataset(other, with_obs=False)])
    assert both.obs is None and both.num_frames == a.num_frames + b.num_frames
    assert np.array_equal(np.concatenate(list(both.iter_obs())), np.concatenate([a.obs, b.obs]))
    assert list(both.episode_length) == list(a.episode_length) + list(b.episode_length)
    assert both.episode_start[len(a.seeds)] == a.num_frames and list(both.seeds[-2:]) == list(b.seeds)
    assert len(both.window_starts(4, 5)) == len(a.window_starts(4, 5)) + len(b.window_starts(4, 5))
    in_memory = concat_datasets([a, b])
    assert np.array_equal(in_memory.obs[a.num_frames:], b.obs) and in_memory.action.shape[0] == both.num_frames
    wall = tmp_path / "wall"
    collect(CollectConfig(env="wall", episodes=1, steps=20, workers=1), wall, progress=False)
    with pytest.raises(ValueError, match="cannot concatenate"):
        concat_datasets([a, load_dataset(wall)])


def test_first_episode_extends_a_dataset_without_repeating_it(pusht_data, tmp_path):
    from gvpwm_ros.data.dataset import load_training_data

    later = tmp_path / "later"
    collect(CollectConfig(env="pusht", episodes=3, first_episode=6, steps=60, shard_size=2, workers=1), later,
            progress=False)
    data = load_dataset(later)
    assert list(data.seeds) == [6, 7, 8]
    # Episode 6 of the split is the same episode whichever folder it is collected into.
    again = rollout_episode("pusht", 6, 60, 0.5, 64)
    assert np.array_equal(data.obs[: data.episode_length[0]], again["obs"])
    both = load_training_data([str(pusht_data), str(later)], with_obs=False)
    assert list(both.seeds) == list(range(9))
    with pytest.raises(ValueError, match="share episodes"):
        load_training_data([str(pusht_data), str(pusht_data)], with_obs=False)
    with pytest.raises(ValueError, match="first_episode"):
        CollectConfig(first_episode=-1)
    with pytest.raises(ValueError, match="first_episode"):
        CollectConfig(episodes=10, first_episode=999_995)


def test_obs_at_reads_a_sample_of_frames_shard_by_shard(pusht_data):
    """What wm-eval fits its probe with: the same frames, in the order asked, whether or not they are in memory."""
    full, lean = load_dataset(pusht_data), load_dataset(pusht_data, with_obs=False)
    assert lean.obs is None
    idx = np.array([300, 0, 243, 244, 5, 365])  # both shards (244 frames each side of the boundary), unsorted
    assert np.array_equal(lean.obs_at(idx), full.obs[idx]) and np.array_equal(full.obs_at(idx), full.obs[idx])
    with pytest.raises(IndexError, match="frame indices"):
        lean.obs_at(np.array([full.num_frames]))


def test_shard_pool_draws_true_windows_from_every_shard_in_turn(pusht_data, tmp_path):
    """Streaming for data larger than memory: each sampled window is the dataset's own (frames, state and action
    chunk agree), every shard of every folder becomes resident in turn, and a seed fixes the draw."""
    from gvpwm_ros.data.dataset import load_training_data
    from gvpwm_ros.data.shard_pool import ShardPool, frame_bytes

    later = tmp_path / "later"
    collect(CollectConfig(env="pusht", episodes=2, first_episode=6, steps=60, shard_size=1, workers=1), later,
            progress=False)
    folders = [pusht_data, later]
    full = load_training_data([str(f) for f in folders], with_obs=True)
    index = load_training_data([str(f) for f in folders], with_obs=False)
    pool = ShardPool(index, resident=2, frameskip=5, swap_every=1, seed=3)
    assert len(pool.files) == 4 and pool.resident == 2 and frame_bytes(pool.index) == full.obs.nbytes
    seen = set(pool.loaded)
    for _ in range(8):
        w = pool.sample(16)
        seen |= set(pool.loaded)
        assert w["obs"].shape == (16, 2, 64, 64, 3) and w["action"].shape == (16, 1, 10)
        for i in range(16):
            t = int(np.flatnonzero((full.state == w["state"][i, 0]).all(axis=1))[0])
            assert np.array_equal(full.obs[t + 5], w["obs"][i, 1]) and np.array_equal(full.state[t + 5], w["state"][i, 1])
            assert np.array_equal(full.action[t:t + 5].reshape(-1), w["action"][i, 0])
    assert seen == set(range(4)) and pool.swaps == 7
    a, b = ShardPool(index, resident=2, seed=5), ShardPool(index, resident=2, seed=5)
    assert all(np.array_equal(a.sample(8)["obs"], b.sample(8)["obs"]) for _ in range(3))
    with pytest.raises(ValueError, match="positive"):
        ShardPool(index, resident=0)


def test_folders_collected_before_first_episode_still_resume(tmp_path):
    out = tmp_path / "old"
    cfg = CollectConfig(env="pusht", episodes=2, steps=30, shard_size=2, workers=1)
    collect(cfg, out, progress=False)
    meta = json.loads((out / "meta.json").read_text())
    del meta["collect"]["first_episode"]  # the settings an older version recorded
    (out / "meta.json").write_text(json.dumps(meta))
    collect(cfg, out, progress=False)  # no "other settings" error
    assert load_dataset(out).seeds.tolist() == [0, 1]
