"""Input limits of the nodes (gvpwm_ros.ros.limits): sizes checked before allocation, rejections counted, and the
planner's answered stamps. Library functions are tested directly; the node logic runs in-process on a context of
the test's own (no graph: callbacks are called directly, publishers replaced by recorders)."""

from __future__ import annotations

import importlib.util
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time

from gvpwm_ros.planning.base import History, PlanResult
from gvpwm_ros.ros import convert, limits
from gvpwm_ros.ros.planning_worker import Job, ObservationHistory, PlanningWorker, ProblemSpec, align_plan

REPO = Path(__file__).resolve().parents[1]


def _rgb(n: int = 64) -> np.ndarray:
    return np.zeros((n, n, 3), np.uint8)


def _task(task_id="pusht_T3_1", env="pusht", horizon=3, frameskip=5, stamp=None):
    data = convert.TaskData("t", env, 3, 5, _rgb())
    msg = convert.task_to_msg(data, stamp or Time(sec=1))
    msg.task_id, msg.horizon, msg.frameskip = task_id, horizon, frameskip
    return msg


def _wait(condition, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


# --- library: sizes before allocation ------------------------------------------------------------------------------
def test_task_horizon_and_frameskip_are_bounded_before_the_goal_is_read():
    huge = _task("pusht_T1000000_3", horizon=1_000_000)
    huge.goal_image.data = b""  # never read: the horizon is refused first
    with pytest.raises(ValueError, match=r"horizon 1000000 is outside 1..1000 \(parameter max_horizon\)"):
        convert.msg_to_task(huge, expected_size=64)
    with pytest.raises(ValueError, match="frameskip 51 is outside 1..50"):
        convert.msg_to_task(_task(frameskip=51))
    assert convert.msg_to_task(_task(horizon=1000)).horizon == 1000
    assert convert.msg_to_task(_task(horizon=2000), max_horizon=2000).horizon == 2000  # the parameter raises it
    long_state = _task()
    long_state.start_state = np.zeros(65).tolist()
    with pytest.raises(ValueError, match="start_state has 65 values"):
        convert.msg_to_task(long_state)
    with pytest.raises(ValueError, match="task_id has 1000 characters"):
        convert.msg_to_task(_task("x" * 1000))


def test_video_plan_count_and_stride_are_checked_against_the_task_before_decoding():
    frames = np.zeros((2, 64, 64, 3), np.uint8)
    # the plan: two frames 5,000,000 env steps apart for T = 1,000,000 (x 5): the span rule alone accepts it
    limits.check_plan_size(2, 5_000_000, 1_000_000, 5)
    with pytest.raises(ValueError, match="horizon 1000000 is outside"):
        convert.msg_to_task(_task(horizon=1_000_000))
    broken = convert.video_plan_to_msg(frames, 15, "oracle", "t")
    for frame in broken.frames:
        frame.data = b""  # never decoded when the count or stride is wrong
    broken.frame_stride = 16
    with pytest.raises(ValueError, match="16 is outside 1..T x frameskip = 15"):
        convert.msg_to_video_plan(broken, 64, horizon=3, frameskip=5)
    gigantic = convert.video_plan_to_msg(frames, 1, "oracle", "t")
    gigantic.frames = [gigantic.frames[0]] * 17
    with pytest.raises(ValueError, match="17 frames; a plan for T=3 x frameskip 5 has 2..16"):
        convert.msg_to_video_plan(gigantic, 64, horizon=3, frameskip=5)
    one = convert.video_plan_to_msg(frames[:1], 15, "oracle", "t")
    with pytest.raises(ValueError, match="1 frames"):
        convert.msg_to_video_plan(one, 64, horizon=3, frameskip=5)
    with pytest.raises(ValueError, match="span 14 env steps"):
        limits.check_plan_size(3, 7, 3, 5)
    with pytest.raises(ValueError, match="span 5 env steps; the task needs exactly"):  # the library function too
        align_plan(np.zeros((2, 4, 4, 3), np.uint8), 5, 3, 5)
    aligned = align_plan(np.zeros((16, 4, 4, 3), np.uint8), 1, 3, 5)
    assert aligned.shape == (4, 4, 4, 3)


def test_images_with_absurd_sizes_or_a_wrong_data_length_are_refused():
    msg = convert.image_to_msg(_rgb(4))
    msg.height = msg.width = 100_000  # data not read: the side is refused
    msg.step = 300_000
    with pytest.raises(ValueError, match="at most 4096 pixels a side"):
        convert.msg_to_image(msg)
    with pytest.raises(ValueError, match="must be 64x64"):
        convert.msg_to_image(msg, 64)
    short = convert.image_to_msg(_rgb(64))
    short.data = bytes(64 * 64 * 3 - 1)
    with pytest.raises(ValueError, match="expected step\\*height"):
        convert.msg_to_image(short, 64)


def test_proprioception_size_and_magnitude_are_checked():
    def msg(values):
        return convert.proprio_to_msg(np.asarray(values, float), "t", 1, Time())

    with pytest.raises(ValueError, match="1 values, pusht has 4"):  # the values=[1.0]
        convert.msg_to_proprio(msg([1.0]), env="pusht")
    with pytest.raises(ValueError, match="exceeds max_proprio_abs 10000"):
        convert.msg_to_proprio(msg([1.0, 2.0, 3e5, 0.0]), env="pusht")
    with pytest.raises(ValueError, match="17 values, expected 1..16"):
        convert.msg_to_proprio(msg(np.zeros(17)))
    assert convert.msg_to_proprio(msg([1.0, 2.0, 3e5, 0.0]), env="pusht", max_abs=1e6)[2] == 3e5
    assert len(convert.msg_to_proprio(msg([3.0, 4.0]), env="wall")) == 2


def test_proprio_dimensions_are_the_envs_own():
    from gvpwm_ros.envs import make

    for env, dim in limits.PROPRIO_DIM.items():
        assert make(env, resolution=16).observation_space["proprio"].shape == (dim,)


def test_action_commands_are_bounded_before_they_are_read():
    msg = convert.action_to_msg(np.zeros((5, 2)), 0, "t", Time())
    msg.num_actions, msg.action_dim = 2**31, 2  # reshape never tried
    with pytest.raises(ValueError, match="at most 50 and 8"):
        convert.msg_to_action(msg)


def test_rejection_reasons_are_cut_and_the_status_count_saturates():
    from gvpwm_ros.ros.node import Rejections

    lines = []
    rejections = Rejections(type("Logger", (), {"warning": staticmethod(lines.append)})())
    rejections("task", "x" * 5000)
    assert len(rejections.last) < 400 and "more characters" in rejections.last and rejections.count == 1
    rejections.count = 2**40
    assert rejections.status_count == 2**32 - 1


def test_history_refuses_an_observation_it_could_not_stack():
    history = ObservationHistory(frameskip=5)
    history.add_observation(0, _rgb(8), np.zeros(4))
    with pytest.raises(ValueError, match=r"proprioception of step 1 has shape \(1,\), the history holds \(4,\)"):
        history.add_observation(1, _rgb(8), np.ones(1))
    assert set(history.proprio) == {0}  # nothing kept
    history.add_observation(0, _rgb(8), np.ones(1))  # its own step again: replaced (the only entry)
    assert history.history(0).proprio.shape == (1, 1)


def test_stamp_pairs_out_of_order_stamps_do_not_push_out_the_current_ones():
    from gvpwm_ros.ros.planning_worker import StampPairs

    pairs = StampPairs(keep=8)
    for n in range(8):  # halves stamped far in the future, whose partners never come
        pairs.add(2**62 - n, "image", n)
    assert pairs.add(10**18, "image", "now") is None
    assert pairs.add(10**18, "proprio", "p") == {"image": "now", "proprio": "p"}
    for n in range(100):
        pairs.add(5 * 10**18 + n, "proprio", n)
    assert len(pairs.halves) == 8


def test_worker_submit_returns_the_job_it_replaced():
    release = threading.Event()

    class Blocking:
        def reset(self, problem):
            pass

        def plan(self, history, step):
            release.wait(5)
            return PlanResult(np.zeros((5, 2)), {})

    done = []
    worker = PlanningWorker(lambda env, T: Blocking(), lambda job, r, s: done.append(job.step), lambda *a: None)
    history = History(np.zeros((1, 8, 8, 3), np.uint8), np.zeros((1, 4)), np.zeros((0, 5, 2)))
    try:
        worker.set_problem(ProblemSpec(1, "pusht", 3, problem="p"))
        assert worker.submit(Job(1, "t", 0, history, None)) is None
        _wait(lambda: worker.busy)
        assert worker.submit(Job(1, "t", 1, history, None)) is None  # step 0 runs: nothing waits
        assert worker.submit(Job(1, "t", 2, history, None)).step == 1  # step 1 never runs
        release.set()
        _wait(lambda: done == [0, 2])
    finally:
        assert worker.stop(timeout=5)


def test_task_set_wraps_around_without_an_episode_limit():
    from gvpwm_ros.ros.tasks import task_set_index

    assert [task_set_index(e, 0, 50, wrap=True) for e in (0, 49, 50, 51, 150)] == [0, 49, 0, 1, 0]
    assert task_set_index(45, 10, 50, wrap=True) == 5
    with pytest.raises(ValueError, match="task index 50 is outside the task set"):
        task_set_index(50, 0, 50)
    with pytest.raises(ValueError, match="task index 60 is outside"):
        task_set_index(0, 60, 50, wrap=True)  # a task_index outside the set is a configuration error


# --- the nodes, in-process ----------------------------------------------------------------------------------------
@pytest.fixture
def context(ros_env, monkeypatch):
    import rclpy

    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, ros_env[key])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    yield ctx
    ctx.try_shutdown()


def _node_module(name: str):
    spec = importlib.util.spec_from_file_location(f"_{name}_under_test", REPO / name / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _params(**values):
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in values.items()]


class Sent:
    """A publisher stand-in that keeps what is published."""

    def __init__(self):
        self.messages = []

    def publish(self, msg):
        self.messages.append(msg)

    def get_subscription_count(self):
        return 1


class ScriptedPlanner:
    """Answers step s with actions 0.1 s; fails the first solve of each step in ``fail_once``."""

    def __init__(self, fail_once=()):
        self.fail_once, self.proprio_shapes = set(fail_once), []

    def reset(self, problem):
        pass

    def plan(self, history, step):
        self.proprio_shapes.append(history.proprio.shape)
        if step in self.fail_once:
            self.fail_once.discard(step)
            raise RuntimeError("solver diverged")
        return PlanResult(np.full((5, 2), 0.1 * step), {"iterations": 1})


def test_planner_bad_pairing_is_rejected_and_a_failed_solve_is_solved_again(context, monkeypatch):
    """The issue's stall: a 64x64 image with Proprioception [1.0] stamped for the previous step. It is rejected
    (counted), the next valid observation is answered; a failed solve marks nothing and the re-send is answered."""
    module = _node_module("planner_node")
    planner = ScriptedPlanner(fail_once={2})
    monkeypatch.setattr(module.PlannerNode, "make_planner", lambda self, env, horizon: planner)
    node = module.PlannerNode(context=context, parameter_overrides=_params(method="mpc_gd"))
    node.action_pub = actions = Sent()
    try:
        task_id = "pusht_T3_1"
        node.on_task(_task(task_id))
        _wait(lambda: node.worker.current_generation() == node.generation)

        def observe(step, sec, values=(100.0, 100.0, 0.0, 0.0)):
            stamp = Time(sec=sec)
            node.on_image(convert.image_to_msg(_rgb(), stamp))
            node.on_proprio(convert.proprio_to_msg(np.asarray(values), task_id, step, stamp))
            return stamp

        def answered(stamp):
            return any(m.observation_stamp == stamp for m in actions.messages)

        s0 = observe(0, 10)
        _wait(lambda: answered(s0))
        observe(0, 11, values=[1.0])  # the bad pairing: refused on arrival, nothing marked
        assert node.rejections.count == 1 and "1 values, pusht has 4" in node.rejections.last
        assert convert.time_to_ns(Time(sec=11)) not in node.answered
        s1 = observe(1, 12)
        _wait(lambda: answered(s1))
        s2 = observe(2, 13)  # its first solve fails
        _wait(lambda: node.rejections.count == 2 and not node.in_flight)
        assert not answered(s2) and convert.time_to_ns(s2) not in node.answered
        observe(2, 13)  # sim_node's re-send (same stamp) is solved again
        _wait(lambda: answered(s2))
        assert [m.step_index for m in actions.messages] == [0, 1, 2]
        assert all(shape[1] == 4 for shape in planner.proprio_shapes)
        assert "planning failed: RuntimeError: solver diverged" in node.rejections.last
    finally:
        node.close()
        node.destroy_node()


def test_planner_refuses_huge_tasks_and_plans_before_allocating(context, monkeypatch):
    module = _node_module("planner_node")
    built = []
    monkeypatch.setattr(module.PlannerNode, "make_planner", lambda self, env, T: built.append(T) or ScriptedPlanner())
    node = module.PlannerNode(context=context)  # gvpwm: waits for a plan
    try:
        node.on_task(_task("pusht_T1000000_3", horizon=1_000_000))
        assert node.task is None and node.rejections.count == 1 and "max_horizon" in node.rejections.last
        node.on_task(_task("pusht_T3_1"))
        plan = convert.video_plan_to_msg(np.zeros((2, 64, 64, 3), np.uint8), 5_000_000, "oracle", "pusht_T3_1")
        node.on_video_plan(plan)
        assert node.plan is None and node.rejections.count == 2 and "frame_stride 5000000" in node.rejections.last
        node.on_video_plan(convert.video_plan_to_msg(np.zeros((4, 64, 64, 3), np.uint8), 5, "oracle", "pusht_T3_1"))
        assert node.plan.shape == (4, 64, 64, 3) and node.rejections.count == 2
        _wait(lambda: built == [3])
    finally:
        node.close()
        node.destroy_node()


def test_video_node_refuses_a_huge_horizon_at_once_and_serves_the_next_task(context):
    from gvpwm_ros.ros.tasks import pick_task

    module = _node_module("video_node")
    node = module.VideoNode(context=context)
    node.plan_pub = plans = Sent()
    try:
        t0 = time.perf_counter()
        node.on_task(_task("pusht_T1000000_3", horizon=1_000_000))
        assert time.perf_counter() - t0 < 0.5 and node.rejections.count == 1
        assert "horizon 1000000 is outside 1..1000" in node.rejections.last and not plans.messages
        task = pick_task("pusht", 3, episode=0, seed=7)  # a seed task: re-made from its id
        node.on_task(_task(task.task_id, stamp=Time(sec=2)))
        assert [m.task_id for m in plans.messages] == [task.task_id] and node.rejections.count == 1
    finally:
        node.destroy_node()


@pytest.fixture(scope="module")
def two_tasks(tmp_path_factory):
    from gvpwm_ros.data.tasks import make_taskset, save_taskset, taskset_path

    folder = tmp_path_factory.mktemp("two_tasks")
    save_taskset(make_taskset("pusht", 3, n=2, progress=False), taskset_path("pusht", 3, folder))
    return folder


def test_sim_node_wraps_around_the_task_set_and_survives_reset_spam(context, two_tasks):
    module = _node_module("sim_node")
    node = module.SimNode(context=context, parameter_overrides=_params(
        horizon=3, taskset_dir=str(two_tasks), episodes=0, auto_reset=False, wait_for_subscribers=0))
    try:
        node.on_reset(None)  # before the first episode: ignored
        assert node.episode is None
        node.start_episode()
        ids = [node.episode.task.task_id]
        for _ in range(5):  # past the end of the two-task set: it starts again
            node.on_reset(None)
            ids.append(node.episode.task.task_id)
        assert ids[0] != ids[1] and ids == [ids[0], ids[1]] * 3 and node.episodes_done == 5
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="task index 2 is outside the task set"):
        module.SimNode(context=context, parameter_overrides=_params(horizon=3, taskset_dir=str(two_tasks),
                                                                    task_index=2))


def test_sim_node_and_video_node_draw_in_another_cameras_look(context, two_tasks):
    from gvpwm_ros.data.tasks import load_taskset
    from gvpwm_ros.envs import make

    sim = _node_module("sim_node")
    node = sim.SimNode(context=context, parameter_overrides=_params(
        horizon=3, taskset_dir=str(two_tasks), auto_reset=False, wait_for_subscribers=0, look="night"))
    node.image_pub = images = Sent()
    try:
        node.start_episode()
        task = load_taskset("pusht", 3, two_tasks, verify=0)[0][0]
        env = make("pusht", look="night")
        env.reset(state=task.start_state, goal=task.goal_state)
        first = convert.msg_to_image(images.messages[0], expected_size=64)
        assert node.episode.task.look == "night" and np.array_equal(first, env.observe()["pixels"])
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="unknown look 'sepia'"):
        sim.SimNode(context=context, parameter_overrides=_params(horizon=3, taskset_dir=str(two_tasks), look="sepia"))
    with pytest.raises(ValueError, match="a Push-T camera look"):
        sim.SimNode(context=context, parameter_overrides=_params(env="wall", look="lab"))
    video = _node_module("video_node")
    node = video.VideoNode(context=context, parameter_overrides=_params(taskset_dir=str(two_tasks), look="night"))
    try:
        frames, _, _ = node.make_plan(convert.msg_to_task(_task(task.task_id), expected_size=64))
        assert np.array_equal(frames[0], env.observe()["pixels"])
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="applies to the sources"):
        video.VideoNode(context=context, parameter_overrides=_params(source="teleport", look="lab"))
