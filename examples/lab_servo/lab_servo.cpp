// lab_servo: the smallest complete servo program on a lab's own devices, to copy and grow.
//
//   lab_servo --devices PLUGIN.so --device-config CONFIG.yaml --camera calib.yaml
//             --stage-calibration stage.yaml --beam beam.yaml [--start x,y,z,rx,ry,rz] [--max-iterations N]
//
// The stage's pose when the program starts is the goal: the desired view is scanned there. The stage then
// goes to --start (metres and degrees, the Stage interface's StagePose), or, without it, the operator moves
// it and presses Enter; the hybrid servo brings the sample back. The model of the devices comes from the
// calibration tools' files (docs/stage-calibration.md): calib.yaml of semvs-calibrate, stage.yaml of
// semvs-calibrate-stage, beam.yaml of semvs-autofocus --beam-output. Exit 0: converged; 1: the run failed
// (a device fault, a file whose content is wrong, not converged); 2: usage (an argument, a missing file, a
// device config the plugin refuses). Every error is one line on stderr.
#include "semvs/calibration/camera_file.hpp"
#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/control/hybrid_servo.hpp"
#include "semvs/devices/plugin.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/usage_error.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>
#include <string>

namespace {

// Frames averaged per wobble side into the references (as semvs-servo): the scan noise of the references
// drops by sqrt(8), so the error the loop sees is the current frame's noise, not twice it.
constexpr int kDesiredFrames = 8;

const char* kUsage =
    "usage: lab_servo --devices PLUGIN.so --device-config CONFIG.yaml --camera calib.yaml "
    "--stage-calibration stage.yaml --beam beam.yaml [--start x,y,z,rx,ry,rz] [--max-iterations N]";

struct Arguments {
  std::map<std::string, std::string> files;  // option -> path
  std::optional<semvs::StagePose> start;
  int max_iterations = 300;
};

// "x,y,z,rx,ry,rz" with every value a finite number.
semvs::StagePose parsePose(const std::string& text) {
  double v[6];
  std::istringstream in(text);
  for (int i = 0; i < 6; ++i) {
    char comma = ',';
    if (!(in >> v[i]) || !std::isfinite(v[i]) || (i < 5 && !(in >> comma)) || comma != ',')
      throw semvs::UsageError("--start: expected x,y,z,rx,ry,rz (metres, degrees), got '" + text + "'");
  }
  if (!(in >> std::ws).eof())
    throw semvs::UsageError("--start: expected six values x,y,z,rx,ry,rz, got '" + text + "'");
  return {v[0], v[1], v[2], v[3], v[4], v[5]};
}

// The files are checked here, before any device is opened: a missing one is a usage error.
Arguments parseArguments(int argc, char** argv) {
  const char* const kFiles[] = {"--devices", "--device-config", "--camera", "--stage-calibration", "--beam"};
  Arguments a;
  for (int i = 1; i < argc; i += 2) {
    const std::string key = argv[i];
    if (i + 1 >= argc) throw semvs::UsageError(key + ": expected a value");
    const std::string value = argv[i + 1];
    if (key == "--start") {
      a.start = parsePose(value);
    } else if (key == "--max-iterations") {
      char* end = nullptr;
      const long n = std::strtol(value.c_str(), &end, 10);
      if (value.empty() || *end != '\0' || n < 1 || n > 100000)
        throw semvs::UsageError("--max-iterations: expected a whole number in [1, 100000], got '" + value +
                                "'");
      a.max_iterations = static_cast<int>(n);
    } else if (std::find(std::begin(kFiles), std::end(kFiles), key) != std::end(kFiles)) {
      a.files[key] = value;
    } else {
      throw semvs::UsageError(key + ": unknown option; " + kUsage);
    }
  }
  for (const char* key : kFiles) {
    if (!a.files.count(key)) throw semvs::UsageError(std::string(key) + ": required; " + kUsage);
    try {
      // The size is checked when a file is read (a plugin may be large: no limit here).
      semvs::checkInputFile(a.files[key], std::numeric_limits<std::uintmax_t>::max(),
                            std::string(key).substr(2));
    } catch (const semvs::Error& e) {
      throw semvs::UsageError(std::string(key) + ": " + e.what());
    }
  }
  return a;
}

// One line per iteration, so that an operator sees the run converge (or not) while it runs.
void printIteration(const semvs::ServoIteration& it) {
  std::printf("iter %3d %-8s photometric_rms %7.2f  depth_step_um %+7.3f  |v| %.3e m/s  |w| %.3e rad/s\n",
              it.iteration, it.phase.c_str(), it.photometric_rms, it.step(2) * 1e6,
              it.command.head<3>().norm(), it.command.tail<3>().norm());
  std::fflush(stdout);
}

int run(const Arguments& a) {
  // The model first, so that a wrong file is reported before the hardware is touched.
  const semvs::StageCalibrationFile stage_file =
      semvs::loadStageCalibration(a.files.at("--stage-calibration"));
  const semvs::BeamFile beam_file = semvs::loadBeamModel(a.files.at("--beam"));
  semvs::HybridServoOptions options;
  options.max_iterations = a.max_iterations;
  options.validate();

  // The devices keep the plugin loaded while they live; the stage is stopped by the servo on every return.
  semvs::LoadedDevices lab = semvs::loadDevicePlugin(a.files.at("--devices"), a.files.at("--device-config"));
  semvs::Stage& stage = *lab.stage;
  semvs::Microscope& sem = *lab.microscope;
  // The camera must be for the microscope's frames, and parallel: the photometric law's projection.
  semvs::CameraFileOptions camera_options;
  camera_options.width = sem.width(), camera_options.height = sem.height();
  const semvs::CameraModel camera =
      semvs::loadParallelCamera(a.files.at("--camera"), "the servo's photometric law", camera_options);
  // beam.yaml holds the half-angle and d0; the blur in pixels needs the camera's pixel size on the sample.
  semvs::BeamModel beam;
  beam.alpha = beam_file.alpha_rad, beam.probe_size = beam_file.probe_diameter_m,
  beam.pixel_size = 1 / camera.px;
  beam.validate();

  // The goal: the sample where it is now. Its pose in the SEM (its plane gives the depth per pixel) is the
  // calibrated stage base composed with the platform pose the stage reports.
  semvs::StagePose desired_pose;
  semvs::Status st = stage.getPose(&desired_pose);
  if (!st) throw semvs::Error("stage: reading the desired pose: " + st.toString());
  const vpHomogeneousMatrix cMs = stage_file.cMf() * semvs::platformFromPose(desired_pose, stage.pivot());
  semvs::DesiredView desired;
  st = semvs::acquireDesired(sem, options, kDesiredFrames, cMs, &desired);
  if (!st) throw semvs::Error("acquiring the desired view: " + st.toString());
  std::printf("desired view acquired at %s\n", desired_pose.toString().c_str());

  if (a.start) {
    st = stage.move(*a.start);
    if (!st) throw semvs::Error("--start " + a.start->toString() + ": " + st.toString());
  } else {
    std::printf("move the stage to the start pose, then press Enter\n");
    std::fflush(stdout);
    std::string line;
    std::getline(std::cin, line);
  }

  semvs::HybridServo servo(sem, stage, stage_file.cMf(), camera, beam, options);
  servo.setDesired(desired);
  const semvs::ServoSummary summary = servo.run(printIteration);
  std::printf("%s\n", summary.brief().c_str());
  // What the stage reports, against the goal: the only truth a lab has (its encoders).
  semvs::StagePose end;
  if (stage.getPose(&end))
    std::printf("final pose error (stage's pose - desired): %s\n",
                semvs::StagePose{end.x - desired_pose.x, end.y - desired_pose.y, end.z - desired_pose.z,
                                 end.rx_deg - desired_pose.rx_deg, end.ry_deg - desired_pose.ry_deg,
                                 end.rz_deg - desired_pose.rz_deg}
                    .toString()
                    .c_str());
  // Converged, and the SEM left at its working distance (not at W +- the wobble).
  return summary.ok() ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(parseArguments(argc, argv));
  } catch (const semvs::UsageError& e) {
    std::fprintf(stderr, "lab_servo: error: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {  // semvs::Error: a file's content, a device
    std::fprintf(stderr, "lab_servo: error: %s\n", e.what());
    return 1;
  }
}
