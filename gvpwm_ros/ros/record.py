"""The recorder: every topic of the graph into a rosbag2 bag (MCAP storage, metadata.yaml, version 9).

There is no rosbag2 wheel: messages arrive as serialized CDR (raw subscriptions, nothing deserialized) and are
written with rosbags' Writer, schemas generated for ROS 2 from the installed message definitions (gvpwm_msgs
from the venv's share/, the rest from rosbags' Jazzy store). The graph's topics (gvpwm_ros.ros.graph) are
subscribed from the start with their own QoS (latched ones transient local); further topics of the namespace
are found every discover_s. SIGINT and SIGTERM end the recording: what already arrived is drained from the
middleware for a moment, then the bag is closed (index and metadata written), so nothing received is lost.

Each topic's connection is added to the bag with its first message, with the QoS profiles its publishers offer
then (metadata.yaml's offered_qos_profiles, as rosbag2 records them: gvpwm_ros.ros.bag_qos), so that a player can
publish latched topics latched; a topic that carried no message is added at the end with its own profile.

What was not received is counted: each message comes with its publisher's gid and publication sequence number
(gvpwm_ros.ros.take), a gap in one publisher's numbers is that many messages lost (gvpwm_ros.ros.losses). The
counts per topic and publisher go into metadata.yaml (custom_data, key gvpwm_ros.recorder.losses, JSON), a warning
into the log as losses happen, and the total into the exit line. Each subscription keeps `depth` messages (1000)
for the recorder while it writes, and every ready subscription is emptied at once (up to 2000 messages).

    python -m gvpwm_ros.ros.record --ros-args -p bag:=bags/run1      (gvpwm record --bag bags/run1)
"""

from __future__ import annotations

import json
import signal
import sys
import time
from datetime import datetime
from pathlib import Path

from gvpwm_ros.ros.environment import apply_to_current_process
from gvpwm_ros.ros.graph import TOPICS, message_class, qos_profile
from gvpwm_ros.ros.losses import KEY as LOSSES_KEY
from gvpwm_ros.ros.losses import LossLedger
from gvpwm_ros.ros.node import dump_stacks_on_sigusr1
from gvpwm_ros.ros.node_params import RECORDER

IGNORED = ("/rosout", "/parameter_events")
DRAIN_S = 0.3  # after the stop signal: spin until nothing arrived for this long (at most 10x)
LOSS_REPORT_S = 2.0  # at most one warning about new losses this often


def typestore():
    """rosbags' Jazzy type store with this project's gvpwm_msgs registered from their installed .msg files."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(Path(sys.prefix, "share", "gvpwm_msgs", "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"gvpwm_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def default_bag() -> Path:
    return Path("bags") / datetime.now().strftime("%Y%m%d-%H%M%S")


class Recorder:
    """A node with raw subscriptions that writes what it receives; ``close()`` finishes the bag."""

    def __init__(self) -> None:
        from rclpy.node import Node
        from rosbags.rosbag2 import StoragePlugin, Writer

        from gvpwm_ros.ros.params import declare
        from gvpwm_ros.ros.take import RawTaker

        self.node = Node("recorder")
        p = declare(self.node, RECORDER)
        if p.depth < 1:
            raise ValueError(f"recorder: depth must be >= 1, got {p.depth}")
        self.depth = p.depth
        self.taker = RawTaker()
        self.drains: dict = {}  # Subscription -> handler(data, sequence, gid), for the draining executor
        self.ledger, self.reported_lost = LossLedger(), 0
        self.store = typestore()
        self.path = Path(p.bag) if p.bag else default_bag()
        if self.path.exists():
            raise ValueError(f"recorder: bag {self.path} exists already; choose a new folder")
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections, self.subscribed, self.last_message = {}, {}, time.monotonic()  # subscribed: topic -> QoS
        self.namespace = self.node.get_namespace().rstrip("/")
        wanted = [t.strip() for t in p.topics.split(",") if t.strip()] or list(TOPICS)
        for name in wanted:
            if name not in TOPICS:
                raise ValueError(f"recorder: {name!r} is not a topic of the graph; known: {', '.join(TOPICS)}")
            topic = TOPICS[name]
            self.subscribe(self.node.resolve_topic_name(name), topic.type, qos_profile(topic))
        if p.discover_s > 0 and not p.topics:
            self.node.create_timer(p.discover_s, self.discover)
        self.node.create_timer(LOSS_REPORT_S, self.report_losses)
        counting = ("per publisher gid" if self.taker.available else
                    f"per topic only: no publisher gid ({self.taker.reason})")
        self.node.get_logger().info(f"recording {len(self.subscribed)} topics into {self.path} (depth {self.depth}; "
                                    f"losses counted from sequence numbers {counting})")

    def subscribe(self, topic: str, type_name: str, qos) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile

        from gvpwm_ros.ros.bag_qos import offered, to_bag

        self.subscribed[topic] = (type_name, qos)
        self.ledger.add_topic(topic)
        ledger, writer, connections = self.ledger, self.writer, self.connections

        def handle(data: bytes, sequence: int | None, gid: str | None) -> None:
            connection = connections.get(topic)
            if connection is None:  # the first message: its publishers are matched, their QoS known
                profiles = offered(self.node, topic) or [to_bag(qos)]  # gone already: the topic's own
                connection = connections[topic] = writer.add_connection(topic, type_name, typestore=self.store,
                                                                        offered_qos_profiles=profiles)
            writer.write(connection, time.time_ns(), data)
            ledger.add(topic, gid, sequence, lambda: self.publisher_node(topic, gid))
            self.last_message = time.monotonic()

        def callback(data: bytes, info: dict) -> None:  # rclpy's take (no draining executor): no gid
            handle(data, info.get("publication_sequence_number"), None)

        ours = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth, reliability=qos.reliability,
                          durability=qos.durability)
        subscription = self.node.create_subscription(message_class(type_name), topic, callback, ours, raw=True)
        self.drains[subscription] = handle

    def publisher_node(self, topic: str, gid: str | None) -> str:
        """The node of the publisher ``gid`` of ``topic`` ("" if the graph does not list it, or no gid)."""
        if gid is None:
            return ""
        for info in self.node.get_publishers_info_by_topic(topic):
            if bytes(info.endpoint_gid)[: len(gid) // 2].hex() == gid:
                return f"{info.node_namespace.rstrip('/')}/{info.node_name}"
        return ""

    def report_losses(self) -> None:
        lost = self.ledger.lost
        if lost > self.reported_lost:
            self.node.get_logger().warning(f"{lost - self.reported_lost} more message(s) lost; so far "
                                           f"{self.ledger.summary()} (publication sequence number gaps)")
            self.reported_lost = lost

    def discover(self) -> None:
        """Topics under the namespace that the table does not name (e.g. a user's extra publisher)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscribed or topic in IGNORED or not topic.startswith(self.namespace + "/"):
                continue
            type_name = types[0]
            try:
                self.store.get_msgdef(type_name)
            except Exception:
                continue  # a type rosbags does not know: cannot write its schema
            infos = self.node.get_publishers_info_by_topic(topic)
            latched = any(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            qos = QoSProfile(depth=self.depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            self.subscribe(topic, type_name, qos)
            self.node.get_logger().info(f"recording {topic} ({type_name}) too")

    def close(self) -> None:
        from gvpwm_ros.ros.bag_qos import to_bag

        counts = {t: self.writer.counts[c.id] for t, c in self.connections.items()}
        for topic, (type_name, qos) in self.subscribed.items():  # the bag lists every recorded topic, as rosbag2's
            if topic not in self.connections:
                self.writer.add_connection(topic, type_name, typestore=self.store, offered_qos_profiles=[to_bag(qos)])
        self.writer.set_custom_data(LOSSES_KEY, json.dumps(self.ledger.to_dict(), separators=(",", ":")))
        self.writer.close()
        self.taker.close()
        print(f"recorder: wrote {sum(counts.values())} messages on {len(counts)} topics to {self.path}; "
              f"{self.ledger.summary()}", flush=True)


def main(args=None) -> int:
    apply_to_current_process()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from gvpwm_ros.ros.take import make_draining_executor

    stop = []
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)  # our handlers: drain before closing
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    dump_stacks_on_sigusr1()
    recorder = None
    try:
        recorder = Recorder()
        executor = make_draining_executor(recorder.taker, recorder.drains)
        executor.add_node(recorder.node)
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        recorder.last_message, deadline = time.monotonic(), time.monotonic() + 10 * DRAIN_S
        while time.monotonic() - recorder.last_message < DRAIN_S and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2
    finally:
        if recorder is not None:
            recorder.close()
            recorder.node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
