# tagloc: top-level targets. See README.md and docs/.
#   make setup         install every Debian package the project needs (idempotent)
#   make build         build the catkin workspace in place (source devel/setup.bash afterwards)
#   make test          setup + build + every gtest and rostest, then catkin_test_results
#   make demo          setup + build + the whole pipeline on a bundled synthetic scene (SCENE=..., rviz:=true)
#   make bench         setup + build + the benchmarks
#   make format        clang-format in place; make format-check fails on any difference

SHELL := /bin/bash
# Debian's ROS 1 lives in /usr; a python3 earlier on PATH (pyenv, venv) has no ROS modules.
export PATH := /usr/bin:/bin:/usr/sbin:/sbin:$(PATH)
export ROS_PYTHON_VERSION := 3

ROOT := $(CURDIR)
JOBS ?= $(shell nproc)
BUILD_TYPE ?= Release
SCENE ?= lab
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

# The exact Debian package list (bookworm names).
APT_PACKAGES := \
  catkin ros-core ros-core-dev rosout \
  libroscpp-dev librostest-dev python3-rostest python3-rosbag librosbag-dev \
  python3-roslaunch python3-rosmaster python3-rostopic python3-rosservice python3-rosnode python3-rospy \
  libnodeletlib-dev libnodeletlib-tools libnodelet-dev pluginlib-dev \
  libtf2-ros-dev libtf2-geometry-msgs-dev libtf2-eigen-dev libtf2-msgs-dev \
  libcv-bridge-dev python3-cv-bridge libimage-transport-dev \
  libdiagnostic-updater-dev libstd-srvs-dev \
  python3-std-srvs python3-std-msgs python3-sensor-msgs python3-geometry-msgs python3-nav-msgs \
  python3-visualization-msgs python3-tf2-ros python3-tf2-msgs python3-rosgraph-msgs python3-diagnostic-msgs \
  rviz \
  libapriltag-dev libceres-dev libopencv-dev libyaml-cpp-dev libeigen3-dev \
  googletest libgtest-dev libbenchmark-dev \
  python3-numpy python3-yaml python3-matplotlib python3-opencv \
  tf2-tools xvfb xauth imagemagick clang-format \
  clang libclang-rt-dev

CATKIN := catkin_make --source $(ROOT) --build $(ROOT)/build -DCMAKE_BUILD_TYPE=$(BUILD_TYPE) -j$(JOBS)

.PHONY: setup build test demo bench format format-check clean

setup:
	@missing=$$(for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q '^install ok installed' || echo $$p; done); \
	if [ -z "$$missing" ]; then echo "setup: all $(words $(APT_PACKAGES)) Debian packages are installed"; \
	else echo "setup: installing:" $$missing; \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get update -q && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$missing; fi

build: setup
	@mkdir -p build devel && touch build/CATKIN_IGNORE devel/CATKIN_IGNORE
	$(CATKIN)
	@# catkin snapshots the devel environment at configure time, and run_tests runs every test in that snapshot.
	@# On a fresh workspace the devel Python folder (tagloc_msgs) did not exist yet at that time: configure once more.
	@[ build/catkin_generated/setup_cached.sh -nt devel/lib/python3/dist-packages ] || cmake build > /dev/null

test: build
	@rm -rf build/test_results
	source devel/setup.bash && $(CATKIN) run_tests -j1
	source devel/setup.bash && catkin_test_results --verbose build/test_results
	@/usr/bin/python3 .ci/test_summary.py build/test_results

# make demo [SCENE=lab|tank|netpen_frame] [rviz:=true]   (rviz needs a display)
demo: build
	source devel/setup.bash && tagloc_bringup/scripts/demo.sh $(SCENE) $(if $(rviz),rviz:=$(rviz))

bench: build
	source devel/setup.bash && $(CATKIN) tagloc_bench && tagloc_bringup/scripts/bench.sh

FORMAT_FILES = $(shell git ls-files '*.cpp' '*.h' '*.hpp')
format:
	@clang-format -i $(FORMAT_FILES)

format-check:
	@clang-format --dry-run -Werror $(FORMAT_FILES)

clean:
	rm -rf build devel
