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

# One library, one folder per module; a module's sources are picked up by name so that adding a file
# does not mean editing this list.
file(GLOB_RECURSE SEMVS_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/*.cpp)
file(GLOB_RECURSE SEMVS_HEADERS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/include/semvs/*.hpp)
add_library(semvs ${SEMVS_SOURCES} ${SEMVS_HEADERS})
add_library(semvs::semvs ALIAS semvs)
target_include_directories(semvs PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
semvs_target_defaults(semvs)
target_compile_definitions(semvs PRIVATE SEMVS_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
target_link_libraries(semvs
  PUBLIC ${VISP_LIBRARIES} Eigen3::Eigen ${OpenCV_LIBS}
  PRIVATE Ceres::ceres yaml-cpp nlohmann_json::nlohmann_json)
target_include_directories(semvs SYSTEM PUBLIC ${VISP_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
set_target_properties(semvs PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  POSITION_INDEPENDENT_CODE ON)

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
