#!/usr/bin/env bash
# make legacy-check: builds the workspace and runs its gtests and rostests in a Debian bullseye root, the Noetic
# generation of ROS 1 (roscpp 1.15, gcc 10, CMake 3.18, OpenCV 4.5, Ceres 1.14, Eigen 3.3, yaml-cpp 0.6, Python 3.9).
#
#   build/legacy/rootfs      the bullseye root (debootstrap + the package list LEGACY_PACKAGES): kept between runs
#   build/legacy/rootfs/tagloc/{src,build,devel}   a copy of the checkout and its build, inside the root
#   build/legacy/logs/       one log per stage (debootstrap, packages, build, test)
#
# Everything runs in a private mount namespace (unshare): the root's /proc, /dev and tmpfs mounts are never seen by
# the host and vanish with the namespace, on success, failure or interrupt alike (the trap unmounts them too). The
# host's build/ and devel/ are not written, apart from build/legacy and build/CATKIN_IGNORE.
#
# Environment: LEGACY_PACKAGES (from the Makefile), JOBS (default nproc), LEGACY_MIRROR (default: the Debian mirror
# of the host's apt sources), LEGACY_REFRESH=1 (start again from a new root), LEGACY_ROOT_ONLY=1 (stop once the root
# and its packages are ready: .ci/run does that part while the host's build runs, most of it is downloading).
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin
export LC_ALL=C

SUITE=bullseye
ROOT=$(cd "$(dirname "$0")/.." && pwd)
STATE=$ROOT/build/legacy
ROOTFS=$STATE/rootfs
LOGS=$STATE/logs
JOBS=${JOBS:-$(nproc)}

say() { echo "legacy-check: $*"; }
die() {
  say "$SUITE: FAILED: $*"
  exit 1
}

if [ "$(id -u)" != 0 ]; then
  # debootstrap, chroot and mount need root.
  exec sudo --preserve-env=LEGACY_PACKAGES,JOBS,LEGACY_MIRROR,LEGACY_REFRESH,LEGACY_ROOT_ONLY "$0" "$@"
fi
if [ "${TAGLOC_LEGACY_NS:-}" != 1 ]; then
  # Re-run inside a private mount namespace: no mount made below can leak to the host.
  command -v unshare > /dev/null || die "unshare (util-linux) is missing"
  export TAGLOC_LEGACY_NS=1
  exec unshare --mount --propagation private "$0" "$@"
fi

[ -n "${LEGACY_PACKAGES:-}" ] || die "LEGACY_PACKAGES is empty (run it as make legacy-check)"
command -v debootstrap > /dev/null || die "debootstrap is missing (make setup installs it)"
mkdir -p "$LOGS"
# The host's catkin must never crawl the root's /usr/share/*/package.xml.
touch "$ROOT/build/CATKIN_IGNORE"

T0=$(date +%s)
stage_start=$T0
stage() {
  local now
  now=$(date +%s)
  say "$1 ($((now - stage_start)) s)"
  stage_start=$now
}
# On failure: the stage's log tail.
fail_log() {
  tail -n 40 "$1" | sed 's/^/  | /'
  die "$2 (full log: ${1#"$ROOT"/})"
}

MOUNTS=()
cleanup() {
  local i
  for ((i = ${#MOUNTS[@]} - 1; i >= 0; i--)); do umount -l "${MOUNTS[$i]}" 2> /dev/null || true; done
  # Processes still running in the root (a rosmaster a test left behind) are ours: stop them by pid.
  local p
  for p in /proc/[0-9]*; do
    [ "$(readlink "$p/root" 2> /dev/null)" = "$ROOTFS" ] && kill -9 "${p#/proc/}" 2> /dev/null || true
  done
}
trap cleanup EXIT
trap 'exit 130' INT TERM
mount_in_root() { # mount_in_root <target under the root> <mount args...>
  local target=$ROOTFS$1
  shift
  mkdir -p "$target"
  mount "$@" "$target"
  MOUNTS+=("$target")
}
in_root() {
  chroot "$ROOTFS" /usr/bin/env -i HOME=/root PATH=/usr/bin:/bin:/usr/sbin:/sbin LANG=C.UTF-8 LC_ALL=C.UTF-8 \
    TERM=dumb DEBIAN_FRONTEND=noninteractive ROS_PYTHON_VERSION=3 ROS_HOSTNAME=localhost /bin/bash -c "$1"
}

# ---- 1. the bullseye root (debootstrap once) ------------------------------------------------------------------
mirror=${LEGACY_MIRROR:-$(apt-cache policy 2> /dev/null | awk '
  $2 ~ /^https?:\/\// && $3 ~ /\/main$/ { url = $2; suite = $3; next }
  url != "" && /o=Debian,/ && suite !~ /-(security|updates|backports)/ { print url; exit }
  { url = "" }')}
mirror=${mirror:-http://deb.debian.org/debian}
[ "${LEGACY_REFRESH:-0}" = 1 ] && rm -rf "$ROOTFS"
if [ ! -e "$ROOTFS/.tagloc-debootstrap-done" ]; then
  say "$SUITE: debootstrap from $mirror into ${ROOTFS#"$ROOT"/} (first run only)"
  rm -rf "$ROOTFS"
  debootstrap --variant=minbase --components=main "$SUITE" "$ROOTFS" "$mirror" > "$LOGS/debootstrap.log" 2>&1 ||
    fail_log "$LOGS/debootstrap.log" "debootstrap"
  # No documentation, no fsync per file, no daemons started by package scripts.
  printf '%s\n' 'path-exclude /usr/share/doc/*' 'path-exclude /usr/share/man/*' 'path-exclude /usr/share/info/*' \
    'path-exclude /usr/share/locale/*' 'force-unsafe-io' > "$ROOTFS/etc/dpkg/dpkg.cfg.d/90-tagloc"
  printf '%s\n' 'APT::Install-Recommends "false";' 'Acquire::Languages "none";' \
    > "$ROOTFS/etc/apt/apt.conf.d/90-tagloc"
  printf '#!/bin/sh\nexit 101\n' > "$ROOTFS/usr/sbin/policy-rc.d" && chmod +x "$ROOTFS/usr/sbin/policy-rc.d"
  echo "deb $mirror $SUITE main" > "$ROOTFS/etc/apt/sources.list"
  touch "$ROOTFS/.tagloc-debootstrap-done"
  stage "$SUITE: root ready"
fi
cp -L /etc/resolv.conf "$ROOTFS/etc/resolv.conf" 2> /dev/null || true
# minbase writes no /etc/hosts: roslaunch (every rostest) must resolve localhost, and the host's name (the root
# shares the host's UTS namespace: ROS nodes advertise http://<hostname>:port and must reach themselves there).
grep -qs '^127\.0\.0\.1[[:space:]].*localhost' "$ROOTFS/etc/hosts" ||
  printf '127.0.0.1\tlocalhost\n::1\tlocalhost ip6-localhost ip6-loopback\n' >> "$ROOTFS/etc/hosts"
host_name=$(hostname)
grep -qsw -- "$host_name" "$ROOTFS/etc/hosts" || printf '127.0.1.1\t%s\n' "$host_name" >> "$ROOTFS/etc/hosts"

mount_in_root /proc -t proc proc
mount_in_root /sys -t sysfs sysfs
mount_in_root /dev --bind /dev
mount_in_root /dev/pts --bind /dev/pts
mount_in_root /dev/shm -t tmpfs tmpfs
mount_in_root /tmp -t tmpfs tmpfs

# ---- 2. the package list (installed again only when it changed) -------------------------------------------------
wanted=$(tr -s ' \n' '\n' <<< "$LEGACY_PACKAGES" | sed '/^$/d' | sort -u)
stamp=$ROOTFS/var/lib/tagloc-legacy-packages
if [ "$(cat "$stamp" 2> /dev/null)" != "$wanted" ]; then
  say "$SUITE: installing $(wc -l <<< "$wanted") packages and their dependencies"
  in_root "apt-get update -q && apt-get install -y -q $(tr '\n' ' ' <<< "$wanted")" > "$LOGS/packages.log" 2>&1 ||
    fail_log "$LOGS/packages.log" "apt-get install in the $SUITE root"
  echo "$wanted" > "$stamp"
  stage "$SUITE: packages installed"
fi
say "$SUITE: $(in_root 'dpkg-query -W -f "\${Package} \${Version}\n" libroscpp-dev libnodeletlib-dev libtf2-dev \
  libcv-bridge-dev g++ cmake libopencv-dev libceres-dev libeigen3-dev libyaml-cpp-dev libapriltag-dev python3 \
  2> /dev/null' | awk '{ sub(/^[0-9]+:/, "", $2); split($2, v, /[-+~]/); printf "%s%s %s", (NR > 1 ? ", " : ""), $1, v[1] }')"

if [ "${LEGACY_ROOT_ONLY:-0}" = 1 ]; then
  say "$SUITE: root and packages ready (total $(($(date +%s) - T0)) s)"
  exit 0
fi

# ---- 3. the checkout, copied into the root (mtimes kept: a second run rebuilds only what changed) ---------------
rm -rf "$ROOTFS/tagloc/src"
mkdir -p "$ROOTFS/tagloc/src"
if git -C "$ROOT" rev-parse --is-inside-work-tree > /dev/null 2>&1; then
  (cd "$ROOT" && git ls-files -z --cached --others --exclude-standard | xargs -0 -r ls -d 2> /dev/null |
    tar -cf - -T -) | tar -C "$ROOTFS/tagloc/src" -xf -
else
  tar -C "$ROOT" --exclude=./build --exclude=./devel --exclude=./install -cf - . | tar -C "$ROOTFS/tagloc/src" -xf -
fi

# ---- 4. build -----------------------------------------------------------------------------------------------------
# Bullseye's catkin (0.8.9) takes gtest/gmock from cmake-extras' GMockConfig.cmake when it is installed (catkin
# depends on it), and then links a test of a second package against a target it defined only for the first
# ("No rule to make target 'gmock_main'"). Without that config, catkin builds gtest/gmock from /usr/src/googletest
# itself, as it does on bookworm.
CATKIN="catkin_make --source /tagloc/src --build /tagloc/build -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_DISABLE_FIND_PACKAGE_GMock=ON -j$JOBS"
say "$SUITE: building the workspace (-j$JOBS)"
if grep -qs '^GMOCK_SOURCE_DIR:PATH' "$ROOTFS/tagloc/build/CMakeCache.txt"; then
  # A build configured with cmake-extras' GMock (before the option above): forget its gtest/gmock entries.
  in_root "cd /tagloc/build && cmake -U 'GMOCK*' -U 'GTEST*' -DCMAKE_DISABLE_FIND_PACKAGE_GMock=ON ." \
    > "$LOGS/build.log" 2>&1 || fail_log "$LOGS/build.log" "reconfiguring the build"
fi
in_root "cd /tagloc && mkdir -p devel && $CATKIN && \
  { [ build/catkin_generated/setup_cached.sh -nt devel/lib/python3/dist-packages ] || cmake build > /dev/null; }" \
  > "$LOGS/build.log" 2>&1 || fail_log "$LOGS/build.log" "the workspace does not build on $SUITE"
stage "$SUITE: built"

# ---- 5. the AprilTag finder against the three shapes of AprilTag 3, on this CMake -----------------------------------
shapes=$(in_root "/tagloc/src/tagloc_localisation/cmake/check_apriltag_shapes.sh /tmp/apriltag-shapes" 2>&1) ||
  shapes_failed=1
sed "s/^/legacy-check: $SUITE: /" <<< "$shapes"
[ -z "${shapes_failed:-}" ] || die "the AprilTag finder is wrong for a shape above"

# ---- 6. every gtest and rostest (none needs a display) -------------------------------------------------------------
say "$SUITE: running the gtests and rostests"
set +e
in_root "cd /tagloc && rm -rf build/test_results && source devel/setup.bash && $CATKIN run_tests -j1; \
  catkin_test_results --verbose build/test_results" > "$LOGS/test.log" 2>&1
summary=$(in_root "python3 /tagloc/src/.ci/test_summary.py /tagloc/build/test_results" 2>&1)
status=$?
set -e
stage "$SUITE: tests run"
if [ $status != 0 ]; then
  { grep -E "^\[ +FAILED +\]|FAILURE|ERROR:|failures: [1-9]|errors: [1-9]|\*\*\* |error:" "$LOGS/test.log" || true; } |
    head -n 40 | sed 's/^/  | /'
  grep -q 'Invoking "make .*run_tests.*" failed' "$LOGS/test.log" &&
    say "$SUITE: the tests did not all build or run (make run_tests failed): see the lines above"
  say "$SUITE: full test log: ${LOGS#"$ROOT"/}/test.log"
fi
say "$SUITE: ${summary#tests: } (total $(($(date +%s) - T0)) s)"
exit $status
