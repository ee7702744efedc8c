# multiarm_sca C++: the header-only Γ evaluator (Eigen), its tests, example, benchmark and
# (built by scikit-build-core) the Python extension multiarm_sca_native.
cmake_minimum_required(VERSION 3.18)
project(multiarm_sca VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

set(_default_tests OFF)
set(_default_python OFF)
if(SKBUILD)  # built by scikit-build-core (pip install ./cpp): the extension only
  set(_default_python ON)
elseif(PROJECT_IS_TOP_LEVEL)
  set(_default_tests ON)
endif()
option(MULTIARM_SCA_BUILD_TESTS "Build the C++ tests (CTest)" ${_default_tests})
option(MULTIARM_SCA_BUILD_EXAMPLES "Build the example and the benchmark" ${_default_tests})
option(MULTIARM_SCA_BUILD_PYTHON "Build the Python extension multiarm_sca_native" ${_default_python})
option(MULTIARM_SCA_NATIVE_ARCH "Compile tests/benchmarks with -march=native (local use only)" OFF)

# Eigen: a system/CMake-prefix install, else the cmeel-eigen wheel of the Python environment
include(cmake/cmeel.cmake)
find_package(Eigen3 3.3 CONFIG QUIET)
if(NOT Eigen3_FOUND)
  multiarm_sca_cmeel_prefix()
  list(APPEND CMAKE_PREFIX_PATH ${_cmeel_prefix})
  find_package(Eigen3 3.3 CONFIG REQUIRED)
endif()

add_library(multiarm_sca_gamma INTERFACE)
add_library(multiarm_sca::gamma ALIAS multiarm_sca_gamma)
target_include_directories(multiarm_sca_gamma INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(multiarm_sca_gamma INTERFACE Eigen3::Eigen)
target_compile_features(multiarm_sca_gamma INTERFACE cxx_std_17)
# GCC notes that 64-byte vectors change the ABI of non-inlined functions; the kernel inlines them
target_compile_options(multiarm_sca_gamma INTERFACE $<$<CXX_COMPILER_ID:GNU>:-Wno-psabi>)
set_target_properties(multiarm_sca_gamma PROPERTIES EXPORT_NAME gamma)

include(cmake/step.cmake)  # multiarm_sca::step (kinematics + QP step) if proxsuite is found
include(cmake/nearfield.cmake)  # multiarm_sca::nearfield (the exact near field) if coal is found

if(MULTIARM_SCA_BUILD_TESTS)
  enable_testing()
  add_executable(test_gamma tests/test_gamma.cpp)
  target_link_libraries(test_gamma PRIVATE multiarm_sca::gamma)
  # Eigen's malloc check and assertions on in the tests (they are off with NDEBUG)
  target_compile_definitions(test_gamma PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  target_compile_options(test_gamma PRIVATE -UNDEBUG)
  set(MULTIARM_SCA_VECTORS "${CMAKE_CURRENT_SOURCE_DIR}/tests/vectors" CACHE PATH
      "Folder of the shared test vectors (tests/_native_vectors.py)")
  add_test(NAME gamma_vectors COMMAND test_gamma vectors "${MULTIARM_SCA_VECTORS}")
  add_test(NAME gamma_refuses_corrupt COMMAND test_gamma corrupt "${MULTIARM_SCA_VECTORS}")
  add_test(NAME gamma_no_allocation COMMAND test_gamma noalloc "${MULTIARM_SCA_VECTORS}")
  add_test(NAME sha256 COMMAND test_gamma sha256 "${MULTIARM_SCA_VECTORS}")
  if(TARGET multiarm_sca_step)
    include(cmake/step_tests.cmake)
  endif()
  # the numerics under every copy of the Γ kernel (MULTIARM_SCA_KERNEL, x86-64): a copy this
  # processor cannot run is reported as skipped
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|amd64")
    foreach(_copy avx512 avx2 baseline)
      add_test(NAME gamma_vectors_${_copy} COMMAND test_gamma vectors "${MULTIARM_SCA_VECTORS}")
      set(_forced gamma_vectors_${_copy})
      if(TARGET multiarm_sca_step)
        add_test(NAME step_qp_${_copy} COMMAND test_step step "${MULTIARM_SCA_VECTORS}")
        list(APPEND _forced step_qp_${_copy})
      endif()
      set_tests_properties(${_forced} PROPERTIES ENVIRONMENT MULTIARM_SCA_KERNEL=${_copy}
                           SKIP_RETURN_CODE 77)
    endforeach()
  endif()
  # the installed package: find_package(multiarm_sca) from the examples and a user project
  set(_deps ${CMAKE_PREFIX_PATH} ${_cmeel_prefix})
  string(REPLACE ";" "%" _deps "${_deps}")
  set(_have_step OFF)
  set(_have_nearfield OFF)
  if(TARGET multiarm_sca_step)
    set(_have_step ON)
  endif()
  if(TARGET multiarm_sca_nearfield)
    set(_have_nearfield ON)
  endif()
  add_test(NAME find_package_installed COMMAND ${CMAKE_COMMAND}
    -DBUILD_DIR=${CMAKE_BINARY_DIR} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}
    -DWORK=${CMAKE_BINARY_DIR}/find_package_test -DDEP_PREFIX=${_deps}
    -DGENERATOR=${CMAKE_GENERATOR} -DVECTORS=${MULTIARM_SCA_VECTORS}
    -DMODEL=${CMAKE_CURRENT_SOURCE_DIR}/../src/multiarm_sca/models/panda-pair.npz
    -DHAVE_STEP=${_have_step} -DHAVE_NEARFIELD=${_have_nearfield}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/test_find_package.cmake)
endif()

if(MULTIARM_SCA_BUILD_EXAMPLES)
  add_executable(bench_gamma bench/bench_gamma.cpp)
  target_link_libraries(bench_gamma PRIVATE multiarm_sca::gamma)
  add_subdirectory(examples/control_loop)
  if(TARGET multiarm_sca_step)
    add_subdirectory(examples/control_step)
  endif()
  if(MULTIARM_SCA_NATIVE_ARCH)
    target_compile_options(bench_gamma PRIVATE -march=native)
  endif()
endif()

if(MULTIARM_SCA_BUILD_PYTHON)
  find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
  find_package(nanobind CONFIG REQUIRED)
  # NOMINSIZE: -O3 as the rest (nanobind would compile for size)
  nanobind_add_module(multiarm_sca_native NB_STATIC NOMINSIZE python/native.cpp
                      python/nearfield_bindings.cpp python/clearance_bindings.cpp)
  target_link_libraries(multiarm_sca_native PRIVATE multiarm_sca::gamma)
  # the compiled near field: coal's C++ library (cmake/nearfield.cmake), else left out
  if(TARGET multiarm_sca_nearfield)
    target_link_libraries(multiarm_sca_native PRIVATE multiarm_sca::nearfield)
    target_compile_definitions(multiarm_sca_native PRIVATE MULTIARM_SCA_WITH_COAL)
    get_target_property(_coal_lib coal::coal IMPORTED_LOCATION_RELEASE)
    get_filename_component(_coal_dir "${_coal_lib}" DIRECTORY)
    set_target_properties(multiarm_sca_native PROPERTIES
      INSTALL_RPATH "$ORIGIN/cmeel.prefix/lib;${_coal_dir}")
  else()
    message(STATUS "coal not found: multiarm_sca_native without the near field")
  endif()
  if(TARGET multiarm_sca_step)
    target_sources(multiarm_sca_native PRIVATE python/step_bindings.cpp)
    target_link_libraries(multiarm_sca_native PRIVATE multiarm_sca::step)
    target_compile_definitions(multiarm_sca_native PRIVATE MULTIARM_SCA_WITH_STEP)
  endif()
  install(TARGETS multiarm_sca_native LIBRARY DESTINATION .)
endif()

# the installable CMake package (cmake/install.cmake): find_package(multiarm_sca) gives
# multiarm_sca::gamma, and multiarm_sca::step and multiarm_sca::nearfield where they were built
if(NOT SKBUILD)
  include(cmake/install.cmake)
endif()
