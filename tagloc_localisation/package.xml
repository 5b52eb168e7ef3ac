<?xml version="1.0"?>
<package format="3">
  <name>tagloc_localisation</name>
  <version>0.1.0</version>
  <description>
    tagloc localisation: the ROS-free core shared by every tagloc package (AprilTag detector wrapper, tag pose,
    SE(3) helpers, the tag map and its YAML file, the paper's algebra) and the localisation nodelet.
  </description>
  <maintainer email="tagloc@example.com">tagloc maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>

  <depend>roscpp</depend>
  <depend>nodelet</depend>
  <depend>pluginlib</depend>
  <depend>tf2</depend>
  <depend>tf2_ros</depend>
  <depend>tf2_eigen</depend>
  <depend>tf2_geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>std_srvs</depend>
  <depend>visualization_msgs</depend>
  <depend>cv_bridge</depend>
  <depend>image_transport</depend>
  <depend>diagnostic_updater</depend>
  <depend>tagloc_msgs</depend>

  <depend>eigen</depend>
  <depend>libopencv-dev</depend>
  <depend>apriltag</depend>
  <depend>yaml-cpp</depend>
  <depend>libceres-dev</depend>

  <exec_depend>rosbag</exec_depend>

  <test_depend>rostest</test_depend>
  <test_depend>rosunit</test_depend>
  <test_depend>rospy</test_depend>

  <export>
    <nodelet plugin="${prefix}/nodelet_plugins.xml"/>
  </export>
</package>
