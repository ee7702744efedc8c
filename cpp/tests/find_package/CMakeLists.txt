# A user project of multiarm_sca (the CMake side of a ros2_control plugin) that builds a
# program on the near field (coal): against the installed package, asking for the components
# in MULTIARM_SCA_COMPONENTS (default: nearfield), or with MULTIARM_SCA_SOURCE (the cpp/
# folder) through add_subdirectory. Configured, built and run by cmake/test_find_package.cmake.
cmake_minimum_required(VERSION 3.18)
project(multiarm_sca_find_package LANGUAGES CXX)
set(MULTIARM_SCA_SOURCE "" CACHE PATH "multiarm_sca's cpp/ folder: add_subdirectory, not find_package")
if(MULTIARM_SCA_SOURCE)
  add_subdirectory(${MULTIARM_SCA_SOURCE} multiarm_sca)
  if(NOT TARGET multiarm_sca::nearfield)
    message(FATAL_ERROR "multiarm_sca::nearfield is not defined (coal not found)")
  endif()
else()
  set(MULTIARM_SCA_COMPONENTS nearfield CACHE STRING "Components to require")
  find_package(multiarm_sca 0.1 CONFIG REQUIRED COMPONENTS ${MULTIARM_SCA_COMPONENTS})
endif()
add_executable(near_two_boxes near_two_boxes.cpp)
target_link_libraries(near_two_boxes PRIVATE multiarm_sca::nearfield)
