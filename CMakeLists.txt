cmake_minimum_required(VERSION 3.16)
project(semvs VERSION 0.1.0 DESCRIPTION "Visual servoing in a scanning electron microscope" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(SEMVS_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SEMVS_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(SEMVS_BUILD_APPS "Build the command-line tools" ON)
option(SEMVS_BUILD_FUZZ "Build the libFuzzer targets of tests/fuzz (clang; docs/fuzzing.md)" OFF)

include(GNUInstallDirs)
include(cmake/SemvsDependencies.cmake)
include(cmake/SemvsTargetDefaults.cmake)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  # ccache caches compiles that use a precompiled header only with this sloppiness (ccache's manual).
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env CCACHE_SLOPPINESS=pch_defines,time_macros
    ${CCACHE_PROGRAM})
endif()

# One library per module, one folder each; a module's sources and headers are picked up by glob so that
# adding a file does not mean editing this list. DEPENDS is the layer table of docs/ARCHITECTURE.md: a
# module sees and links only the modules it names (cmake/SemvsModules.cmake says how).
include(cmake/SemvsModules.cmake)
semvs_add_module(core)
semvs_add_module(camera DEPENDS core)
# io: the scene file states its projection as the camera model's kind.
semvs_add_module(io DEPENDS core camera)
# devices reads a plugin's configuration file (io) and loads the plugin (libdl).
semvs_add_module(devices EXCLUDE sim DEPENDS core io)
semvs_add_module(features DEPENDS core camera)
semvs_add_module(control DEPENDS core camera devices features)
semvs_add_module(autofocus DEPENDS core devices features)
semvs_add_module(calibration DEPENDS core camera io)
semvs_add_module(tracking DEPENDS core camera io features)
# The simulator is one more device implementation: no algorithm links it. It states its beam in the
# algorithms' defocus model (features) and reads its settings from the scene file (io).
semvs_add_module(sim FOLDER devices/sim DEPENDS core camera devices io features)
semvs_add_umbrella()

# The platform every module builds on.
target_link_libraries(semvs_core PUBLIC ${VISP_LIBRARIES} Eigen3::Eigen ${OpenCV_LIBS})
target_include_directories(semvs_core SYSTEM PUBLIC ${VISP_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(semvs_io PUBLIC yaml-cpp)
target_link_libraries(semvs_devices PRIVATE ${CMAKE_DL_LIBS})
target_link_libraries(semvs_calibration PRIVATE Ceres::ceres nlohmann_json::nlohmann_json)

# The renderer's private headers (src/devices/sim/), for white-box tests and benchmarks of the simulator.
add_library(semvs_sim_internals INTERFACE)
target_include_directories(semvs_sim_internals INTERFACE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(semvs_sim_internals INTERFACE semvs_sim)

add_subdirectory(proto)
if(SEMVS_BUILD_APPS)
  add_subdirectory(apps)
endif()
if(SEMVS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SEMVS_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(SEMVS_BUILD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SEMVS_BUILD_FUZZ needs clang (libFuzzer), not ${CMAKE_CXX_COMPILER_ID}")
  endif()
  enable_testing()
  add_subdirectory(tests/fuzz)
endif()

include(cmake/SemvsInstall.cmake)
