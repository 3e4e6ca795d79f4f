# The gRPC device link: examples/grpc-devices built out of tree against the installed package, and the tools
# driving semvs-device-server through it (grpc_devices_regression_test.cpp). Needs gRPC (proto/).
if(NOT TARGET semvs-device-server)
  if(TARGET grpc_devices_regression_test)
    target_compile_definitions(grpc_devices_regression_test PRIVATE SEMVS_NO_GRPC)
  endif()
  return()
endif()
set(work_dir ${CMAKE_CURRENT_BINARY_DIR}/example)
set(build_example ${CMAKE_CURRENT_BINARY_DIR}/build_example.sh)
include(${PROJECT_SOURCE_DIR}/tests/support/build_against_install.cmake)
semvs_build_against_install(SCRIPT ${build_example} NAME examples/grpc-devices
  SOURCE_DIR ${PROJECT_SOURCE_DIR}/examples/grpc-devices WORK_DIR ${work_dir} LINKER_FLAGS SHARED MODULE
  EXPECT semvs_grpc_devices.so)
add_test(NAME grpc.example_plugin_builds_against_the_installed_package COMMAND sh ${build_example})
set_tests_properties(grpc.example_plugin_builds_against_the_installed_package PROPERTIES LABELS unit TIMEOUT 900)
if(TARGET grpc_devices_regression_test)
  # The test builds the example itself (the same locked script) before its first run.
  target_compile_definitions(grpc_devices_regression_test PRIVATE
    SEMVS_GRPC_BUILD_EXAMPLE="sh ${build_example}"
    SEMVS_GRPC_PLUGIN="${work_dir}/build/semvs_grpc_devices.so")
  add_dependencies(grpc_devices_regression_test semvs-device-server semvs-servo semvs-autofocus)
endif()
