<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gvpwm_ros</name>
  <version>0.8.0</version>
  <description>
    GVP-WM over ROS 2: sim_node, video_node and planner_node around the gvpwm_ros
    library (Push-T and Wall simulators, a world model, planners). The library is
    usable without ROS; only gvpwm_ros.ros imports rclpy and message modules.
    make setup installs it from pyproject.toml into a venv; colcon builds it through
    setup.py, which also builds the interface package gvpwm_msgs (msg_defs/) into the
    same install prefix (colcon does not crawl into a package's subfolders).
  </description>
  <maintainer email="gvpwm@example.invalid">gvpwm_ros maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>gvpwm_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pymunk</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
