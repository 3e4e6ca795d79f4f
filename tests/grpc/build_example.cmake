# Installs semvs into WORK_DIR/prefix and builds examples/grpc-devices against it in WORK_DIR/build: the
# lab's path for an out-of-tree device plugin. Incremental (an unchanged install keeps its files, so the
# plugin is not rebuilt), and locked: the ctest and the gRPC regression tests may run it at the same time.
file(MAKE_DIRECTORY ${WORK_DIR})
file(LOCK ${WORK_DIR}/.lock GUARD PROCESS TIMEOUT 900)
set(prefix ${WORK_DIR}/prefix)
execute_process(COMMAND ${CMAKE_COMMAND} --install ${SEMVS_BINARY_DIR} --prefix ${prefix} --component library
  RESULT_VARIABLE rc OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "cmake --install failed (${rc})")
endif()
if(NOT BUILD_TYPE)
  set(BUILD_TYPE Release)
endif()
string(TOUPPER "${BUILD_TYPE}" build_type_upper)
execute_process(COMMAND ${CMAKE_COMMAND} -S ${EXAMPLE_SOURCE_DIR} -B ${WORK_DIR}/build -G ${GENERATOR}
  -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=${BUILD_TYPE} -DCMAKE_CXX_COMPILER=${CXX_COMPILER}
  "-DCMAKE_CXX_FLAGS=${CXX_FLAGS}" "-DCMAKE_CXX_FLAGS_${build_type_upper}=${CXX_FLAGS_CONFIG}"
  "-DCMAKE_SHARED_LINKER_FLAGS=${SHARED_LINKER_FLAGS}" "-DCMAKE_MODULE_LINKER_FLAGS=${MODULE_LINKER_FLAGS}"
  RESULT_VARIABLE rc OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "configuring examples/grpc-devices against the installed package failed (${rc})")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR}/build RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "building examples/grpc-devices failed (${rc})")
endif()
if(NOT EXISTS ${WORK_DIR}/build/semvs_grpc_devices.so)
  message(FATAL_ERROR "examples/grpc-devices built no semvs_grpc_devices.so")
endif()
