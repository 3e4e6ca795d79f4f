# A lab's path: install semvs into a prefix, then build a tiny out-of-tree program against
# find_package(semvs) and run it. The consumer is built with this build's compiler and flags: a library built
# with a sanitizer (scripts/test.sh --sanitize) links only into a program built with the same one.
include(${PROJECT_SOURCE_DIR}/tests/support/build_against_install.cmake)
set(install_and_consume ${CMAKE_CURRENT_BINARY_DIR}/install_and_consume.sh)
semvs_build_against_install(SCRIPT ${install_and_consume} NAME "the consumer"
  SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/consumer WORK_DIR ${CMAKE_CURRENT_BINARY_DIR}/package_check FRESH
  LINKER_FLAGS EXE SHARED RUN semvs_consumer semvs_umbrella_consumer)
add_test(NAME package.install_and_consume COMMAND sh ${install_and_consume})
set_tests_properties(package.install_and_consume PROPERTIES LABELS unit TIMEOUT 600)
