"""Start a node graph from a YAML configuration: each node its own OS process (there is no ros2 launch here).

Configuration (gvpwm_ros/configs/*.yaml are the shipped ones)::

    launch:                    # optional; all keys optional
      domain_id: 0             # 0: $ROS_DOMAIN_ID if set, else a free one (environment.free_domain_id)
      namespace: ""            # e.g. /robot1: the whole graph moves under it (topic names are relative)
      record: ""               # a bag folder: the recorder runs too (first started, last stopped)
      stop_grace_s: 5.0        # how long a node may exit in after SIGINT; then SIGUSR1 (its stacks), SIGTERM, SIGKILL
      discovery: LOCALHOST     # SUBNET: a graph across hosts (this host runs some of the nodes; docs/cluster.md)
      static_peers: ""         # with SUBNET: the other hosts' addresses, ";"-separated (ROS_STATIC_PEERS)
    nodes:                     # the nodes to start, by name, each with its parameters
      sim_node: {env: pusht, horizon: 25, exit_when_done: true}
      video_node: {source: oracle}
      planner_node: {method: gvpwm, planner_overrides: {C: 100}}

Every parameter is checked against the node's table (gvpwm_ros.ros.node_params) before anything starts.
Unless the configuration sets it, sim_node's wait_for_subscribers is the number of observation subscribers
started here (planner_node, the recorder, a video_node that generates from the first observation), so the first
observation reaches them all; planner_node's realtime
(its diagnostics' solve deadline) follows sim_node's mode. Any node may set rclpy's use_sim_time.
Children get LOCALHOST discovery, the domain id, a log dir, and die with the launcher (PR_SET_PDEATHSIG) even
if it is killed. Their output is printed line by line, prefixed ``[name]``. The graph stops when any node exits
(e.g. sim_node with exit_when_done) or on SIGINT/SIGTERM: nodes get SIGINT, the recorder last.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from gvpwm_ros.ros.environment import free_domain_id, ros_environment
from gvpwm_ros.ros.node_params import NODES
from gvpwm_ros.ros.params import validate

REPO = Path(__file__).resolve().parents[2]
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
LAUNCH_KEYS = {"domain_id": 0, "namespace": "", "record": "", "stop_grace_s": 5.0, "discovery": "LOCALHOST",
               "static_peers": ""}


def watches_observations(video_params: dict) -> bool:
    """Whether a video_node with these parameters subscribes to observation: source generated, unless its
    start_image is start_state (video_node/video_node.py)."""
    return video_params.get("source") == "generated" and video_params.get("start_image", "auto") != "start_state"


@dataclass
class LaunchConfig:
    nodes: dict[str, dict]
    """Node name -> validated parameters, in start order."""
    domain_id: int = 0
    namespace: str = ""
    record: str = ""
    stop_grace_s: float = 5.0
    discovery: str = "LOCALHOST"
    static_peers: str = ""


def node_command(name: str) -> list[str]:
    """The command line that runs node ``name`` (before its --ros-args): from the source tree when gvpwm_ros is
    imported from one (an editable install), else the installed executable (``ros2 run gvpwm_ros NAME``'s)."""
    if (REPO / "package.xml").exists():
        if name == "recorder":
            return [sys.executable, "-m", "gvpwm_ros.ros.record"]
        return [sys.executable, str(REPO / name / f"{name}.py")]
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        executable = Path(get_package_prefix("gvpwm_ros")) / "lib" / "gvpwm_ros" / name
    except PackageNotFoundError:
        executable = None
    if executable is None or not os.access(executable, os.X_OK):
        raise FileNotFoundError(f"{name}: gvpwm_ros is installed without a source tree and no lib/gvpwm_ros/{name} "
                                f"is on AMENT_PREFIX_PATH (source the colcon install's setup.bash)")
    return [str(executable)]


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """``node.param=value`` (value parsed as YAML) into a configuration's nodes, before it is checked."""
    for item in overrides:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or not node or not param:
            raise ValueError(f"--set {item!r}: expected NODE.PARAM=VALUE, e.g. planner_node.world_model=wm.pt")
        nodes = data.setdefault("nodes", {})
        if node not in nodes:
            raise ValueError(f"--set {item!r}: the configuration starts no {node} (it starts {', '.join(nodes)})")
        nodes[node] = dict(nodes[node] or {}, **{param: yaml.safe_load(value)})
    return data


def parse_config(text: str, where: str = "config", overrides: list[str] = ()) -> LaunchConfig:
    data = yaml.safe_load(text) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping with 'nodes' (and optionally 'launch'), got {type(data).__name__}")
    data = apply_overrides(data, list(overrides))
    unknown = sorted(set(data) - {"launch", "nodes"})
    if unknown:
        raise ValueError(f"{where}: unknown top-level key(s) {unknown}; expected 'launch' and 'nodes'")
    launch = dict(data.get("launch") or {})
    bad = sorted(set(launch) - set(LAUNCH_KEYS))
    if bad:
        raise ValueError(f"{where}: unknown launch key(s) {bad}; known: {sorted(LAUNCH_KEYS)}")
    nodes = data.get("nodes") or {}
    if not isinstance(nodes, dict) or not nodes:
        raise ValueError(f"{where}: 'nodes' must map node names to their parameters; known nodes: "
                         f"{', '.join(n for n in NODES if n != 'recorder')}")
    checked = {}
    for name, params in nodes.items():
        if name not in NODES or name == "recorder":
            raise ValueError(f"{where}: unknown node {name!r}; known: {', '.join(n for n in NODES if n != 'recorder')} "
                             "(record with launch.record)")
        checked[name] = validate(name, NODES[name], params or {})
    values = {}
    for key, default in LAUNCH_KEYS.items():
        value = launch.get(key, default)
        value = default if value is None else value
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not type(default):
            raise ValueError(f"{where}: launch.{key} must be a {type(default).__name__}, got {value!r}")
        values[key] = value
    config = LaunchConfig(checked, **values)
    if not 0 <= config.domain_id <= 101:
        raise ValueError(f"{where}: launch.domain_id must be in 0..101 (0: a free one), got {config.domain_id}")
    from gvpwm_ros.ros.environment import DISCOVERY_RANGES

    if config.discovery not in DISCOVERY_RANGES:
        raise ValueError(f"{where}: launch.discovery must be one of {', '.join(DISCOVERY_RANGES)}, got "
                         f"{config.discovery!r}")
    if config.static_peers and config.discovery == "LOCALHOST":
        raise ValueError(f"{where}: launch.static_peers needs launch.discovery: SUBNET")
    return config


def resolve_config(name: str | Path) -> Path:
    """A path as given, or the name of a shipped configuration (``pusht_demo`` -> gvpwm_ros/configs/pusht_demo.yaml)."""
    path = Path(name)
    if not path.exists() and (CONFIG_DIR / f"{path.stem}.yaml").exists() and path.parent == Path("."):
        return CONFIG_DIR / f"{path.stem}.yaml"
    return path


def load_config(path: str | Path, overrides: list[str] = ()) -> LaunchConfig:
    path = Path(path)
    if not path.exists():
        shipped = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.yaml")))
        raise FileNotFoundError(f"launch configuration {path} not found (shipped ones, by name: {shipped})")
    return parse_config(path.read_text(), str(path), overrides)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the launcher dies, however it dies."""
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


@dataclass
class Child:
    name: str
    process: subprocess.Popen
    reader: threading.Thread | None = None
    returncode: int | None = field(default=None)


class Launch:
    """A running graph. ``run()`` blocks until it stopped and returns the exit code (0: every node exited 0)."""

    def __init__(self, config: LaunchConfig, out=None) -> None:
        self.config, self.out = config, out or sys.stdout
        inherited = os.environ.get("ROS_DOMAIN_ID", "").strip()
        self.domain_id = config.domain_id or (int(inherited) if inherited.isdigit() else free_domain_id())
        self.children: list[Child] = []
        self.stopping = threading.Event()
        self.print_lock = threading.Lock()
        self.tmp = tempfile.TemporaryDirectory(prefix="gvpwm-launch-")

    def say(self, line: str) -> None:
        with self.print_lock:
            self.out.write(line if line.endswith("\n") else line + "\n")
            self.out.flush()

    def _argv(self, name: str, params: dict) -> list[str]:
        params_file = Path(self.tmp.name) / f"{name}.yaml"
        params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
        ros_args = ["--ros-args", "--params-file", str(params_file)]
        if self.config.namespace:
            ros_args += ["-r", f"__ns:={self.config.namespace}"]
        return node_command(name) + ros_args

    def commands(self) -> list[tuple[str, list[str]]]:
        """(name, command line) of each process, in start order: the recorder first."""
        plan = [(name, dict(params)) for name, params in self.config.nodes.items()]
        sim = next((params for name, params in plan if name == "sim_node"), None)
        video = self.config.nodes.get("video_node")
        if sim is not None and "wait_for_subscribers" not in sim:  # the planner's, the recorder's, video_node's
            sim["wait_for_subscribers"] = (int("planner_node" in self.config.nodes) + int(bool(self.config.record))
                                           + int(video is not None and watches_observations(video)))
        planner = next((params for name, params in plan if name == "planner_node"), None)
        if planner is not None and "wait_for_subscribers" not in planner:  # the sim's and the recorder's
            planner["wait_for_subscribers"] = int(sim is not None) + int(bool(self.config.record))
        if planner is not None and sim is not None and "realtime" not in planner:  # for its diagnostics
            planner["realtime"] = sim.get("mode", "lockstep") == "realtime"
        if self.config.record:
            bag = Path(self.config.record).resolve()
            if bag.exists():
                raise ValueError(f"bag {bag} exists already; choose a new folder")
            plan.insert(0, ("recorder", {"bag": str(bag)}))
        return [(name, self._argv(name, params)) for name, params in plan]

    def start(self) -> None:
        env = ros_environment(self.domain_id, discovery=self.config.discovery, static_peers=self.config.static_peers)
        env["PYTHONUNBUFFERED"] = "1"
        argvs = self.commands()
        # All children are forked before any reader thread exists (preexec_fn is only safe without threads).
        for name, argv in argvs:
            process = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                       bufsize=1, start_new_session=True, preexec_fn=_die_with_parent)
            self.children.append(Child(name, process))
            if name == "recorder":
                self._wait_ready(self.children[-1], "recording")  # its subscriptions exist before any publisher
        for child in self.children:
            child.reader = threading.Thread(target=self._relay, args=(child,), daemon=True)
            child.reader.start()
        peers = f" (static peers {self.config.static_peers})" if self.config.static_peers else ""
        self.say(f"[launch] ROS_DOMAIN_ID={self.domain_id}, {self.config.discovery} discovery{peers}; started "
                 + ", ".join(f"{c.name} (pid {c.process.pid})" for c in self.children))

    def _wait_ready(self, child: Child, word: str, timeout_s: float = 60.0) -> None:
        """Relay the child's output (in this thread) until a line contains ``word``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.stopping.is_set():
                raise RuntimeError("stop requested while starting")
            line = child.process.stdout.readline()
            if not line:
                raise RuntimeError(f"{child.name} exited before it was ready (code {child.process.wait()})")
            self.say(f"[{child.name}] {line.rstrip()}")
            if word in line:
                return
        raise RuntimeError(f"{child.name} was not ready within {timeout_s:.0f} s")

    def _relay(self, child: Child) -> None:
        for line in child.process.stdout:
            self.say(f"[{child.name}] {line.rstrip()}")

    def run(self) -> int:
        previous = {s: signal.signal(s, lambda *_: self.stopping.set()) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            try:
                self.start()
            except RuntimeError as exc:  # the recorder did not come up
                self.say(f"[launch] {exc}: stopping")
                self.stop()
                return 1
            while not self.stopping.is_set():
                exited = [c for c in self.children if c.process.poll() is not None]
                if exited:
                    self.say(f"[launch] {exited[0].name} exited with code {exited[0].process.returncode}: stopping")
                    break
                self.stopping.wait(0.1)
            else:
                self.say("[launch] stop requested: stopping the graph")
            return self.stop()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
            self.tmp.cleanup()

    def stop(self) -> int:
        nodes = [c for c in self.children if c.name != "recorder"]
        recorder = [c for c in self.children if c.name == "recorder"]
        self._stop_all(nodes)
        if recorder:
            time.sleep(0.5)  # let the recorder take the nodes' last messages
            self._stop_all(recorder)
        for child in self.children:
            if child.reader is not None:
                child.reader.join(timeout=2.0)
        codes = {c.name: c.process.returncode for c in self.children}
        self.say("[launch] stopped: " + ", ".join(f"{n} exit {code}" for n, code in codes.items()))
        return 0 if all(code == 0 for code in codes.values()) else 1

    def _stop_all(self, children: list[Child]) -> None:
        for sig, wait in ((signal.SIGINT, self.config.stop_grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [c for c in children if c.process.poll() is None]
            if not alive:
                return
            if sig == signal.SIGTERM:  # first ask where they hang: every node writes its stacks on SIGUSR1
                self.say(f"[launch] {', '.join(c.name for c in alive)} still running: their stacks (SIGUSR1)")
                for child in alive:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(child.process.pid, signal.SIGUSR1)
                time.sleep(0.5)
            if sig != signal.SIGINT:
                self.say(f"[launch] {', '.join(c.name for c in alive)} still running: {signal.Signals(sig).name}")
            for child in alive:
                try:
                    os.killpg(child.process.pid, sig)  # the child's own process group: it and anything it started
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(c.process.poll() is None for c in alive):
                time.sleep(0.05)
