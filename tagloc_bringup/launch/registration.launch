<?xml version="1.0"?>
<!-- tagloc registration: register tag pairs with
       rosservice call /tagloc_registration/register_pair "{parent_id: 0, child_id: 1, min_frames: 0, timeout: 0}"
     watch them in rviz, then save the map with
       rosservice call /tagloc_registration/save_map "{path: ''}"
     Starts the nodelet manager tagloc_manager with the nodelet tagloc_registration loaded in it and the camera mount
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
  <arg name="reference_tag" default="0"/>
  <arg name="rviz" default="true"/>
  <arg name="imu" default="" doc="sensor_msgs/Imu topic of the vehicle (attitude in a gravity-aligned frame, arbitrary yaw); empty = not used"/>
  <arg name="pressure" default="" doc="sensor_msgs/FluidPressure topic (Pa) of a depth sensor at base_frame's origin; empty = not used"/>
  <arg name="imu_frame" default="imu_link" doc="the Imu messages' header frame_id (child of the imu_mount static tf)"/>
  <arg name="imu_mount" default="0 0 0 0 0 0" doc="x y z yaw pitch roll of imu_frame in base_frame (static tf, published when imu is set)"/>
  <!-- beyond the common args -->
  <arg name="standalone" default="false" doc="run the nodelet in its own process instead of tagloc_manager"/>
  <arg name="config" default="$(find tagloc_registration)/config/registration.yaml" doc="parameter file"/>
  <arg name="output" default="screen"/>
  <arg name="rviz_config" default="$(find tagloc_bringup)/rviz/registration.rviz"/>

  <!-- The manager (tagloc_manager: a nodelet manager that loads the nodelet in its own process and publishes the
       camera mount, and with imu the IMU mount, as static tf; one process instead of three) -->
  <node unless="$(arg standalone)" pkg="tagloc_localisation" type="tagloc_manager" name="tagloc_manager"
        output="$(arg output)"
        args="$(eval '--load tagloc_registration tagloc_registration/RegistrationNodelet --static-tf ' + arg('camera_mount') + ' ' + arg('base_frame') + ' ' + arg('camera_frame') + ((' --static-tf ' + arg('imu_mount') + ' ' + arg('base_frame') + ' ' + arg('imu_frame')) if arg('imu') != '' else ''))">
    <remap from="camera/image_raw" to="$(arg camera_ns)/$(arg image)"/>
    <remap from="camera/camera_info" to="$(arg camera_ns)/camera_info"/>
  </node>

  <!-- standalone: the nodelet alone in its own process and the mounts from static_transform_publisher -->
  <group if="$(arg standalone)">
    <node pkg="tf2_ros" type="static_transform_publisher" name="tagloc_camera_mount"
          args="$(arg camera_mount) $(arg base_frame) $(arg camera_frame)"/>
    <node if="$(eval arg('imu') != '')" pkg="tf2_ros" type="static_transform_publisher" name="tagloc_imu_mount"
          args="$(arg imu_mount) $(arg base_frame) $(arg imu_frame)"/>
    <node pkg="nodelet" type="nodelet" name="tagloc_registration" output="$(arg output)"
          args="standalone tagloc_registration/RegistrationNodelet">
      <remap from="camera/image_raw" to="$(arg camera_ns)/$(arg image)"/>
      <remap from="camera/camera_info" to="$(arg camera_ns)/camera_info"/>
    </node>
  </group>

  <!-- the nodelet's parameters (its private namespace /tagloc_registration, in the manager or standalone) -->
  <group ns="tagloc_registration">
    <rosparam command="load" file="$(arg config)"/>
    <param name="tag_family" value="$(arg tag_family)"/>
    <param name="tag_size" value="$(arg tag_size)"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="world_frame" value="$(arg world_frame)"/>
    <param name="base_frame" value="$(arg base_frame)"/>
    <param name="camera_frame" value="$(arg camera_frame)"/>
    <param name="reference_tag" value="$(arg reference_tag)"/>
    <param if="$(eval arg('imu') != '')" name="imu_topic" type="str" value="$(arg imu)"/>
    <param if="$(eval arg('pressure') != '')" name="pressure_topic" type="str" value="$(arg pressure)"/>
  </group>

  <!-- the camera image with the detections drawn, for rviz's Camera panel -->
  <node if="$(arg rviz)" pkg="tagloc_bringup" type="tagloc_overlay.py" name="tagloc_overlay">
    <remap from="image" to="$(arg camera_ns)/$(arg image)"/>
    <remap from="detections" to="/tagloc_registration/detections"/>
  </node>
  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="tagloc_rviz" args="-d $(arg rviz_config)"/>
</launch>
