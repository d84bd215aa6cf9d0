"""The node graph across two hosts: sim_node (and the recorder) in one network namespace, video_node and
planner_node in another, joined by a veth pair on a private subnet this test creates and removes (root only, as CI
runs). Discovery over the subnet with the other host as static peer, data over UDP (shared memory off): one
lockstep episode succeeds there as it does on one host, action for action."""

from __future__ import annotations

import os

import numpy as np
import pytest

from gvpwm_ros.ros.environment import free_domain_id
from gvpwm_ros.ros.harness import HORIZON, TwoHosts, start_node
from test_ros_graph import assets, node_params, reference_episode, stop  # noqa: F401 (assets: a fixture)

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root (CI runs as root)")


def test_a_lockstep_episode_across_two_hosts_is_the_one_host_episode(assets, tmp_path):
    from gvpwm_ros.ros.analyze import episodes, read_bag

    params = node_params(assets, sim_node={"exit_when_done": True, "wait_for_subscribers": 2})
    domain = free_domain_id()
    base = {**os.environ, "ROS_LOG_DIR": str(tmp_path / "logs")}
    bag = tmp_path / "bag"
    with TwoHosts() as hosts:
        sim_env, planner_env = hosts.environment(0, domain, base), hosts.environment(1, domain, base)
        assert sim_env["ROS_STATIC_PEERS"] == hosts.address[1] and sim_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
        processes = {
            "recorder": start_node("recorder", {"bag": str(bag)}, sim_env, tmp_path / "recorder.log",
                                   hosts.run_in(0)),
            "video_node": start_node("video_node", params["video_node"], planner_env, tmp_path / "video.log",
                                     hosts.run_in(1)),
            "planner_node": start_node("planner_node", params["planner_node"], planner_env, tmp_path / "planner.log",
                                       hosts.run_in(1)),
        }
        processes["sim_node"] = start_node("sim_node", params["sim_node"], sim_env, tmp_path / "sim.log",
                                           hosts.run_in(0))
        try:
            assert processes["sim_node"].wait(timeout=120) == 0, (tmp_path / "sim.log").read_text()
        finally:
            codes = {n: stop(p) for n, p in processes.items()}
        sent = hosts.bytes_sent(0), hosts.bytes_sent(1)
    assert codes == {"recorder": 0, "video_node": 0, "planner_node": 0, "sim_node": 0}, codes
    assert "done: success" in (tmp_path / "sim.log").read_text()
    # The data crossed the veth: the observations one way (4 images of 12 KB), the 16-frame plan never to host 0
    # but the commands and status back, a few KB of discovery each way.
    assert sent[0] > 4 * 12288 and sent[1] > 2000, sent
    record = episodes(read_bag(bag))[0]
    _, reference = reference_episode(assets)
    np.testing.assert_array_equal(record.actions, np.asarray(reference["actions"], dtype=np.float32))
    assert record.status.done and record.status.success == reference["success"]
    assert len(record.actions) == HORIZON * 5
