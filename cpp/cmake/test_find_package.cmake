# The find_package story, run by CTest (cmake -P): install this build into a scratch prefix,
# then configure, build and run against the installed package (not the build tree):
#   examples/control_loop (multiarm_sca::gamma), examples/control_step (multiarm_sca::step) and
#   tests/find_package (multiarm_sca::nearfield), where this build has them, and that project
#   with multiarm_sca inside it (add_subdirectory); and check that a required component whose
#   dependency is missing fails with its reason.
# -D: BUILD_DIR, SOURCE_DIR, WORK, DEP_PREFIX (Eigen's, proxsuite's and coal's prefixes,
# %-separated), GENERATOR, VECTORS, MODEL (a model of the step scene), HAVE_STEP,
# HAVE_NEARFIELD.
string(REPLACE "%" ";" DEP_PREFIX "${DEP_PREFIX}")
set(prefix "${WORK}/prefix")
file(REMOVE_RECURSE "${WORK}")

# run(what pattern COMMAND...): the command must succeed and its output match the pattern
function(run what pattern)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  string(REPLACE ";" " " cmd "${ARGN}")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${what}: failed (${rc}): ${cmd}\n${out}")
  endif()
  if(NOT out MATCHES "${pattern}")
    message(FATAL_ERROR "${what}: the output of ${cmd} does not match '${pattern}':\n${out}")
  endif()
  if(what)
    message(STATUS "ok: ${what}")
  endif()
endfunction()

# refused(what pattern SOURCE BUILD ARGS...): configuring SOURCE must fail, saying the pattern
function(refused what pattern source build)
  execute_process(COMMAND ${CMAKE_COMMAND} -S "${source}" -B "${build}" ${gen} ${ARGN}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(rc EQUAL 0)
    message(FATAL_ERROR "${what}: configured, but it should have failed")
  endif()
  if(NOT out MATCHES "${pattern}")
    message(FATAL_ERROR "${what}: the error does not match '${pattern}':\n${out}")
  endif()
  message(STATUS "ok: ${what}")
endfunction()

# configure, build and run a project: build(NAME SOURCE what pattern PROGRAM ARGS...)
function(build name source what pattern program)
  run("" "" ${CMAKE_COMMAND} -S "${source}" -B "${WORK}/${name}" ${gen} ${extra})
  run("" "" ${CMAKE_COMMAND} --build "${WORK}/${name}")
  run("${what}" "${pattern}" "${WORK}/${name}/${program}" ${ARGN})
endfunction()

set(gen)
if(GENERATOR)
  set(gen -G "${GENERATOR}")
endif()
# the prefixes for every configure below, through the environment (a list argument would be
# split by the calls in between)
string(REPLACE ";" ":" paths "${prefix};${DEP_PREFIX}")
set(ENV{CMAKE_PREFIX_PATH} "${paths}")
set(extra)

run("" "" ${CMAKE_COMMAND} --install "${BUILD_DIR}" --prefix "${prefix}")
# Γ only (no fingerprint check: the model is synthetic)
build(control_loop "${SOURCE_DIR}/examples/control_loop"
      "control_loop against the installed package" "25 steps.*min Γ"
      control_loop "${VECTORS}/points.npz" - 500 0.05)
if(HAVE_STEP)
  build(control_step "${SOURCE_DIR}/examples/control_step"
        "control_step against the installed package" "25 steps: step median.*0 refused"
        control_step "${VECTORS}/step/panda-pair.step.npz" "${MODEL}" 500 0.05)
  refused("without proxsuite's headers the step is refused"
          "step: proxsuite's headers.*not found" "${SOURCE_DIR}/examples/control_step"
          "${WORK}/no_proxsuite" -DMULTIARM_SCA_PROXSUITE_INCLUDE=/nonexistent)
endif()
if(HAVE_NEARFIELD)
  build(nearfield "${SOURCE_DIR}/tests/find_package"
        "the near field against the installed package" "rows 1, distance 0.300000"
        near_two_boxes)
  set(extra "-DMULTIARM_SCA_SOURCE=${SOURCE_DIR}")  # multiarm_sca inside the project
  build(subdirectory "${SOURCE_DIR}/tests/find_package"
        "the near field through add_subdirectory" "rows 1, distance 0.300000" near_two_boxes)
  set(extra)
  refused("without coal the near field is refused"
          "nearfield: coal not found, add coal's prefix" "${SOURCE_DIR}/tests/find_package"
          "${WORK}/no_coal" -DCMAKE_DISABLE_FIND_PACKAGE_coal=ON)
endif()
refused("an unknown component is refused" "unknown component 'qp'"
        "${SOURCE_DIR}/tests/find_package" "${WORK}/unknown" -DMULTIARM_SCA_COMPONENTS=qp)
