cmake_minimum_required(VERSION 3.10)
project(tagloc_msgs)

find_package(catkin REQUIRED COMPONENTS message_generation std_msgs geometry_msgs)

add_message_files(FILES TagDetection.msg TagDetectionArray.msg PairInView.msg)
add_service_files(FILES RegisterPair.srv SaveMap.srv)
generate_messages(DEPENDENCIES std_msgs geometry_msgs)

catkin_package(CATKIN_DEPENDS message_runtime std_msgs geometry_msgs)
