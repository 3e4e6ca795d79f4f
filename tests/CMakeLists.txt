find_package(GTest REQUIRED)
include(GoogleTest)

# The helpers every test program uses (numeric differentiation, scratch directories, files, running the
# tools), with only core under them, and the precompiled header (the library's heavy headers and gtest) that
# every test program reuses.
add_library(semvs_test_base STATIC ${CMAKE_CURRENT_SOURCE_DIR}/support/test_support.cpp
                                   ${CMAKE_CURRENT_SOURCE_DIR}/support/test_support.hpp)
target_include_directories(semvs_test_base PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support)
target_link_libraries(semvs_test_base PUBLIC semvs::core GTest::gtest)
semvs_target_defaults(semvs_test_base HEADERS <gtest/gtest.h>)
target_compile_definitions(semvs_test_base PUBLIC
  SEMVS_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  SEMVS_BINARY_DIR="${PROJECT_BINARY_DIR}"
  SEMVS_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  SEMVS_APPS_DIR="${PROJECT_BINARY_DIR}/apps")
# The test programs' own code at -O1 in a Release build (the library they test stays at -O3): their time is
# spent in the library and the simulator, and -O1 takes a quarter off each program's compile (about 12 s ->
# 9 s of CPU for scene_test, docs/fuzzing.md "Build time"). PUBLIC, so the programs that reuse the
# precompiled header have the same flags.
target_compile_options(semvs_test_base PUBLIC $<$<CONFIG:Release>:-O1>)

# The other helpers (the tools' CLI tests, the texture bank, the model scenes), with every module under them.
file(GLOB SEMVS_TEST_SUPPORT CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/support/*.cpp)
list(REMOVE_ITEM SEMVS_TEST_SUPPORT ${CMAKE_CURRENT_SOURCE_DIR}/support/test_support.cpp)
add_library(semvs_test_support STATIC ${SEMVS_TEST_SUPPORT})
target_link_libraries(semvs_test_support PUBLIC semvs_test_base semvs::semvs semvs_sim_internals)
semvs_target_defaults(semvs_test_support PCH_FROM semvs_test_base)

# Test programs that link only the modules they name (SEMVS_LEAN_TEST_<program>) instead of every one: the ThreadSanitizer pass of
# scripts/test.sh builds these alone, and with them only the modules they need (not calibration or
# tracking, about 40 % of the library's code).
set(SEMVS_LEAN_TEST_concurrency_regression_test semvs::control semvs::autofocus semvs::sim semvs::devices semvs::io)

# One executable per test file. The file name sets the ctest label:
#   *_test.cpp            -> unit
#   *_regression_test.cpp -> regression (closed loops on the simulated SEM)
#   *_slow_test.cpp       -> slow
file(GLOB_RECURSE SEMVS_TEST_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
foreach(test_file ${SEMVS_TEST_FILES})
  get_filename_component(test_name ${test_file} NAME_WE)
  file(RELATIVE_PATH rel ${CMAKE_CURRENT_SOURCE_DIR} ${test_file})
  get_filename_component(module ${rel} DIRECTORY)
  # COST: on a clean clone ctest has no timings yet and starts tests in this order; the long ones first keep
  # the last minutes of `ctest -j` from running one slow test on one core.
  set(label unit)
  set(cost 1)
  if(test_name MATCHES "_regression_test$")
    set(label regression)
    set(cost 100)
  elseif(test_name MATCHES "_slow_test$")
    set(label slow)
    set(cost 1000)
  endif()
  add_executable(${test_name} ${test_file})
  semvs_target_defaults(${test_name} PCH_FROM semvs_test_base)
  if(DEFINED SEMVS_LEAN_TEST_${test_name})
    target_link_libraries(${test_name} PRIVATE semvs_test_base ${SEMVS_LEAN_TEST_${test_name}} GTest::gtest_main)
  else()
    target_link_libraries(${test_name} PRIVATE semvs_test_support GTest::gtest_main)
  endif()
  # gtest_discover_tests takes one value per property, so the module goes into the test names instead of a
  # second label: `ctest -R '^calibration\.'` runs one module, `ctest -L regression` one kind.
  gtest_discover_tests(${test_name}
    WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
    TEST_PREFIX "${module}."
    PROPERTIES LABELS ${label} COST ${cost}
    DISCOVERY_TIMEOUT 60)
endforeach()
# The CAD-model tracker is compared with ViSP's own edge tracker on ViSP's cube sequence.
target_link_libraries(model_tracker_cube_regression_test PRIVATE visp_mbt)

add_subdirectory(devices/plugins)
add_subdirectory(grpc)
add_subdirectory(examples)
add_subdirectory(package)
add_subdirectory(layers)

# The tracker's regression test compares with ViSP's template tracker (visp_tt: no dependency of the library).
target_link_libraries(template_tracker_regression_test PRIVATE visp_tt)
