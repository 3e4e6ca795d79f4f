# The gRPC device server (proto/semvs_devices.proto) for the simulated pair; built when gRPC is found.
add_executable(semvs-device-server ${CMAKE_CURRENT_SOURCE_DIR}/semvs-device-server.cpp)
target_link_libraries(semvs-device-server PRIVATE semvs_cli semvs_devices_proto)
target_compile_options(semvs-device-server PRIVATE -Wall -Wextra)
install(TARGETS semvs-device-server RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT apps)
# Beside the other tools (tests find them in apps/ of the build tree).
set_target_properties(semvs-device-server PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/..)
