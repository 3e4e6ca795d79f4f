# Builds the probe TARGET of BINARY_DIR. EXPECT reject: the build must fail, and because HEADER was not
# found (GCC: "HEADER: No such file or directory", clang: "'HEADER' file not found"); any other failure is
# reported as such. EXPECT accept: the build must succeed.
execute_process(COMMAND ${CMAKE_COMMAND} --build ${BINARY_DIR} --target ${TARGET}
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
set(log "${out}${err}")
if(EXPECT STREQUAL "accept")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${TARGET}: expected to compile, it failed:\n${log}")
  endif()
  message(STATUS "${TARGET}: compiles, as expected")
elseif(EXPECT STREQUAL "reject")
  if(rc EQUAL 0)
    message(FATAL_ERROR "${TARGET}: expected the include of ${HEADER} to be refused, it compiled")
  endif()
  string(FIND "${log}" "${HEADER}: No such file or directory" gcc_says)
  string(FIND "${log}" "'${HEADER}' file not found" clang_says)
  if(gcc_says EQUAL -1 AND clang_says EQUAL -1)
    message(FATAL_ERROR "${TARGET}: failed, but not because ${HEADER} was not found:\n${log}")
  endif()
  message(STATUS "${TARGET}: ${HEADER} not found, as expected")
else()
  message(FATAL_ERROR "check_probe.cmake: EXPECT must be accept or reject, got '${EXPECT}'")
endif()
