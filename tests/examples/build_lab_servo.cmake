# Installs semvs into WORK_DIR/prefix and builds examples/lab_servo against it in WORK_DIR/build: a lab's
# path for its own control program. Incremental (an unchanged install keeps its files, so the example is not
# rebuilt), and locked: the test's cases may run it at the same time.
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
  "-DCMAKE_EXE_LINKER_FLAGS=${EXE_LINKER_FLAGS}"
  RESULT_VARIABLE rc OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "configuring examples/lab_servo against the installed package failed (${rc})")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR}/build RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "building examples/lab_servo failed (${rc})")
endif()
if(NOT EXISTS ${WORK_DIR}/build/lab_servo)
  message(FATAL_ERROR "examples/lab_servo built no lab_servo")
endif()
