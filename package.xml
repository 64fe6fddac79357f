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

  <!-- the nodes: client library, lifecycle services, messages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- the launch files (share/mems_control/launch) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- numerics, parameter files, report figures -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- bag metadata: ruamel.yaml is what rosbags reads and writes it with -->
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <!-- pip only (no rosdep key): `pip install rosbags==0.11.9 mcap==1.6.0 filterpy`
       rosbags: bag reading and the message typestore (recorder, mems report/replay)
       mcap: the recorder's MCAP writer
       filterpy: the `ekf` estimator method
       numba (optional): compiled RK4 kernels; without it the plain numpy path runs
       dask[distributed] (optional): the Dask engine of mems sweep (requirements-dev.txt) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-flake8</test_depend>
  <test_depend>python3-pydocstyle</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
