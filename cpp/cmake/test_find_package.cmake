# The find_package story, run by CTest (cmake -P): install this build into a scratch prefix,
# then configure, build and run against the installed package (not the build tree):
#   examples/control_loop (multiarm_sca::gamma), examples/control_step (multiarm_sca::step) and
#   tests/find_package (multiarm_sca::nearfield), where this build has them, and that project
#   with multiarm_sca inside it (add_subdirectory); and check that a required component whose
#   dependency is missing fails with its reason.
# -D: BUILD_DIR, SOURCE_DIR, WORK, DEP_PREFIX (Eigen's, proxsuite's and coal's prefixes, ';'
# separated as %-joined), GENERATOR, VECTORS, MODEL (a model of the step scene), HAVE_STEP,
# HAVE_NEARFIELD.
string(REPLACE "%" ";" DEP_PREFIX "${DEP_PREFIX}")
set(prefix "${WORK}/prefix")
file(REMOVE_RECURSE "${WORK}")

function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    string(REPLACE ";" " " cmd "${ARGN}")
    message(FATAL_ERROR "failed (${rc}): ${cmd}\n${out}\n${err}")
  endif()
  set(out "${out}" PARENT_SCOPE)
endfunction()

function(expect what pattern)
  if(DEFINED rc AND NOT rc EQUAL 0 AND NOT refused)
    message(FATAL_ERROR "${what}: exit code ${rc}")
  endif()
  if(refused AND rc EQUAL 0)
    message(FATAL_ERROR "${what}: configured, but it should have failed")
  endif()
  if(NOT out MATCHES "${pattern}")
    message(FATAL_ERROR "${what}: output does not match '${pattern}':\n${out}")
  endif()
  message(STATUS "ok: ${what}")
endfunction()

set(gen)
if(GENERATOR)
  set(gen -G "${GENERATOR}")
endif()
# the prefixes for every configure below, through the environment (a list argument would be
# split by the calls in between)
string(REPLACE ";" ":" paths "${prefix};${DEP_PREFIX}")
set(ENV{CMAKE_PREFIX_PATH} "${paths}")
set(refused FALSE)

run(${CMAKE_COMMAND} --install "${BUILD_DIR}" --prefix "${prefix}")
# Γ only
run(${CMAKE_COMMAND} -S "${SOURCE_DIR}/examples/control_loop" -B "${WORK}/control_loop" ${gen}
   )
run(${CMAKE_COMMAND} --build "${WORK}/control_loop")
execute_process(  # (an empty argument, no fingerprint check: not through run())
  COMMAND "${WORK}/control_loop/control_loop" "${VECTORS}/points.npz" "" 500 0.05
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
expect("control_loop against the installed package" "25 steps.*min Γ")
unset(rc)
if(HAVE_STEP)
  run(${CMAKE_COMMAND} -S "${SOURCE_DIR}/examples/control_step" -B "${WORK}/control_step" ${gen}
     )
  run(${CMAKE_COMMAND} --build "${WORK}/control_step")
  run("${WORK}/control_step/control_step" "${VECTORS}/step/panda-pair.step.npz" "${MODEL}" 500 0.05)
  expect("control_step against the installed package" "25 steps: step median.*0 refused")
  # a missing dependency of a required component: its reason
  set(refused TRUE)
  execute_process(
    COMMAND ${CMAKE_COMMAND} -S "${SOURCE_DIR}/examples/control_step" -B "${WORK}/no_proxsuite"
            ${gen} -DMULTIARM_SCA_PROXSUITE_INCLUDE=/nonexistent
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  expect("without proxsuite's headers the step is refused" "step: proxsuite's headers.*not found")
  set(refused FALSE)
  unset(rc)
endif()
if(HAVE_NEARFIELD)
  run(${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/find_package" -B "${WORK}/nearfield" ${gen}
     )
  run(${CMAKE_COMMAND} --build "${WORK}/nearfield")
  run("${WORK}/nearfield/near_two_boxes")
  expect("the near field against the installed package" "rows 1, distance 0.300000")
  # the same user project with multiarm_sca inside it (add_subdirectory)
  run(${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/find_package" -B "${WORK}/subdirectory" ${gen}
      "-DMULTIARM_SCA_SOURCE=${SOURCE_DIR}")
  run(${CMAKE_COMMAND} --build "${WORK}/subdirectory")
  run("${WORK}/subdirectory/near_two_boxes")
  expect("the near field through add_subdirectory" "rows 1, distance 0.300000")
  set(refused TRUE)
  execute_process(
    COMMAND ${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/find_package" -B "${WORK}/no_coal" ${gen}
            -DCMAKE_DISABLE_FIND_PACKAGE_coal=ON
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  expect("without coal the near field is refused" "nearfield: coal not found, add coal's prefix")
  set(refused FALSE)
  unset(rc)
endif()
set(refused TRUE)
execute_process(
  COMMAND ${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/find_package" -B "${WORK}/unknown" ${gen}
          -DMULTIARM_SCA_COMPONENTS=qp
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
expect("an unknown component is refused" "unknown component 'qp'")
