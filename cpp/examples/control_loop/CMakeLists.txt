# A fixed-rate control loop that evaluates a Γ model. Works two ways, as a plugin would:
#   inside the multiarm_sca build (add_subdirectory: the target multiarm_sca::gamma exists), or
#   standalone against an installed multiarm_sca:
#     cmake -S cpp/examples/control_loop -B build-example -DCMAKE_PREFIX_PATH="<prefix>;<eigen prefix>"
cmake_minimum_required(VERSION 3.18)
project(multiarm_sca_control_loop LANGUAGES CXX)
if(NOT TARGET multiarm_sca::gamma)
  find_package(multiarm_sca 0.1 CONFIG REQUIRED COMPONENTS gamma)
endif()
add_executable(control_loop control_loop.cpp)
target_link_libraries(control_loop PRIVATE multiarm_sca::gamma)
