#pragma once
// Every public header of semvs, for a program that would rather not pick them one by one (link
// semvs::semvs). Inside the library a module includes only the headers of its own layers
// (docs/ARCHITECTURE.md); tests/layers/umbrella_header_test.cpp checks that this list is complete.

#include "semvs/core/clock.hpp"
#include "semvs/core/echo.hpp"
#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include "semvs/camera/distortion.hpp"
#include "semvs/camera/parallel_projection.hpp"
#include "semvs/camera/perspective_projection.hpp"

#include "semvs/io/atomic_file.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/pattern_spec.hpp"
#include "semvs/io/plot.hpp"
#include "semvs/io/scene.hpp"
#include "semvs/io/usage_error.hpp"
#include "semvs/io/yaml_document.hpp"

#include "semvs/devices/frame.hpp"
#include "semvs/devices/microscope.hpp"
#include "semvs/devices/plugin.hpp"
#include "semvs/devices/sample_motion.hpp"
#include "semvs/devices/stage.hpp"
#include "semvs/devices/stage_prediction.hpp"

#include "semvs/devices/sim/beam_from_settings.hpp"
#include "semvs/devices/sim/render_pyramid.hpp"
#include "semvs/devices/sim/sample_texture.hpp"
#include "semvs/devices/sim/simulated_sem.hpp"
#include "semvs/devices/sim/simulated_stage.hpp"
#include "semvs/devices/sim/simulation.hpp"

#include "semvs/features/defocus.hpp"
#include "semvs/features/depth_feature.hpp"
#include "semvs/features/frame_check.hpp"
#include "semvs/features/photometric.hpp"
#include "semvs/features/photometric_feature.hpp"
#include "semvs/features/sharpness.hpp"

#include "semvs/control/coarse_registration.hpp"
#include "semvs/control/depth_law.hpp"
#include "semvs/control/eye_to_hand.hpp"
#include "semvs/control/hybrid_law.hpp"
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/control/levenberg_marquardt_law.hpp"

#include "semvs/autofocus/autofocus_result.hpp"
#include "semvs/autofocus/dynamic_autofocus.hpp"
#include "semvs/autofocus/fit_autofocus.hpp"
#include "semvs/autofocus/focus_error_stats.hpp"
#include "semvs/autofocus/focus_probe.hpp"
#include "semvs/autofocus/focus_scale.hpp"
#include "semvs/autofocus/golden_autofocus.hpp"
#include "semvs/autofocus/servo_autofocus.hpp"
#include "semvs/autofocus/sweep_autofocus.hpp"

#include "semvs/calibration/calibration_io.hpp"
#include "semvs/calibration/calibration_plots.hpp"
#include "semvs/calibration/calibration_types.hpp"
#include "semvs/calibration/calibrator.hpp"
#include "semvs/calibration/grid_sanity.hpp"
#include "semvs/calibration/linear_initialization.hpp"
#include "semvs/calibration/model_selection.hpp"
#include "semvs/calibration/pattern_detection.hpp"
#include "semvs/calibration/view_outliers.hpp"

#include "semvs/tracking/partial_pose.hpp"
#include "semvs/tracking/template_tracker.hpp"
