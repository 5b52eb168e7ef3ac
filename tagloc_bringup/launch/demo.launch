<?xml version="1.0"?>
<!-- tagloc demo: the whole pipeline on a bundled synthetic scene, no camera needed. In one ROS graph (sim time from
     the bags): registration of every tag pair by tagloc_operator while the registration bag plays, save_map, then
     localisation with that map while the localisation bag plays. tagloc_demo.py runs the phases and records the
     results in out_dir; the launch ends when it is done. `make demo` makes the bags, runs this and prints the tables.
       roslaunch tagloc_bringup demo.launch fixtures:=<folder with <scene>_registration.bag ...> scene:=lab -->
<launch>
  <arg name="camera_ns" default="/camera"/>
  <arg name="image" default="image_raw"/>
  <arg name="tag_family" default="tag36h11"/>
  <arg name="tag_size" default="0.224"/>
  <arg name="world_frame" default="map"/>
  <arg name="base_frame" default="base_link"/>
  <arg name="camera_frame" default="camera_optical_frame"/>
  <arg name="camera_mount" default="0 0 0 -1.5708 0 -1.5708"/>
  <arg name="reference_tag" default="0"/>
  <arg name="rviz" default="false"/>
  <arg name="imu" default="" doc="sensor_msgs/Imu topic of the vehicle (attitude in a gravity-aligned frame, arbitrary yaw); empty = not used"/>
  <arg name="pressure" default="" doc="sensor_msgs/FluidPressure topic (Pa) of a depth sensor at base_frame's origin; empty = not used"/>
  <arg name="imu_frame" default="imu_link" doc="the Imu messages' header frame_id (child of the imu_mount static tf)"/>
  <arg name="imu_mount" default="0 0 0 0 0 0" doc="x y z yaw pitch roll of imu_frame in base_frame (static tf, published when imu is set)"/>
  <!-- beyond the common args -->
  <arg name="scene" default="lab" doc="bundled scene name: lab, tank, netpen_frame"/>
  <arg name="fixtures" default="$(find tagloc_bringup)/../build/tagloc_demo/$(arg scene)"
       doc="folder holding the scene's bags (tagloc_make_bags --out; make demo writes them there)"/>
  <arg name="out_dir" default="$(arg fixtures)/demo_$(arg scene)" doc="where the map and the results go"/>
  <arg name="map_path" default="$(arg out_dir)/tagloc_map.yaml"/>
  <arg name="rate" default="1.0" doc="bag play rate"/>
  <arg name="estimator" default="fused"/>
  <arg name="output" default="log"/>
  <arg name="water_density" default="1025.0" doc="kg/m^3 of the scene's water (pressure to depth; 1000 fresh, 1025 sea)"/>

  <param name="/use_sim_time" value="true"/>

  <!-- one process: tagloc_manager with both nodelets loaded in it and the mounts published as static tf -->
  <node pkg="tagloc_localisation" type="tagloc_manager" name="tagloc_manager" output="$(arg output)"
        args="$(eval '--load tagloc_registration tagloc_registration/RegistrationNodelet --load tagloc_localisation tagloc_localisation/LocalisationNodelet --static-tf ' + arg('camera_mount') + ' ' + arg('base_frame') + ' ' + arg('camera_frame') + ((' --static-tf ' + arg('imu_mount') + ' ' + arg('base_frame') + ' ' + arg('imu_frame')) if arg('imu') != '' else ''))">
    <remap from="camera/image_raw" to="$(arg camera_ns)/$(arg image)"/>
    <remap from="camera/camera_info" to="$(arg camera_ns)/camera_info"/>
    <remap from="image" to="$(arg camera_ns)/$(arg image)"/>
    <remap from="camera_info" to="$(arg camera_ns)/camera_info"/>
  </node>

  <group ns="tagloc_registration">
    <rosparam command="load" file="$(find tagloc_registration)/config/registration.yaml"/>
    <param name="tag_family" value="$(arg tag_family)"/>
    <param name="tag_size" value="$(arg tag_size)"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="world_frame" value="$(arg world_frame)"/>
    <param name="base_frame" value="$(arg base_frame)"/>
    <param name="camera_frame" value="$(arg camera_frame)"/>
    <param name="reference_tag" value="$(arg reference_tag)"/>
    <param if="$(eval arg('imu') != '')" name="imu_topic" type="str" value="$(arg imu)"/>
    <param if="$(eval arg('pressure') != '')" name="pressure_topic" type="str" value="$(arg pressure)"/>
    <param name="water_density" value="$(arg water_density)"/>
  </group>

  <group ns="tagloc_localisation">
    <rosparam command="load" file="$(find tagloc_localisation)/config/localisation.yaml"/>
    <param name="tag_family" value="$(arg tag_family)"/>
    <param name="tag_size" value="$(arg tag_size)"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="world_frame" value="$(arg world_frame)"/>
    <param name="base_frame" value="$(arg base_frame)"/>
    <param name="camera_frame" value="$(arg camera_frame)"/>
    <param name="reference_tag" value="$(arg reference_tag)"/>
    <param name="estimator" value="$(arg estimator)"/>
    <param if="$(eval arg('imu') != '')" name="imu_topic" type="str" value="$(arg imu)"/>
    <param if="$(eval arg('pressure') != '')" name="pressure_topic" type="str" value="$(arg pressure)"/>
    <param name="water_density" value="$(arg water_density)"/>
  </group>

  <node pkg="tagloc_bringup" type="tagloc_demo.py" name="tagloc_demo" required="true" output="screen">
    <param name="registration_bag" value="$(arg fixtures)/$(arg scene)_registration.bag"/>
    <param name="localisation_bag" value="$(arg fixtures)/$(arg scene)_localisation.bag"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="out_dir" value="$(arg out_dir)"/>
    <param name="rate" value="$(arg rate)"/>
  </node>

  <!-- rviz: the camera image with the detections drawn, the ground-truth path, and the scene frame (z up) -->
  <node if="$(arg rviz)" pkg="tagloc_bringup" type="tagloc_overlay.py" name="tagloc_overlay">
    <remap from="image" to="$(arg camera_ns)/$(arg image)"/>
    <remap from="detections" to="/tagloc_localisation/detections"/>
    <param name="scene_file" value="$(arg fixtures)/$(arg scene)_scene.yaml"/>
    <param name="world_frame" value="$(arg world_frame)"/>
  </node>
  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="tagloc_rviz" args="-d $(find tagloc_bringup)/rviz/demo.rviz"/>
</launch>
