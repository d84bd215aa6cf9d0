"""The topics of the gvpwm_ros node graph: one table that the nodes, the recorder, the analyser and
docs/interfaces.md agree on.

Names are relative: a node started in a namespace (``__ns:=/robot1``) or with remaps moves the whole graph; only
/diagnostics and /clock are absolute, as ROS tools (rqt_robot_monitor, use_sim_time's clock subscription) expect.
Each entry names the message type and the QoS profile (a name in ``gvpwm_ros.ros.qos``) that both sides use.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    name: str
    """Relative topic name."""
    type: str
    """ROS type name, e.g. "sensor_msgs/msg/Image"."""
    qos: str
    """Profile name in gvpwm_ros.ros.qos."""
    publisher: str
    subscribers: str
    what: str


TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic("task", "gvpwm_msgs/msg/Task", "LATCHED", "sim_node", "video_node, planner_node",
          "the running task: env, horizon, frameskip, goal image, start state (one per episode)"),
    Topic("video_plan", "gvpwm_msgs/msg/VideoPlan", "LATCHED", "video_node", "planner_node",
          "the video plan of the running task (one per task)"),
    Topic("observation", "sensor_msgs/msg/Image", "OBSERVATION", "sim_node", "planner_node",
          "rgb8 camera image, one per model step"),
    Topic("proprio", "gvpwm_msgs/msg/Proprioception", "OBSERVATION", "sim_node", "planner_node",
          "proprioception with the observation's stamp, task id and step index"),
    Topic("action", "gvpwm_msgs/msg/ActionCommand", "COMMAND", "planner_node", "sim_node",
          "one model step's chunk of raw env actions, answering one observation"),
    Topic("executed_action", "gvpwm_msgs/msg/ActionCommand", "STATUS", "sim_node", "recorder, monitors",
          "what sim_node executed in a model step; stamp: when the command in force was taken up, "
          "observation_stamp: the observation that command answered"),
    Topic("planner_status", "gvpwm_msgs/msg/PlannerStatus", "STATUS", "planner_node", "recorder, monitors",
          "costs, dynamics violation, solve time, iterations and rejections of each solve"),
    Topic("episode_status", "gvpwm_msgs/msg/EpisodeStatus", "STATUS", "sim_node", "recorder, monitors",
          "progress, success, goal errors and counters of the running episode"),
    Topic("imagined", "gvpwm_msgs/msg/VideoPlan", "STATUS", "planner_node (optional)", "monitors",
          "the planner's imagined future z_{t+1..T}, decoded to images (publish_imagined: true)"),
    Topic("reset", "std_msgs/msg/Empty", "COMMAND", "anyone", "sim_node", "start the next task now"),
    Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "STATUS", "sim_node, video_node, planner_node",
          "recorder, monitors", "one DiagnosticStatus per node at 1 Hz (steady clock): OK / WARN / ERROR, the reason, "
          "the counters as key-values (gvpwm_ros.ros.diagnostics)"),
    Topic("/clock", "rosgraph_msgs/msg/Clock", "CLOCK", "sim_node", "nodes with use_sim_time, recorder",
          "simulated time: lockstep one model step per executed command, real time the simulation's env steps"),
)}


def message_class(type_name: str):
    """The Python message class of a ROS type name ("pkg/msg/Name")."""
    import importlib

    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def qos_profile(topic: Topic):
    from gvpwm_ros.ros import qos

    return getattr(qos, topic.qos)
