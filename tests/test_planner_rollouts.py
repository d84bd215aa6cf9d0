"""On-policy planner data (data/planner_rollouts.py): tasks from their own seed range, episodes replayed to every env
step, an ordinary dataset the predictor can mix in."""

import json

import numpy as np
import pytest

from gvpwm_ros.data.collect import SPLIT_SEED_BASE
from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.data.planner_rollouts import (PLANNER_SEED_BASE, PlannerCollectConfig, collect_planner,
                                             replay_episode, training_tasks)
from gvpwm_ros.data.tasks import TASK_SEED_BASE


def test_training_tasks_are_deterministic_and_never_evaluation_tasks():
    cfg = PlannerCollectConfig(episodes=3, horizon=5)
    a, b = training_tasks(cfg), training_tasks(cfg)
    assert [t.seed for t in a] == [t.seed for t in b] and len(a) == 3
    assert all(t.seed >= PLANNER_SEED_BASE + 5000 for t in a)
    assert PLANNER_SEED_BASE > TASK_SEED_BASE + 1000 * 80 + 50 * 50 and PLANNER_SEED_BASE > max(SPLIT_SEED_BASE.values())
    assert np.array_equal(a[0].actions, b[0].actions)
    later = training_tasks(PlannerCollectConfig(episodes=2, horizon=5, first_task=1))  # a later round's new tasks
    assert [t.seed for t in later] == [t.seed for t in a[1:]]
    # Seeds checked in batches by a pool's map: the same tasks whatever the batch or the order of evaluation.
    def reversed_map(fn, items):
        return list(reversed([fn(x) for x in reversed(list(items))]))

    for batch in (1, 2, 7):
        assert [t.seed for t in training_tasks(cfg, reversed_map, batch=batch)] == [t.seed for t in a]


def test_replay_keeps_every_env_step_and_reaches_the_replayed_state():
    task = training_tasks(PlannerCollectConfig(episodes=1, horizon=4))[0]
    ep = replay_episode(task, task.actions, 64)
    n = 4 * 5
    assert ep["obs"].shape == (n + 1, 64, 64, 3) and ep["proprio"].shape == (n + 1, 4)
    assert np.isnan(ep["action"][-1]).all() and np.isfinite(ep["action"][:-1]).all() and ep["kind"] == "planner"
    np.testing.assert_allclose(ep["state"][-1], task.goal_state, atol=1e-6)  # the expert's actions reach its goal


def test_collect_planner_writes_a_resumable_dataset(tmp_path):
    cfg = PlannerCollectConfig(episodes=2, horizon=4, method="unipi", shard_size=1, workers=1)
    meta = collect_planner(cfg, tmp_path / "p", progress=False)
    assert meta["episodes"] == {"count": 2, "frames": 42, "kinds": {"planner": 2}}
    data = load_dataset(tmp_path / "p")
    assert data.obs.shape == (42, 64, 64, 3) and list(data.episode_length) == [21, 21]
    assert np.isfinite(data.action[data.episode_start[1] - 2]).all()
    assert np.isfinite(meta["stats"]["action_std"]).all()
    episodes = [json.loads(x) for x in (tmp_path / "p" / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == 2 and all(np.isfinite(e["position_error"]) for e in episodes)
    # The frames are what executing the recorded actions gives: replay episode 0 again.
    task = training_tasks(cfg)[0]
    again = replay_episode(task, data.action[:20], 64)
    assert np.array_equal(again["obs"], data.obs[:21])
    # Resume: finished shards stay; other settings into the same folder are refused.
    before = (tmp_path / "p" / "shard-00000.npz").stat().st_mtime_ns
    collect_planner(cfg, tmp_path / "p", progress=False)
    assert (tmp_path / "p" / "shard-00000.npz").stat().st_mtime_ns == before
    with pytest.raises(ValueError, match="other settings"):
        collect_planner(PlannerCollectConfig(episodes=3, horizon=4, method="unipi", workers=1), tmp_path / "p",
                        progress=False)
    # Two worker processes (tasks found and episodes planned in the pool): the same episodes.
    pooled = collect_planner(PlannerCollectConfig(episodes=2, horizon=4, method="unipi", shard_size=1, workers=2),
                             tmp_path / "pooled", progress=False)
    assert pooled["episodes"] == meta["episodes"]
    assert np.array_equal(load_dataset(tmp_path / "pooled").obs, data.obs)


def test_bad_planner_collect_settings_are_rejected():
    with pytest.raises(ValueError, match="unknown env"):
        PlannerCollectConfig(env="cartpole")
    with pytest.raises(ValueError, match="method"):
        PlannerCollectConfig(method="random")
    with pytest.raises(ValueError, match="horizon"):
        PlannerCollectConfig(horizon=2)
    with pytest.raises(ValueError, match="first_task"):
        PlannerCollectConfig(first_task=-1)


def test_cli_collect_planner(tmp_path, capsys):
    from gvpwm_ros.cli import main

    out = tmp_path / "cli"
    assert main(["data", "collect-planner", "--env", "pusht", "--episodes", "1", "--horizon", "4", "--method", "unipi",
                 "--workers", "1", "--out", str(out)]) == 0
    assert json.loads((out / "meta.json").read_text())["collect"]["method"] == "unipi"
    assert '"planner": 1' in capsys.readouterr().out
    assert main(["data", "collect-planner", "--env", "pusht", "--episodes", "0", "--out", str(tmp_path / "x")]) == 2
