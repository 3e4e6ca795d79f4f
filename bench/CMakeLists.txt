# Google Benchmark programs, run on demand (not part of ctest): each bench/NAME_bench.cpp is one program.
find_package(benchmark REQUIRED)
file(GLOB SEMVS_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(bench_source ${SEMVS_BENCH_SOURCES})
  get_filename_component(bench ${bench_source} NAME_WE)
  add_executable(${bench} ${bench_source})
  target_link_libraries(${bench} PRIVATE semvs::semvs semvs_sim_internals benchmark::benchmark)
  target_compile_options(${bench} PRIVATE -Wall -Wextra)
  target_compile_definitions(${bench} PRIVATE SEMVS_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
endforeach()
# The CAD-model tracker's baseline is ViSP's edge tracker.
target_link_libraries(model_tracker_bench PRIVATE visp_mbt)
# The tracker's benchmark runs ViSP's template tracker beside it (visp_tt: no dependency of the library).
target_link_libraries(template_tracker_bench PRIVATE visp_tt)
# The synthetic scene it shares with the model tracker's tests (a header-only file of tests/support).
target_include_directories(model_tracker_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
