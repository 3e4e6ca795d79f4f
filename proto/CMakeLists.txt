# The device link's contract (semvs_devices.proto) is installed with the library, for out-of-tree clients
# and servers (examples/grpc-devices); with gRPC found (Debian: libgrpc++-dev protobuf-compiler-grpc) its C++
# code is generated here for semvs-device-server.
install(FILES ${CMAKE_CURRENT_SOURCE_DIR}/semvs_devices.proto
  DESTINATION ${CMAKE_INSTALL_DATADIR}/semvs/proto COMPONENT library)

option(SEMVS_BUILD_GRPC "Build semvs-device-server and the gRPC device tests (needs gRPC)" ON)
if(NOT SEMVS_BUILD_GRPC)
  return()
endif()
find_package(gRPC CONFIG)
find_program(SEMVS_PROTOC protoc)
if(NOT gRPC_FOUND OR NOT SEMVS_PROTOC)
  message(STATUS "gRPC or protoc not found: no semvs-device-server (scripts/install-deps.sh installs them)")
  return()
endif()

set(generated ${CMAKE_CURRENT_BINARY_DIR}/semvs_devices.pb.cc ${CMAKE_CURRENT_BINARY_DIR}/semvs_devices.pb.h
  ${CMAKE_CURRENT_BINARY_DIR}/semvs_devices.grpc.pb.cc ${CMAKE_CURRENT_BINARY_DIR}/semvs_devices.grpc.pb.h)
add_custom_command(OUTPUT ${generated}
  COMMAND ${SEMVS_PROTOC} --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${CMAKE_CURRENT_BINARY_DIR}
    --grpc_out=${CMAKE_CURRENT_BINARY_DIR} --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
    ${CMAKE_CURRENT_SOURCE_DIR}/semvs_devices.proto
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/semvs_devices.proto
  COMMENT "protoc semvs_devices.proto")
add_library(semvs_devices_proto STATIC ${generated})
target_include_directories(semvs_devices_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(semvs_devices_proto PUBLIC gRPC::grpc++ protobuf::libprotobuf)
