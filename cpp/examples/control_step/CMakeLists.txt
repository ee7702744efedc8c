# A fixed-rate loop around the whole control step (kinematics, Γ, QP) in C++. Works two ways, as
# a plugin would: inside the multiarm_sca build (add_subdirectory, built when proxsuite's
# headers are found: the target multiarm_sca::step exists), or standalone against an installed
# multiarm_sca:
#   cmake -S cpp/examples/control_step -B build-step -DCMAKE_PREFIX_PATH="<prefix>;<cmeel prefix>"
cmake_minimum_required(VERSION 3.18)
project(multiarm_sca_control_step LANGUAGES CXX)
if(NOT TARGET multiarm_sca::step)
  find_package(multiarm_sca 0.1 CONFIG REQUIRED COMPONENTS step)
endif()
add_executable(control_step control_step.cpp)
target_link_libraries(control_step PRIVATE multiarm_sca::step)
