# A lab's path: install semvs into a prefix, then build a tiny out-of-tree program against
# find_package(semvs) and run it.
add_test(NAME package.install_and_consume
  COMMAND ${CMAKE_COMMAND}
    -DSEMVS_BINARY_DIR=${PROJECT_BINARY_DIR}
    -DCONSUMER_SOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/package_check
    -DGENERATOR=${CMAKE_GENERATOR}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/install_and_consume.cmake)
set_tests_properties(package.install_and_consume PROPERTIES LABELS unit TIMEOUT 600)
