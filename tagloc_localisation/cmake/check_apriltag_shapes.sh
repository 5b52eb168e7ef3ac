#!/usr/bin/env bash
# Configures a small project with tagloc_apriltag.cmake against the three shapes of AprilTag 3 (and one broken
# install), built from the AprilTag of this machine, and checks what the module links or that it refuses:
#   split     a CMake config with apriltag::apriltag + apriltag::apriltag-utils (Debian bookworm)
#   upstream  a CMake config with apriltag::apriltag alone holding every symbol (upstream's CMake install)
#   pkgconfig no CMake config, apriltag.pc only (Debian bullseye)
#   broken    a CMake config with apriltag::apriltag alone and no image_u8_* in it: the configure must stop
# Usage: check_apriltag_shapes.sh <scratch folder>. Needs libapriltag.so and libapriltag-utils.so (Debian's split).
# Prints one line per shape and exits 1 if any is not as expected.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
work=${1:?usage: check_apriltag_shapes.sh <scratch folder>}
libdir=$(dirname "$(find /usr/lib /usr/local/lib -name 'libapriltag.so' -print -quit 2> /dev/null)")
[ -e "$libdir/libapriltag-utils.so" ] || {
  echo "apriltag shapes: needs libapriltag.so and libapriltag-utils.so (found: ${libdir:-none})"
  exit 1
}
rm -rf "$work" && mkdir -p "$work/proj"
cat > "$work/proj/CMakeLists.txt" << EOF
cmake_minimum_required(VERSION 3.10)
project(tagloc_apriltag_shapes C CXX)
include($here/tagloc_apriltag.cmake)
file(WRITE \${CMAKE_BINARY_DIR}/libraries.txt "\${TAGLOC_APRILTAG_LIBRARIES}")
EOF
# A config file of one or two imported targets, each on the given library file.
write_config() { # write_config <dir> <main library file> [<utils library file>]
  mkdir -p "$1"
  {
    echo "add_library(apriltag::apriltag UNKNOWN IMPORTED)"
    echo "set_target_properties(apriltag::apriltag PROPERTIES IMPORTED_LOCATION $2)"
    if [ -n "${3:-}" ]; then
      echo "add_library(apriltag::apriltag-utils UNKNOWN IMPORTED)"
      echo "set_target_properties(apriltag::apriltag-utils PROPERTIES IMPORTED_LOCATION $3)"
    fi
  } > "$1/apriltagConfig.cmake"
}
write_config "$work/split" "$libdir/libapriltag.so" "$libdir/libapriltag-utils.so"
# One library holding every symbol, as upstream builds it: a linker script over Debian's two.
echo "INPUT($libdir/libapriltag.so $libdir/libapriltag-utils.so)" > "$work/libapriltag-all.so"
write_config "$work/upstream" "$work/libapriltag-all.so"
write_config "$work/broken" "$libdir/libapriltag.so"

failed=0
check() { # check <shape> <expected: libraries regex, or FAIL> <cmake args...>
  local shape=$1 want=$2 got
  shift 2
  if cmake -S "$work/proj" -B "$work/build-$shape" "$@" > "$work/$shape.log" 2>&1; then
    got=$(cat "$work/build-$shape/libraries.txt")
  elif grep -q "does not provide every function tagloc" "$work/$shape.log"; then
    got=FAIL # refused by the link check, as it should be
  else
    got="configure error (see the log)"
  fi
  if [[ "$got" =~ ^($want)$ ]]; then
    echo "apriltag shapes: $shape: ok ($got)"
  else
    echo "apriltag shapes: $shape: WRONG: got '$got', expected '$want' (log: $work/$shape.log)"
    failed=1
  fi
}
check split "apriltag::apriltag;apriltag::apriltag-utils" -Dapriltag_DIR="$work/split"
check upstream "apriltag::apriltag" -Dapriltag_DIR="$work/upstream"
check pkgconfig ".*/libapriltag\.so;.*/libapriltag-utils\.so" -DCMAKE_DISABLE_FIND_PACKAGE_apriltag=ON
check broken FAIL -Dapriltag_DIR="$work/broken"
exit $failed
