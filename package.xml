<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sample_consensus</name>
  <version>0.1.0</version>
  <description>
    Consensus of double-integrator agents under nonuniform sampling and changing balanced
    topology: certified gain design, a reference simulator, and rclpy agent and supervisor nodes.
  </description>
  <maintainer email="maintainers@users.noreply.sampleconsensus.example">sample_consensus maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- every import of the package and its launch file (test/test_package_xml.py checks) -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-cvxpy-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-threadpoolctl-pip</exec_depend>
  <!-- mcap and mcap-ros2-support (imported as mcap, mcap_ros2) have no rosdep key that we could
       find; install them from requirements/ (pinned per Python version) -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>iproute2</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
