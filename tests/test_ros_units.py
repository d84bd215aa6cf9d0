"""The node graph's machinery without ROS processes: parameters, launch configurations, the planner's history and
worker thread, and sim_node's stepping."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from gvpwm_ros.planning.base import History, PlanResult
from gvpwm_ros.ros.launch import CONFIG_DIR, parse_config
from gvpwm_ros.ros.node_params import NODES, PLANNER_NODE, SIM_NODE
from gvpwm_ros.ros.params import validate
from gvpwm_ros.ros.planning_worker import (Job, ObservationHistory, PlanningWorker, ProblemSpec, method_uses_video,
                                           parse_prepare)


# --- parameters and configurations -----------------------------------------------------------------------------
def test_every_parameter_has_a_default_and_a_description():
    for name, spec in NODES.items():
        assert len({p.name for p in spec}) == len(spec), name
        for p in spec:
            assert isinstance(p.default, (bool, int, float, str)) and len(p.description) > 15, (name, p.name)


def test_validate_coerces_and_names_unknown_parameters():
    values = validate("planner_node", PLANNER_NODE, {"planner_overrides": {"C": 8}, "torch_threads": 2})
    assert values == {"planner_overrides": '{"C": 8}', "torch_threads": 2}
    assert validate("sim_node", SIM_NODE, {"republish_s": 2})["republish_s"] == 2.0  # int for a float is fine
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) horizn; sim_node has: .*horizon"):
        validate("sim_node", SIM_NODE, {"horizn": 25})
    with pytest.raises(ValueError, match="sim_node.horizon must be a int"):
        validate("sim_node", SIM_NODE, {"horizon": "25"})
    with pytest.raises(ValueError, match="sim_node.exit_when_done must be a bool"):
        validate("sim_node", SIM_NODE, {"exit_when_done": 1})


@pytest.mark.parametrize("text, match", [
    ("nodes: {sim_node: {horizn: 3}}", r"unknown parameter\(s\) horizn"),
    ("nodes: {camera_node: {}}", "unknown node 'camera_node'"),
    ("nodes: {sim_node: {}}\nlaunch: {domain: 3}", r"unknown launch key\(s\) \['domain'\]"),
    ("nodes: {sim_node: {}}\nlaunch: {domain_id: 300}", "domain_id must be in 0..101"),
    ("nodes: {sim_node: {}}\nlaunch: {namespace: 5}", "launch.namespace must be a str"),
    ("launch: {}", "'nodes' must map node names"),
    ("node: {}", r"unknown top-level key\(s\) \['node'\]"),
])
def test_launch_configurations_are_checked_before_anything_starts(text, match):
    with pytest.raises(ValueError, match=match):
        parse_config(text)


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_configurations_are_valid(path):
    config = parse_config(path.read_text(), str(path))
    assert "sim_node" in config.nodes and "planner_node" in config.nodes


# --- planner_node's history and worker -------------------------------------------------------------------------
def _obs(step: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full((8, 8, 3), step, np.uint8), np.array([step, 0.0, 0.0, 0.0])


def test_history_is_what_run_episode_gives_the_planner():
    """run_episode: pixels[-3:], proprio[-3:], actions[-2:] (none at the first step)."""
    history, pixels, actions = ObservationHistory(frameskip=5), [], []
    for step in range(6):
        history.add_observation(step, *_obs(step))
        pixels.append(_obs(step)[0])
        h = history.history(step)
        expected_actions = np.stack(actions[-2:]) if len(pixels) > 1 else np.zeros((0, 5, 2))
        np.testing.assert_array_equal(h.pixels, np.stack(pixels[-3:]))
        np.testing.assert_array_equal(h.actions, expected_actions)
        chunk = np.full((5, 2), step / 10)
        history.add_action(step, chunk)
        actions.append(chunk)
    assert len(history.pixels) <= 4  # old steps are forgotten


def test_history_after_a_restart_starts_at_the_first_observation_seen():
    history = ObservationHistory(frameskip=5)
    history.add_observation(7, *_obs(7))
    assert history.history(7).pixels.shape == (1, 8, 8, 3)
    history.add_action(7, np.zeros((5, 2)))
    history.add_observation(8, *_obs(8))
    assert len(history.history(8).pixels) == 2


class SlowPlanner:
    def __init__(self):
        self.resets, self.release = [], threading.Event()

    def reset(self, problem):
        self.resets.append(problem)

    def plan(self, history, step):
        self.release.wait(5)
        if step == 99:
            raise RuntimeError("boom")
        return PlanResult(np.full((5, 2), step, float), {"iterations": 1})


def _wait(condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_worker_drops_results_of_an_older_problem_and_reports_errors():
    planner, results, errors = SlowPlanner(), [], []
    worker = PlanningWorker(lambda env, T: planner, lambda job, r, s: results.append((job.step, r)),
                            lambda job, msg, tb, fatal: errors.append(msg))
    history = History(np.zeros((1, 8, 8, 3), np.uint8), np.zeros((1, 4)), np.zeros((0, 5, 2)))
    try:
        worker.set_problem(ProblemSpec(1, "pusht", 3, problem="p1"))
        worker.submit(Job(1, "t", 0, history, None))
        _wait(lambda: worker.busy)
        worker.set_problem(ProblemSpec(2, "pusht", 3, problem="p2"))  # a new plan while step 0 is solving
        worker.submit(Job(2, "t", 1, history, None))
        planner.release.set()
        _wait(lambda: results)
        _wait(lambda: not worker.busy)
        assert [step for step, _ in results] == [1]  # step 0's result was for problem 1: dropped
        assert planner.resets == ["p1", "p2"]
        worker.submit(Job(2, "t", 99, history, None))
        _wait(lambda: errors)
        assert errors == ["RuntimeError: boom"]
    finally:
        assert worker.stop(timeout=5)


def test_which_configurations_need_the_video_plan():
    assert method_uses_video("gvpwm")
    assert not method_uses_video("gvpwm", "no_video_guidance")
    assert method_uses_video("unipi") and not method_uses_video("mpc_cem")
    assert method_uses_video("gvpwm", preset="tuned")
    with pytest.raises(ValueError, match="unknown GVP-WM preset"):
        method_uses_video("gvpwm", preset="best")


# --- sim_node's stepping ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def task():
    from gvpwm_ros.data.tasks import load_taskset

    return load_taskset("pusht", 25)[0][0]


def test_lockstep_executes_the_commands_float32_actions(task):
    from gvpwm_ros.ros.stepping import Episode

    episode, env = Episode(task, 64), task.make_env(64)
    chunk = task.actions[:5].astype(np.float32)
    episode.execute(chunk)
    for a in chunk.astype(np.float64):
        env.step(a)
    np.testing.assert_array_equal(episode.env.get_state(), env.get_state())
    assert (episode.step, episode.env_step, episode.done) == (1, 5, False)


def test_realtime_holds_the_latest_commands_last_action(task):
    from gvpwm_ros.ros.stepping import Episode

    episode = Episode(task, 64)
    assert episode.tick() is False and episode.held == 1  # no command yet: stand still, counted as held
    chunk = np.arange(10, dtype=np.float64).reshape(5, 2) / 10
    episode.accept(chunk)
    for _ in range(4):
        episode.tick()
    assert episode.step == 1  # 5 env steps: one model step
    executed = episode.take_executed()
    np.testing.assert_array_equal(executed, np.vstack([[0, 0], chunk[:4]]))
    for _ in range(3):
        episode.tick()
    np.testing.assert_array_equal(np.stack(episode.executed), [chunk[4], chunk[4], chunk[4]])
    assert episode.held == 3


def _doc_parameter_rows(doc: str) -> dict[str, dict[str, str]]:
    """node -> {parameter: default as written} from the tables under '### <node>' of the doc's '## Parameters'."""
    section = doc.split("\n## Parameters\n", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for block in section.split("\n### ")[1:]:
        name, _, body = block.partition("\n")
        cells = [line.split("|")[1:3] for line in body.splitlines() if line.startswith("| `")]
        rows[name.strip()] = {c[0].strip().strip("`"): c[1].strip().strip("`") for c in cells}
    return rows


def test_interfaces_doc_names_every_topic_and_parameter():
    """The doc's parameter tables list exactly the declared parameters of every node, with their defaults and
    descriptions: they are generated from gvpwm_ros/ros/node_params.py (a missing or stale row fails)."""
    import json
    from pathlib import Path

    from gvpwm_ros.ros.graph import TOPICS
    from gvpwm_ros.ros.params import doc_tables

    doc = (Path(__file__).resolve().parents[1] / "docs" / "interfaces.md").read_text()
    missing = [f"topic {t}" for t in TOPICS if f"| `{t}` |" not in doc]
    assert not missing, f"docs/interfaces.md lacks {missing}"
    documented = _doc_parameter_rows(doc)
    declared = {n: {p.name: json.dumps(p.default) for p in spec} for n, spec in NODES.items()}
    assert set(documented) == set(declared), f"parameter sections {sorted(documented)}, nodes {sorted(declared)}"
    wrong = [f"{n}.{name}: documented {documented[n].get(name, 'nothing')}, declared {declared[n].get(name, 'none')}"
             for n in declared for name in sorted(set(declared[n]) | set(documented[n]))
             if documented[n].get(name) != declared[n].get(name)]
    assert not wrong, f"docs/interfaces.md's parameter tables are not the declared parameters: {wrong}"
    assert doc_tables(doc, NODES) == doc, ("a parameter description in docs/interfaces.md differs from "
                                           "gvpwm_ros/ros/node_params.py; regenerate the tables with "
                                           "python -m gvpwm_ros.ros.node_params docs/interfaces.md")


def test_doc_tables_replace_each_node_table_and_refuse_a_missing_or_stale_section():
    from gvpwm_ros.ros.params import Param, describe, doc_tables

    nodes = {"a": (Param("x", 1, "the x of a, in units"),), "b": (Param("y", "", "the y of b, in units"),)}
    text = ("# Doc\n\n## Parameters\n\nintro\n\n### a\n\n| Parameter | Default | Description |\n|---|---|---|\n"
            "| `old` | `2` | gone |\n\ntext after\n\n### b\n\n| Parameter |\n\n## Running\n\n| `x` | kept |\n")
    out = doc_tables(text, nodes)
    assert describe(nodes["a"]) + "\n\ntext after" in out and describe(nodes["b"]) + "\n\n## Running" in out
    assert "| `old` |" not in out and out.endswith("## Running\n\n| `x` | kept |\n") and doc_tables(out, nodes) == out
    with pytest.raises(ValueError, match="no '### b' section"):
        doc_tables(text.replace("### b", "#### b"), nodes)
    with pytest.raises(ValueError, match=r"sections of no node: \['c'\]"):
        doc_tables(text.replace("## Running", "### c\n\n| t |\n\n## Running"), nodes)
    with pytest.raises(ValueError, match="'### b' has no parameter table"):
        doc_tables(text.replace("| Parameter |\n\n## Running", "\n## Running"), nodes)


def test_worker_prepares_a_problem_at_once_and_reports_a_failed_build_once():
    built, errors = [], []

    def make(env, horizon):
        built.append(env)
        raise FileNotFoundError("world-model checkpoint x.pt not found")

    worker = PlanningWorker(make, lambda *a: None, lambda job, msg, tb, fatal: errors.append((job, msg, fatal)))
    try:
        worker.set_problem(ProblemSpec(1, "wall", 3, problem="p"))  # no job: built (and failing) right away
        _wait(lambda: errors)
        time.sleep(0.2)
        assert built == ["wall"] and errors == [(None, "cannot build or reset the planner for wall T=3: "
                                                 "FileNotFoundError: world-model checkpoint x.pt not found", True)]
    finally:
        assert worker.stop(timeout=5)


def test_a_prebuilt_planner_serves_its_setting_and_another_is_built():
    """planner_node's prepare: the planner built at start-up is reset for a task of its setting, not built again."""
    prebuilt, built = SlowPlanner(), []

    def make(env, horizon):
        built.append((env, horizon))
        return SlowPlanner()

    worker = PlanningWorker(make, lambda *a: None, lambda *a: None, prebuilt=(("pusht", 25), prebuilt))
    try:
        worker.set_problem(ProblemSpec(1, "pusht", 25, problem="p1"))
        _wait(lambda: prebuilt.resets == ["p1"])
        assert built == [] and worker.planner is prebuilt
        worker.set_problem(ProblemSpec(2, "pusht", 50, problem="p2"))
        _wait(lambda: built == [("pusht", 50)])
    finally:
        assert worker.stop(timeout=5)


@pytest.mark.parametrize("text", ["pusht", "pusht:", "maze:25", "pusht:0", "pusht:2.5", "25:pusht"])
def test_prepare_is_env_colon_horizon(text):
    assert parse_prepare("") is None and parse_prepare("wall:50") == ("wall", 50)
    with pytest.raises(ValueError, match="prepare must be env:horizon"):
        parse_prepare(text)


def test_set_overrides_a_parameter_before_the_check():
    text = "nodes: {sim_node: {horizon: 25}, planner_node: {}}"
    config = parse_config(text, overrides=["sim_node.horizon=50", "planner_node.planner_overrides={C: 8}"])
    assert config.nodes["sim_node"]["horizon"] == 50
    assert config.nodes["planner_node"]["planner_overrides"] == '{"C": 8}'
    with pytest.raises(ValueError, match="starts no video_node"):
        parse_config(text, overrides=["video_node.source=mb5"])
    with pytest.raises(ValueError, match="expected NODE.PARAM=VALUE"):
        parse_config(text, overrides=["horizon=50"])


def test_tasks_from_a_seed_are_found_again_by_their_id():
    from gvpwm_ros.ros.tasks import find_task, pick_task

    task = pick_task("pusht", 3, episode=0, seed=7)
    again = find_task(task.task_id, "pusht", 3)  # not in any task set: re-made from the seed in the id
    assert task.task_id.startswith("pusht_T3_") and again.task_id == task.task_id
    np.testing.assert_array_equal(again.actions, task.actions)
    shipped = pick_task("pusht", 25, episode=1, task_index=2)
    assert find_task(shipped.task_id, "pusht", 25).task_id == shipped.task_id
    with pytest.raises(ValueError, match="does not name a seed"):
        find_task("somebody-elses-task", "pusht", 25)


def test_launch_makes_sim_and_planner_wait_for_the_recorder(tmp_path):
    """With a recorder, sim_node waits for 2 observation subscribers and planner_node answers only once its action
    topic has the sim's and the recorder's subscriptions (else a bag can miss the first commands). A video_node
    that generates from the first observation is one more observation subscriber."""
    from gvpwm_ros.ros.launch import Launch

    import yaml

    def waits(text: str) -> dict:
        launch = Launch(parse_config(text))  # kept alive: its temporary folder holds the parameter files
        commands = dict(launch.commands())
        return {name: yaml.safe_load(open(argv[argv.index("--params-file") + 1]).read())["/**"]["ros__parameters"]
                .get("wait_for_subscribers") for name, argv in commands.items()}

    recorded = waits(f"launch:\n  record: {tmp_path / 'bag'}\nnodes:\n  sim_node: {{}}\n  planner_node: {{}}\n")
    assert recorded["sim_node"] == 2 and recorded["planner_node"] == 2
    assert waits("nodes:\n  planner_node: {}\n")["planner_node"] == 0
    generated = "nodes:\n  sim_node: {}\n  video_node: {source: generated%s}\n  planner_node: {}\n"
    assert waits(generated % "")["sim_node"] == 2  # video_node waits for the first observation too
    assert waits(generated % ", start_image: start_state")["sim_node"] == 1


def test_recover_history_rebuilds_each_steps_history_as_the_planner_had_it():
    """A mid-episode start's history and replay equal what an uninterrupted planner's ObservationHistory held."""
    from gvpwm_ros.ros.planning_worker import ObservationHistory, recover_history

    rng = np.random.default_rng(0)
    pixels = [rng.integers(0, 255, (8, 8, 3), dtype=np.uint8) for _ in range(6)]
    proprio = [rng.normal(size=4) for _ in range(6)]
    chunks = [rng.normal(size=(5, 2)).astype(np.float32) for _ in range(5)]
    live, expected = ObservationHistory(5), []
    for step in range(6):
        live.add_observation(step, pixels[step], proprio[step])
        expected.append(live.history(step))
        if step < 5:
            live.add_action(step, chunks[step])
    history, replay = recover_history(5, pixels, proprio, chunks)
    assert [s for s, _, _ in replay] == [0, 1, 2, 3, 4]
    for (step, got, chunk), want in zip(replay, expected):
        for name in ("pixels", "proprio", "actions"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        np.testing.assert_array_equal(chunk, chunks[step])
    final = history.history(5)
    for name in ("pixels", "proprio", "actions"):
        np.testing.assert_array_equal(getattr(final, name), getattr(expected[5], name))
    with pytest.raises(ValueError, match="n \\+ 1 observations and n executed chunks"):
        recover_history(5, pixels, proprio, chunks[:3])
    with pytest.raises(ValueError, match="expected \\(5, 2\\)"):
        recover_history(5, pixels[:2], proprio[:2], [np.zeros((4, 2))])
