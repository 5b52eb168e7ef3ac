<?xml version="1.0"?>
<package format="3">
  <name>tagloc_bringup</name>
  <version>0.1.0</version>
  <description>tagloc bringup: launch files, rviz configs, the synthetic scenes and the demo.</description>
  <maintainer email="tagloc@example.com">tagloc maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>
  <depend>tagloc_localisation</depend>
  <depend>tagloc_msgs</depend>
  <exec_depend>tagloc_registration</exec_depend>
  <test_depend>rostest</test_depend>
</package>
