"""On-policy planner data (data/planner_rollouts.py): tasks from their own seed range, episodes replayed to every env
step, an ordinary dataset the predictor can mix in."""

import json

import numpy as np
import pytest

from gvpwm_ros.data.collect import SPLIT_SEED_BASE
from gvpwm_ros.data.dataset import load_dataset
from gvpwm_ros.data.planner_rollouts import (PLANNER_SEED_BASE, PlannerCollectConfig, branch_heads, collect_planner,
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
    with pytest.raises(ValueError, match="sampling refinement"):
        PlannerCollectConfig(method="unipi", branches=4)
    for bad in ({"branches": -1}, {"branch_last": 0}, {"branch_steps": 0}):
        with pytest.raises(ValueError, match="branch"):
            PlannerCollectConfig(**bad)


def test_branch_heads_take_the_models_best_half_then_draws_and_continue_within_bounds():
    import torch

    C, h, A = 12, 2, 4
    heads = torch.arange(C * h * A, dtype=torch.float64).reshape(C, h, A) / (C * h * A)
    costs = torch.tensor([5.0, 0.1, 9.0, 0.3, 7.0, 0.2, 8.0, 6.0, 4.0, 3.0, 2.0, 1.0], dtype=torch.float64)
    low, high = -0.5 * torch.ones(A, dtype=torch.float64), 0.5 * torch.ones(A, dtype=torch.float64)
    rng = np.random.default_rng(0)
    out = branch_heads({"heads": heads, "costs": costs}, 5, 4, low, high, 0.3, rng)
    assert out.shape == (5, 4, A)
    index = [int(torch.nonzero((heads[:, :h] == out[i, :h]).all(-1).all(-1))[0]) for i in range(5)]
    assert index[:3] == [1, 5, 3]  # the three lowest costs, the refinement's pick first
    assert len(set(index)) == 5 and not set(index[3:]) & {1, 5, 3}  # then two draws from the rest, no repeats
    assert (out[:, h:].abs() <= 0.5).all() and out[:, h:].std() > 0.1  # continued by clipped draws
    again = branch_heads({"heads": heads, "costs": costs}, 5, 4, low, high, 0.3, np.random.default_rng(0))
    assert torch.equal(out, again)  # deterministic in the generator
    assert branch_heads({"heads": heads, "costs": costs}, 3, 1, low, high, 0.3, rng).shape == (3, 1, A)  # cut


def test_collect_planner_branches_execute_the_refinements_candidates_from_the_real_state(tmp_path):
    """Each branch starts with the real episode's history; the first at an MPC step is the refinement's pick, whose
    first chunk is what the episode executed; the rest of each branch is its actions executed from the real state."""
    cfg = PlannerCollectConfig(episodes=1, horizon=4, shard_size=1, workers=1, branches=4, branch_last=3,
                               branch_steps=2, overrides={"I_alm": 2, "O_alm": 2, "C": 20, "compile": False})
    meta = collect_planner(cfg, tmp_path / "b", progress=False)
    # MPC steps 2 and 3 have at most 3 steps left and the H - 1 = 2 steps of history before them: 2 x 4 branches.
    assert meta["episodes"]["kinds"] == {"planner": 1, "branch": 8}
    data = load_dataset(tmp_path / "b")
    assert list(data.episode_length) == [21] + [2 * 5 + 2 * 5 + 1] * 8
    task = training_tasks(cfg)[0]
    for j in range(8):
        step = 2 + j // 4
        s0, b = step * 5, data.episode_start[1 + j]
        assert np.array_equal(data.obs[b: b + 11], data.obs[s0 - 10: s0 + 1])  # the real history
        assert np.array_equal(data.action[b: b + 10], data.action[s0 - 10: s0])
        env = task.make_env(64)
        env.set_state(data.state[s0])
        for i, a in enumerate(data.action[b + 10: b + 20]):
            obs = env.step(a)[0]
            assert np.array_equal(obs["pixels"], data.obs[b + 11 + i])
        if j % 4 == 0:  # the pick: the episode executed its first chunk
            np.testing.assert_allclose(data.action[b + 10: b + 15], data.action[s0: s0 + 5], atol=1e-6)
    assert len({data.action[data.episode_start[1 + j] + 10].tobytes() for j in range(4)}) == 4  # four candidates
    summary = json.loads((tmp_path / "b" / "episodes.jsonl").read_text().splitlines()[0])
    assert summary["branches"] == 8
    assert meta["collection"]["env_steps"] == (4 + 8 * 2) * 5  # the episode's and the branches' simulated steps


def test_cli_collect_planner(tmp_path, capsys):
    from gvpwm_ros.cli import main

    out = tmp_path / "cli"
    assert main(["data", "collect-planner", "--env", "pusht", "--episodes", "1", "--horizon", "4", "--method", "unipi",
                 "--workers", "1", "--out", str(out)]) == 0
    assert json.loads((out / "meta.json").read_text())["collect"]["method"] == "unipi"
    assert '"planner": 1' in capsys.readouterr().out
    assert main(["data", "collect-planner", "--env", "pusht", "--episodes", "0", "--out", str(tmp_path / "x")]) == 2
    # Branches need GVP-WM's refinement: refused for another method, as a clear error (exit 2).
    assert main(["data", "collect-planner", "--env", "pusht", "--episodes", "1", "--method", "unipi", "--branches", "2",
                 "--out", str(tmp_path / "y")]) == 2
    assert "sampling refinement" in capsys.readouterr().err
