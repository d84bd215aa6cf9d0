"""What a recording missed, from the publication sequence numbers of the messages it received.

Each DDS publisher (data writer) numbers its messages 1, 2, 3, ...; the middleware hands that number to the
subscriber with every message (rmw_message_info_t.publication_sequence_number, with the publisher's gid). A
subscriber that receives 1, 2, 5 from one publisher lost 3 and 4: dropped from a queue that overflowed (the
subscriber's or the publisher's history depth, a slow disk, a stalled process). Counted per topic and publisher
(gid), this is the recorder's loss count; it is stored in the bag's metadata.yaml under custom_data (a string map
that rosbag2 readers carry along and otherwise ignore) as JSON, key ``KEY``.

What numbers cannot tell: messages a publisher sent before the recorder's first one from it (a late start, or a
volatile topic's history before matching: ``first_sequence`` > 1 shows it) and after its last one (a publisher
whose final messages never arrived). Those are not counted as lost. A number at or below the last one seen is
``late`` (a duplicate or a reordering, which reliable DDS does not do), not lost.

No ROS imports: the analyser reads the counts from a bag's metadata without ROS.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

KEY = "gvpwm_ros.recorder.losses"
"""custom_data key in metadata.yaml; its value is the JSON of ``LossLedger.to_dict()``."""
UNKNOWN = "unknown"
"""Publisher key when the middleware gave no gid (rclpy's own take; then publishers of a topic are not told apart)."""
UNSUPPORTED = (0, 2**64 - 1)  # RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED, and 0 (never a DDS number)


@dataclass
class PublisherCount:
    node: str = ""
    """The publisher's node (namespace/name) when the graph still listed it at its first message, else ""."""
    received: int = 0
    lost: int = 0
    """Sequence numbers skipped between the first and the last received."""
    late: int = 0
    first_sequence: int | None = None
    last_sequence: int | None = None
    unnumbered: int = 0
    """Messages without a sequence number (a middleware that does not support them): not checked."""

    def add(self, sequence: int | None) -> int:
        """Count one received message; return how many this one shows lost (the gap before it)."""
        self.received += 1
        if sequence is None or sequence in UNSUPPORTED:
            self.unnumbered += 1
            return 0
        if self.last_sequence is None:
            self.first_sequence = self.last_sequence = sequence
            return 0
        if sequence <= self.last_sequence:
            self.late += 1
            return 0
        gap = sequence - self.last_sequence - 1
        self.lost += gap
        self.last_sequence = sequence
        return gap


class LossLedger:
    """Topic -> publisher gid (hex) -> PublisherCount."""

    def __init__(self) -> None:
        self.topics: dict[str, dict[str, PublisherCount]] = {}

    def add(self, topic: str, gid: str | None, sequence: int | None, node: str | None = None) -> int:
        """Count a message of ``topic`` from publisher ``gid``; ``node`` names a publisher seen for the first time
        (a callable, called only then, or a str). Returns the messages it shows lost."""
        publishers = self.topics.setdefault(topic, {})
        key = gid or UNKNOWN
        count = publishers.get(key)
        if count is None:
            name = node() if callable(node) else node
            count = publishers[key] = PublisherCount(node=name or "")
        return count.add(sequence)

    def add_topic(self, topic: str) -> None:
        self.topics.setdefault(topic, {})

    @property
    def lost(self) -> int:
        return sum(c.lost for publishers in self.topics.values() for c in publishers.values())

    def lost_by_topic(self) -> dict[str, int]:
        return {t: sum(c.lost for c in p.values()) for t, p in self.topics.items()}

    def to_dict(self) -> dict:
        return {"lost": self.lost, "method": "publication sequence number gaps per publisher (gid)",
                "topics": {t: {"lost": sum(c.lost for c in p.values()),
                               "publishers": {gid: asdict(c) for gid, c in p.items()}}
                           for t, p in sorted(self.topics.items())}}

    @classmethod
    def from_dict(cls, data: dict) -> "LossLedger":
        ledger = cls()
        for topic, entry in data.get("topics", {}).items():
            ledger.topics[topic] = {gid: PublisherCount(**c) for gid, c in entry.get("publishers", {}).items()}
        return ledger

    def summary(self) -> str:
        """One line: "lost 0 messages" or "lost 12 messages: /action 10 (/planner_node), ..."."""
        parts = []
        for topic, publishers in sorted(self.topics.items()):
            for gid, c in publishers.items():
                if c.lost:
                    who = c.node or (f"publisher {gid[-8:]}" if gid != UNKNOWN else "unknown publisher")
                    parts.append(f"{topic} {c.lost} of {c.received + c.lost} ({who})")
        unnumbered = sum(c.unnumbered for p in self.topics.values() for c in p.values())
        text = f"lost {self.lost} message{'s' if self.lost != 1 else ''}" + (": " + ", ".join(parts) if parts else "")
        if unnumbered:
            text += f" ({unnumbered} without a sequence number, not checked)"
        return text


def read_losses(bag: str | Path) -> LossLedger | None:
    """The recorder's loss count of a bag folder (None: a bag recorded without one, e.g. by another recorder)."""
    import yaml

    metadata = yaml.safe_load((Path(bag) / "metadata.yaml").read_text()) or {}
    custom = (metadata.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}
    return LossLedger.from_dict(json.loads(custom[KEY])) if KEY in custom else None
