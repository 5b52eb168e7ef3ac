# tagloc: top-level targets. See README.md and docs/.
#   make setup         install every Debian package the project needs (idempotent)
#   make build         build the catkin workspace in place (source devel/setup.bash afterwards)
#   make test          setup + build + every gtest and rostest, then catkin_test_results
#   make demo          setup + build + the whole pipeline on a bundled synthetic scene (SCENE=..., rviz:=true)
#   make bench         setup + build + the benchmarks
#   make format        clang-format in place; make format-check fails on any difference
#   make legacy-check  build and test in a Debian bullseye root (ROS 1 of the Noetic generation), host untouched
#   make fuzz          setup + the libFuzzer targets, FUZZ_SECONDS (default 600) each (docs/ROBUSTNESS.md)
#   make test-sanitize setup + the gtests built with AddressSanitizer and UBSan in build-sanitize/, run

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
  python3-numpy python3-scipy python3-yaml python3-matplotlib python3-opencv \
  tf2-tools xvfb xauth imagemagick clang-format debootstrap \
  clang libclang-rt-dev

# The Debian bullseye package list (the Noetic generation: roscpp 1.15, gcc 10, CMake 3.18, OpenCV 4.5, Ceres 1.14),
# installed by make legacy-check in its bullseye root only. The same names as above (rviz too: no test starts it, but
# the launch files' check needs every node's package); not needed there: python3-matplotlib (plots of make demo),
# google benchmark (unused), the screenshot and format tools.
APT_PACKAGES_BULLSEYE := \
  build-essential cmake pkg-config \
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
  googletest libgtest-dev \
  python3-numpy python3-yaml python3-opencv tf2-tools

CATKIN := catkin_make --source $(ROOT) --build $(ROOT)/build -DCMAKE_BUILD_TYPE=$(BUILD_TYPE) -j$(JOBS)

.PHONY: setup build test demo bench format format-check clean legacy-check fuzz fuzz-build fuzz-run test-sanitize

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
	@$(MAKE) --no-print-directory fuzz-run FUZZ_SECONDS=$(FUZZ_TEST_SECONDS)
	@rm -rf build/test_results
	source devel/setup.bash && $(CATKIN) run_tests -j1
	source devel/setup.bash && catkin_test_results --verbose build/test_results
	@/usr/bin/python3 .ci/test_summary.py build/test_results

# make demo [SCENE=lab|tank|netpen_frame] [rviz:=true]   (rviz needs a display)
demo: build
	source devel/setup.bash && TAGLOC_DEMO_IMU=$(IMU) tagloc_bringup/scripts/demo.sh $(SCENE) $(if $(rviz),rviz:=$(rviz))

bench: build
	source devel/setup.bash && $(CATKIN) tagloc_bench && tagloc_bringup/scripts/bench.sh

# ---- fuzzing (docs/ROBUSTNESS.md) -----------------------------------------------------------------------------------
# libFuzzer targets built by clang with ASan and UBSan, a plain CMake project in build/fuzz (not part of catkin's).
# `make test` runs each for FUZZ_TEST_SECONDS (0 = skip the fuzzers), `make fuzz` for FUZZ_SECONDS. What they find is
# written to build/fuzz/artifacts/; `build/fuzz/fuzz_<target> <file>` replays it.
FUZZ_TARGETS := map detect
FUZZ_SECONDS ?= 600
FUZZ_TEST_SECONDS ?= 60
FUZZ_SRC := $(ROOT)/tagloc_localisation/fuzz
FUZZ_BUILD := $(ROOT)/build/fuzz

fuzz-build: setup
	@mkdir -p $(FUZZ_BUILD)
	@cmake -S $(FUZZ_SRC) -B $(FUZZ_BUILD) -DCMAKE_CXX_COMPILER=clang++ > $(FUZZ_BUILD)/configure.log || \
	  { cat $(FUZZ_BUILD)/configure.log; exit 1; }
	cmake --build $(FUZZ_BUILD) -j$(JOBS)

fuzz-run:
	@if [ "$(FUZZ_SECONDS)" = 0 ]; then echo "fuzz: skipped (FUZZ_SECONDS=0)"; exit 0; fi; \
	$(MAKE) --no-print-directory fuzz-build && mkdir -p $(FUZZ_BUILD)/artifacts && \
	for t in $(FUZZ_TARGETS); do \
	  mkdir -p $(FUZZ_BUILD)/corpus/$$t; \
	  dict=$$([ -f $(FUZZ_SRC)/$$t.dict ] && echo -dict=$(FUZZ_SRC)/$$t.dict); \
	  echo "fuzz_$$t: $(FUZZ_SECONDS) s (log: $(FUZZ_BUILD)/fuzz_$$t.log)"; \
	  if ! $(FUZZ_BUILD)/fuzz_$$t $(FUZZ_BUILD)/corpus/$$t $(FUZZ_SRC)/corpus/$$t $$dict -max_total_time=$(FUZZ_SECONDS) \
	      -timeout=20 -rss_limit_mb=2048 -print_final_stats=1 -artifact_prefix=$(FUZZ_BUILD)/artifacts/fuzz_$$t- \
	      > $(FUZZ_BUILD)/fuzz_$$t.log 2>&1; then \
	    tail -n 60 $(FUZZ_BUILD)/fuzz_$$t.log; \
	    echo "fuzz_$$t FAILED: the input is in $(FUZZ_BUILD)/artifacts/; replay: $(FUZZ_BUILD)/fuzz_$$t <file>"; exit 1; \
	  fi; \
	  grep -E '^(Done|stat::number_of_executed_units|stat::peak_rss_mb)' $(FUZZ_BUILD)/fuzz_$$t.log | tr '\n' ' '; echo; \
	done

fuzz:
	@$(MAKE) --no-print-directory fuzz-run FUZZ_SECONDS=$(FUZZ_SECONDS)

# ---- the gtests under AddressSanitizer + UBSan (docs/ROBUSTNESS.md) ------------------------------------------------
# A second catkin workspace build in build-sanitize/ (gcc, -O1 -g1: line tables for the reports; -O2 -g compiled
# too slowly for CI); only the gtests and what they link are built; then each gtest in 2 x JOBS shards, JOBS at a
# time (.ci/sanitize_tests.sh). Any sanitizer report fails the run.
SANITIZE_DIR := $(ROOT)/build-sanitize
SANITIZE_FLAGS := -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer
# the slowest first (the shards of the renderer's tests take longest)
SANITIZE_GTESTS := tagloc_sim-test tagloc_fused_pose-test tagloc_core-test tagloc_registration_core-test \
  tagloc_tracking-test tagloc_localisation_pipeline-test tagloc_localisation_defaults-test
# gcc 12 with ASan warns "may be used uninitialized" inside <regex>'s std::function (a false positive), which the
# packages' -Werror makes an error: that warning is off in this build only.
SANITIZE_CXX_FLAGS := $(SANITIZE_FLAGS) -Wno-maybe-uninitialized
SANITIZE_CATKIN := catkin_make --source $(ROOT) --build $(SANITIZE_DIR)/build -DCATKIN_DEVEL_PREFIX=$(SANITIZE_DIR)/devel \
  -DCMAKE_BUILD_TYPE=Sanitize "-DCMAKE_CXX_FLAGS_SANITIZE=-O1 -g1" "-DCMAKE_C_FLAGS_SANITIZE=-O1 -g1" \
  "-DCMAKE_CXX_FLAGS=$(SANITIZE_CXX_FLAGS)" "-DCMAKE_C_FLAGS=$(SANITIZE_FLAGS)" \
  "-DCMAKE_EXE_LINKER_FLAGS=$(SANITIZE_FLAGS)" "-DCMAKE_SHARED_LINKER_FLAGS=$(SANITIZE_FLAGS)" -j$(JOBS)
SANITIZE_ENV := ASAN_OPTIONS=detect_leaks=1:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1 \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1

test-sanitize: setup
	@mkdir -p $(SANITIZE_DIR) && touch $(SANITIZE_DIR)/CATKIN_IGNORE
	$(SANITIZE_CATKIN) $(SANITIZE_GTESTS)
	@rm -rf $(SANITIZE_DIR)/test_results
	@source $(SANITIZE_DIR)/devel/setup.bash && export $(SANITIZE_ENV) && \
	  .ci/sanitize_tests.sh $(SANITIZE_DIR)/devel $(SANITIZE_DIR)/test_results $(JOBS) $(SANITIZE_GTESTS)
	@/usr/bin/python3 .ci/test_summary.py $(SANITIZE_DIR)/test_results

FORMAT_FILES = $(shell git ls-files '*.cpp' '*.h' '*.hpp')
format:
	@clang-format -i $(FORMAT_FILES)

format-check:
	@clang-format --dry-run -Werror $(FORMAT_FILES)

# Build and test in a Debian bullseye root under build/legacy (kept: a second run is quick); see .ci/legacy_check.sh.
legacy-check: setup
	@LEGACY_PACKAGES="$(APT_PACKAGES_BULLSEYE)" JOBS=$(JOBS) .ci/legacy_check.sh

clean:
	rm -rf build devel build-sanitize
