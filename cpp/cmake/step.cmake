# multiarm_sca::step: the kinematics and the control step (kinematics.hpp, step.hpp), header-only
# on Eigen and proxsuite's dense solver (its headers: a system/CMake-prefix install, else the
# proxsuite wheel of the Python environment). Without proxsuite only multiarm_sca::gamma is
# built and the Python extension has no Kinematics/Step (the controller then runs in Python).
option(MULTIARM_SCA_BUILD_STEP "Build the control step (needs proxsuite's headers)" ON)
if(MULTIARM_SCA_BUILD_STEP)
  multiarm_sca_cmeel_prefix()
  find_path(MULTIARM_SCA_PROXSUITE_INCLUDE proxsuite/proxqp/dense/dense.hpp
            HINTS ${_cmeel_prefix}/include)
  if(MULTIARM_SCA_PROXSUITE_INCLUDE)
    add_library(multiarm_sca_step INTERFACE)
    add_library(multiarm_sca::step ALIAS multiarm_sca_step)
    target_include_directories(multiarm_sca_step INTERFACE
      $<BUILD_INTERFACE:${MULTIARM_SCA_PROXSUITE_INCLUDE}>)
    target_link_libraries(multiarm_sca_step INTERFACE multiarm_sca_gamma)
    set_target_properties(multiarm_sca_step PROPERTIES EXPORT_NAME step)
    message(STATUS "multiarm_sca: control step with proxsuite from ${MULTIARM_SCA_PROXSUITE_INCLUDE}")
  else()
    message(STATUS "multiarm_sca: proxsuite headers not found, no control step")
  endif()
endif()
