<!-- Shared by the localisation rostests: a synthetic localisation bag (default the lab's) played with clock into
     tagloc_manager / tagloc_localisation, with the camera mount static tf. -->
<launch>
  <arg name="fixtures"/>
  <arg name="bag" default="$(arg fixtures)/lab_localisation.bag"/>
  <arg name="estimator" default="fused"/>
  <arg name="map_path" default="$(arg fixtures)/lab_truth_map.yaml"/>
  <arg name="bag_rate" default="1.0"/>
  <arg name="quad_decimate" default="2.0"/>
  <arg name="tracking" default="true"/>
  <!-- 0: the corner-noise model of the nodelet's default (its covariance is what the tests check) -->
  <arg name="corner_sigma" default="0.0"/>
  <!-- the bag's simulated IMU (e.g. /imu/data) as the attitude prior; the mount as the scene's imu.mount -->
  <arg name="imu" default=""/>
  <arg name="imu_mount" default="0 0 0 0 0 0"/>
  <param name="use_sim_time" value="true"/>

  <node pkg="tf2_ros" type="static_transform_publisher" name="camera_mount"
        args="0 0 0 -1.5708 0 -1.5708 base_link camera_optical_frame"/>
  <node if="$(eval arg('imu') != '')" pkg="tf2_ros" type="static_transform_publisher" name="imu_mount"
        args="$(arg imu_mount) base_link imu_link"/>
  <node pkg="nodelet" type="nodelet" name="tagloc_manager" args="manager" output="screen"/>
  <node pkg="nodelet" type="nodelet" name="tagloc_localisation" output="screen"
        args="load tagloc_localisation/LocalisationNodelet tagloc_manager">
    <rosparam command="load" file="$(find tagloc_localisation)/config/localisation.yaml"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="estimator" value="$(arg estimator)"/>
    <param name="quad_decimate" value="$(arg quad_decimate)"/>
    <param name="tracking" value="$(arg tracking)"/>
    <param name="corner_sigma" value="$(arg corner_sigma)"/>
    <param name="imu_topic" value="$(arg imu)"/>
    <param name="world_frame" value="map"/>
    <param name="base_frame" value="base_link"/>
    <param name="camera_frame" value="camera_optical_frame"/>
    <!-- never drop a frame in the test, however slow the machine: the bags are 10 Hz and 340-2000 frames -->
    <param name="queue_size" value="3000"/>
    <remap from="image" to="/camera/image_raw"/>
  </node>
  <!-- -d: the nodelet subscribes before the first image; -k: stays up at the end so the checker reads its last poses -->
  <node pkg="rosbag" type="play" name="bag" required="true"
        args="--clock -d 3 -k -r $(arg bag_rate) $(arg bag)"/>
</launch>
