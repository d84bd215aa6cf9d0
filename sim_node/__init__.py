"""sim_node: the thin rclpy node (sim_node.py); `ros2 run gvpwm_ros sim_node` after a colcon build."""
