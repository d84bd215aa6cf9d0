"""Camera looks: the same Push-T state drawn as another camera would, reproducibly, with the own look unchanged and
the named looks never drawn by training; tasks, video sources and eval settings carry the look through."""

import numpy as np
import pytest

from gvpwm_ros.data.tasks import load_taskset
from gvpwm_ros.envs import make
from gvpwm_ros.envs.pusht import DEFAULT_LOOK, render_pusht
from gvpwm_ros.envs.pusht_looks import HELD_OUT_LOOKS, LOOKS, VALIDATION_LOOKS, Look, near_named_look, training_look
from gvpwm_ros.eval.runner import EvalSpec
from gvpwm_ros.video import make_video_plan

STATE = np.array([120.0, 300.0, 260.0, 240.0, 0.7, 0.0, 0.0])


def test_the_own_look_is_the_renderer_the_models_were_trained_on():
    assert LOOKS["default"] == DEFAULT_LOOK
    env, own = make("pusht"), make("pusht", look="default")
    for e in (env, own):
        e.reset(seed=4)
    assert np.array_equal(env.render_at(64), own.render_at(64))
    assert np.array_equal(render_pusht(STATE, 64), render_pusht(STATE, 64, look=DEFAULT_LOOK,
                                                                goal_region=STATE[2:5]))  # no goal region drawn


@pytest.mark.parametrize("name", [n for n in LOOKS if n != "default"])
def test_other_looks_draw_the_same_scene_differently_and_reproducibly(name):
    env = make("pusht", look=name)
    env.reset(seed=4, state=STATE)
    img = env.observe()["pixels"]
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert np.array_equal(img, env.render_at(64))  # the camera noise is seeded by the state
    own = render_pusht(STATE, 64)
    assert np.abs(img.astype(int) - own).mean() > 20  # another camera, not the project's
    moved = STATE.copy()
    moved[:2] += 60.0
    env.set_state(moved)
    assert not np.array_equal(env.observe()["pixels"], img)


def test_a_goal_region_is_drawn_where_the_goal_is():
    look = Look(goal=(255, 0, 0))
    away = STATE.copy()
    away[:4] = (40.0, 40.0, 420.0, 420.0)  # agent and block far from the goal region at STATE's block pose
    img = render_pusht(away, 64, look=look, goal_region=STATE[2:5])
    region = (img[..., 0] > 200) & (img[..., 1] < 100)
    at_goal = away.copy()
    at_goal[2:5] = STATE[2:5]
    block = np.any(render_pusht(at_goal, 64) != 255, axis=2) & ~np.any(render_pusht(away, 64) != 255, axis=2)
    assert region.sum() > 20 and (region & ~block).sum() == 0 and region.sum() > 0.6 * block.sum()


def test_training_looks_vary_and_never_come_near_a_named_look():
    rng = np.random.default_rng(0)
    looks = [training_look(rng) for _ in range(2000)]
    assert all(near_named_look(lk) is None for lk in looks)
    assert len({lk.background for lk in looks}) > 1000
    assert 0.35 < np.mean([lk.goal is not None for lk in looks]) < 0.65
    assert 0.35 < np.mean([lk.agent_outline is not None for lk in looks]) < 0.65
    assert training_look(np.random.default_rng(5)) == training_look(np.random.default_rng(5))
    for name in (*VALIDATION_LOOKS, *HELD_OUT_LOOKS):
        assert near_named_look(LOOKS[name]) == name


def test_unknown_looks_and_bad_colours_are_clear_errors():
    with pytest.raises(ValueError, match="unknown look 'sepia': expected one of default, studio, workshop, lab, night"):
        make("pusht", look="sepia")
    with pytest.raises(ValueError, match="Look.agent"):
        Look(agent=(0, 0, 300))


def test_a_task_seen_through_a_look_draws_start_goal_and_plan_in_it():
    task = load_taskset("pusht", 25, verify=0, split="val")[0][0]
    lab = task.seen_through("lab")
    assert lab.task_id == task.task_id and task.look == "default"
    start = lab.make_env().observe()["pixels"]
    env = make("pusht", look="lab")
    env.reset(state=task.start_state, goal=task.goal_state)
    assert np.array_equal(start, env.observe()["pixels"])
    plan = make_video_plan(lab, "oracle")
    assert np.array_equal(plan.frames[0], start) and np.array_equal(plan.frames[-1], lab.goal_image())
    assert not np.array_equal(plan.frames[0], make_video_plan(task, "oracle").frames[0])
    with pytest.raises(ValueError, match="draws in the project's own look only"):
        make_video_plan(lab, "teleport")
    wall = load_taskset("wall", 25, verify=0, split="val")[0][0]
    with pytest.raises(ValueError, match="camera looks are Push-T's"):
        wall.seen_through("lab")


def test_eval_settings_name_and_check_the_look():
    spec = EvalSpec(env="pusht", horizon=25, look="night")
    assert spec.name == "pusht_T25_gvpwm_oracle_look-night"
    assert EvalSpec(env="pusht", horizon=25).name == "pusht_T25_gvpwm_oracle"
    with pytest.raises(ValueError, match="camera looks are Push-T's"):
        EvalSpec(env="wall", horizon=25, look="lab")
    with pytest.raises(ValueError, match="corruptions redraw scenes"):
        EvalSpec(env="pusht", horizon=25, source="morph", look="lab")
    with pytest.raises(ValueError, match="unknown look"):
        EvalSpec(env="pusht", horizon=25, look="sepia")
