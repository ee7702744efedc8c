# CTest of the kinematics and the control step (tests/test_step.cpp, vectors of
# tests/_step_vectors.py in ${MULTIARM_SCA_VECTORS}/step)
add_executable(test_step tests/test_step.cpp)
target_link_libraries(test_step PRIVATE multiarm_sca::step)
target_compile_definitions(test_step PRIVATE EIGEN_RUNTIME_NO_MALLOC)
target_compile_options(test_step PRIVATE -UNDEBUG)
add_test(NAME step_kinematics COMMAND test_step kinematics "${MULTIARM_SCA_VECTORS}")
add_test(NAME step_qp COMMAND test_step step "${MULTIARM_SCA_VECTORS}")
add_test(NAME step_limits COMMAND test_step limits "${MULTIARM_SCA_VECTORS}")
add_test(NAME step_filter COMMAND test_step filter "${MULTIARM_SCA_VECTORS}")
# the near field inside the step (tests/test_nearfield_step.cpp, vectors of
# tests/_nearfield_step_vectors.py in ${MULTIARM_SCA_VECTORS}/step), where coal is found
if(TARGET multiarm_sca_nearfield)
  add_executable(test_nearfield_step tests/test_nearfield_step.cpp)
  target_link_libraries(test_nearfield_step PRIVATE multiarm_sca::step multiarm_sca::nearfield)
  # NDEBUG kept, as in a controller: with assertions on, proxsuite's model check refuses a QP
  # whose C is all zero (a step without Γ models and no near pair), which its release accepts
  add_test(NAME nearfield_step COMMAND test_nearfield_step "${MULTIARM_SCA_VECTORS}")
endif()
# the dual active-set solver of the step's reduced QP against proxsuite (tests/test_dense_qp.cpp)
add_executable(test_dense_qp tests/test_dense_qp.cpp)
target_link_libraries(test_dense_qp PRIVATE multiarm_sca::step)
target_compile_options(test_dense_qp PRIVATE -UNDEBUG)
add_test(NAME dense_qp COMMAND test_dense_qp)
