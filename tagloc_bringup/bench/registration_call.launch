<!-- make bench: one ~register_pair call on the lab registration bag, timed (bench/registration_call.py). -->
<launch>
  <arg name="fixtures"/>
  <arg name="out" default=""/>
  <param name="use_sim_time" value="true"/>
  <node pkg="tf2_ros" type="static_transform_publisher" name="camera_mount"
        args="0 0 0 -1.5708 0 -1.5708 base_link camera_optical_frame"/>
  <node pkg="nodelet" type="nodelet" name="tagloc_manager" args="manager"/>
  <node pkg="nodelet" type="nodelet" name="tagloc_registration"
        args="load tagloc_registration/RegistrationNodelet tagloc_manager">
    <rosparam command="load" file="$(find tagloc_registration)/config/registration.yaml"/>
    <param name="map_path" value="/tmp/tagloc_bench_registration_map.yaml"/>
  </node>
  <node pkg="tagloc_bringup" type="registration_call.py" name="registration_call" required="true" output="screen">
    <param name="out" value="$(arg out)"/>
  </node>
  <node pkg="rosbag" type="play" name="bag" args="--clock -d 3 $(arg fixtures)/lab_registration.bag"/>
</launch>
