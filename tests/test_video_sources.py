"""Video-plan sources: oracle, MB-k, and the synthetic zero-shot failures, on short expert segments."""

from dataclasses import replace

import numpy as np
import pytest

from gvpwm_ros.data.tasks import Task, load_taskset
from gvpwm_ros.envs import make, pusht_geometry as geo
from gvpwm_ros.envs.pusht import render_pusht
from gvpwm_ros.envs.wall import render_wall
from gvpwm_ros.video import corrupt
from gvpwm_ros.video.blur import motion_blur
from gvpwm_ros.video.render import Scene, render_pusht_scene, render_wall_scene, scenes_from_states
from gvpwm_ros.video.sources import SOURCES, make_video_plan

R = 48


def short_task(env: str, horizon: int = 6) -> Task:
    """The first shipped task cut to `horizon` model steps (its goal is where the cut segment ends)."""
    task = load_taskset(env, 25, verify=0)[0][0]
    task = replace(task, horizon=horizon, actions=task.actions[:horizon * task.frameskip])
    task.goal_state = task.replay(16)[1][-1]
    return task


@pytest.fixture(scope="module")
def pusht_task() -> Task:
    return short_task("pusht")


@pytest.fixture(scope="module")
def wall_task() -> Task:
    return short_task("wall")


def test_scene_renderers_match_the_simulators():
    rng = np.random.default_rng(0)
    for _ in range(5):
        state = np.array([*rng.uniform(50, 450, 2), *rng.uniform(100, 400, 2), rng.uniform(-3, 3), 0, 0])
        assert np.array_equal(render_pusht_scene(Scene([state[:2]], state[2:5]), R), render_pusht(state, R))
        pos, layout = rng.uniform(8, 56, 2), np.array([32.0, rng.uniform(14, 51)])
        assert np.array_equal(render_wall_scene(Scene([pos]), layout, R), render_wall(pos, layout, R))


def test_oracle_is_the_replay_subsampled(pusht_task):
    frames, _ = pusht_task.replay(R)
    plan = make_video_plan(pusht_task, "oracle", resolution=R)
    assert plan.frames.shape == (7, R, R, 3) and plan.horizon == 6 and plan.frame_stride == 1
    assert np.array_equal(plan.raw_frames, frames) and np.array_equal(plan.frames, frames[::5])
    assert np.array_equal(plan.frames[-1], pusht_task.goal_image(R))


@pytest.mark.parametrize("k", [3, 5, 10])
def test_motion_blur_sources(pusht_task, k):
    frames, _ = pusht_task.replay(R)
    plan = make_video_plan(pusht_task, f"mb{k}", resolution=R)
    assert np.array_equal(plan.raw_frames, motion_blur(frames, k))
    assert np.array_equal(plan.frames, motion_blur(frames, k)[::5])
    assert np.array_equal(plan.frames[0], frames[0]) and np.array_equal(plan.frames[-1], frames[-1])
    assert not np.array_equal(plan.frames[1:-1], frames[5:-1:5])  # the agent moves, so blur shows


@pytest.mark.parametrize("env, name", [(e, n) for n, s in SOURCES.items() if s.uses_severity for e in s.envs])
def test_corruptions_are_the_oracle_at_severity_0_and_change_it_above(env, name, pusht_task, wall_task):
    task = pusht_task if env == "pusht" else wall_task
    oracle = make_video_plan(task, "oracle", resolution=R)
    same = make_video_plan(task, name, resolution=R, severity=0.0, seed=3)
    assert np.array_equal(same.raw_frames, oracle.raw_frames)
    bad = make_video_plan(task, name, resolution=R, severity=0.8, seed=3)
    assert bad.frames.shape == oracle.frames.shape and bad.severity == 0.8
    assert not np.array_equal(bad.raw_frames, oracle.raw_frames)
    # Start and goal are what a first-last-frame generator is given: never edited.
    assert np.array_equal(bad.raw_frames[[0, -1]], oracle.raw_frames[[0, -1]])
    again = make_video_plan(task, name, resolution=R, severity=0.8, seed=3)
    assert np.array_equal(again.raw_frames, bad.raw_frames)  # deterministic given the seed


def test_teleport_shows_the_agent_at_its_goal_for_a_seeded_run(pusht_task):
    _, states = pusht_task.replay(16)
    scenes = scenes_from_states("pusht", states)
    last = len(scenes) - 1  # 30
    out = corrupt.teleport("pusht", scenes, 0.5, np.random.default_rng(1))
    moved = [i for i in range(last + 1) if not np.array_equal(out[i].agents[0], scenes[i].agents[0])]
    n = round(0.5 * (last - 1))
    at_goal = [i for i in range(last + 1) if out[i].extra.get("teleport")]
    assert len(at_goal) == n and at_goal == list(range(at_goal[0], at_goal[0] + n)) and 1 <= at_goal[0]
    assert set(moved) <= set(at_goal) and all(np.array_equal(out[i].agents[0], states[-1, :2]) for i in at_goal)
    assert all(np.array_equal(out[i].block, scenes[i].block) for i in range(last + 1))  # the block as recorded
    runs = {next(i for i, s in enumerate(corrupt.teleport("pusht", scenes, 0.5, np.random.default_rng(seed)))
                 if s.extra) for seed in range(10)}
    assert len(runs) > 1  # the seed picks where the run starts
    block = corrupt.teleport("pusht", scenes, 1.0, np.random.default_rng(1), target="block")
    assert all(np.array_equal(s.block, states[-1, 2:5]) for s in block[1:])  # severity 1: all interior frames


def test_bilocation_adds_a_ghost_ahead_on_the_trajectory(wall_task):
    _, states = wall_task.replay(16)
    scenes = scenes_from_states("wall", states)
    out = corrupt.bilocation("wall", scenes, 0.5, np.random.default_rng(0))
    lag = 15  # ceil(0.5 * 30)
    assert len(out[0].agents) == 1 and len(out[-1].agents) == 1
    for i in range(1, 30):
        assert len(out[i].agents) == 2 and np.array_equal(out[i].agents[1], states[min(i + lag, 30)])
    # The rendered frame shows two dots: twice the red mass of the oracle frame where they are apart.
    frame = render_wall_scene(out[5], wall_task.layout, 65)
    oracle = render_wall_scene(scenes[5], wall_task.layout, 65)
    red = lambda f: (255 - f[..., 1].astype(int)).sum() - (255 - f[..., 0].astype(int)).sum()  # noqa: E731
    assert red(frame) > 1.8 * red(oracle)


def test_morph_shrinks_the_stem_and_shifts_the_colour(pusht_task):
    _, states = pusht_task.replay(16)
    scenes = scenes_from_states("pusht", states)
    out = corrupt.morph("pusht", scenes, 1.0, np.random.default_rng(0))
    mid = out[15]  # sin(pi / 2) = 1: full drift
    assert mid.stem_scale == pytest.approx(0.25) and mid.block_color == corrupt.MORPH_COLOR
    assert out[0].stem_scale == 1.0 and out[-1].block_color == scenes[-1].block_color
    assert 0.25 < out[5].stem_scale < 1.0
    frame = render_pusht_scene(mid, 96)
    assert (np.abs(frame.astype(int) - corrupt.MORPH_COLOR).sum(-1) == 0).sum() > 50  # brown block pixels
    with pytest.raises(ValueError, match="no block"):
        corrupt.morph("wall", scenes_from_states("wall", np.zeros((5, 2))), 0.5, np.random.default_rng(0))


def test_rigid_violation_goes_through_the_block_and_the_wall(pusht_task):
    _, states = pusht_task.replay(16)
    out = corrupt.rigid_violation("pusht", scenes_from_states("pusht", states), 1.0, np.random.default_rng(0))
    assert np.allclose(out[15].agents[0], geo.cog_world(states[15, 2:5]), atol=2.0)  # inside the block mid-plan
    assert all(np.array_equal(o.block, s[2:5]) for o, s in zip(out, states))  # the block does not respond
    task = load_taskset("wall", 25, verify=0)[0][0]  # crosses the door, far from the straight line
    _, wall_states = task.replay(16)
    out = corrupt.rigid_violation("wall", scenes_from_states("wall", wall_states), 1.0, np.random.default_rng(0))
    line = np.linspace(wall_states[0], wall_states[-1], len(wall_states))
    assert np.allclose([o.agents[0] for o in out], line)  # straight, at constant speed
    env = make("wall")
    env.reset(layout=task.layout, state=wall_states[0], goal=wall_states[-1])
    assert not any(env.blocked(p) for p in wall_states)  # the expert goes through the door
    assert any(env.blocked(o.agents[0]) for o in out)  # the corrupted dot goes through the wall


def test_make_video_plan_refuses_bad_requests(pusht_task, wall_task):
    with pytest.raises(ValueError, match="unknown video source"):
        make_video_plan(pusht_task, "wan")
    with pytest.raises(ValueError, match="no severity"):
        make_video_plan(pusht_task, "oracle", severity=0.5)
    with pytest.raises(ValueError, match=r"severity must be in \[0, 1\]"):
        make_video_plan(pusht_task, "teleport", severity=1.5)
    with pytest.raises(ValueError, match="applies to pusht"):
        make_video_plan(wall_task, "morph")
    with pytest.raises(ValueError, match="must divide"):
        make_video_plan(pusht_task, "oracle", frameskip=7)
