cmake_minimum_required(VERSION 3.10)
project(tagloc_bringup)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(TAGLOC_WARNINGS -Wall -Wextra -Werror)

find_package(catkin REQUIRED COMPONENTS tagloc_localisation tagloc_msgs roscpp rosbag sensor_msgs geometry_msgs
  rosgraph_msgs std_msgs)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(yaml-cpp REQUIRED)

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES tagloc_sim
  CATKIN_DEPENDS tagloc_localisation tagloc_msgs
)

# ---- ROS-free synthetic camera: scenes, renderer, trajectories ---------------------------------------------------
add_library(tagloc_sim
  src/sim/scene.cpp
  src/sim/renderer.cpp
  src/sim/trajectory.cpp
  src/sim/adversarial.cpp
  src/sim/inertial.cpp
)
target_include_directories(tagloc_sim PUBLIC include ${catkin_INCLUDE_DIRS} PRIVATE ${YAML_CPP_INCLUDE_DIR})
target_compile_definitions(tagloc_sim PRIVATE TAGLOC_SCENES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenes")
target_link_libraries(tagloc_sim PUBLIC ${catkin_LIBRARIES} ${OpenCV_LIBS} PRIVATE ${YAML_CPP_LIBRARIES})
target_compile_options(tagloc_sim PRIVATE ${TAGLOC_WARNINGS})
add_dependencies(tagloc_sim ${catkin_EXPORTED_TARGETS})

# ---- ROS skin: messages of a frame, bag writer, live publisher ------------------------------------------------------
add_library(tagloc_sim_ros src/ros/sim_messages.cpp)
target_link_libraries(tagloc_sim_ros PUBLIC tagloc_sim ${catkin_LIBRARIES})
target_compile_options(tagloc_sim_ros PRIVATE ${TAGLOC_WARNINGS})
add_dependencies(tagloc_sim_ros ${catkin_EXPORTED_TARGETS})

add_executable(tagloc_make_bags src/tools/make_bags.cpp)
target_include_directories(tagloc_make_bags PRIVATE src/ros)
target_link_libraries(tagloc_make_bags tagloc_sim_ros)
target_compile_options(tagloc_make_bags PRIVATE ${TAGLOC_WARNINGS})

add_executable(tagloc_sim_camera src/nodes/sim_camera.cpp)
target_include_directories(tagloc_sim_camera PRIVATE src/ros)
target_link_libraries(tagloc_sim_camera tagloc_sim_ros)
target_compile_options(tagloc_sim_camera PRIVATE ${TAGLOC_WARNINGS})

# ---- fixtures for the rostests: the small lab bags, written into the build folder (never committed) -------------
set(TAGLOC_FIXTURES_DIR ${CMAKE_BINARY_DIR}/tagloc_fixtures)
set(TAGLOC_FIXTURE_FILES
  ${TAGLOC_FIXTURES_DIR}/lab_registration.bag
  ${TAGLOC_FIXTURES_DIR}/lab_localisation.bag
  ${TAGLOC_FIXTURES_DIR}/lab_truth_map.yaml
  ${TAGLOC_FIXTURES_DIR}/lab_scene.yaml)
add_custom_command(
  OUTPUT ${TAGLOC_FIXTURE_FILES}
  COMMAND $<TARGET_FILE:tagloc_make_bags> --scene ${CMAKE_CURRENT_SOURCE_DIR}/scenes/lab.yaml --out ${TAGLOC_FIXTURES_DIR}
  DEPENDS tagloc_make_bags ${CMAKE_CURRENT_SOURCE_DIR}/scenes/lab.yaml
  COMMENT "tagloc_fixtures: writing the lab bags into ${TAGLOC_FIXTURES_DIR}"
  VERBATIM)
# the tank's and the net pen frame's own localisation paths (17 and 10 s to render, 340 and 260 MB): the odometry
# rostests with the tank's 200 Hz IMU turned 90 deg, and the net pen's rostests with its IMU and pressure sensor
set(TAGLOC_PATH_FIXTURE_FILES)
foreach(scene tank netpen_frame)
  set(files ${TAGLOC_FIXTURES_DIR}/${scene}_localisation.bag ${TAGLOC_FIXTURES_DIR}/${scene}_truth_map.yaml)
  add_custom_command(
    OUTPUT ${files}
    COMMAND $<TARGET_FILE:tagloc_make_bags> --scene ${CMAKE_CURRENT_SOURCE_DIR}/scenes/${scene}.yaml
            --out ${TAGLOC_FIXTURES_DIR} --only localisation
    DEPENDS tagloc_make_bags ${CMAKE_CURRENT_SOURCE_DIR}/scenes/${scene}.yaml
    COMMENT "tagloc_fixtures: writing the ${scene} localisation bag into ${TAGLOC_FIXTURES_DIR}"
    VERBATIM)
  list(APPEND TAGLOC_PATH_FIXTURE_FILES ${files})
endforeach()
add_custom_target(tagloc_fixtures DEPENDS ${TAGLOC_FIXTURE_FILES} ${TAGLOC_PATH_FIXTURE_FILES})

# The estimator's adversarial sequences of every bundled scene (20 seeded episodes each, tagloc_bringup/adversarial.h):
# target tagloc_adversarial_fixtures (about 5.3 GB, 7000 frames), played by the rostests localisation_adversarial_<scene>
# that docs/accuracy/localisation.md runs by hand (not part of make test: see there).
set(TAGLOC_ADVERSARIAL_SEEDS 20)
set(TAGLOC_ADVERSARIAL_FILES)
foreach(scene lab tank netpen_frame)
  set(files ${TAGLOC_FIXTURES_DIR}/${scene}_adversarial_localisation.bag ${TAGLOC_FIXTURES_DIR}/${scene}_adversarial_truth_map.yaml)
  add_custom_command(
    OUTPUT ${files}
    COMMAND $<TARGET_FILE:tagloc_make_bags> --scene ${CMAKE_CURRENT_SOURCE_DIR}/scenes/${scene}.yaml
            --out ${TAGLOC_FIXTURES_DIR} --adversarial ${TAGLOC_ADVERSARIAL_SEEDS}
    DEPENDS tagloc_make_bags ${CMAKE_CURRENT_SOURCE_DIR}/scenes/${scene}.yaml
    COMMENT "tagloc_adversarial_fixtures: writing the ${scene} adversarial bag into ${TAGLOC_FIXTURES_DIR}"
    VERBATIM)
  list(APPEND TAGLOC_ADVERSARIAL_FILES ${files})
endforeach()
add_custom_target(tagloc_adversarial_fixtures DEPENDS ${TAGLOC_ADVERSARIAL_FILES})

install(TARGETS tagloc_sim tagloc_sim_ros tagloc_make_bags tagloc_sim_camera
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
install(DIRECTORY include/${PROJECT_NAME}/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(DIRECTORY scenes DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

add_executable(tagloc_render src/tools/render.cpp)
target_link_libraries(tagloc_render tagloc_sim ${OpenCV_LIBS})
target_include_directories(tagloc_render PRIVATE ${catkin_INCLUDE_DIRS})
target_compile_options(tagloc_render PRIVATE ${TAGLOC_WARNINGS})
install(TARGETS tagloc_render RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})

add_executable(tagloc_corner_noise src/tools/corner_noise.cpp)
target_link_libraries(tagloc_corner_noise tagloc_sim ${OpenCV_LIBS})
target_include_directories(tagloc_corner_noise PRIVATE ${catkin_INCLUDE_DIRS})
target_compile_options(tagloc_corner_noise PRIVATE ${TAGLOC_WARNINGS})
install(TARGETS tagloc_corner_noise RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})

add_executable(tagloc_evaluate_localiser src/tools/evaluate_localiser.cpp)
target_link_libraries(tagloc_evaluate_localiser tagloc_sim ${OpenCV_LIBS})
target_include_directories(tagloc_evaluate_localiser PRIVATE ${catkin_INCLUDE_DIRS})
target_compile_options(tagloc_evaluate_localiser PRIVATE ${TAGLOC_WARNINGS})
install(TARGETS tagloc_evaluate_localiser RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})

# ---- tests ---------------------------------------------------------------------------------------------------------
if(CATKIN_ENABLE_TESTING)
  catkin_add_gtest(tagloc_sim-test test/test_sim_selfcheck.cpp test/test_inertial.cpp)
  target_link_libraries(tagloc_sim-test tagloc_sim)
  target_compile_options(tagloc_sim-test PRIVATE ${TAGLOC_WARNINGS})

  find_package(roslaunch REQUIRED)
  find_package(rostest REQUIRED)
  # Every launch file parses, names existing packages/nodes and sets every arg (demo.launch's `fixtures` has none).
  roslaunch_add_file_check(launch USE_TEST_DEPENDENCIES IGNORE_UNSET_ARGS)
  # End to end: registration then localisation from the lab bags through save_map and the saved file.
  add_rostest(test/pipeline.test DEPENDENCIES tagloc_fixtures ARGS fixtures:=${TAGLOC_FIXTURES_DIR})
endif()

# ---- benchmarks (make bench: target tagloc_bench, then scripts/bench.sh; docs/PERFORMANCE.md) ----------------------
add_executable(tagloc_bench_localisation bench/bench_localisation.cpp)
target_link_libraries(tagloc_bench_localisation tagloc_sim ${OpenCV_LIBS})
target_include_directories(tagloc_bench_localisation PRIVATE ${catkin_INCLUDE_DIRS})
target_compile_options(tagloc_bench_localisation PRIVATE ${TAGLOC_WARNINGS})
add_executable(tagloc_bench_latency bench/bench_latency.cpp)
target_link_libraries(tagloc_bench_latency ${catkin_LIBRARIES})
target_include_directories(tagloc_bench_latency PRIVATE ${catkin_INCLUDE_DIRS})
target_compile_options(tagloc_bench_latency PRIVATE ${TAGLOC_WARNINGS})
add_dependencies(tagloc_bench_latency ${catkin_EXPORTED_TARGETS})
add_executable(tagloc_bench_ros bench/bench_ros.cpp)
target_include_directories(tagloc_bench_ros PRIVATE src/ros ${catkin_INCLUDE_DIRS})
target_link_libraries(tagloc_bench_ros tagloc_sim_ros ${catkin_LIBRARIES})
target_compile_options(tagloc_bench_ros PRIVATE ${TAGLOC_WARNINGS})
add_dependencies(tagloc_bench_ros ${catkin_EXPORTED_TARGETS})
add_custom_target(tagloc_bench DEPENDS tagloc_bench_localisation tagloc_bench_latency tagloc_bench_ros tagloc_render
  tagloc_make_bags
  tagloc_fixtures tagloc_localisation_nodelet tagloc_registration_nodelet)
if(CATKIN_ENABLE_TESTING)
  # The tracking path's poses equal the full-frame path's where both see the same tags (rendered lab frames).
  catkin_add_gtest(tagloc_tracking-test bench/test_tracking.cpp)
  target_link_libraries(tagloc_tracking-test tagloc_sim)
  target_compile_options(tagloc_tracking-test PRIVATE ${TAGLOC_WARNINGS})

  # The localisation nodelet's per-image core on rendered frames (no ROS).
  catkin_add_gtest(tagloc_localisation_pipeline-test bench/test_localisation_pipeline.cpp)
  target_link_libraries(tagloc_localisation_pipeline-test tagloc_sim)
  target_compile_options(tagloc_localisation_pipeline-test PRIVATE ${TAGLOC_WARNINGS})
endif()
