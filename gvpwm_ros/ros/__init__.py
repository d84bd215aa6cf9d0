"""ROS 2 adapter: the only place in gvpwm_ros that imports rclpy or message modules.

- ``environment``: the environment variables every ROS process here needs
  (LOCALHOST discovery, a domain id per run, a log dir); free of ROS imports.
- ``qos``: the named QoS profiles of the node graph.
- ``convert``: numpy <-> message conversion with validation.

Nothing is imported eagerly: ``gvpwm_ros.ros.environment`` stays cheap.
"""
