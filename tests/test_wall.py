"""Wall simulator: the door is the only way through, success, determinism, bad input."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gvpwm_ros.data.wall_policies import WallExpert, WallRandomWalk
from gvpwm_ros.envs import make
from gvpwm_ros.envs.wall import DOOR_HALF_HEIGHT, WALL_HALF_WIDTH


def test_gymnasium_api():
    env = make("wall", resolution=32)
    check_env(env)
    obs, info = env.reset(seed=1)
    assert obs["pixels"].shape == (32, 32, 3) and obs["proprio"].shape == (2,)
    wall_x, door_y = env.layout
    assert 30 <= wall_x <= 34 and 14 <= door_y <= 51
    assert np.sign(info["state"][0] - wall_x) != np.sign(env.goal_state[0] - wall_x)


@pytest.mark.parametrize("seed", range(3))
def test_wall_blocks_outside_the_door(seed):
    env = make("wall")
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    walk = WallRandomWalk(rng)
    wall_x, door_y = env.layout
    prev = env.get_state()
    for _ in range(400):
        s = env.step(walk.act(prev))[4]["state"]
        if np.sign(s[0] - wall_x) != np.sign(prev[0] - wall_x):  # crossed the wall's centre line
            assert abs(s[1] - door_y) < DOOR_HALF_HEIGHT
        assert abs(s[0] - wall_x) >= WALL_HALF_WIDTH or abs(s[1] - door_y) < DOOR_HALF_HEIGHT
        assert 5.0 < s[0] < 59.0 and 5.0 < s[1] < 59.0
        prev = s


def test_pushing_into_the_wall_stops_there_and_slides():
    env = make("wall")
    env.reset(layout=[32.0, 20.0], state=[20.0, 45.0], goal=[50.0, 45.0])
    for _ in range(30):
        s = env.step(np.array([1.0, -0.2]))[4]["state"]
    assert s[0] < 32.0 - WALL_HALF_WIDTH and s[1] < 45.0


def test_expert_crosses_and_succeeds():
    env = make("wall")
    env.reset(seed=7)
    expert = WallExpert(np.random.default_rng(7), env.layout, env.goal_state, steps=125)
    s = env.get_state()
    expert.reset(s)
    for _ in range(125):
        _, _, _, _, info = env.step(expert.act(s))
        s = info["state"]
    assert info["success"]


def test_determinism_round_trip_and_bad_input():
    def run():
        env = make("wall")
        env.reset(seed=3)
        return np.stack([env.step(np.array([0.7, 0.3]))[4]["state"] for _ in range(20)])

    assert np.array_equal(run(), run())
    env = make("wall")
    env.reset(seed=3)
    s = env.get_state()
    env.set_state(s)
    assert np.array_equal(env.get_state(), s)
    for bad in (np.array([np.nan, 0.0]), np.zeros(4)):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    with pytest.raises(ValueError, match="inside a wall"):
        env.set_state(np.array([env.layout[0], 5.5]))


def test_render_draws_dot_and_walls():
    env = make("wall", resolution=65)
    env.reset(layout=[32.0, 20.0], state=[15.0, 40.0], goal=[50.0, 40.0])
    img = env.render()
    assert tuple(img[40, 15]) == (255, 0, 0) or (img[40, 15, 0] > 240 and img[40, 15, 1] < 40)
    assert img[50, 32].max() == 0  # wall, outside the door
    assert img[20, 32].min() == 255  # the door is open
    assert img[2, 30].max() == 0  # border
