# A fixed-rate loop around the whole control step (kinematics, Γ, QP) in C++. Built inside the
# multiarm_sca build when the step is (proxsuite's headers found: the target multiarm_sca::step).
add_executable(control_step control_step.cpp)
target_link_libraries(control_step PRIVATE multiarm_sca::step)
