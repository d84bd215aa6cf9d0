"""video_node: the thin rclpy node (video_node.py); `ros2 run gvpwm_ros video_node` after a colcon build."""
