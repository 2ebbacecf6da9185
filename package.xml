<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>loadshare_ros</name>
  <version>0.1.0</version>
  <description>
    Grasp planning for load sharing in human-robot collaborative lifting of unknown objects:
    perception of the object and the human's grasp from a depth camera, candidate surface grasps,
    a load-sharing QP ranking, and IK-checked execution on a 7-DOF arm.
  </description>
  <maintainer email="maintainers@loadshare.invalid">loadshare_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Every module loadshare_ros/ imports, by its rosdep key (test/unit/test_package.py checks
       the list against the imports). The "-pip" keys name PyPI packages in rosdistro's
       python.yaml; requirements.txt pins the tested versions of all of them. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- in the wheel-based venv generated from msg/tf2_msgs by scripts/setup_env.sh -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>coal</exec_depend>
  <exec_depend>example-robot-data</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>
  <!-- rosbags reads and writes the bags; its zstd and lz4 backends come with it -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <!-- the scene simulator (loadshare_ros/sim, make_scene_bag) and the benchmarks -->
  <test_depend>python3-open3d-pip</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-psutil</test_depend>
  <test_depend>ament_index_python</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
