"""gvpwm_ros: GVP-WM (grounding generated video plans in world-model planning) over ROS 2.

The library (simulators, data, world model, planners) is plain Python and usable without
ROS. Only the adapter package ``gvpwm_ros.ros`` imports rclpy and message modules; the
nodes are thin wrappers over it. Submodules are not imported here: import what you use.
"""

__version__ = "0.1.0"
