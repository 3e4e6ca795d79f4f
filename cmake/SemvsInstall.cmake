include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

install(TARGETS semvs EXPORT semvsTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/semvs DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY data/ DESTINATION ${CMAKE_INSTALL_DATADIR}/semvs)
install(EXPORT semvsTargets NAMESPACE semvs:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/semvs)

configure_package_config_file(cmake/semvsConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/semvsConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/semvs)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/semvsConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/semvsConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/semvsConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/semvs)
