# A lab's path: install semvs into a prefix, then build a tiny out-of-tree program against
# find_package(semvs) and run it. The consumer is built with this build's compiler and flags: a library built
# with a sanitizer (scripts/test.sh --sanitize) links only into a program built with the same one.
string(TOUPPER "${CMAKE_BUILD_TYPE}" build_type_upper)
add_test(NAME package.install_and_consume
  COMMAND ${CMAKE_COMMAND}
    -DSEMVS_BINARY_DIR=${PROJECT_BINARY_DIR}
    -DCONSUMER_SOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/package_check
    -DGENERATOR=${CMAKE_GENERATOR}
    -DCXX_COMPILER=${CMAKE_CXX_COMPILER}
    -DBUILD_TYPE=${CMAKE_BUILD_TYPE}
    "-DCXX_FLAGS=${CMAKE_CXX_FLAGS}"
    "-DCXX_FLAGS_CONFIG=${CMAKE_CXX_FLAGS_${build_type_upper}}"
    "-DEXE_LINKER_FLAGS=${CMAKE_EXE_LINKER_FLAGS}"
    "-DSHARED_LINKER_FLAGS=${CMAKE_SHARED_LINKER_FLAGS}"
    -P ${CMAKE_CURRENT_SOURCE_DIR}/install_and_consume.cmake)
set_tests_properties(package.install_and_consume PROPERTIES LABELS unit TIMEOUT 600)
