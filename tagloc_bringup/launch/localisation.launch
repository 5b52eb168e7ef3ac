<?xml version="1.0"?>
<!-- tagloc localisation: loads the map written by registration, broadcasts every tag as static tf and publishes the
     vehicle pose (/tagloc_localisation/pose, tf world_frame -> base_frame, ~path, ~detections) for every image.
     Starts the nodelet manager tagloc_manager with the nodelet tagloc_localisation loaded in it and the camera mount
     published as static tf, all in one process (or, with standalone:=true, the nodelet alone in its own process and
     the mount from static_transform_publisher) and, with rviz:=true, rviz. -->
<launch>
  <arg name="camera_ns" default="/camera"/>
  <arg name="image" default="image_raw"/>
  <arg name="tag_family" default="tag36h11"/>
  <arg name="tag_size" default="0.224"/>
  <arg name="map_path" default="$(env HOME)/.ros/tagloc_map.yaml"/>
  <arg name="world_frame" default="map"/>
  <arg name="base_frame" default="base_link"/>
  <arg name="camera_frame" default="camera_optical_frame"/>
  <arg name="camera_mount" default="0 0 0 -1.5708 0 -1.5708"/>
  <arg name="reference_tag" default="0" doc="accepted for symmetry with registration.launch; unused here (the map fixes the world frame)"/>
  <arg name="rviz" default="true"/>
  <arg name="imu" default="" doc="sensor_msgs/Imu topic of the vehicle (attitude in a gravity-aligned frame, arbitrary yaw); empty = not used"/>
  <arg name="pressure" default="" doc="sensor_msgs/FluidPressure topic (Pa) of a depth sensor (its position: the tf base_frame to its frame_id); empty = not used"/>
  <arg name="imu_frame" default="imu_link" doc="the Imu messages' header frame_id (child of the imu_mount static tf)"/>
  <arg name="imu_mount" default="0 0 0 0 0 0" doc="x y z yaw pitch roll of imu_frame in base_frame (static tf, published when imu is set)"/>
  <!-- beyond the common args -->
  <arg name="estimator" default="fused" doc="fused (all visible map tags) or best_tag (paper Eq. 6)"/>
  <arg name="odom_frame" default="" doc="set to publish world_frame -> odom_frame (REP-105) instead of -> base_frame"/>
  <arg name="publish_tf" default="true"/>
  <arg name="standalone" default="false" doc="run the nodelet in its own process instead of tagloc_manager"/>
  <arg name="config" default="$(find tagloc_localisation)/config/localisation.yaml" doc="parameter file"/>
  <arg name="output" default="screen"/>
  <arg name="rviz_config" default="$(find tagloc_bringup)/rviz/localisation.rviz"/>

  <!-- The manager (tagloc_manager: a nodelet manager that loads the nodelet in its own process and publishes the
       camera mount, and with imu the IMU mount, as static tf; one process instead of three) -->
  <node unless="$(arg standalone)" pkg="tagloc_localisation" type="tagloc_manager" name="tagloc_manager"
        output="$(arg output)"
        args="$(eval '--load tagloc_localisation tagloc_localisation/LocalisationNodelet --static-tf ' + arg('camera_mount') + ' ' + arg('base_frame') + ' ' + arg('camera_frame') + ((' --static-tf ' + arg('imu_mount') + ' ' + arg('base_frame') + ' ' + arg('imu_frame')) if arg('imu') != '' else ''))">
    <remap from="image" to="$(arg camera_ns)/$(arg image)"/>
    <remap from="camera_info" to="$(arg camera_ns)/camera_info"/>
  </node>

  <!-- standalone: the nodelet alone in its own process and the mounts from static_transform_publisher -->
  <group if="$(arg standalone)">
    <node pkg="tf2_ros" type="static_transform_publisher" name="tagloc_camera_mount"
          args="$(arg camera_mount) $(arg base_frame) $(arg camera_frame)"/>
    <node if="$(eval arg('imu') != '')" pkg="tf2_ros" type="static_transform_publisher" name="tagloc_imu_mount"
          args="$(arg imu_mount) $(arg base_frame) $(arg imu_frame)"/>
    <node pkg="nodelet" type="nodelet" name="tagloc_localisation" output="$(arg output)"
          args="standalone tagloc_localisation/LocalisationNodelet">
      <remap from="image" to="$(arg camera_ns)/$(arg image)"/>
      <remap from="camera_info" to="$(arg camera_ns)/camera_info"/>
    </node>
  </group>

  <!-- the nodelet's parameters (its private namespace /tagloc_localisation, in the manager or standalone) -->
  <group ns="tagloc_localisation">
    <rosparam command="load" file="$(arg config)"/>
    <param name="tag_family" value="$(arg tag_family)"/>
    <param name="tag_size" value="$(arg tag_size)"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="world_frame" value="$(arg world_frame)"/>
    <param name="base_frame" value="$(arg base_frame)"/>
    <param name="camera_frame" value="$(arg camera_frame)"/>
    <param name="estimator" value="$(arg estimator)"/>
    <param name="odom_frame" value="$(arg odom_frame)"/>
    <param name="publish_tf" value="$(arg publish_tf)"/>
    <param if="$(eval arg('imu') != '')" name="imu_topic" type="str" value="$(arg imu)"/>
    <param if="$(eval arg('pressure') != '')" name="pressure_topic" type="str" value="$(arg pressure)"/>
  </group>

  <!-- the camera image with the detections drawn, for rviz's Camera panel -->
  <node if="$(arg rviz)" pkg="tagloc_bringup" type="tagloc_overlay.py" name="tagloc_overlay">
    <remap from="image" to="$(arg camera_ns)/$(arg image)"/>
    <remap from="detections" to="/tagloc_localisation/detections"/>
  </node>
  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="tagloc_rviz" args="-d $(arg rviz_config)"/>
</launch>
