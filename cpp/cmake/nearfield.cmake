# multiarm_sca::nearfield: the exact near field (nearfield.hpp, and with multiarm_sca::step
# nearfield_step.hpp), header-only on coal's C++ library (a system/CMake-prefix install, else
# the one the pin wheel of the Python environment ships). Without coal the target is left out
# and the Python extension has no NearFieldEvaluator (the near field then runs in Python).
option(MULTIARM_SCA_BUILD_NEARFIELD "Build the near field (needs coal's C++ library)" ON)
if(MULTIARM_SCA_BUILD_NEARFIELD)
  set(Boost_NO_WARN_NEW_VERSIONS ON)  # coal finds the pin wheel's Boost, newer than FindBoost
  find_package(coal CONFIG QUIET)
  if(NOT coal_FOUND)
    multiarm_sca_cmeel_prefix()
    if(_cmeel_prefix)
      list(APPEND CMAKE_PREFIX_PATH ${_cmeel_prefix})
      find_package(coal CONFIG QUIET)
    endif()
  endif()
  if(coal_FOUND)
    add_library(multiarm_sca_nearfield INTERFACE)
    add_library(multiarm_sca::nearfield ALIAS multiarm_sca_nearfield)
    target_link_libraries(multiarm_sca_nearfield INTERFACE multiarm_sca_gamma coal::coal)
    set_target_properties(multiarm_sca_nearfield PROPERTIES EXPORT_NAME nearfield)
    message(STATUS "multiarm_sca: near field with coal ${coal_VERSION} from ${coal_DIR}")
  else()
    message(STATUS "multiarm_sca: coal not found, no near field")
  endif()
endif()
