# Build settings shared by the project's targets: warnings, and the precompiled headers that cut the compile
# time (docs/fuzzing.md, "Build time", has the figures). Apply to a target with
#   semvs_target_defaults(TARGET)                   its own precompiled header (a library: one per target)
#   semvs_target_defaults(TARGET PCH_FROM OTHER)    reuse OTHER's (test programs, tools: one header for all)
# A target that reuses must have the same compile flags and definitions as OTHER, or the compiler ignores
# (GCC) or refuses (clang) the header; the test programs and the tools get theirs from the target they link.
#
# SEMVS_PCH (ON): most of a translation unit's compile time here is ViSP, OpenCV, Eigen, gtest and CLI11
# being parsed again; a precompiled header parses them once per target. ccache caches such builds only
# with sloppiness pch_defines,time_macros, which CMakeLists.txt sets for its launcher. Clang also writes
# the mtime of the header CMake generates into the precompiled header, so each fresh build folder (a CI's
# clean clone) made another one and missed the cache on every translation unit using it:
# -fno-pch-timestamp leaves it out (ninja's depfiles still rebuild it when a header changes).
option(SEMVS_PCH "Precompile the heavy third-party headers (ViSP, OpenCV, Eigen, gtest, CLI11)" ON)

# What (nearly) every translation unit of the library includes, directly or through semvs/core/pose.hpp.
set(SEMVS_PCH_LIBRARY_HEADERS
  <algorithm> <array> <cmath> <cstdio> <functional> <limits> <memory> <sstream> <string> <vector>
  <Eigen/Core> <Eigen/Geometry>
  <opencv2/core.hpp> <opencv2/imgproc.hpp>
  <visp3/core/vpColVector.h> <visp3/core/vpHomogeneousMatrix.h> <visp3/core/vpImage.h> <visp3/core/vpMatrix.h>)

# SEMVS_LINKER (gold): the linker of every program and shared library. A build links about a hundred
# programs against ViSP, OpenCV and Ceres; GNU gold links one of the test programs in 0.4 s against 1.8 s for
# the default ld.bfd (docs/fuzzing.md, "Build time"), and it comes with binutils, so it is on every machine
# that has the compiler. Empty: the compiler's default linker.
set(SEMVS_LINKER gold CACHE STRING "Linker for -fuse-ld= (gold, lld, mold, bfd; empty: the compiler's default)")
if(SEMVS_LINKER)
  include(CheckCXXSourceCompiles)
  set(CMAKE_REQUIRED_LINK_OPTIONS -fuse-ld=${SEMVS_LINKER})
  check_cxx_source_compiles("int main() { return 0; }" SEMVS_HAVE_LINKER_${SEMVS_LINKER})
  unset(CMAKE_REQUIRED_LINK_OPTIONS)
  if(SEMVS_HAVE_LINKER_${SEMVS_LINKER})
    add_link_options(-fuse-ld=${SEMVS_LINKER})
  else()
    message(STATUS "semvs: -fuse-ld=${SEMVS_LINKER} does not link here; the compiler's default linker is used")
  endif()
endif()

function(semvs_target_defaults target)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "PCH_FROM" "HEADERS")
  target_compile_options(${target} PRIVATE -Wall -Wextra)
  if(SEMVS_PCH)
    target_compile_options(${target} PRIVATE "$<$<CXX_COMPILER_ID:Clang>:SHELL:-Xclang -fno-pch-timestamp>")
    if(arg_PCH_FROM)
      target_precompile_headers(${target} REUSE_FROM ${arg_PCH_FROM})
    else()
      target_precompile_headers(${target} PRIVATE ${SEMVS_PCH_LIBRARY_HEADERS} ${arg_HEADERS})
    endif()
  endif()
endfunction()
