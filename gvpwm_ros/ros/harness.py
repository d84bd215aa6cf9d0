"""A harness for running the node graph from Python: the tests' and the benchmarks' shared machinery.

- ``make_assets``: a task set of one short Push-T task and a small random world model (what is exercised is the
  plumbing and the input handling, not the planner's skill);
- ``graph_params`` the three nodes' parameters on those assets (a cheap GVP-WM);
- ``start_node`` / ``stop_node``: one node as its own process, as gvpwm launch runs it (a ROS parameter file);
- ``Participant``: an in-process member of the graph (its own rclpy context on the graph's domain, no signal
  handlers) that records what arrives on the topics it listens to and publishes what it is given.

The caller gives the ROS environment (``gvpwm_ros.ros.environment.ros_environment``: LOCALHOST discovery and a
domain id of its own). No pytest here: a timeout is a TimeoutError, a node that died an AssertionError.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from gvpwm_ros.ros.graph import TOPICS

REPO = Path(__file__).resolve().parents[2]
HORIZON = 3
OVERRIDES = {"I_alm": 2, "O_alm": 2, "C": 8}  # a cheap GVP-WM; deterministic like the paper's


def make_assets(folder: Path, horizon: int = HORIZON) -> tuple[Path, Path]:
    """(task set folder, world-model checkpoint) in ``folder``: one ``horizon``-step Push-T task and a small
    random world model (seeded: the same file every time)."""
    import torch

    from gvpwm_ros.data.tasks import make_taskset, save_taskset, taskset_path
    from gvpwm_ros.world_model.config import WorldModelConfig
    from gvpwm_ros.world_model.model import WorldModel, save_checkpoint

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    save_taskset(make_taskset("pusht", horizon, n=1, progress=False), taskset_path("pusht", horizon, folder))
    torch.manual_seed(0)
    model = WorldModel(WorldModelConfig(resolution=64, keypoints=4, encoder_channels=16, hidden=32, layers=1))
    with torch.no_grad():  # the predictor's output layer starts at zero: perturb it, or every action is 0
        for p in model.predictor.parameters():
            p.add_(0.1 * torch.randn_like(p))
    save_checkpoint(model, folder / "wm.pt")
    return folder, folder / "wm.pt"


def graph_params(assets: tuple[Path, Path], horizon: int = HORIZON, **changes) -> dict:
    """sim_node, video_node and planner_node parameters on ``assets``; ``changes``: node -> parameters to set."""
    folder, checkpoint = assets
    params = {
        "sim_node": {"env": "pusht", "horizon": horizon, "taskset_dir": str(folder), "start_delay_s": 0.5},
        "video_node": {"source": "oracle", "taskset_dir": str(folder)},
        "planner_node": {"method": "gvpwm", "world_model": str(checkpoint), "planner_overrides": OVERRIDES},
    }
    for name, values in changes.items():
        params[name].update(values)
    return params


def start_node(name: str, params: dict, env: dict, log: Path, prefix: tuple[str, ...] = ()) -> subprocess.Popen:
    """One node as its own process, parameters given as a ROS parameter file (as gvpwm launch does); output to
    ``log`` (the parameter file beside it, .yaml). ``prefix``: a command it runs under (TwoHosts.run_in)."""
    import yaml

    from gvpwm_ros.ros.node_params import NODES
    from gvpwm_ros.ros.params import validate

    params_file = log.with_suffix(".yaml")
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": validate(name, NODES[name], params)}}))
    program = ["-m", "gvpwm_ros.ros.record"] if name == "recorder" else [str(REPO / name / f"{name}.py")]
    return subprocess.Popen([*prefix, sys.executable, *program, "--ros-args", "--params-file", str(params_file)],
                            env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)


def stop_node(process: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT and wait; a node still there after ``timeout`` is killed and a TimeoutError raised."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            raise TimeoutError(f"process {process.args[1]} did not exit within {timeout} s of SIGINT") from None
    return process.returncode


def rss_mb(pid: int, field: str = "VmRSS") -> float:
    """A process's resident memory (VmRSS) or its peak (VmHWM), MB, from /proc."""
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise ValueError(f"no {field} for {pid}")


class Participant:
    """An in-process member of the graph: records what arrives, publishes what it is given."""

    def __init__(self, env: dict) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):  # rcl reads them from this process
            if key in env:
                os.environ[key] = env[key]
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node(f"probe_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}
        self.publishers: dict[str, object] = {}

    def listen(self, *names: str) -> None:
        from gvpwm_ros.ros.graph import message_class, qos_profile

        for name in names:
            self.received[name] = []
            topic = TOPICS[name]
            self.node.create_subscription(message_class(topic.type), name, self.received[name].append,
                                          qos_profile(topic))

    def advertise(self, name: str, msg_type) -> None:
        from gvpwm_ros.ros.graph import qos_profile

        if name not in self.publishers:
            self.publishers[name] = self.node.create_publisher(msg_type, name, qos_profile(TOPICS[name]))

    def publish(self, name: str, msg) -> None:
        self.advertise(name, type(msg))
        self.publishers[name].publish(msg)

    def spin_until(self, condition, timeout: float, what: str, processes=()) -> None:
        """Spin until ``condition()``; AssertionError when one of ``processes`` exits, TimeoutError after
        ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            for p in processes:
                assert p.poll() is None, f"{p.args[1]} exited with {p.returncode} while waiting for {what}"
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def now(self):
        return self.node.get_clock().now().to_msg()

    def close(self) -> None:
        self.node.destroy_node()
        self.context.try_shutdown()


class TwoHosts:
    """Two network namespaces joined by a veth pair on a private /30, standing in for two hosts (root only).

    ``with TwoHosts() as hosts``: ``hosts.address[i]`` is host i's address, ``hosts.run_in(i)`` the command prefix
    that runs a process on it, ``hosts.environment(i, domain_id)`` its ROS environment (SUBNET discovery, the
    other host as static peer, UDP only: processes in two namespaces still share /dev/shm, and Fast DDS's
    shared-memory transport would carry the data past the network). Everything is removed on exit; nothing outside
    the two namespaces is ever addressed.
    """

    def __init__(self, tag: str | None = None) -> None:
        tag = tag or f"{os.getpid() % 100000}"
        self.names = (f"gvpwm_a{tag}", f"gvpwm_b{tag}")
        third = 100 + os.getpid() % 150  # one /30 of 10.213.0.0/16 per test process
        self.address = (f"10.213.{third}.1", f"10.213.{third}.2")
        self.links = (f"gva{tag}", f"gvb{tag}")

    def _ip(self, *args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, text=True)

    def __enter__(self) -> "TwoHosts":
        try:
            for name in self.names:
                self._ip("netns", "add", name)
            self._ip("link", "add", self.links[0], "type", "veth", "peer", "name", self.links[1])
            for name, link, address in zip(self.names, self.links, self.address):
                self._ip("link", "set", link, "netns", name)
                self._ip("-n", name, "addr", "add", f"{address}/30", "dev", link)
                self._ip("-n", name, "link", "set", link, "up", "multicast", "on")
                self._ip("-n", name, "link", "set", "lo", "up")
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        for name in self.names:  # deleting a namespace deletes its end of the veth pair, and so the pair
            subprocess.run(["ip", "netns", "del", name], capture_output=True)

    def bytes_sent(self, host: int) -> int:
        """Bytes host ``host`` sent over its end of the veth pair so far (what crossed the network)."""
        import json

        out = subprocess.run(["ip", "-n", self.names[host], "-s", "-j", "link", "show", "dev", self.links[host]],
                             check=True, capture_output=True, text=True).stdout
        return int(json.loads(out)[0]["stats64"]["tx"]["bytes"])

    def run_in(self, host: int) -> tuple[str, ...]:
        return ("ip", "netns", "exec", self.names[host])

    def environment(self, host: int, domain_id: int, base: dict | None = None) -> dict[str, str]:
        from gvpwm_ros.ros.environment import ros_environment

        env = ros_environment(domain_id, base, discovery="SUBNET", static_peers=self.address[1 - host])
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
        return env
