# Finds AprilTag 3 in any of the shapes a ROS 1 user has and sets TAGLOC_APRILTAG_LIBRARIES (targets to link).
#
#   1. Debian bookworm's libapriltag-dev: CMake config with two targets, apriltag::apriltag (the detector, families,
#      apriltag_to_image, estimate_tag_pose) and apriltag::apriltag-utils (image_u8_*, matd_*, ...).
#   2. Upstream AprilTag 3 installed by CMake (a source install, ros-noetic-apriltag): CMake config with
#      apriltag::apriltag only, which holds every symbol.
#   3. Debian bullseye's libapriltag-dev: no CMake config, a pkg-config file (-lapriltag) and the same split as
#      bookworm (libapriltag-utils.so next to libapriltag.so, not named in the .pc file).
#
# Whatever was found, a configure-time link check proves that every libapriltag function tagloc calls resolves,
# so a wrong install fails here with a clear message instead of at link time. The list of those functions, and
# which library holds them, is in docs/CORE.md ("libapriltag: what tagloc uses").
#
# Sets: TAGLOC_APRILTAG_LIBRARIES, TAGLOC_APRILTAG_INCLUDE_DIRS (empty for CMake configs: the targets carry them),
#       TAGLOC_APRILTAG_SOURCE (one line saying what was used), TAGLOC_APRILTAG_SMALL_CLUSTER_POOL (ON for
#       Debian bullseye's 0.10.0, whose quad finder overruns a table on small images).

set(TAGLOC_APRILTAG_LIBRARIES "")
set(TAGLOC_APRILTAG_INCLUDE_DIRS "")

find_package(apriltag CONFIG QUIET)
if(apriltag_FOUND AND TARGET apriltag::apriltag)
  set(TAGLOC_APRILTAG_LIBRARIES apriltag::apriltag)
  if(TARGET apriltag::apriltag-utils)
    list(APPEND TAGLOC_APRILTAG_LIBRARIES apriltag::apriltag-utils)
    set(TAGLOC_APRILTAG_SOURCE "CMake config in ${apriltag_DIR} (apriltag::apriltag + apriltag::apriltag-utils)")
  else()
    set(TAGLOC_APRILTAG_SOURCE "CMake config in ${apriltag_DIR} (apriltag::apriltag)")
  endif()
else()
  find_package(PkgConfig QUIET)
  if(PKG_CONFIG_FOUND)
    pkg_check_modules(TAGLOC_APRILTAG_PC QUIET apriltag)
  endif()
  if(NOT TAGLOC_APRILTAG_PC_FOUND)
    message(FATAL_ERROR "tagloc: AprilTag 3 not found: no apriltag CMake config (apriltagConfig.cmake) and no "
      "pkg-config file apriltag.pc. Install libapriltag-dev (Debian), ros-noetic-apriltag, or AprilTag 3 from "
      "source, or point apriltag_DIR at the folder of apriltagConfig.cmake.")
  endif()
  # Absolute paths of the libraries named by the .pc file (the include folder is the parent of apriltag/).
  foreach(lib ${TAGLOC_APRILTAG_PC_LIBRARIES})
    find_library(TAGLOC_APRILTAG_PC_LIB_${lib} NAMES ${lib} HINTS ${TAGLOC_APRILTAG_PC_LIBRARY_DIRS})
    if(NOT TAGLOC_APRILTAG_PC_LIB_${lib})
      message(FATAL_ERROR "tagloc: apriltag.pc names -l${lib} but no such library was found")
    endif()
    list(APPEND TAGLOC_APRILTAG_LIBRARIES ${TAGLOC_APRILTAG_PC_LIB_${lib}})
  endforeach()
  # A split install (Debian) keeps image_u8_* and matd_* in libapriltag-utils, next to libapriltag, unnamed by the
  # .pc file. Take it when it is there; the link check below says whether it was needed.
  list(GET TAGLOC_APRILTAG_LIBRARIES 0 _tagloc_apriltag_main)
  get_filename_component(_tagloc_apriltag_dir ${_tagloc_apriltag_main} DIRECTORY)
  find_library(TAGLOC_APRILTAG_UTILS_LIBRARY NAMES apriltag-utils HINTS ${_tagloc_apriltag_dir} NO_DEFAULT_PATH)
  if(TAGLOC_APRILTAG_UTILS_LIBRARY)
    list(APPEND TAGLOC_APRILTAG_LIBRARIES ${TAGLOC_APRILTAG_UTILS_LIBRARY})
  endif()
  set(TAGLOC_APRILTAG_INCLUDE_DIRS ${TAGLOC_APRILTAG_PC_INCLUDE_DIRS})
  set(TAGLOC_APRILTAG_SOURCE "pkg-config apriltag ${TAGLOC_APRILTAG_PC_VERSION} (${TAGLOC_APRILTAG_LIBRARIES})")
  # Debian bullseye numbers its AprilTag 3 snapshot 0.10.0; its gradient-cluster pool table is one entry short
  # (the detector pads small images for it: Detector::detect()).
  if(TAGLOC_APRILTAG_PC_VERSION VERSION_LESS 3)
    set(TAGLOC_APRILTAG_SMALL_CLUSTER_POOL ON)
    string(APPEND TAGLOC_APRILTAG_SOURCE ", small images padded (its cluster pool table is one entry short)")
  endif()
endif()

# Every libapriltag function tagloc calls, from C++ and with the headers included as tagloc includes them
# (zarray_size/zarray_get are inline in the header; bullseye's family and pose headers need the extern "C").
include(CheckCXXSourceCompiles)
if(NOT TAGLOC_APRILTAG_LINKS)
  unset(TAGLOC_APRILTAG_LINKS CACHE) # a failed check is tried again at the next configure, a passed one is kept
endif()
set(CMAKE_REQUIRED_LIBRARIES ${TAGLOC_APRILTAG_LIBRARIES} m)
set(CMAKE_REQUIRED_INCLUDES ${TAGLOC_APRILTAG_INCLUDE_DIRS})
set(CMAKE_REQUIRED_QUIET ON)
check_cxx_source_compiles([[
#include <apriltag/apriltag.h>
#include <apriltag/common/image_u8.h>
extern "C"
{
#include <apriltag/apriltag_pose.h>
#include <apriltag/tag16h5.h>
#include <apriltag/tag25h9.h>
#include <apriltag/tag36h11.h>
#include <apriltag/tagCircle21h7.h>
#include <apriltag/tagCircle49h12.h>
#include <apriltag/tagCustom48h12.h>
#include <apriltag/tagStandard41h12.h>
#include <apriltag/tagStandard52h13.h>
}
int main(int argc, char** argv)
{
  (void)argv;
  if (argc > 1000)
  {
    void* f[] = {(void*)apriltag_detector_create, (void*)apriltag_detector_destroy,
                 (void*)apriltag_detector_add_family_bits, (void*)apriltag_detector_detect,
                 (void*)apriltag_detections_destroy, (void*)apriltag_to_image, (void*)estimate_tag_pose,
                 (void*)image_u8_destroy, (void*)tag16h5_create, (void*)tag16h5_destroy, (void*)tag25h9_create,
                 (void*)tag25h9_destroy, (void*)tag36h11_create, (void*)tag36h11_destroy,
                 (void*)tagCircle21h7_create, (void*)tagCircle21h7_destroy, (void*)tagCircle49h12_create,
                 (void*)tagCircle49h12_destroy, (void*)tagCustom48h12_create, (void*)tagCustom48h12_destroy,
                 (void*)tagStandard41h12_create, (void*)tagStandard41h12_destroy, (void*)tagStandard52h13_create,
                 (void*)tagStandard52h13_destroy};
    return (int)(sizeof(f) / sizeof(f[0]));
  }
  return 0;
}
]] TAGLOC_APRILTAG_LINKS)
unset(CMAKE_REQUIRED_LIBRARIES)
unset(CMAKE_REQUIRED_INCLUDES)
unset(CMAKE_REQUIRED_QUIET)
if(NOT TAGLOC_APRILTAG_LINKS)
  message(FATAL_ERROR "tagloc: the AprilTag found (${TAGLOC_APRILTAG_SOURCE}) does not provide every function tagloc "
    "calls (see docs/CORE.md, libapriltag: what tagloc uses); CMakeFiles/CMakeError.log has the linker's message.")
endif()
message(STATUS "tagloc: AprilTag from ${TAGLOC_APRILTAG_SOURCE}")
