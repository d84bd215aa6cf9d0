"""planner_node: the thin rclpy node (planner_node.py); `ros2 run gvpwm_ros planner_node` after a colcon build."""
