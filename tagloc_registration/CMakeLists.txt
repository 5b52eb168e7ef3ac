cmake_minimum_required(VERSION 3.10)
project(tagloc_registration)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(TAGLOC_WARNINGS -Wall -Wextra -Werror)

set(CATKIN_DEPS tagloc_localisation tagloc_msgs roscpp nodelet pluginlib tf2_ros tf2_eigen sensor_msgs geometry_msgs
    std_msgs std_srvs visualization_msgs cv_bridge image_transport diagnostic_updater)
find_package(catkin REQUIRED COMPONENTS ${CATKIN_DEPS})
find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
find_package(Ceres REQUIRED)
find_package(yaml-cpp REQUIRED)

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES tagloc_registration_core tagloc_registration_ros
  CATKIN_DEPENDS ${CATKIN_DEPS}
)

# ---- ROS-free core: pair estimation, pose graph, registration state ----------------------------------------------
# tagloc_core (tagloc_localisation) comes through catkin; no ROS header is used here and only tagloc_core (plus
# Ceres) is linked, not the ROS libraries in catkin_LIBRARIES.
set(TAGLOC_CORE_LIBRARIES ${catkin_LIBRARIES})
list(FILTER TAGLOC_CORE_LIBRARIES INCLUDE REGEX "tagloc_core")
add_library(tagloc_registration_core
  src/core/gravity_estimator.cpp
  src/core/pair_collector.cpp
  src/core/pair_estimator.cpp
  src/core/pose_graph.cpp
  src/core/registrar.cpp
  src/core/registration_params.cpp
)
target_include_directories(tagloc_registration_core PUBLIC include ${catkin_INCLUDE_DIRS} ${EIGEN3_INCLUDE_DIR}
  PRIVATE ${CERES_INCLUDE_DIRS})
target_link_libraries(tagloc_registration_core PUBLIC ${TAGLOC_CORE_LIBRARIES} ${OpenCV_LIBS} PRIVATE ${CERES_LIBRARIES})
target_compile_options(tagloc_registration_core PRIVATE ${TAGLOC_WARNINGS})
add_dependencies(tagloc_registration_core ${catkin_EXPORTED_TARGETS})

# ---- ROS wrapper --------------------------------------------------------------------------------------------------
add_library(tagloc_registration_ros src/registration_ros.cpp)
target_include_directories(tagloc_registration_ros PUBLIC include ${catkin_INCLUDE_DIRS})
target_link_libraries(tagloc_registration_ros PUBLIC tagloc_registration_core ${catkin_LIBRARIES})
target_compile_options(tagloc_registration_ros PRIVATE ${TAGLOC_WARNINGS})
add_dependencies(tagloc_registration_ros ${catkin_EXPORTED_TARGETS})

# ---- nodelet plugin -----------------------------------------------------------------------------------------------
add_library(tagloc_registration_nodelet src/nodelets/registration_nodelet.cpp)
target_link_libraries(tagloc_registration_nodelet tagloc_registration_ros ${catkin_LIBRARIES})
target_compile_options(tagloc_registration_nodelet PRIVATE ${TAGLOC_WARNINGS})

install(TARGETS tagloc_registration_core tagloc_registration_ros tagloc_registration_nodelet
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_GLOBAL_BIN_DESTINATION})
install(DIRECTORY include/${PROJECT_NAME}/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(FILES nodelet_plugins.xml DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
install(DIRECTORY config test DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

# ---- tests --------------------------------------------------------------------------------------------------------
if(CATKIN_ENABLE_TESTING)
  catkin_add_gtest(tagloc_registration_core-test
    test/test_main.cpp
    test/test_gravity_estimator.cpp
    test/test_pair_estimator.cpp
    test/test_pose_graph.cpp
    test/test_registrar.cpp
    test/test_pair_collector.cpp
    test/test_registration_params.cpp
  )
  target_link_libraries(tagloc_registration_core-test tagloc_registration_core ${YAML_CPP_LIBRARIES})
  target_include_directories(tagloc_registration_core-test PRIVATE ${YAML_CPP_INCLUDE_DIR})
  # The defaults test reads the package's parameter file and README (one source of truth: the parameter struct).
  target_compile_definitions(tagloc_registration_core-test PRIVATE
    TAGLOC_REGISTRATION_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
  target_compile_options(tagloc_registration_core-test PRIVATE ${TAGLOC_WARNINGS})

  find_package(rostest REQUIRED)
  # Maps are written inside the build folder, so that test runs of several checkouts on one machine never share a file.
  # The lab bag comes from the sim part of tagloc_bringup (target tagloc_fixtures, possibly configured after this
  # package: target dependencies are resolved when the build system is generated).
  if(TARGET tagloc_fixtures OR EXISTS ${CMAKE_SOURCE_DIR}/tagloc_bringup/scenes/lab.yaml)
    add_rostest(test/registration_services.test DEPENDENCIES tagloc_fixtures tagloc_registration_nodelet
      ARGS fixtures:=${CMAKE_BINARY_DIR}/tagloc_fixtures
      map_path:=${CMAKE_BINARY_DIR}/tagloc_registration_services_test_map.yaml)
    add_rostest(test/registration_lab.test DEPENDENCIES tagloc_fixtures tagloc_registration_nodelet
      ARGS fixtures:=${CMAKE_BINARY_DIR}/tagloc_fixtures map_path:=${CMAKE_BINARY_DIR}/tagloc_registration_lab_test_map.yaml)
    add_rostest(test/registration_gravity.test DEPENDENCIES tagloc_fixtures tagloc_registration_nodelet
      ARGS fixtures:=${CMAKE_BINARY_DIR}/tagloc_fixtures
      map_path:=${CMAKE_BINARY_DIR}/tagloc_registration_gravity_test_map.yaml)
    add_rostest(test/registration_gravity_bag.test DEPENDENCIES tagloc_fixtures tagloc_registration_nodelet
      ARGS fixtures:=${CMAKE_BINARY_DIR}/tagloc_fixtures
      map_path:=${CMAKE_BINARY_DIR}/tagloc_registration_gravity_bag_test_map.yaml)
    # Both nodelets loaded and unloaded 30 times each into one manager while images flow: services, output, manager
    # RSS (docs/ROBUSTNESS.md).
    catkin_add_executable_with_gtest(tagloc_nodelet_cycles-test test/test_nodelet_cycles.cpp EXCLUDE_FROM_ALL)
    target_link_libraries(tagloc_nodelet_cycles-test ${catkin_LIBRARIES})
    add_dependencies(tagloc_nodelet_cycles-test ${catkin_EXPORTED_TARGETS})
    target_compile_options(tagloc_nodelet_cycles-test PRIVATE ${TAGLOC_WARNINGS})
    add_rostest(test/nodelet_cycles.test DEPENDENCIES tagloc_nodelet_cycles-test tagloc_fixtures
      tagloc_registration_nodelet tagloc_localisation_nodelet
      ARGS fixtures:=${CMAKE_BINARY_DIR}/tagloc_fixtures
      map_path:=${CMAKE_BINARY_DIR}/tagloc_nodelet_cycles_test_map.yaml)
  else()
    message(STATUS "tagloc_registration: no tagloc_fixtures: the services and lab rostests are skipped")
  endif()
endif()
