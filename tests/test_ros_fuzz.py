"""A seeded fuzz of the node graph: a few thousand hostile messages on every input topic (task, video_plan,
observation, proprio, action, reset), including the cases of issue 35 (a bad proprio pairing for the previous step,
a seed task of horizon 1,000,000, a two-frame plan 5,000,000 env steps apart, resets past the end of the task set,
images whose data disagree with their size, empty and gigantic plans). Every node must stay alive, within a memory
bound, count what it rejected, and run a normal lockstep episode afterwards, with run_episode's actions.

The messages and the driving are gvpwm_ros.ros.fuzz's (bench/fuzz_graph.py runs a longer one); graph, task and
world model are test_ros_graph's (a 3-step Push-T task in a one-task set, a small random model).
"""

from __future__ import annotations

import os
import time

import numpy as np

from gvpwm_ros.ros.fuzz import NODE_NAMES, Fuzz
from test_ros_graph import HORIZON, assets, node_params, probe, reference_episode, start_node, stop  # noqa: F401

SEED = int(os.environ.get("GVPWM_FUZZ_SEED", 35))
MESSAGES = int(os.environ.get("GVPWM_FUZZ_MESSAGES", 3000))  # e.g. 20000 for a longer run (-s prints the figures)
RATE = float(os.environ.get("GVPWM_FUZZ_RATE", 300.0))  # messages per second (the nodes share 2 cores here)
RSS_GROWTH_MB = 100.0  # peak RSS of a node during the fuzz over its RSS before it


def test_hostile_messages_on_every_topic_then_a_normal_episode(assets, ros_env, tmp_path, probe):
    from gvpwm_ros.ros import convert

    params = node_params(assets, sim_node={"episodes": 0, "auto_reset": False, "republish_s": 0.5})
    processes = {n: start_node(n, params[n], ros_env, tmp_path / f"{n}.log") for n in NODE_NAMES}
    t_start = time.monotonic()
    try:
        fuzz = Fuzz(probe, processes, SEED, HORIZON)
        fuzz.start()
        r = fuzz.send(MESSAGES, RATE)

        # --- every node alive, within its memory bound, and counting what it refused ----------------------------
        assert not r.exit_codes and {n: p.poll() for n, p in processes.items()} == {n: None for n in NODE_NAMES}
        assert all(g < RSS_GROWTH_MB for g in r.growth_mb.values()), f"peak RSS over the start, MB: {r.growth_mb}"
        fuzz.collect(tmp_path / "video_node.log")
        expected, rejected = r.expected, r.rejected
        # the topics' queue depths may drop some of a burst before a node sees it (about 20 % here, of task and
        # observation messages): at least 40 % must be counted
        assert rejected["planner"] >= 0.4 * (expected["planner"] + expected["task"]), (rejected, expected)
        assert rejected["sim"] >= 0.4 * expected["sim"] and rejected["sim_stale"] >= 0.4 * expected["stale"]
        assert rejected["video"] >= 0.4 * expected["task"], (rejected, expected)
        for needle in ("max_horizon", "frameskip", "1 values, pusht has 4", "must be 64x64", "max_proprio_abs",
                       "NaN or inf", "frame_stride", "frames; a plan for T=3", "characters"):
            assert needle in r.reasons, f"no planner rejection mentions {needle!r}"
        video_log = (tmp_path / "video_node.log").read_text()
        assert "horizon 1000000 is outside 1..1000" in video_log
        assert "starting again at task 0" in (tmp_path / "sim_node.log").read_text()  # resets past the set's end

        # --- a normal lockstep episode afterwards: run_episode's actions --------------------------------------
        executed, final = fuzz.normal_episode()
        _, reference = reference_episode(assets)
        actions = np.concatenate([convert.msg_to_action(m) for m in executed])
        assert [m.step_index for m in executed] == list(range(HORIZON))
        np.testing.assert_array_equal(actions, np.asarray(reference["actions"], np.float32))
        assert final.step_index == HORIZON and final.success == reference["success"]
        total_s = time.monotonic() - t_start
        print(f"fuzz: {dict(r.sent)} in {r.seconds:.1f} s; rejected: planner {rejected['planner']}, sim "
              f"{rejected['sim']} (+{rejected['sim_stale']} stale), video {rejected['video']}; expected "
              f"{dict(expected)}; RSS MB before {r.rss_before_mb}, peak {r.rss_peak_mb}; test {total_s:.1f} s")
    finally:
        codes = {n: stop(p) for n, p in processes.items()}
    assert codes == {n: 0 for n in NODE_NAMES}
