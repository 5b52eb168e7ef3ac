<!-- make bench: end-to-end latency of the localisation nodelet (image in -> ~pose out, wall clock) and the nodelet
     manager's CPU per image, with a bag played at its own rate (the 60 FPS lab bag of scripts/bench.sh; with imu:=,
     its simulated IMU at 100 Hz, and pressure:=, its pressure sensor, as a vehicle's: the attitude prior and
     ~odometry). The probe ends the launch when the bag is over. -->
<launch>
  <arg name="bag"/>
  <arg name="map_path"/>
  <arg name="tracking" default="true"/>
  <arg name="nthreads" default="1"/>
  <arg name="out" default=""/>
  <arg name="imu" default=""/>
  <arg name="pressure" default=""/>
  <param name="use_sim_time" value="true"/>
  <node pkg="tf2_ros" type="static_transform_publisher" name="camera_mount"
        args="0 0 0 -1.5708 0 -1.5708 base_link camera_optical_frame"/>
  <node if="$(eval arg('imu') != '')" pkg="tf2_ros" type="static_transform_publisher" name="imu_mount"
        args="0 0 0 0 0 0 base_link imu_link"/>  <!-- lab.yaml's imu.mount -->
  <node pkg="nodelet" type="nodelet" name="tagloc_manager" args="manager"/>
  <node pkg="nodelet" type="nodelet" name="tagloc_localisation"
        args="load tagloc_localisation/LocalisationNodelet tagloc_manager">
    <rosparam command="load" file="$(find tagloc_localisation)/config/localisation.yaml"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="tracking" value="$(arg tracking)"/>
    <param name="nthreads" value="$(arg nthreads)"/>
    <param name="queue_size" value="1"/>
    <param name="imu_topic" value="$(arg imu)"/>
    <param name="pressure_topic" value="$(arg pressure)"/>
    <remap from="image" to="/camera/image_raw"/>
  </node>
  <node pkg="tagloc_bringup" type="tagloc_bench_latency" name="latency_probe" required="true" output="screen">
    <param name="out" value="$(arg out)"/>
    <param name="label" value="tracking=$(arg tracking) nthreads=$(arg nthreads) imu=$(arg imu)"/>
    <param name="cpu_of" value="/tagloc_manager"/>
    <remap from="image" to="/camera/image_raw"/>
    <remap from="pose" to="/tagloc_localisation/pose"/>
  </node>
  <node pkg="rosbag" type="play" name="bag" args="--clock -d 3 $(arg bag)"/>
</launch>
