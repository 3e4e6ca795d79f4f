# A lab's path, for the tests that build an out-of-tree project against the installed package: install semvs
# (the library component) into WORK_DIR/prefix, configure and build the consumer in WORK_DIR/build with this
# build's generator, compiler and flags (a library built with a sanitizer, scripts/test.sh --sanitize, links
# only into a program built with the same one), check what it must have built, and run the programs named.
#
# Included (tests/package, tests/grpc, tests/examples), it defines
#   semvs_build_against_install(SCRIPT <file.sh> NAME <what, for the messages> SOURCE_DIR <dir> WORK_DIR <dir>
#     [FRESH] [LINKER_FLAGS EXE|SHARED|MODULE ...] [EXPECT <file> ...] [RUN <program> ...])
# which writes SCRIPT, a sh script that runs this file in script mode with those as -D variables:
#   SEMVS_BINARY_DIR, SOURCE_DIR, WORK_DIR, NAME  the build to install, the consumer, where, its name
#   GENERATOR, CXX_COMPILER, BUILD_TYPE, CXX_FLAGS, CXX_FLAGS_CONFIG  the parent build's (BUILD_TYPE default
#                                                 Release; CXX_FLAGS_CONFIG is CMAKE_CXX_FLAGS_<BUILD_TYPE>)
#   EXE_LINKER_FLAGS, SHARED_LINKER_FLAGS, MODULE_LINKER_FLAGS  each passed on only if given (LINKER_FLAGS)
#   EXPECT   files the build must have made (relative to WORK_DIR/build)
#   RUN      programs in WORK_DIR/build to run after it, each to exit 0 (its output is printed)
#   FRESH    ON: the prefix and the build are removed first. Otherwise the run is incremental: an unchanged
#            install keeps its files, so the consumer is not rebuilt.
# Runs on one WORK_DIR are locked against each other: a test's cases, or a ctest and a regression test
# building the same example, may run the script at the same time.

if(NOT CMAKE_SCRIPT_MODE_FILE)
  set(SEMVS_BUILD_AGAINST_INSTALL_SCRIPT ${CMAKE_CURRENT_LIST_FILE})
  function(semvs_build_against_install)
    cmake_parse_arguments(PARSE_ARGV 0 arg "FRESH" "SCRIPT;NAME;SOURCE_DIR;WORK_DIR" "LINKER_FLAGS;EXPECT;RUN")
    string(TOUPPER "${CMAKE_BUILD_TYPE}" config)
    set(fresh OFF)
    if(arg_FRESH)
      set(fresh ON)
    endif()
    set(content "#!/bin/sh\nexec '${CMAKE_COMMAND}' '-DSEMVS_BINARY_DIR=${PROJECT_BINARY_DIR}' \\
  '-DSOURCE_DIR=${arg_SOURCE_DIR}' '-DWORK_DIR=${arg_WORK_DIR}' '-DNAME=${arg_NAME}' '-DFRESH=${fresh}' \\
  '-DEXPECT=${arg_EXPECT}' '-DRUN=${arg_RUN}' \\
  '-DGENERATOR=${CMAKE_GENERATOR}' '-DCXX_COMPILER=${CMAKE_CXX_COMPILER}' '-DBUILD_TYPE=${CMAKE_BUILD_TYPE}' \\
  '-DCXX_FLAGS=${CMAKE_CXX_FLAGS}' '-DCXX_FLAGS_CONFIG=${CMAKE_CXX_FLAGS_${config}}' \\\n")
    foreach(kind ${arg_LINKER_FLAGS})
      string(APPEND content "  '-D${kind}_LINKER_FLAGS=${CMAKE_${kind}_LINKER_FLAGS}' \\\n")
    endforeach()
    string(APPEND content "  -P '${SEMVS_BUILD_AGAINST_INSTALL_SCRIPT}'\n")
    file(GENERATE OUTPUT ${arg_SCRIPT} CONTENT "${content}")
  endfunction()
  return()
endif()

# Script mode.
file(MAKE_DIRECTORY ${WORK_DIR})
file(LOCK ${WORK_DIR}/.lock GUARD PROCESS TIMEOUT 900)
set(prefix ${WORK_DIR}/prefix)
if(FRESH)
  file(REMOVE_RECURSE ${prefix} ${WORK_DIR}/build)
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --install ${SEMVS_BINARY_DIR} --prefix ${prefix} --component library
  RESULT_VARIABLE rc OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "cmake --install failed (${rc})")
endif()
if(NOT BUILD_TYPE)
  set(BUILD_TYPE Release)
endif()
string(TOUPPER "${BUILD_TYPE}" build_type_upper)
set(linker_flags)
foreach(kind EXE SHARED MODULE)
  if(DEFINED ${kind}_LINKER_FLAGS)
    list(APPEND linker_flags "-DCMAKE_${kind}_LINKER_FLAGS=${${kind}_LINKER_FLAGS}")
  endif()
endforeach()
execute_process(COMMAND ${CMAKE_COMMAND} -S ${SOURCE_DIR} -B ${WORK_DIR}/build -G ${GENERATOR}
  -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=${BUILD_TYPE} -DCMAKE_CXX_COMPILER=${CXX_COMPILER}
  "-DCMAKE_CXX_FLAGS=${CXX_FLAGS}" "-DCMAKE_CXX_FLAGS_${build_type_upper}=${CXX_FLAGS_CONFIG}" ${linker_flags}
  RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "configuring ${NAME} against the installed package failed (${rc})")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${WORK_DIR}/build RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "building ${NAME} failed (${rc})")
endif()
foreach(file ${EXPECT})
  if(NOT EXISTS ${WORK_DIR}/build/${file})
    message(FATAL_ERROR "${NAME} built no ${file}")
  endif()
endforeach()
foreach(program ${RUN})
  execute_process(COMMAND ${WORK_DIR}/build/${program} RESULT_VARIABLE rc OUTPUT_VARIABLE out)
  message(STATUS "${program} said: ${out}")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${NAME}: the program ${program} failed (${rc})")
  endif()
endforeach()
