# A user project of the installed package (the CMake side of a ros2_control plugin): it asks
# for the components in MULTIARM_SCA_COMPONENTS (default: nearfield) and builds a program on
# the near field (coal). Configured, built and run by cmake/test_find_package.cmake.
cmake_minimum_required(VERSION 3.18)
project(multiarm_sca_find_package LANGUAGES CXX)
set(MULTIARM_SCA_COMPONENTS nearfield CACHE STRING "Components to require")
find_package(multiarm_sca 0.1 CONFIG REQUIRED COMPONENTS ${MULTIARM_SCA_COMPONENTS})
add_executable(near_two_boxes near_two_boxes.cpp)
target_link_libraries(near_two_boxes PRIVATE multiarm_sca::nearfield)
