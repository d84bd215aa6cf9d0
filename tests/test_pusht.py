"""Push-T simulator: published physics, the wall rule, success and coverage, determinism, bad input."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gvpwm_ros.envs import make, pusht_geometry as geo
from gvpwm_ros.envs.pusht import WALL_FACES, render_pusht


def far_block_state(agent=(100.0, 100.0)):
    return np.array([*agent, 330.0, 330.0, 0.0, 0.0, 0.0])


def test_gymnasium_api():
    env = make("pusht", resolution=32)
    check_env(env, skip_render_check=False)
    obs, info = env.reset(seed=3)
    assert obs["pixels"].shape == (32, 32, 3) and obs["pixels"].dtype == np.uint8
    assert obs["proprio"].shape == (4,)
    assert np.allclose(obs["proprio"][:2], info["state"][:2])


def test_pd_controller_reaches_its_target():
    env = make("pusht")
    env.reset(state=far_block_state())
    target = np.array([220.0, 160.0])
    for _ in range(30):
        pos = env.get_state()[:2]
        env.step((target - pos) / 100.0)
    state = env.get_state()
    assert np.linalg.norm(state[:2] - target) < 1.0
    assert np.linalg.norm(state[5:7]) < 5.0  # settled


def test_pushed_block_moves_and_turns():
    env = make("pusht")
    # Block at (250, 250), angle 0: its bar spans x in [190, 310], y in [250, 280]. Push its left end upward (-y).
    env.reset(state=np.array([200.0, 300.0, 250.0, 250.0, 0.0, 0.0, 0.0]))
    before = env.get_state()
    for _ in range(15):
        env.step(np.array([0.0, -0.2]))
    after = env.get_state()
    assert after[3] < before[3] - 10.0  # moved up
    assert abs(after[4] - before[4]) > np.deg2rad(5)  # and turned (off-centre push)


def test_block_untouched_stays_put():
    env = make("pusht")
    env.reset(state=far_block_state())
    for _ in range(20):
        env.step(np.array([0.3, 0.0]))
    assert np.array_equal(env.get_state()[2:5], far_block_state()[2:5])


@pytest.mark.parametrize("seed", range(4))
def test_nothing_tunnels_through_walls(seed):
    env = make("pusht", reward=False)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(250):
        s = env.get_state()
        # Aim through the block (it ends up squeezed against the walls), with large noise.
        env.step(np.clip((s[2:4] - s[:2]) / 100.0 + rng.normal(0, 0.3, 2), -1, 1))
        s = env.get_state()
        outline = geo.to_world(geo.OUTLINE, s[2:5])
        assert outline.min() > WALL_FACES[0] - 1.01 and outline.max() < WALL_FACES[1] + 1.01
        assert 14.0 <= s[0] <= 498.0 and 14.0 <= s[1] <= 498.0


def test_out_of_range_actions_are_clipped():
    a, b = make("pusht"), make("pusht")
    a.reset(state=far_block_state())
    b.reset(state=far_block_state())
    a.step(np.array([5.0, -3.0]))
    b.step(np.array([1.0, -1.0]))
    assert np.array_equal(a.get_state(), b.get_state())
    # The PD target is clipped to the arena: pushing into a corner keeps the agent inside.
    for _ in range(30):
        a.step(np.array([-1.0, -1.0]))
    assert np.all(a.get_state()[:2] >= 14.0)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([np.inf, 0.0]), np.zeros(3), "left", None])
def test_bad_actions_raise(bad):
    env = make("pusht")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_determinism_and_state_round_trip():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.5, 0.5, size=(80, 2))

    def run(env):
        env.reset(seed=11)
        return np.stack([env.step(a)[4]["state"] for a in actions])

    assert np.array_equal(run(make("pusht")), run(make("pusht")))  # bit for bit

    env = make("pusht")
    env.reset(seed=5)
    for a in actions[:40]:
        env.step(a)
    s = env.get_state()
    env.set_state(s)
    assert np.array_equal(env.get_state(), s)
    # The future depends on the state alone: two simulators set to it agree exactly.
    other = make("pusht")
    other.reset(state=s)
    env.set_state(s)
    for a in actions[40:]:
        assert np.array_equal(env.step(a)[4]["state"], other.step(a)[4]["state"])


def test_success_test_on_hand_built_states():
    goal = np.array([100.0, 100.0, 250.0, 250.0, 0.5, 0.0, 0.0])
    assert geo.pusht_success(goal, goal)
    near = goal + np.array([0, 0, 19.0, 0, 0, 0, 0])
    far = goal + np.array([12.0, 0, 17.0, 0, 0, 0, 0])  # joint norm 20.8 over agent and block
    assert geo.pusht_success(near, goal) and not geo.pusht_success(far, goal)
    assert not geo.pusht_success(goal + np.array([0, 0, 0, 0, np.pi / 9 + 0.01, 0, 0]), goal)
    wrapped = goal.copy()
    wrapped[4], goal_w = -3.1, goal.copy()
    goal_w[4] = 3.1
    assert geo.pusht_success(wrapped, goal_w)  # 0.083 rad apart across the wrap


def test_coverage_on_hand_built_poses():
    pose = np.array([250.0, 250.0, 0.3])
    assert geo.coverage(pose, pose) == pytest.approx(1.0)
    # Shift 10 units along the body x axis: bar overlap 110 * 30, stem 20 * 90, the parts touch only on a line.
    shift = geo.to_world(np.array([[10.0, 0.0]]), np.array([0.0, 0.0, 0.3]))[0]
    moved = np.array([pose[0] + shift[0], pose[1] + shift[1], 0.3])
    assert geo.coverage(moved, pose) == pytest.approx((110 * 30 + 20 * 90) / 6300, abs=1e-9)
    assert geo.coverage(np.array([450.0, 450.0, 0.0]), np.array([60.0, 60.0, 0.0])) == 0.0


def test_env_reports_success_against_its_goal():
    env = make("pusht")
    goal = np.array([100.0, 100.0, 300.0, 300.0, 0.2, 0.0, 0.0])
    _, info = env.reset(state=goal, goal=goal)
    assert info["success"] and info["position_error"] == 0.0
    _, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert reward == pytest.approx(1.0) and not terminated and not truncated


@pytest.mark.parametrize("resolution", [64, 96, 224])
def test_render_resolutions(resolution):
    img = render_pusht(far_block_state(), resolution)
    assert img.shape == (resolution, resolution, 3) and img.dtype == np.uint8
    k = resolution / 512
    agent_px = img[int(100 * k), int(100 * k)]
    block_px = img[int(345 * k), int(330 * k)]  # inside the bar (y in [330, 360])
    assert agent_px[2] > 200 and agent_px[0] < 100  # RoyalBlue
    assert tuple(block_px) == (119, 136, 153)
