# libFuzzer targets (docs/fuzzing.md), built with clang when SEMVS_BUILD_FUZZ is on: the library then carries
# -fsanitize=fuzzer-no-link,address,undefined (scripts/test.sh --fuzz sets it), each NAME_fuzz.cpp here is one
# target linked with -fsanitize=fuzzer, and corpus/NAME/ holds its seed inputs. Adding a target is adding
# one NAME_fuzz.cpp (and its seeds): the ctest test fuzz.NAME, label fuzz, runs it for SEMVS_FUZZ_SECONDS.
set(SEMVS_FUZZ_SECONDS 20 CACHE STRING "Seconds each fuzz target runs under ctest")
set(SEMVS_FUZZ_RSS_MB 2048 CACHE STRING "Memory limit of a fuzz target (libFuzzer -rss_limit_mb)")
# One view through findChessboardCornersSB can take 10 s under ASan on a loaded 2-core machine (a fuzzed
# 192 x 160 image took 10 to 12 s): a hang is what takes longer than that.
set(SEMVS_FUZZ_TIMEOUT 30 CACHE STRING "Seconds one input may take before libFuzzer reports a hang")

# The loaders the targets fuzz, and what they call, compiled once for all of them: core, camera and io whole,
# and from devices, calibration and tracking only the files that read a device configuration, a camera or
# calibration file, a stage calibration, a pattern image, a views file or a .cao model. Linking those three
# modules whole made the fuzz pass compile their solvers and trackers too (more than half of its build
# time) for code no target reaches. A loader that starts calling another file of its module fails to link
# here, and the file is added to the list.
set(SEMVS_FUZZ_MODULE_FILES
  devices/plugin.cpp
  calibration/calibration_io.cpp calibration/camera_file.cpp calibration/stage_calibration_file.cpp
  calibration/calibration_types.cpp calibration/calibration_result.cpp calibration/pattern_detection.cpp
  calibration/grid_sanity.cpp calibration/view_outliers.cpp
  tracking/views_file.cpp tracking/cao_model.cpp)
file(GLOB SEMVS_FUZZ_LOADER_SOURCES ${PROJECT_SOURCE_DIR}/src/core/*.cpp ${PROJECT_SOURCE_DIR}/src/camera/*.cpp
  ${PROJECT_SOURCE_DIR}/src/io/*.cpp)
foreach(f ${SEMVS_FUZZ_MODULE_FILES})
  list(APPEND SEMVS_FUZZ_LOADER_SOURCES ${PROJECT_SOURCE_DIR}/src/${f})
endforeach()
add_library(semvs_fuzz_loaders STATIC ${SEMVS_FUZZ_LOADER_SOURCES})
target_compile_options(semvs_fuzz_loaders PRIVATE -Wall -Wextra)
foreach(module core camera io devices features calibration tracking)
  target_include_directories(semvs_fuzz_loaders PUBLIC ${SEMVS_LAYERS_DIR}/${module})
endforeach()
target_include_directories(semvs_fuzz_loaders SYSTEM PUBLIC ${VISP_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(semvs_fuzz_loaders PUBLIC ${VISP_LIBRARIES} Eigen3::Eigen ${OpenCV_LIBS} yaml-cpp
  Ceres::ceres nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})

file(GLOB SEMVS_FUZZ_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cpp)
foreach(fuzz_file ${SEMVS_FUZZ_FILES})
  get_filename_component(fuzz_name ${fuzz_file} NAME_WE)
  string(REGEX REPLACE "_fuzz$" "" corpus_name ${fuzz_name})
  add_executable(${fuzz_name} ${fuzz_file} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_support.hpp)
  target_compile_options(${fuzz_name} PRIVATE -Wall -Wextra -fsanitize=fuzzer)
  target_link_options(${fuzz_name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${fuzz_name} PRIVATE semvs_fuzz_loaders)
  # New inputs go to a work folder in the build tree; the committed seeds are only read.
  set(work ${CMAKE_CURRENT_BINARY_DIR}/corpus/${corpus_name})
  file(MAKE_DIRECTORY ${work})
  add_test(NAME fuzz.${corpus_name}
    COMMAND $<TARGET_FILE:${fuzz_name}> -max_total_time=${SEMVS_FUZZ_SECONDS} -rss_limit_mb=${SEMVS_FUZZ_RSS_MB}
      -timeout=${SEMVS_FUZZ_TIMEOUT} -print_final_stats=1
      ${work} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${corpus_name})
  set_tests_properties(fuzz.${corpus_name} PROPERTIES LABELS fuzz TIMEOUT 600)
endforeach()
