# The layer rule at compile time (cmake/SemvsModules.cmake): a probe is a source compiled as a member of a
# module (linked to the module's target, it sees exactly the include roots the module's own sources see)
# that includes one header. Each probe is a ctest test, label unit, that builds it and checks the outcome:
# reject (the compile stops because the header is not found) or accept (it compiles, so a reject is the
# rule at work and not a broken probe). The probes are not part of `all`.
set(SEMVS_LAYERS_PROBE_DIR ${CMAKE_CURRENT_BINARY_DIR}/probes)

# semvs_layers_probe(NAME TARGET HEADER accept|reject)
function(semvs_layers_probe name target header expect)
  set(source ${SEMVS_LAYERS_PROBE_DIR}/${name}.cpp)
  file(WRITE ${source} "// A source of ${target} that includes ${header}: expected to ${expect}.\n#include \"${header}\"\n")
  add_library(layers_probe_${name} OBJECT EXCLUDE_FROM_ALL ${source})
  target_link_libraries(layers_probe_${name} PRIVATE ${target})
  add_test(NAME layers.${name}
    COMMAND ${CMAKE_COMMAND} -DBINARY_DIR=${PROJECT_BINARY_DIR} -DTARGET=layers_probe_${name}
      -DHEADER=${header} -DEXPECT=${expect} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_probe.cmake)
  # Each test runs the build tool on this build tree: never two at once.
  set_tests_properties(layers.${name} PROPERTIES LABELS unit RESOURCE_LOCK semvs_build_tree TIMEOUT 300)
endfunction()

# What the layers forbid: the two dependencies the code had before the split, a device interface reaching
# into its simulator, a lower layer reaching up, two algorithms knowing each other, the renderer's
# private headers seen from outside the simulator.
semvs_layers_probe(features_cannot_include_sim semvs_features semvs/devices/sim/sample_texture.hpp reject)
semvs_layers_probe(features_cannot_include_io semvs_features semvs/io/scene.hpp reject)
semvs_layers_probe(calibration_cannot_include_sim semvs_calibration semvs/devices/sim/sample_texture.hpp reject)
semvs_layers_probe(devices_cannot_include_sim semvs_devices semvs/devices/sim/simulated_sem.hpp reject)
semvs_layers_probe(core_cannot_include_camera semvs_core semvs/camera/parallel_projection.hpp reject)
semvs_layers_probe(camera_cannot_include_io semvs_camera semvs/io/scene.hpp reject)
semvs_layers_probe(control_cannot_include_autofocus semvs_control semvs/autofocus/focus_probe.hpp reject)
semvs_layers_probe(apps_cannot_include_renderer semvs semvs/devices/sim/render_plane.hpp reject)
# What they allow: a module's own headers and those of the modules below it.
semvs_layers_probe(features_can_include_features semvs_features semvs/features/sharpness.hpp accept)
semvs_layers_probe(features_can_include_camera semvs_features semvs/camera/distortion.hpp accept)
semvs_layers_probe(sim_can_include_devices semvs_sim semvs/devices/stage.hpp accept)
semvs_layers_probe(calibration_can_include_pattern_spec semvs_calibration semvs/io/pattern_spec.hpp accept)
# The scene file states its projection as the camera model's kind.
semvs_layers_probe(io_can_include_camera semvs_io semvs/camera/camera_model.hpp accept)
# The two public headers that reached across the layers before the split compile within their own.
semvs_layers_probe(features_can_include_defocus semvs_features semvs/features/defocus.hpp accept)
semvs_layers_probe(calibration_can_include_pattern_detection semvs_calibration
  semvs/calibration/pattern_detection.hpp accept)

# The include roots can be stepped around only by a relative path out of a module's folder.
add_test(NAME layers.no_relative_includes
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_no_relative_includes.cmake)
set_tests_properties(layers.no_relative_includes PROPERTIES LABELS unit)

# No library object carries the source tree's path in a definition (SEMVS_DATA_DIR was one, on every object).
add_test(NAME layers.library_definitions_hold_no_source_path
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DBINARY_DIR=${PROJECT_BINARY_DIR}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/check_compile_commands.cmake)
set_tests_properties(layers.library_definitions_hold_no_source_path PROPERTIES LABELS unit)
