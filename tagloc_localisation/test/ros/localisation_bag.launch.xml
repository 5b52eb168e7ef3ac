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
  <!-- the bag's simulated pressure sensor (e.g. /pressure) as the filter's depth; "" = not used -->
  <arg name="pressure" default=""/>
  <!-- kg/m^3: the scene's water (its scene YAML's water.density: lab and netpen_frame 1025, tank 1000) -->
  <arg name="water_density" default="1025.0"/>
  <!-- the bag's image topic (its camera_info is the one beside it) -->
  <arg name="image_topic" default="/camera/image_raw"/>
  <!-- gap_length > 0: a topic_gap_relay leaves out the images (and camera_info) stamped in [first image + gap_start,
       + gap_length] (s): a stretch without any tag; the nodelet subscribes the relay's output -->
  <arg name="gap_start" default="0.0"/>
  <arg name="gap_length" default="0.0"/>
  <!-- >= 0: the IMU / the pressure sensor stops that many seconds after its first message in the bag (relayed) -->
  <arg name="imu_cut" default="-1.0"/>
  <arg name="pressure_cut" default="-1.0"/>
  <param name="use_sim_time" value="true"/>

  <node pkg="tf2_ros" type="static_transform_publisher" name="camera_mount"
        args="0 0 0 -1.5708 0 -1.5708 base_link camera_optical_frame"/>
  <node if="$(eval arg('imu') != '')" pkg="tf2_ros" type="static_transform_publisher" name="imu_mount"
        args="$(arg imu_mount) base_link imu_link"/>
  <node if="$(eval float(arg('gap_length')) > 0)" pkg="tagloc_localisation" type="topic_gap_relay.py"
        name="image_gap_relay" output="screen">
    <param name="topics" value="$(eval arg('image_topic') + ':/tagloc_test/gapped/image_raw '
        + arg('image_topic').rsplit('/', 1)[0] + '/camera_info:/tagloc_test/gapped/camera_info')"/>
    <param name="gap_start" value="$(arg gap_start)"/>
    <param name="gap_length" value="$(arg gap_length)"/>
    <param name="bag" value="$(arg bag)"/>
  </node>
  <node if="$(eval arg('imu') != '' and float(arg('imu_cut')) >= 0)" pkg="tagloc_localisation"
        type="topic_gap_relay.py" name="imu_cut_relay" output="screen">
    <param name="topics" value="$(arg imu):/tagloc_test/cut/imu"/>
    <param name="gap_start" value="$(arg imu_cut)"/>
    <param name="gap_length" value="-1.0"/>
    <param name="bag" value="$(arg bag)"/>
  </node>
  <node if="$(eval arg('pressure') != '' and float(arg('pressure_cut')) >= 0)" pkg="tagloc_localisation"
        type="topic_gap_relay.py" name="pressure_cut_relay" output="screen">
    <param name="topics" value="$(arg pressure):/tagloc_test/cut/pressure"/>
    <param name="gap_start" value="$(arg pressure_cut)"/>
    <param name="gap_length" value="-1.0"/>
    <param name="bag" value="$(arg bag)"/>
  </node>
  <node pkg="nodelet" type="nodelet" name="tagloc_manager" args="manager" output="screen"/>
  <node pkg="nodelet" type="nodelet" name="tagloc_localisation" output="screen"
        args="load tagloc_localisation/LocalisationNodelet tagloc_manager">
    <rosparam command="load" file="$(find tagloc_localisation)/config/localisation.yaml"/>
    <param name="map_path" value="$(arg map_path)"/>
    <param name="estimator" value="$(arg estimator)"/>
    <param name="quad_decimate" value="$(arg quad_decimate)"/>
    <param name="tracking" value="$(arg tracking)"/>
    <param name="corner_sigma" value="$(arg corner_sigma)"/>
    <param name="imu_topic" value="$(eval '/tagloc_test/cut/imu' if arg('imu') != '' and float(arg('imu_cut')) >= 0
                                      else arg('imu'))"/>
    <param name="pressure_topic" value="$(eval '/tagloc_test/cut/pressure' if arg('pressure') != ''
                                           and float(arg('pressure_cut')) >= 0 else arg('pressure'))"/>
    <param name="water_density" value="$(arg water_density)"/>
    <param name="world_frame" value="map"/>
    <param name="base_frame" value="base_link"/>
    <param name="camera_frame" value="camera_optical_frame"/>
    <!-- never drop a frame in the test, however slow the machine: the bags are 10 Hz and 340-2000 frames -->
    <param name="queue_size" value="3000"/>
    <remap from="image" to="$(eval '/tagloc_test/gapped/image_raw' if float(arg('gap_length')) > 0
                               else arg('image_topic'))"/>
  </node>
  <!-- -d: the nodelet subscribes before the first image; -k: stays up at the end so the checker reads its last poses -->
  <node pkg="rosbag" type="play" name="bag" required="true"
        args="--clock -d 3 -k -r $(arg bag_rate) $(arg bag)"/>
</launch>
