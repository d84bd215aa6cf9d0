"""QoS profiles in bags: what the recorder stores per topic (rosbag2's offered_qos_profiles) and what a player
publishes with.

rosbag2 stores, for each topic, the QoS profiles its publishers offered. A player that ignores them publishes
every topic volatile, and a late subscriber to a latched topic (task, video_plan) never gets it. Durations are
written as rosbag2 writes them: sec/nsec, the infinite one as (2147483647, 4294967295).
"""

from __future__ import annotations

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

INFINITE = QosTime(2147483647, 4294967295)
_INFINITE_NS = 2**63 - 1


def _time(nanoseconds: int) -> QosTime:
    if nanoseconds <= 0 or nanoseconds >= _INFINITE_NS:
        return INFINITE if nanoseconds else QosTime(0, 0)
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def to_bag(profile) -> Qos:
    """An rclpy QoSProfile as a rosbags Qos (what metadata.yaml holds)."""
    return Qos(
        history=QosHistory[profile.history.name],
        depth=int(profile.depth),
        reliability=QosReliability[profile.reliability.name],
        durability=QosDurability[profile.durability.name],
        deadline=_time(profile.deadline.nanoseconds),
        lifespan=_time(profile.lifespan.nanoseconds),
        liveliness=QosLiveliness[profile.liveliness.name],
        liveliness_lease_duration=_time(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def offered(node, topic: str) -> list[Qos]:
    """The distinct QoS profiles that the publishers of ``topic`` offer now."""
    profiles: list[Qos] = []
    for info in node.get_publishers_info_by_topic(topic):
        qos = to_bag(info.qos_profile)
        if qos not in profiles:
            profiles.append(qos)
    return profiles


def playback_profile(profiles: list[Qos], fallback=None):
    """The rclpy QoSProfile a player publishes a topic with, from its recorded offered profiles.

    As rosbag2's player adapts them: reliable only if every publisher was reliable, transient local (latched) only
    if every one was. Keep-last with the largest recorded depth; discovery does not carry a publisher's history
    (recorded as unknown, depth 0), so mostly the depth of ``fallback`` (the graph's own profile of the topic: 1
    for the latched ones), else 10. Without recorded profiles (another recorder, an older bag): ``fallback``, else
    reliable, volatile, depth 10.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not profiles:
        return fallback or QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    reliable = all(p.reliability == QosReliability.RELIABLE for p in profiles)
    latched = all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles)
    depth = max((p.depth for p in profiles if p.history == QosHistory.KEEP_LAST and p.depth > 0),
                default=fallback.depth if fallback is not None else 10)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(depth, 1),
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
