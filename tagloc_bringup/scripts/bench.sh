#!/bin/bash
# make bench: the benchmarks of docs/PERFORMANCE.md (reports only; nothing is asserted). Run from the repository root
# after `make build` and `catkin_make tagloc_bench` (the Makefile's bench target does both).
#   tagloc_bringup/scripts/bench.sh [--quick]
# Prints: the CPU; per-frame costs on rendered 1280x720 frames with 1, 3 and 6 tags (plain full-frame path and tracking
# path, 1 and 2 threads, again with 1 alone if the 2-thread rows crash); a 587-tag map against a 10-tag one; the
# 587-tag map's load time; the renderer's frames/s (every scene and sequence);
# the nodelet's end-to-end latency with a 60 FPS lab bag; over ROS, what the vehicle pays: localisation.launch fed by
# a separate process at 30 and 60 Hz with 1, 3 and 6 tags (CPU of the launch's process tree from /proc, idle CPU,
# latency, frames without a pose; tagloc_bench_ros) and how soon far tags are found; one registration call's duration.
set -u
export PATH=/usr/bin:/bin:$PATH
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
set +u; source "$ROOT/devel/setup.bash"; set -u
BIN=$ROOT/devel/lib/tagloc_bringup
OUT=$ROOT/build/tagloc_bench
FRAMES=40; REPEAT=3; SECONDS_60=6; ROS_SECONDS=10; IDLE_SECONDS=10
[ "${1:-}" = "--quick" ] && { FRAMES=20; REPEAT=2; SECONDS_60=3; ROS_SECONDS=4; IDLE_SECONDS=4; }
mkdir -p "$OUT"
export ROS_MASTER_URI=http://localhost:${TAGLOC_BENCH_PORT:-11871}
export ROS_LOG_DIR=$OUT/ros_log

echo "== tagloc benchmark $(date -u +%FT%TZ), commit $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null)"
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(nproc) cores; load: $(cut -d' ' -f1-3 /proc/loadavg)"
echo
echo "== per-frame work on rendered 1280x720 frames ($BIN/tagloc_bench_localisation --frames $FRAMES --repeat $REPEAT)"
"$BIN/tagloc_bench_localisation" --frames "$FRAMES" --repeat "$REPEAT" --map-out "$OUT/map587.yaml"
status=$?
if [ "$status" -ge 128 ]; then
  # killed by a signal: libapriltag 3.3.0's worker pool can crash with more than one thread (nthreads > 1 in the
  # nodelets' docs); the rows with 1 thread and the later sections again, without the 2-thread rows
  echo "tagloc_bench_localisation died of signal $((status - 128)) (its 2-thread rows use libapriltag's worker pool);"
  echo "again with 1 thread only:"
  "$BIN/tagloc_bench_localisation" --frames "$FRAMES" --repeat "$REPEAT" --map-out "$OUT/map587.yaml" --threads 1
fi
echo
echo "== renderer, every bundled scene and sequence with motion blur, one thread (tagloc_render --scene S --sequence Q --bench 20)"
for scene in lab tank netpen_frame; do
  for sequence in registration localisation; do
    "$BIN/tagloc_render" --scene "$scene" --sequence "$sequence" --bench 20 --out "$OUT/render" 2>&1 | tail -1
  done
done
echo
echo "== end-to-end latency, 60 FPS lab bag (tagloc_make_bags --fps 60 --seconds $SECONDS_60), image in -> ~pose out"
if [ ! -f "$OUT/bag60/lab_localisation.bag" ] || [ "$SECONDS_60" != "$(cat "$OUT/bag60/seconds" 2>/dev/null)" ]; then
  "$BIN/tagloc_make_bags" --scene lab --out "$OUT/bag60" --fps 60 --seconds "$SECONDS_60" --only localisation >/dev/null &&
    echo "$SECONDS_60" > "$OUT/bag60/seconds"
fi
MAP=$ROOT/build/tagloc_fixtures/lab_truth_map.yaml
rm -f "$OUT/latency.txt"
for tracking in false true; do
  timeout 180 roslaunch --screen tagloc_bringup latency.launch bag:="$OUT/bag60/lab_localisation.bag" \
    map_path:="$MAP" tracking:=$tracking out:="$OUT/latency.txt" >"$OUT/latency_$tracking.log" 2>&1
done
# the same with the bag's IMU (100 Hz) and pressure sensor: the attitude prior, ~odometry, ~pose from it
timeout 180 roslaunch --screen tagloc_bringup latency.launch bag:="$OUT/bag60/lab_localisation.bag" \
  map_path:="$MAP" tracking:=true imu:=/imu/data pressure:=/pressure out:="$OUT/latency.txt" \
  >"$OUT/latency_imu.log" 2>&1
cat "$OUT/latency.txt" 2>/dev/null || echo "latency: no result (see $OUT/latency_*.log)"
echo
echo "== over ROS: roslaunch tagloc_bringup localisation.launch rviz:=false, 1280x720 mono8 frames published by"
echo "   tagloc_bench_ros (another process) for $ROS_SECONDS s per row; CPU = the launch's whole process tree (/proc)"
# A master of its own (roscore, not part of the measured tree), then the launch as a user starts it.
roscore -p "${TAGLOC_BENCH_PORT:-11871}" >"$OUT/roscore.log" 2>&1 &
CORE=$!
for _ in $(seq 100); do rosparam list >/dev/null 2>&1 && break; sleep 0.2; done
for mode in rows far; do
  roslaunch tagloc_bringup localisation.launch rviz:=false map_path:="$OUT/bench_ros_map_1.yaml" \
    >"$OUT/ros_launch_$mode.log" 2>&1 &
  LAUNCH=$!
  if [ "$mode" = rows ]; then
    timeout 600 "$BIN/tagloc_bench_ros" --pid "$LAUNCH" --seconds "$ROS_SECONDS" --idle "$IDLE_SECONDS" \
      --map-dir "$OUT" 2>"$OUT/bench_ros.err" || echo "tagloc_bench_ros failed (see $OUT/bench_ros.err)"
  else
    echo
    timeout 300 "$BIN/tagloc_bench_ros" --pid "$LAUNCH" --far --rates 30 --idle 2 --map-dir "$OUT" \
      2>"$OUT/bench_ros_far.err" | grep -v -e '^idle' -e 'wakeups/s$' || echo "tagloc_bench_ros --far failed (see $OUT/bench_ros_far.err)"
  fi
  kill -INT "$LAUNCH"; wait "$LAUNCH" 2>/dev/null
done
kill -INT "$CORE"; wait "$CORE" 2>/dev/null
echo
rm -f "$OUT/registration.txt"
echo "== one registration call (pair 0-1 of the lab registration bag, min_frames 15, frames at 10 Hz)"
timeout 120 roslaunch tagloc_bringup registration_call.launch fixtures:="$ROOT/build/tagloc_fixtures" \
  out:="$OUT/registration.txt" >"$OUT/registration.log" 2>&1
cat "$OUT/registration.txt" 2>/dev/null || echo "registration: no result (see $OUT/registration.log)"
