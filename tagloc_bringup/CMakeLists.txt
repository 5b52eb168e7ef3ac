cmake_minimum_required(VERSION 3.10)
project(tagloc_bringup)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(TAGLOC_WARNINGS -Wall -Wextra -Werror)

find_package(catkin REQUIRED COMPONENTS tagloc_localisation tagloc_msgs)
catkin_package()
