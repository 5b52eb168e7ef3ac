#!/usr/bin/env bash
# Screenshots of tagloc's rviz configs on the synthetic lab scene, under Xvfb (software GL), into docs/images/.
#   tagloc_bringup/scripts/screenshots.sh [FIXTURES_DIR] [OUT_DIR]
# FIXTURES_DIR holds lab_registration.bag, lab_localisation.bag, lab_truth_map.yaml, lab_scene.yaml
# (default build/tagloc_fixtures, made by `catkin_make tagloc_fixtures`). The views are shown in the scene's frame
# (z up) through the static tf scene -> map of the overlay node; otherwise the configs are the shipped ones.
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
here=$(cd "$(dirname "$0")/.." && pwd)
root=$(cd "$here/.." && pwd)
fix=${1:-$root/build/tagloc_fixtures}
out=${2:-$root/docs/images}
mkdir -p "$out"
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
export ROS_MASTER_URI=http://localhost:${TAGLOC_SHOT_PORT:-11451}
export ROS_HOME="$work/ros"
export LIBGL_ALWAYS_SOFTWARE=1

shot() {  # shot NAME LAUNCH BAG SECONDS [launch args...]
  local name=$1 launch=$2 bag=$3 secs=$4
  shift 4
  # The scene frame is z up with the room's south-west floor corner at the origin: look from the south, above.
  sed -e 's/Fixed Frame: map/Fixed Frame: scene/' -e 's/^      Distance: .*/      Distance: 11.5/' -e 's/Pitch: .*/Pitch: 0.95/' \
      -e 's/Yaw: .*/Yaw: 4.45/' -e 's/Focal Point: .*/Focal Point: {X: 2.9, Y: 4.0, Z: 0.3}/' \
      -e '0,/Offset: {X: 0, Y: 0, Z: 0}/s//Offset: {X: 2.9, Y: 4.3, Z: 0}/' \
      "$here/rviz/$name.rviz" > "$work/$name.rviz"
  xvfb-run -a -s "-screen 0 1500x900x24" bash -c "
    roscore -p ${ROS_MASTER_URI##*:} > '$work/roscore.log' 2>&1 &
    sleep 3
    rosparam set /use_sim_time true
    roslaunch tagloc_bringup $launch rviz:=true rviz_config:='$work/$name.rviz' output:=log $* > '$work/$name.log' 2>&1 &
    # The launch's own tagloc_overlay draws the image; this one only broadcasts scene -> map.
    rosrun tagloc_bringup tagloc_overlay.py __name:=tagloc_scene_frame _scene_file:='$fix/lab_scene.yaml' \
      > '$work/overlay.log' 2>&1 &
    sleep 8
    if [ $name = registration ]; then rosrun tagloc_bringup tagloc_operator.py _idle_save:=0 > '$work/op.log' 2>&1 & fi
    rosbag play --clock -q '$bag' -u $secs > '$work/play.log' 2>&1
    sleep 2
    import -window root '$out/rviz_$name.png'
    rosnode kill -a > /dev/null 2>&1 || true
    kill %1 2>/dev/null || true
  " || true
  echo "wrote $out/rviz_$name.png"
}

shot registration registration.launch "$fix/lab_registration.bag" 29
shot localisation localisation.launch "$fix/lab_localisation.bag" 20 map_path:="$fix/lab_truth_map.yaml"
