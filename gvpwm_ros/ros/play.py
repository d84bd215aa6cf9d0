"""Play a rosbag2 bag back: its messages republished as recorded, with the QoS their publishers offered.

There is no ros2 bag here; this is its `play`. Messages go out serialized, as they are in the bag (nothing is
deserialized), in the order of their record time:
  - timing: the recorded gaps scaled by 1 / rate; or, with ``fast``, as fast as the subscribers take them (each
    message waits until every reliable subscriber has acknowledged it);
  - QoS: from metadata.yaml's offered_qos_profiles (gvpwm_ros.ros.bag_qos.playback_profile), so task and
    video_plan are latched again; a bag without them gets the graph's own profile of the topic
    (gvpwm_ros.ros.graph), else reliable and volatile;
  - topics: all, or those named; each may be remapped (``task:=/robot2/task``);
  - ``wait_for_subscribers``: before the first message, until every played topic has that many subscribers.
At the end every publisher waits (up to 2 s) until its subscribers have what it sent.

    gvpwm play bags/demo --topics task,video_plan,observation,proprio --wait-for-subscribers 1
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

ACK_TIMEOUT_S = 5.0


@dataclass
class PlayOptions:
    rate: float = 1.0
    """Playback speed against the recording (2.0: twice as fast); ignored with fast."""
    fast: bool = False
    """As fast as the subscribers take the messages, ignoring the recorded timing."""
    topics: list[str] = field(default_factory=list)
    """Topics to play (with or without the leading /); empty: all in the bag."""
    remap: dict[str, str] = field(default_factory=dict)
    """Recorded topic name -> the name to publish on."""
    wait_for_subscribers: int = 0
    """Before the first message, wait until every played topic has this many subscribers."""
    wait_timeout_s: float = 30.0


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def parse_remaps(items: list[str]) -> dict[str, str]:
    """``from:=to`` pairs (as ros2 bag play --remap takes them) into a dict of absolute names."""
    remap = {}
    for item in items:
        source, sep, target = item.partition(":=")
        if not sep or not source or not target:
            raise ValueError(f"remap {item!r}: expected FROM:=TO, e.g. task:=/robot2/task")
        remap[_absolute(source)] = _absolute(target)
    return remap


def _fallback_profile(topic: str):
    from gvpwm_ros.ros.graph import TOPICS, qos_profile

    entry = TOPICS.get(topic.lstrip("/")) or TOPICS.get(topic)
    return qos_profile(entry) if entry else None


class BagPlayer:
    """Publishers for a bag's connections; ``play()`` sends its messages. Needs an initialised rclpy context."""

    def __init__(self, bag: Path, options: PlayOptions, node) -> None:
        from rosbags.rosbag2 import Reader

        from gvpwm_ros.ros.bag_qos import playback_profile
        from gvpwm_ros.ros.graph import message_class

        if not (Path(bag) / "metadata.yaml").exists():
            raise FileNotFoundError(f"{bag}: not a rosbag2 folder (no metadata.yaml)")
        if not options.fast and not options.rate > 0:
            raise ValueError(f"rate must be > 0, got {options.rate}")
        self.options, self.node = options, node
        self.reader = Reader(bag)
        self.reader.open()
        wanted = {_absolute(t) for t in options.topics}
        recorded = {c.topic for c in self.reader.connections}
        if wanted - recorded:
            raise ValueError(f"{bag} has no topic {', '.join(sorted(wanted - recorded))}; "
                             f"it has {', '.join(sorted(recorded))}")
        unknown_remaps = set(options.remap) - recorded
        if unknown_remaps:
            raise ValueError(f"remap of {', '.join(sorted(unknown_remaps))}: not a topic of {bag}")
        self.connections, self.publishers, self.skipped = [], {}, []
        for connection in self.reader.connections:
            if wanted and connection.topic not in wanted:
                continue
            try:
                msg_class = message_class(connection.msgtype)
            except (ImportError, AttributeError, ValueError):
                self.skipped.append(f"{connection.topic} ({connection.msgtype}: type not installed)")
                continue
            qos = playback_profile(list(connection.ext.offered_qos_profiles), _fallback_profile(connection.topic))
            name = options.remap.get(connection.topic, connection.topic)
            if connection.topic not in self.publishers:
                self.publishers[connection.topic] = node.create_publisher(msg_class, name, qos)
            self.connections.append(connection)
        if not self.connections:
            raise ValueError(f"{bag}: nothing to play (skipped: {', '.join(self.skipped) or 'none'})")
        self.total = sum(c.msgcount for c in self.connections)

    def wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.options.wait_timeout_s
        while True:
            missing = [t for t, p in self.publishers.items()
                       if p.get_subscription_count() < self.options.wait_for_subscribers]
            if not missing:
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"fewer than {self.options.wait_for_subscribers} subscriber(s) after "
                                   f"{self.options.wait_timeout_s:.0f} s on {', '.join(missing)}")
            time.sleep(0.05)

    def play(self, progress=None, stop=lambda: False) -> int:
        """Publish every selected message; the count sent. ``progress``: a tqdm-like bar (update(1))."""
        from rclpy.duration import Duration
        from rclpy.qos import ReliabilityPolicy

        if self.options.wait_for_subscribers > 0:
            self.wait_for_subscribers()
        sent, first, start = 0, None, time.monotonic()
        for connection, timestamp, data in self.reader.messages(connections=self.connections):
            if stop():
                break
            first = timestamp if first is None else first
            if not self.options.fast:
                due = start + (timestamp - first) / 1e9 / self.options.rate
                while (wait := due - time.monotonic()) > 0 and not stop():
                    time.sleep(min(wait, 0.05))
            publisher = self.publishers[connection.topic]
            publisher.publish(bytes(data))
            if self.options.fast and publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
            sent += 1
            if progress is not None:
                progress.update(1)
        for publisher in self.publishers.values():
            if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                publisher.wait_for_all_acked(Duration(seconds=2.0))
        return sent

    def close(self) -> None:
        self.reader.close()


def main(bag: Path, options: PlayOptions) -> int:
    """Play ``bag`` in a node of its own (called by `gvpwm play`, which set up the ROS environment)."""
    import signal

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from tqdm import tqdm

    stop: list[bool] = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    player = None
    try:
        node = rclpy.create_node("player")
        player = BagPlayer(bag, options, node)
        for line in player.skipped:
            print(f"gvpwm play: skipped {line}", flush=True)
        timing = "as fast as subscribers take them" if options.fast else f"at {options.rate:g}x the recorded timing"
        print(f"gvpwm play: {player.total} messages on {len(player.publishers)} topics {timing}", flush=True)
        with tqdm(total=player.total, unit="msg", desc="play") as bar:
            sent = player.play(progress=bar, stop=lambda: bool(stop))
        print(f"gvpwm play: sent {sent} of {player.total} messages" + (" (stopped)" if stop else ""), flush=True)
        return 130 if stop else 0
    finally:
        if player is not None:
            player.close()
        rclpy.try_shutdown()
