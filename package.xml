<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mems_control</name>
  <version>0.1.0</version>
  <description>
    Observer-based robust control of MEMS over ROS 2: a plant simulator for the coupled
    Van der Pol-Duffing MEMS and the electrostatic parallel-plate microactuator, an
    H-infinity Kalman filter and a flatness-based observer, a nonlinear H-infinity controller
    with a Riccati solve at every tick, and flatness-based adaptive neurofuzzy output feedback.
  </description>
  <maintainer email="mems-control@example.org">mems_control developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (bag writing/reading) has no rosdep key: pip install rosbags (README) -->
  <!-- dask[distributed] (optional: the Dask engine of mems sweep): pip, requirements-dev.txt -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-flake8</test_depend>
  <test_depend>python3-pydocstyle</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
