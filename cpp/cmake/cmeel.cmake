# multiarm_sca_cmeel_prefix(): _cmeel_prefix, the cmeel prefix of the Python environment (the
# Eigen, proxsuite and pin wheels install their headers, libraries and CMake packages there;
# `python -m cmeel cmake`), found once; empty without Python or cmeel.
macro(multiarm_sca_cmeel_prefix)
  if(NOT DEFINED _cmeel_prefix)
    set(_cmeel_prefix "")
    find_package(Python 3.10 COMPONENTS Interpreter QUIET)
    if(Python_EXECUTABLE)
      execute_process(
        COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
        OUTPUT_VARIABLE _cmeel_prefix OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
    endif()
  endif()
endmacro()
