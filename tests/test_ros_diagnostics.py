"""/diagnostics and /clock: the level functions (gvpwm_ros.ros.diagnostics, no ROS) and one lockstep graph whose
nodes all run with use_sim_time on sim_node's /clock."""

from __future__ import annotations

import pytest

from gvpwm_ros.ros import diagnostics as d
from gvpwm_ros.ros.params import validate
from gvpwm_ros.ros.node_params import NODES


# --- the level functions ---------------------------------------------------------------------------------------
def test_combine_takes_the_worst_condition_and_names_every_reason_at_that_level():
    report = d.combine([(d.WARN, "a"), (d.ERROR, "b"), (d.WARN, "c"), (d.ERROR, "e")], "fine", {"n": 3, "x": 0.5,
                                                                                              "f": False})
    assert (report.level, report.level_name, report.message) == (d.ERROR, "ERROR", "b; e")
    assert report.values == {"n": "3", "x": "0.5", "f": "false"}
    assert d.combine([], "fine", {}).message == "fine" and d.combine([], "fine", {}).level == d.OK


def test_sim_report_levels():
    waiting = d.sim_report(d.SimHealth(waiting_for_subscribers=2))
    assert waiting.level == d.WARN and "waiting for 2 more observation subscriber" in waiting.message
    running = d.sim_report(d.SimHealth(task_id="pusht_T3_0", episode=1, step=2, horizon=3, sim_time_s=1.1,
                                       waiting_for_command_s=0.2))
    assert running.level == d.OK and "step 2/3" in running.message and running.values["sim_time_s"] == "1.1"
    stalled = d.sim_report(d.SimHealth(episode=1, step=2, horizon=3, waiting_for_command_s=d.STALL_S + 1))
    assert stalled.level == d.WARN and "no command for the observation of step 2" in stalled.message
    recent = d.sim_report(d.SimHealth(episode=1, rejected=4, last_rejection="action command: NaN",
                                      rejection_age_s=2.0, stale=1, stale_age_s=1.0))
    assert recent.level == d.WARN and "4 rejected command(s)" in recent.message and "NaN" in recent.message
    assert "1 stale command(s)" in recent.message
    assert recent.values["rejected_messages"] == "4" and recent.values["stale_commands"] == "1"
    old = d.sim_report(d.SimHealth(episode=1, rejected=4, rejection_age_s=d.RECENT_S + 1, stale=1,
                                   stale_age_s=d.RECENT_S + 1))
    assert old.level == d.OK and old.values["rejected_messages"] == "4"  # the counts stay, the WARN is over
    over = d.sim_report(d.SimHealth(task_id="t", episode=1, episode_ended=True, success=True, episodes_done=1,
                                    episodes=1, waiting_for_command_s=None))
    assert over.level == d.OK and "success" in over.message and "all episodes done" in over.message


def test_video_report_levels():
    assert d.video_report(d.VideoHealth()).message == "waiting for a task"
    assert d.video_report(d.VideoHealth()).level == d.WARN
    served = d.video_report(d.VideoHealth(source="oracle", task_id="t", served=True, plans=1, last_plan_s=0.3))
    assert served.level == d.OK and served.values["plans_published"] == "1"
    failed = d.video_report(d.VideoHealth(task_id="t", served=False, rejected=1, last_rejection="task 't': no such",
                                          rejection_age_s=0.5))
    assert failed.level == d.ERROR and failed.message.startswith("no video plan for task t")


def test_planner_report_levels():
    assert d.planner_report(d.PlannerHealth()).level == d.WARN
    assert d.planner_report(d.PlannerHealth()).message == "waiting for a task"
    no_plan = d.planner_report(d.PlannerHealth(task_id="t", frameskip=5, needs_video=True, has_plan=False))
    assert no_plan.level == d.WARN and "waiting for the video plan of task t" in no_plan.message
    unused = d.planner_report(d.PlannerHealth(task_id="t", frameskip=5, needs_video=False))
    assert unused.level == d.OK
    slow = dict(task_id="t", frameskip=5, has_plan=True, solves=3, last_step=2, last_solve_s=0.8)
    lockstep = d.planner_report(d.PlannerHealth(**slow))
    assert lockstep.level == d.OK and "model step 0.50 s" in lockstep.message
    assert lockstep.values["model_step_s"] == "0.5" and lockstep.values["last_solve_s"] == "0.8"
    realtime = d.planner_report(d.PlannerHealth(**slow, realtime=True))
    assert realtime.level == d.WARN and "over the model step of 0.50 s" in realtime.message
    fast = d.planner_report(d.PlannerHealth(**dict(slow, last_solve_s=0.1), realtime=True))
    assert fast.level == d.OK
    broken = d.planner_report(d.PlannerHealth(build_error="no checkpoint wm.pt", rejected=1, rejection_age_s=0.0))
    assert broken.level == d.ERROR and "planner build failed: no checkpoint wm.pt" == broken.message
    assert broken.values["build_error"] == "no checkpoint wm.pt"


def test_every_node_accepts_use_sim_time_and_the_planner_has_realtime():
    for name, spec in NODES.items():
        assert validate(name, spec, {"use_sim_time": True}) == {"use_sim_time": True}
    with pytest.raises(ValueError, match="must be a bool"):
        validate("sim_node", NODES["sim_node"], {"use_sim_time": 1})
    assert validate("planner_node", NODES["planner_node"], {"realtime": True}) == {"realtime": True}


def test_launch_sets_the_planner_realtime_from_the_sim_mode(tmp_path):
    import yaml

    from gvpwm_ros.ros.launch import Launch, load_config

    for mode, expected in (("lockstep", False), ("realtime", True)):
        config = tmp_path / f"{mode}.yaml"
        config.write_text(yaml.safe_dump({"nodes": {"sim_node": {"mode": mode}, "planner_node": {}}}))
        launcher = Launch(load_config(config))
        argv = dict(launcher.commands())["planner_node"]
        written = yaml.safe_load(open(argv[argv.index("--params-file") + 1]))
        assert written["/**"]["ros__parameters"]["realtime"] is expected


# --- the graph -----------------------------------------------------------------------------------------------------
def _ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


def test_graph_publishes_diagnostics_and_runs_on_the_simulated_clock(ros_env, tmp_path, tmp_path_factory,
                                                                     monkeypatch):
    """All three nodes with use_sim_time: before sim_node's first /clock the planner already reports (a steady
    timer), WARN waiting for a task; then one lockstep episode runs on /clock (observation stamps are the clock's
    values, one model step apart; the planner's command stamps are simulated time), and every node reports OK."""
    from gvpwm_ros.ros.harness import HORIZON, Participant, graph_params, make_assets, start_node, stop_node

    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, ros_env[key])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    assets = make_assets(tmp_path_factory.mktemp("assets"), HORIZON)
    sim_time = {"use_sim_time": True}
    params = graph_params(assets, HORIZON, sim_node={**sim_time, "wait_for_subscribers": 2},
                          video_node=sim_time, planner_node=sim_time)
    names = ("sim_node", "video_node", "planner_node")
    processes = [start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in names]
    probe = Participant(ros_env)
    try:
        probe.listen("/diagnostics", "/clock", "proprio", "action", "episode_status")

        def statuses(node):
            return [(_ns(m.header.stamp), s) for m in probe.received["/diagnostics"] for s in m.status
                    if s.name.startswith(node + ": ")]

        probe.spin_until(lambda: all(statuses(n) for n in names), 60, "diagnostics from every node", processes)
        assert not probe.received["/clock"]  # sim_node waits for the second observation subscriber
        stamp, first = statuses("planner_node")[0]
        assert stamp == 0 and first.level == bytes([1]) and first.message == "waiting for a task"  # no /clock yet
        assert statuses("sim_node")[0][1].level == bytes([1])  # waiting for a subscriber
        probe.listen("observation")  # the second subscriber: the episode starts
        probe.spin_until(lambda: any(m.done for m in probe.received["episode_status"]), 90, "the episode's end",
                         processes)
        seen = len(probe.received["/diagnostics"])
        probe.spin_until(lambda: len(probe.received["/diagnostics"]) >= seen + 6, 10, "two more reports per node",
                         processes)
    finally:
        probe.close()
        codes = [stop_node(p) for p in processes]
    assert codes == [0, 0, 0], [(tmp_path / f"{n}.log").read_text() for n in names]

    step_ns, tick_ns = 5 * 10**8, 10**8  # Push-T: frameskip 5 env steps of 0.1 s
    clock = [_ns(m.clock) for m in probe.received["/clock"]]
    assert clock == sorted(clock) and clock[0] == tick_ns  # the first episode starts one env step in
    expected = [tick_ns + n * step_ns for n in range(HORIZON + 1)]
    assert sorted(set(clock)) == expected  # one model step per executed command
    obs = {m.step_index: _ns(m.header.stamp) for m in probe.received["proprio"]}
    assert obs == dict(enumerate(expected))  # sim_node stamps with its simulated time
    actions = probe.received["action"]
    assert [m.step_index for m in actions] == list(range(HORIZON))
    assert all(expected[0] <= _ns(m.header.stamp) <= expected[-1] for m in actions)  # the planner's clock: /clock

    for node, title in (("sim_node", "simulation"), ("video_node", "video plans"), ("planner_node", "planning")):
        stamp, last = statuses(node)[-1]
        assert last.name == f"{node}: {title}" and last.hardware_id == f"/{node}"
        assert last.level == bytes([0]), (node, last.message)
        assert stamp == expected[-1]  # stamped with the simulated time, which has stopped at the episode's end
    values = {kv.key: kv.value for kv in statuses("planner_node")[-1][1].values}
    assert values["solves"] == str(HORIZON) and values["model_step_s"] == "0.5" and values["realtime"] == "false"
    assert float(values["last_solve_s"]) > 0 and values["rejected_messages"] == "0"
    sim = {kv.key: kv.value for kv in statuses("sim_node")[-1][1].values}
    assert sim["step"] == str(HORIZON) and sim["sim_time_s"] == "1.6" and sim["stale_commands"] == "0"
    assert "all episodes done" in statuses("sim_node")[-1][1].message
    assert {kv.key: kv.value for kv in statuses("video_node")[-1][1].values}["plans_published"] == "1"


def test_a_planner_that_cannot_be_built_reports_error_before_it_exits(ros_env, tmp_path, monkeypatch):
    from gvpwm_ros.data.tasks import make_taskset
    from gvpwm_ros.ros import convert
    from gvpwm_ros.ros.harness import Participant, start_node

    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, ros_env[key])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    planner = start_node("planner_node", {"method": "mpc_cem", "world_model": str(tmp_path / "missing.pt")}, ros_env,
                         tmp_path / "planner_node.log")
    probe = Participant(ros_env)
    try:
        probe.listen("/diagnostics")
        probe.spin_until(lambda: probe.received["/diagnostics"], 60, "the planner's first report", [planner])
        task = make_taskset("pusht", 3, n=1, progress=False)[0]
        data = convert.TaskData(task.task_id, task.env, task.horizon, task.frameskip, task.goal_image(64),
                                task.start_state)
        probe.publish("task", convert.task_to_msg(data, probe.now()))
        probe.spin_until(lambda: any(s.level == bytes([2]) for m in probe.received["/diagnostics"] for s in m.status),
                         60, "an ERROR report")
        assert planner.wait(timeout=15) == 2
    finally:
        probe.close()
        if planner.poll() is None:
            planner.kill()
            planner.wait()
    error = next(s for m in probe.received["/diagnostics"] for s in m.status if s.level == bytes([2]))
    assert error.message.startswith("planner build failed: ") and "missing.pt" in error.message
    assert {kv.key for kv in error.values} >= {"build_error", "rejected_messages", "solves"}
