#!/usr/bin/env bash
# make demo: the whole tagloc pipeline on a bundled synthetic scene, unattended.
#   tagloc_bringup/scripts/demo.sh [SCENE] [extra roslaunch args, e.g. rviz:=true]
#   TAGLOC_DEMO_IMU=1 (make demo IMU=1): with the bags' simulated IMU (/imu/data, the scene's mount) and pressure
#   sensor (/pressure) in registration and localisation: the map gets gravity, ~pose and ~odometry use them.
# Renders the scene's bags, runs demo.launch (registration with an operator script, save_map, localisation with
# that map), then prints the paper's Table 3, the per-tag errors, the trajectory error and writes plots.
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
here=$(cd "$(dirname "$0")/.." && pwd)
root=$(cd "$here/.." && pwd)
scene=${1:-lab}
shift || true
scene_file="$here/scenes/$scene.yaml"
[ -f "$scene_file" ] || { echo "demo: no scene '$scene' (have: $(cd "$here/scenes" && ls *.yaml | sed 's/.yaml//' | tr '\n' ' '))" >&2; exit 2; }
out="$root/build/tagloc_demo/$scene"
mkdir -p "$out"
# A private ROS master so that the demo does not disturb (or get disturbed by) a running one.
export ROS_MASTER_URI=http://localhost:${TAGLOC_DEMO_PORT:-11411}
export ROS_HOME="$out/ros_home"

echo "== tagloc demo: scene '$scene' =="
echo "-- 1/3 rendering the synthetic bags into $out"
start=$(date +%s)
rosrun tagloc_bringup tagloc_make_bags --scene "$scene_file" --out "$out"
echo "   done in $(( $(date +%s) - start )) s"

echo "-- 2/3 registration, then localisation (roslaunch tagloc_bringup demo.launch)"
rm -f "$out/demo_$scene/tagloc_map.yaml"
# The scene's tag family, size, reference tag and camera mount, as a user would pass them for their own setup.
scene_args=$(/usr/bin/python3 - "$scene_file" <<'PY'
import sys, yaml
s = yaml.safe_load(open(sys.argv[1]))
mount = " ".join(str(v) for v in s.get("camera_mount", [0, 0, 0, -1.5708, 0, -1.5708]))
print("tag_family:=%s tag_size:=%s reference_tag:=%s" % (s.get("family", "tag36h11"), s["tag_size"],
                                                          s.get("reference_tag", 0)))
print("camera_mount:=%s" % mount)
imu = " ".join(str(v) for v in (s.get("imu") or {}).get("mount", [0, 0, 0, 0, 0, 0]))
print("imu_mount:=%s" % imu)
print("water_density:=%s" % float((s.get("water") or {}).get("density", 1025.0)))
PY
)
mapfile -t scene_lines <<< "$scene_args"
read -r -a scene_argv <<< "${scene_lines[0]}"
imu_args=()
if [ -n "${TAGLOC_DEMO_IMU:-}" ] && [ "${TAGLOC_DEMO_IMU}" != 0 ]; then
  imu_args=(imu:=/imu/data pressure:=/pressure "${scene_lines[2]}" "${scene_lines[3]}")
fi
echo "   ${scene_lines[0]} ${scene_lines[1]} ${imu_args[*]}"
roslaunch -p "${ROS_MASTER_URI##*:}" tagloc_bringup demo.launch fixtures:="$out" scene:="$scene" "${scene_argv[@]}" \
  "${scene_lines[1]}" "${imu_args[@]}" "$@" 2>&1 \
  | grep --line-buffered -E "phase|register_pair|save_map|reload_map|localisation:|registration:|FATAL|ERROR" || true
[ -f "$out/demo_$scene/tagloc_map.yaml" ] || { echo "demo: no map was saved; see $ROS_HOME/log" >&2; exit 1; }
[ -f "$out/demo_$scene/trajectory.csv" ] || { echo "demo: localisation recorded nothing; see $ROS_HOME/log" >&2; exit 1; }

echo "-- 3/3 results against the ground truth"
/usr/bin/python3 "$here/scripts/tagloc_evaluate.py" --map "$out/demo_$scene/tagloc_map.yaml" \
  --truth "$out/${scene}_truth_map.yaml" --scene "$out/${scene}_scene.yaml" \
  --trajectory "$out/demo_$scene/trajectory.csv" --plots "$out/demo_$scene/plots"
echo
echo "map:     $out/demo_$scene/tagloc_map.yaml"
echo "results: $out/demo_$scene/ (registration.csv, trajectory.csv)"
echo "plots:   $out/demo_$scene/plots/ (top_view.png, error_over_time.png)"
