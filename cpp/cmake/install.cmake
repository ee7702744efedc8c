# The installable CMake package: find_package(multiarm_sca [COMPONENTS step nearfield]) gives
# multiarm_sca::gamma (Eigen) and, for what this build found, multiarm_sca::step (proxsuite's
# headers) and multiarm_sca::nearfield (coal). One export file per target, so that the
# config file (multiarm_scaConfig.cmake.in) includes a target only once its dependency is
# found again on the user's machine.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
set(MULTIARM_SCA_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/multiarm_sca)
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS multiarm_sca_gamma EXPORT multiarm_scaTargets)
install(EXPORT multiarm_scaTargets NAMESPACE multiarm_sca:: DESTINATION ${MULTIARM_SCA_CMAKE_DIR})
# MULTIARM_SCA_HAVE_<NAME>: whether the target was built (and is installed, in its own file)
foreach(_name IN ITEMS Step Nearfield)
  string(TOLOWER ${_name} _lower)
  string(TOUPPER ${_name} _upper)
  set(MULTIARM_SCA_HAVE_${_upper} OFF)
  if(TARGET multiarm_sca_${_lower})
    set(MULTIARM_SCA_HAVE_${_upper} ON)
    install(TARGETS multiarm_sca_${_lower} EXPORT multiarm_sca${_name}Targets)
    install(EXPORT multiarm_sca${_name}Targets NAMESPACE multiarm_sca::
            DESTINATION ${MULTIARM_SCA_CMAKE_DIR})
  endif()
endforeach()
configure_package_config_file(cmake/multiarm_scaConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/multiarm_scaConfig.cmake
  INSTALL_DESTINATION ${MULTIARM_SCA_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/multiarm_scaConfigVersion.cmake
  COMPATIBILITY SameMajorVersion ARCH_INDEPENDENT)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/multiarm_scaConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/multiarm_scaConfigVersion.cmake
        DESTINATION ${MULTIARM_SCA_CMAKE_DIR})
