<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>emp_ros</name>
  <version>0.1.0</version>
  <description>
    Elastic Motion Policy (EMP): one-shot SE(3) LPV-DS learning and real-time morphing, with
    ROS 2 nodes (policy, passive DS impedance controller, PyBullet simulator), a small graph
    launcher and rosbag2 MCAP record/play tools.
  </description>
  <maintainer email="emp-maintainers@example.com">EMP maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- ROS packages imported by emp_ros/, sim/, emp_perception/ (tests/test_package.py checks) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- optional: /tf and /tf_static are published when it is installed -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- Python dependencies, by their rosdep keys (rosdistro rosdep/python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- From pip, no rosdep key in rosdistro's python.yaml: cvxpy clarabel osqp rosbags
       example-robot-data (its ROS package, if installed, also provides the URDF);
       see docs/ros2_workspace.md. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
