cmake_minimum_required(VERSION 3.16)
project(gvpwm_msgs)

# Built with plain cmake into the project's venv by scripts/setup.sh
# (AMENT_PREFIX_PATH and CMAKE_PREFIX_PATH point at the venv).
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActionCommand.msg"
  "msg/EpisodeStatus.msg"
  "msg/PlannerStatus.msg"
  "msg/Proprioception.msg"
  "msg/Task.msg"
  "msg/VideoPlan.msg"
  "srv/EpisodeHistory.srv"
  DEPENDENCIES builtin_interfaces std_msgs sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
