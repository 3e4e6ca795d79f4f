# An out-of-tree device plugin: a gRPC client of proto/semvs_devices.proto, built against an installed semvs
#   cmake -S examples/grpc-devices -B build-grpc -DCMAKE_PREFIX_PATH=/where/semvs/is/installed
# and loaded by the tools with --devices build-grpc/semvs_grpc_devices.so --device-config CONFIG.yaml
# (docs/microscope.md, "Devices over gRPC"; tests/grpc builds it so).
cmake_minimum_required(VERSION 3.16)
project(semvs_grpc_devices LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(semvs REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_program(PROTOC protoc)
if(NOT PROTOC)
  message(FATAL_ERROR "protoc not found (Debian: protobuf-compiler)")
endif()
# The contract is installed with semvs, under PREFIX/share/semvs/proto (semvs_DIR is PREFIX/lib[/ARCH]/cmake/semvs).
find_file(SEMVS_DEVICES_PROTO semvs_devices.proto
  HINTS ${semvs_DIR}/../../../share/semvs/proto ${semvs_DIR}/../../../../share/semvs/proto NO_DEFAULT_PATH)
if(NOT SEMVS_DEVICES_PROTO)
  message(FATAL_ERROR "semvs_devices.proto not found next to the semvs package in ${semvs_DIR}")
endif()
get_filename_component(proto_dir ${SEMVS_DEVICES_PROTO} DIRECTORY)

set(generated ${CMAKE_CURRENT_BINARY_DIR}/semvs_devices.pb.cc ${CMAKE_CURRENT_BINARY_DIR}/semvs_devices.grpc.pb.cc)
add_custom_command(OUTPUT ${generated}
  COMMAND ${PROTOC} --proto_path=${proto_dir} --cpp_out=${CMAKE_CURRENT_BINARY_DIR}
    --grpc_out=${CMAKE_CURRENT_BINARY_DIR} --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
    ${SEMVS_DEVICES_PROTO}
  DEPENDS ${SEMVS_DEVICES_PROTO}
  COMMENT "protoc semvs_devices.proto")

# A MODULE: loaded with dlopen, never linked against.
add_library(semvs_grpc_devices MODULE grpc_devices.cpp ${generated})
set_target_properties(semvs_grpc_devices PROPERTIES PREFIX "" CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_include_directories(semvs_grpc_devices PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(semvs_grpc_devices PRIVATE semvs::semvs gRPC::grpc++ yaml-cpp)
target_compile_options(semvs_grpc_devices PRIVATE -Wall -Wextra)
# The copy of semvs linked in stays private to the plugin.
target_link_options(semvs_grpc_devices PRIVATE -Wl,--exclude-libs,ALL)
