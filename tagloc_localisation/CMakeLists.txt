cmake_minimum_required(VERSION 3.10)
project(tagloc_localisation)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(TAGLOC_WARNINGS -Wall -Wextra -Werror)

set(CATKIN_DEPS roscpp nodelet pluginlib tf2 tf2_ros tf2_eigen tf2_geometry_msgs sensor_msgs geometry_msgs nav_msgs
    std_srvs visualization_msgs cv_bridge image_transport diagnostic_updater tagloc_msgs)
find_package(catkin REQUIRED COMPONENTS ${CATKIN_DEPS})
find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc calib3d)
include(cmake/tagloc_apriltag.cmake) # AprilTag 3 of any shape: TAGLOC_APRILTAG_LIBRARIES
find_package(yaml-cpp REQUIRED)
find_package(Ceres REQUIRED)

catkin_package(
  INCLUDE_DIRS include ${EIGEN3_INCLUDE_DIR}
  LIBRARIES tagloc_core tagloc_ros_common
  CATKIN_DEPENDS ${CATKIN_DEPS}
  DEPENDS OpenCV
)

# ---- ROS-free core: shared by registration, localisation and the synthetic scenes -------------------------------
add_library(tagloc_core
  src/core/se3.cpp
  src/core/camera_model.cpp
  src/core/detector.cpp
  src/core/tag_pose.cpp
  src/core/tag_map.cpp
  src/core/tag_graph.cpp
  src/core/vehicle_pose.cpp
  src/core/corner_noise.cpp
  src/core/attitude.cpp
  src/core/odometry_filter.cpp
  src/core/motion_filter.cpp
)
target_include_directories(tagloc_core PUBLIC include ${EIGEN3_INCLUDE_DIR} ${OpenCV_INCLUDE_DIRS}
  PRIVATE ${YAML_CPP_INCLUDE_DIR} ${CERES_INCLUDE_DIRS} ${TAGLOC_APRILTAG_INCLUDE_DIRS})
target_link_libraries(tagloc_core PUBLIC ${OpenCV_LIBS} PRIVATE ${TAGLOC_APRILTAG_LIBRARIES} ${YAML_CPP_LIBRARIES} ${CERES_LIBRARIES})
target_compile_options(tagloc_core PRIVATE ${TAGLOC_WARNINGS})
if(TAGLOC_APRILTAG_SMALL_CLUSTER_POOL)
  target_compile_definitions(tagloc_core PRIVATE TAGLOC_APRILTAG_SMALL_CLUSTER_POOL)
endif()

install(TARGETS tagloc_core
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_GLOBAL_BIN_DESTINATION})
install(DIRECTORY include/${PROJECT_NAME}/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})

# ---- tests ---------------------------------------------------------------------------------------------------------
if(CATKIN_ENABLE_TESTING)
  catkin_add_gtest(tagloc_core-test
    test/core/test_se3.cpp
    test/core/test_camera_model.cpp
    test/core/test_tag_pose.cpp
    test/core/test_tag_map.cpp
    test/core/test_tag_map_limits.cpp
    test/core/test_tag_graph.cpp
    test/core/test_vehicle_pose.cpp
    test/core/test_detector.cpp
    test/core/test_attitude.cpp
    test/core/test_odometry_filter.cpp
    test/core/test_motion_filter.cpp
    test/core/test_tag_tracker.cpp
  )
  target_link_libraries(tagloc_core-test tagloc_core ${TAGLOC_APRILTAG_LIBRARIES})
  target_include_directories(tagloc_core-test PRIVATE ${TAGLOC_APRILTAG_INCLUDE_DIRS})
  target_compile_options(tagloc_core-test PRIVATE ${TAGLOC_WARNINGS})
endif()

# ---- localisation: per-image estimators (ROS-free, part of tagloc_core), ROS wrapper, nodelet, node -------------
target_sources(tagloc_core PRIVATE src/core/fused_pose.cpp src/core/tag_tracker.cpp src/core/localisation_params.cpp
  src/core/localisation_pipeline.cpp)

# ROS helpers shared by both nodelets (image checks and mono8, camera_info, messages, parameters): ros_common.h.
add_library(tagloc_ros_common src/ros_common.cpp)
target_include_directories(tagloc_ros_common PUBLIC include ${catkin_INCLUDE_DIRS})
target_link_libraries(tagloc_ros_common PUBLIC tagloc_core ${catkin_LIBRARIES})
add_dependencies(tagloc_ros_common ${catkin_EXPORTED_TARGETS})
target_compile_options(tagloc_ros_common PRIVATE ${TAGLOC_WARNINGS})

# ROS wrapper (one library), nodelet plugin, standalone node.
add_library(tagloc_localisation_ros src/localisation_ros.cpp)
target_include_directories(tagloc_localisation_ros PUBLIC include ${catkin_INCLUDE_DIRS})
target_link_libraries(tagloc_localisation_ros tagloc_ros_common tagloc_core ${catkin_LIBRARIES})
add_dependencies(tagloc_localisation_ros ${catkin_EXPORTED_TARGETS})
target_compile_options(tagloc_localisation_ros PRIVATE ${TAGLOC_WARNINGS})

add_library(tagloc_localisation_nodelet src/nodelets/localisation_nodelet.cpp)
target_link_libraries(tagloc_localisation_nodelet tagloc_localisation_ros ${catkin_LIBRARIES})
target_compile_options(tagloc_localisation_nodelet PRIVATE ${TAGLOC_WARNINGS})

add_executable(tagloc_localisation_node src/localisation_node.cpp)
target_link_libraries(tagloc_localisation_node tagloc_localisation_ros ${catkin_LIBRARIES})
target_compile_options(tagloc_localisation_node PRIVATE ${TAGLOC_WARNINGS})

# The launch files' nodelet manager: loads their nodelet in its own process and publishes the mounts as static tf.
add_executable(tagloc_manager src/manager_node.cpp)
target_link_libraries(tagloc_manager tagloc_ros_common ${catkin_LIBRARIES})
target_compile_options(tagloc_manager PRIVATE ${TAGLOC_WARNINGS})

install(TARGETS tagloc_ros_common tagloc_localisation_ros tagloc_localisation_nodelet tagloc_localisation_node
  tagloc_manager
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
install(FILES nodelet_plugins.xml DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
install(DIRECTORY config DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

if(CATKIN_ENABLE_TESTING)
  catkin_add_gtest(tagloc_fused_pose-test test/test_fused_pose.cpp)
  target_link_libraries(tagloc_fused_pose-test tagloc_core)
  target_compile_options(tagloc_fused_pose-test PRIVATE ${TAGLOC_WARNINGS})

  catkin_add_gtest(tagloc_ros_common-test test/ros/test_ros_common.cpp)
  target_link_libraries(tagloc_ros_common-test tagloc_ros_common)
  target_compile_options(tagloc_ros_common-test PRIVATE ${TAGLOC_WARNINGS})

  # The nodelet's defaults (no master): its parameter structs against config/localisation.yaml, the README table and
  # the names readParameters() reads (one source of truth: the structs).
  catkin_add_gtest(tagloc_localisation_defaults-test test/test_localisation_defaults.cpp)
  target_link_libraries(tagloc_localisation_defaults-test tagloc_ros_common ${YAML_CPP_LIBRARIES})
  target_include_directories(tagloc_localisation_defaults-test PRIVATE ${YAML_CPP_INCLUDE_DIR})
  target_compile_definitions(tagloc_localisation_defaults-test PRIVATE
    TAGLOC_LOCALISATION_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
  target_compile_options(tagloc_localisation_defaults-test PRIVATE ${TAGLOC_WARNINGS})

  # rostests on the synthetic lab (and net pen) bags, written into the build folder by the target tagloc_fixtures (tagloc_bringup,
  # configured after this package: target dependencies are resolved when the build system is generated, so naming it
  # here works; cmake_language(DEFER) would need CMake 3.19, newer than Noetic's 3.16).
  find_package(rostest REQUIRED)
  set(TAGLOC_FIXTURES_DIR ${CMAKE_BINARY_DIR}/tagloc_fixtures)
  foreach(t localisation_bag_fused localisation_bag_imu localisation_bag_imu_netpen_frame localisation_bag_best_tag
      localisation_reload localisation_inputs)
    add_rostest(test/${t}.test DEPENDENCIES tagloc_localisation_nodelet tagloc_fixtures
      ARGS fixtures:=${TAGLOC_FIXTURES_DIR})
  endforeach()
  # ~odometry: an image gap (ros/topic_gap_relay.py), ~pose beside it, sensors that stop, the tank's IMU turned and
  # off the origin, the net pen's 5 s looking away, and the checker's own evaluation on odometry made from the truth.
  foreach(t localisation_bag_odometry localisation_odometry_sensor_cut
      localisation_bag_odometry_tank localisation_bag_odometry_netpen_frame odometry_checker_selftest)
    add_rostest(test/${t}.test DEPENDENCIES tagloc_localisation_nodelet tagloc_fixtures
      ARGS fixtures:=${TAGLOC_FIXTURES_DIR})
  endforeach()
  # Hostile images, camera_info, stamps and map files into localisation.launch (ros/hostile_checker.py).
  add_rostest(test/localisation_hostile.test DEPENDENCIES tagloc_localisation_nodelet tagloc_manager tagloc_fixtures
    ARGS fixtures:=${TAGLOC_FIXTURES_DIR})
  # The launch files' process layout: one tagloc_manager with the nodelet and the mounts (ros/launch_checker.py).
  foreach(t launch_localisation launch_registration)
    add_rostest(test/${t}.test DEPENDENCIES tagloc_localisation_nodelet tagloc_manager tagloc_fixtures
      ARGS fixtures:=${TAGLOC_FIXTURES_DIR})
  endforeach()

  # The localisation wrapper's parameters, in-process with a master (no fixtures): a wrong type is FATAL.
  add_rostest_gtest(tagloc_localisation_params-test test/localisation_params.test test/ros/test_localisation_params.cpp)
  target_link_libraries(tagloc_localisation_params-test tagloc_localisation_ros)
  target_compile_options(tagloc_localisation_params-test PRIVATE ${TAGLOC_WARNINGS})
endif()
