"""Observation-to-action latency with the graph split over two hosts (UDP) against one host (shared memory).

The two hosts are two network namespaces joined by a veth pair (gvpwm_ros.ros.harness.TwoHosts; root only). Host 0
runs `gvpwm launch` with sim_node and the recorder, host 1 `gvpwm launch` with video_node and planner_node, each with
`discovery: SUBNET` and the other's address as static peer, as docs/cluster.md describes (FASTDDS_BUILTIN_TRANSPORTS
=UDPv4: across namespaces shared memory would still be used otherwise). The one-host run is the same graph in one
`gvpwm launch` on the loopback. One Push-T T=25 task, oracle plan, the shipped model and tuned preset (prepared);
the numbers are read from each run's bag (gvpwm_ros.ros.analyze). Writes results/bench/ros_hosts.json.

    sudo .venv/bin/python bench/ros_hosts.py [--task-index 0]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from gvpwm_ros.ros.analyze import analyze
from gvpwm_ros.ros.environment import free_domain_id, ros_environment
from gvpwm_ros.ros.harness import TwoHosts

GVPWM = [sys.executable, "-c", "import sys; from gvpwm_ros.cli import main; sys.exit(main())"]
KEEP = ("success", "steps_executed", "latency_s", "solve_s", "outside_solve_share", "cycle_s")


def nodes(task_index: int) -> dict:
    return {"sim_node": {"env": "pusht", "horizon": 25, "task_index": task_index, "exit_when_done": True,
                         "wait_for_subscribers": 2},
            "video_node": {"source": "oracle"}, "planner_node": {"prepare": "pusht:25"}}


def summary(bag: Path, work: Path) -> dict:
    episode = analyze(bag, work / f"{bag.name}-analysis", video=False, plots=False)["episodes"][0]
    return {k: episode[k] for k in KEEP}


def one_host(work: Path, task_index: int) -> dict:
    config = work / "one.yaml"
    config.write_text(yaml.safe_dump({"nodes": nodes(task_index)}))
    env = ros_environment(free_domain_id(), {**os.environ, "ROS_LOG_DIR": str(work / "logs")})
    subprocess.run([*GVPWM, "launch", str(config), "--record", str(work / "one_bag")], env=env, check=True,
                   capture_output=True, timeout=600)
    return summary(work / "one_bag", work)


def two_hosts(work: Path, task_index: int) -> dict:
    domain, graph = free_domain_id(), nodes(task_index)
    with TwoHosts() as hosts:
        runs = []
        for host, names in ((1, ("video_node", "planner_node")), (0, ("sim_node",))):
            config = work / f"host{host}.yaml"
            launch = {"discovery": "SUBNET", "static_peers": hosts.address[1 - host], "domain_id": domain}
            config.write_text(yaml.safe_dump({"launch": launch, "nodes": {n: graph[n] for n in names}}))
            env = {**os.environ, "ROS_LOG_DIR": str(work / "logs"), "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
            record = ["--record", str(work / "two_bag")] if host == 0 else []
            runs.append(subprocess.Popen([*hosts.run_in(host), *GVPWM, "launch", str(config), *record], env=env,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT))
        sim = runs[1]
        if sim.wait(timeout=600) != 0:
            raise SystemExit("host 0's graph failed")
        runs[0].terminate()
        runs[0].wait(timeout=60)
        sent = [hosts.bytes_sent(0), hosts.bytes_sent(1)]
    return {**summary(work / "two_bag", work), "bytes_sent_per_host": sent}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task-index", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/bench/ros_hosts.json"))
    args = parser.parse_args()
    if os.geteuid() != 0:
        raise SystemExit("network namespaces need root")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        result = {"task_index": args.task_index, "one_host_shared_memory": one_host(work, args.task_index),
                  "two_hosts_udp": two_hosts(work, args.task_index), "load_avg": os.getloadavg()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
