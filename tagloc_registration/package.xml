<?xml version="1.0"?>
<package format="3">
  <name>tagloc_registration</name>
  <version>0.1.0</version>
  <description>tagloc registration: tag-pair registration by service call, live rviz view and atomic map saving.</description>
  <maintainer email="tagloc@example.com">tagloc maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>
  <depend>tagloc_localisation</depend>
  <depend>tagloc_msgs</depend>
  <depend>roscpp</depend>
  <depend>nodelet</depend>
  <depend>pluginlib</depend>
  <depend>tf2_ros</depend>
  <depend>tf2_eigen</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>visualization_msgs</depend>
  <depend>cv_bridge</depend>
  <depend>image_transport</depend>
  <depend>diagnostic_updater</depend>
  <depend>eigen</depend>
  <depend>libceres-dev</depend>

  <test_depend>rostest</test_depend>
  <test_depend>rosbag</test_depend>
  <test_depend>rospy</test_depend>
  <test_depend>tf2_ros</test_depend>

  <export>
    <nodelet plugin="${prefix}/nodelet_plugins.xml"/>
  </export>
</package>
