# examples/lab_servo built out of tree against the installed package, as a lab builds it, and run on the test
# plugin with the calibration tools' files (lab_servo_regression_test.cpp).
set(work_dir ${CMAKE_CURRENT_BINARY_DIR}/lab_servo)
set(build_example ${CMAKE_CURRENT_BINARY_DIR}/build_lab_servo.sh)
include(${PROJECT_SOURCE_DIR}/tests/support/build_against_install.cmake)
semvs_build_against_install(SCRIPT ${build_example} NAME examples/lab_servo
  SOURCE_DIR ${PROJECT_SOURCE_DIR}/examples/lab_servo WORK_DIR ${work_dir} LINKER_FLAGS EXE EXPECT lab_servo)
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
