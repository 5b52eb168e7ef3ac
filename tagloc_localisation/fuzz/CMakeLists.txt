# libFuzzer targets for the core library, built with clang and the address and undefined-behaviour sanitizers.
# A plain CMake project, separate from the catkin workspace (it has no package.xml, so catkin does not see it):
#   cmake -S tagloc_localisation/fuzz -B build/fuzz -DCMAKE_CXX_COMPILER=clang++ && cmake --build build/fuzz
# The Makefile's `make fuzz` and `make test` do this. See docs/ROBUSTNESS.md.
cmake_minimum_required(VERSION 3.10)
project(tagloc_fuzz CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "libFuzzer needs clang: configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc calib3d)
find_package(apriltag REQUIRED)
find_package(yaml-cpp REQUIRED)

set(CORE ${CMAKE_CURRENT_SOURCE_DIR}/../src/core)
set(SANITIZE -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)

# The core sources the two paths run through, instrumented for coverage (fuzzer-no-link) and the sanitizers.
set(CORE_SOURCES ${CORE}/se3.cpp ${CORE}/camera_model.cpp ${CORE}/detector.cpp ${CORE}/tag_pose.cpp ${CORE}/tag_map.cpp)
add_library(tagloc_fuzz_core STATIC ${CORE_SOURCES})
target_include_directories(tagloc_fuzz_core PUBLIC ../include ${EIGEN3_INCLUDE_DIR} ${OpenCV_INCLUDE_DIRS}
  PRIVATE ${YAML_CPP_INCLUDE_DIR})
target_compile_options(tagloc_fuzz_core PUBLIC ${SANITIZE} -fsanitize=fuzzer-no-link PRIVATE -Wall -Wextra -Werror)
target_link_libraries(tagloc_fuzz_core PUBLIC ${OpenCV_LIBS} apriltag::apriltag apriltag::apriltag-utils
  ${YAML_CPP_LIBRARIES})

foreach(target fuzz_map fuzz_detect)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} tagloc_fuzz_core)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Werror)
  target_link_options(${target} PRIVATE ${SANITIZE} -fsanitize=fuzzer)
endforeach()

# What a map load costs (not a fuzzer; no sanitizers): cmake --build build/fuzz --target map_load_cost
add_library(tagloc_map_plain STATIC EXCLUDE_FROM_ALL ${CORE_SOURCES})
target_include_directories(tagloc_map_plain PUBLIC ../include ${EIGEN3_INCLUDE_DIR} ${OpenCV_INCLUDE_DIRS}
  PRIVATE ${YAML_CPP_INCLUDE_DIR})
target_compile_options(tagloc_map_plain PRIVATE -O2 -Wall -Wextra -Werror)
target_link_libraries(tagloc_map_plain PUBLIC ${OpenCV_LIBS} apriltag::apriltag apriltag::apriltag-utils
  ${YAML_CPP_LIBRARIES})
add_executable(map_load_cost EXCLUDE_FROM_ALL map_load_cost.cpp)
target_link_libraries(map_load_cost tagloc_map_plain)
target_compile_options(map_load_cost PRIVATE -O2 -Wall -Wextra -Werror)
