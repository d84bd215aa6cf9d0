"""Named QoS profiles of the gvpwm_ros node graph, each chosen on purpose.

Publishers and subscribers of one topic must use the same profile: a mismatched pair
(say a TRANSIENT_LOCAL publisher and a VOLATILE subscriber that expects the latched
sample) receives nothing, with only a warning in the log. All profiles are RELIABLE:
BEST_EFFORT loses the first messages after matching and most multi-megabyte video plans.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

OBSERVATION = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
)
"""Camera observations (sensor_msgs/Image), sim_node -> planner_node.

Reliable, not best-effort as usual for cameras: the simulator runs in lockstep with the
planner, which needs every frame. Volatile (an old frame is no use to a late joiner),
keep the last 5 so a briefly slow subscriber does not lose any.
"""

COMMAND = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)
"""Action commands (gvpwm_msgs/ActionCommand), planner_node -> sim_node.

Reliable: a lost chunk would stall or desynchronise the episode. Volatile: a command is
only meaningful for the step it answers. Depth 10 absorbs bursts.
"""

LATCHED = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
)
"""Published once, needed by late joiners: tasks (gvpwm_msgs/Task) and video plans
(gvpwm_msgs/VideoPlan).

Transient local with depth 1: a node that starts after the publication still receives
the latest one, and only the latest. Both sides of the topic must use this profile.
"""

STATUS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)
"""Planner and episode status (gvpwm_msgs/PlannerStatus, EpisodeStatus), for monitors and
recorders.

Reliable so that recorded bags have every step; volatile, depth 10.
"""

CLOCK = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)
"""Simulated time (rosgraph_msgs/Clock), sim_node -> every node with use_sim_time (and the recorder).

Reliable: it also serves rclpy's own /clock subscription, which is best effort (depth 1), and the recorder, which
counts gaps. Volatile: a late joiner waits for the next step's clock.
"""
