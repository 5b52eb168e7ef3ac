<?xml version="1.0"?>
<package format="3">
  <name>tagloc_msgs</name>
  <version>0.1.0</version>
  <description>Messages and services of tagloc: AprilTag detections, pair registration, map saving.</description>
  <maintainer email="tagloc@example.com">tagloc maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>
  <build_depend>message_generation</build_depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>message_runtime</exec_depend>
</package>
