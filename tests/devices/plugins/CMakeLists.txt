# Shared libraries the device plugin tests load (tests/devices/device_plugin_test.cpp,
# tests/apps/devices_cli_regression_test.cpp): a plugin with the simulated pair, one of another plugin ABI,
# one that is no plugin. They land in tests/devices/plugins/ of the build tree.
set(semvs_test_plugins semvs_test_sim_devices semvs_test_other_abi semvs_test_no_plugin)
foreach(plugin ${semvs_test_plugins})
  add_library(${plugin} MODULE ${CMAKE_CURRENT_SOURCE_DIR}/sim_devices_plugin.cpp)
  target_link_libraries(${plugin} PRIVATE semvs::semvs)
  # As a lab's plugin is best built (docs/microscope.md): the copy of semvs inside stays private; and no
  # GNU unique symbols, which would keep the library loaded after dlclose (the lifetime test checks that;
  # Clang makes none and has no such option).
  target_compile_options(${plugin} PRIVATE -Wall -Wextra $<$<CXX_COMPILER_ID:GNU>:-fno-gnu-unique>)
  target_link_options(${plugin} PRIVATE -Wl,--exclude-libs,ALL)
  set_target_properties(${plugin} PROPERTIES PREFIX "" LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
    CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
endforeach()
target_compile_definitions(semvs_test_other_abi PRIVATE SEMVS_TEST_PLUGIN_ABI=SEMVS_DEVICES_ABI_VERSION+1)
target_compile_definitions(semvs_test_no_plugin PRIVATE SEMVS_TEST_NO_ENTRY_POINT)
foreach(test_target device_plugin_test devices_cli_test devices_cli_regression_test)
  if(TARGET ${test_target})
    add_dependencies(${test_target} ${semvs_test_plugins})
    if(TARGET semvs-servo)
      add_dependencies(${test_target} semvs-servo semvs-autofocus)
    endif()
  endif()
endforeach()
