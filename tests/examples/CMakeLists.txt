# examples/lab_servo built out of tree against the installed package, as a lab builds it, and run on the test
# plugin with the calibration tools' files (lab_servo_regression_test.cpp).
set(work_dir ${CMAKE_CURRENT_BINARY_DIR}/lab_servo)
string(TOUPPER "${CMAKE_BUILD_TYPE}" build_type_upper)
set(build_example ${CMAKE_CURRENT_BINARY_DIR}/build_lab_servo.sh)
file(GENERATE OUTPUT ${build_example} CONTENT
"#!/bin/sh
exec '${CMAKE_COMMAND}' '-DSEMVS_BINARY_DIR=${PROJECT_BINARY_DIR}' \\
  '-DEXAMPLE_SOURCE_DIR=${PROJECT_SOURCE_DIR}/examples/lab_servo' '-DWORK_DIR=${work_dir}' \\
  '-DGENERATOR=${CMAKE_GENERATOR}' '-DCXX_COMPILER=${CMAKE_CXX_COMPILER}' '-DBUILD_TYPE=${CMAKE_BUILD_TYPE}' \\
  '-DCXX_FLAGS=${CMAKE_CXX_FLAGS}' '-DCXX_FLAGS_CONFIG=${CMAKE_CXX_FLAGS_${build_type_upper}}' \\
  '-DEXE_LINKER_FLAGS=${CMAKE_EXE_LINKER_FLAGS}' -P '${CMAKE_CURRENT_SOURCE_DIR}/build_lab_servo.cmake'
")
if(TARGET lab_servo_regression_test)
  # The test builds the example itself (the locked script) before its first run.
  target_compile_definitions(lab_servo_regression_test PRIVATE
    SEMVS_LAB_SERVO_BUILD="sh ${build_example}"
    SEMVS_LAB_SERVO="${work_dir}/build/lab_servo"
    SEMVS_TEST_PLUGIN="$<TARGET_FILE:semvs_test_sim_devices>")
  # Only those that exist: a build without the tools (SEMVS_BUILD_APPS=OFF, as the TSan pass) still
  # configures; the test then cannot run, and is not run there.
  foreach(needed semvs_test_sim_devices semvs-simulate semvs-calibrate semvs-calibrate-stage semvs-autofocus)
    if(TARGET ${needed})
      add_dependencies(lab_servo_regression_test ${needed})
    endif()
  endforeach()
endif()
