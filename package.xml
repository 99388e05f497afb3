<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rover_slip_loc</name>
  <version>0.1.0</version>
  <description>
    Planetary-rover localization from wheel odometry and an IMU, corrected for the wheel slip
    that a terramechanics model of the wheels on the soil predicts (Gargiulo et al., 2021).
  </description>
  <maintainer email="rover-slip-loc@example.org">rover_slip_loc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- odom -> base_link (publish_tf); the node logs once and goes on where it is missing -->
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- Soil-map images (rover_slip_loc/maps/images.py): PGM and PNG -->
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The progress bar of rover_sim's reproduce (rover_sim/studies/progress.py) -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- Bags (rover_slip_loc/bags): rosbags (key in rosdistro rosdep/python.yaml, a pip rule).
       The `mcap` Python library has no rosdep key: README.md gives its pip install step, as for
       Dask's `distributed` (a localization_campaign on a cluster), which has none either. -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>mcap-ros2-support</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
