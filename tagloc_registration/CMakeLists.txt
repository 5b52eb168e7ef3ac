cmake_minimum_required(VERSION 3.10)
project(tagloc_registration)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(TAGLOC_WARNINGS -Wall -Wextra -Werror)

set(CATKIN_DEPS tagloc_localisation tagloc_msgs roscpp nodelet pluginlib tf2_ros tf2_eigen sensor_msgs geometry_msgs
    std_srvs visualization_msgs cv_bridge image_transport diagnostic_updater)
find_package(catkin REQUIRED COMPONENTS ${CATKIN_DEPS})

catkin_package(CATKIN_DEPENDS ${CATKIN_DEPS})
