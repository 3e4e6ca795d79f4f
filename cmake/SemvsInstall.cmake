include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# semvs::semvs (every module) and one target per module: semvs::core, semvs::camera, ...
install(TARGETS semvs ${SEMVS_MODULE_TARGETS} EXPORT semvsTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT library
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT library
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT library
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/semvs DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT library)
install(DIRECTORY data/ DESTINATION ${CMAKE_INSTALL_DATADIR}/semvs COMPONENT data)
install(EXPORT semvsTargets NAMESPACE semvs:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/semvs COMPONENT library)

configure_package_config_file(cmake/semvsConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/semvsConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/semvs)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/semvsConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/semvsConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/semvsConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/semvs COMPONENT library)
