// semvs-device-server: serves the simulated SmarPod and SEM of a scene over gRPC
// (proto/semvs_devices.proto), the counterpart of the example device plugin examples/grpc-devices. A lab's
// own server implements the same services with its vendor SDK. --latency-ms delays every answer, to test a
// client over a slow link. Runs until SIGINT or SIGTERM; then stops the stage.
#include "cli.hpp"

#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "semvs/io/usage_error.hpp"

#include "semvs_devices.grpc.pb.h"

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <limits>
#include <thread>

namespace pb = semvs::devices::v1;
using grpc::ServerContext;

namespace {

const char* kProgram = "semvs-device-server";

void toProto(const semvs::Status& s, pb::Status* out) {
  out->set_code(static_cast<pb::StatusCode>(s.code()));
  out->set_message(s.message());
}

void toProto(const semvs::StagePose& p, pb::Pose* out) {
  out->set_x(p.x), out->set_y(p.y), out->set_z(p.z);
  out->set_rx_deg(p.rx_deg), out->set_ry_deg(p.ry_deg), out->set_rz_deg(p.rz_deg);
}

semvs::StagePose fromProto(const pb::Pose& p) {
  return {p.x(), p.y(), p.z(), p.rx_deg(), p.ry_deg(), p.rz_deg()};
}

void toProto(const Eigen::Vector3d& v, pb::Vector3* out) {
  out->set_x(v.x()), out->set_y(v.y()), out->set_z(v.z());
}

// Sleeps the injected latency before a call is answered.
class Latency {
 public:
  explicit Latency(double seconds) : seconds_(seconds) {}
  void wait() const {
    if (seconds_ > 0) std::this_thread::sleep_for(std::chrono::duration<double>(seconds_));
  }

 private:
  double seconds_;
};

class StageService final : public pb::Stage::Service {
 public:
  StageService(semvs::Stage& stage, const Latency& latency) : stage_(stage), latency_(latency) {}

  grpc::Status GetLimits(ServerContext*, const pb::Empty*, pb::StageLimitsReply* out) override {
    latency_.wait();
    const semvs::StageLimits& l = stage_.limits();
    pb::StageLimits* o = out->mutable_limits();
    toProto(l.min, o->mutable_min());
    toProto(l.max, o->mutable_max());
    o->set_max_linear_speed(l.max_linear_speed);
    o->set_max_angular_speed(l.max_angular_speed);
    o->set_max_linear_acceleration(l.max_linear_acceleration);
    o->set_max_angular_acceleration(l.max_angular_acceleration);
    o->set_linear_resolution(l.linear_resolution);
    o->set_angular_resolution(l.angular_resolution);
    toProto(semvs::Status::ok(), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status GetState(ServerContext*, const pb::Empty*, pb::StageState* out) override {
    latency_.wait();
    out->set_move_status(static_cast<pb::MoveStatus>(stage_.moveStatus()));
    out->set_referenced(stage_.isReferenced());
    toProto(stage_.pivot(), out->mutable_pivot());
    out->set_pivot_mode(stage_.pivotMode() == semvs::PivotMode::kFixed ? pb::PIVOT_FIXED
                                                                       : pb::PIVOT_RELATIVE);
    const double timeout = stage_.commandTimeout();
    out->set_command_timeout(std::isfinite(timeout) ? timeout : 0.0);
    toProto(semvs::Status::ok(), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status GetPose(ServerContext*, const pb::Empty*, pb::PoseReply* out) override {
    latency_.wait();
    semvs::StagePose pose;
    toProto(stage_.getPose(&pose), out->mutable_status());
    toProto(pose, out->mutable_pose());
    return grpc::Status::OK;
  }
  grpc::Status Reference(ServerContext*, const pb::Empty*, pb::StatusReply* out) override {
    latency_.wait();
    toProto(stage_.reference(), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status Move(ServerContext*, const pb::MoveRequest* in, pb::StatusReply* out) override {
    latency_.wait();
    semvs::MoveOptions o;
    o.wait = in->wait();
    o.hold_time = in->hold_time();
    toProto(stage_.move(fromProto(in->target()), o), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status SetVelocity(ServerContext*, const pb::VelocityRequest* in, pb::VelocityReply* out) override {
    latency_.wait();
    vpColVector twist(in->twist_size()), applied(6, 0.0);
    for (int i = 0; i < in->twist_size(); ++i) twist[i] = in->twist(i);
    const semvs::TwistFrame frame =
        in->frame() == pb::PLATFORM ? semvs::TwistFrame::kPlatform : semvs::TwistFrame::kBase;
    const semvs::Status st = stage_.setVelocity(twist, frame, &applied);
    toProto(st, out->mutable_status());
    if (st)
      for (unsigned i = 0; i < applied.size(); ++i) out->add_applied(applied[i]);
    return grpc::Status::OK;
  }
  grpc::Status Stop(ServerContext*, const pb::Empty*, pb::StatusReply* out) override {
    latency_.wait();
    toProto(stage_.stop(), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status SetCommandTimeout(ServerContext*, const pb::Seconds* in, pb::StatusReply* out) override {
    latency_.wait();
    const double s = in->seconds() == 0 ? std::numeric_limits<double>::infinity() : in->seconds();
    toProto(stage_.setCommandTimeout(s), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status SetPivot(ServerContext*, const pb::PivotRequest* in, pb::StatusReply* out) override {
    latency_.wait();
    const Eigen::Vector3d c(in->pivot().x(), in->pivot().y(), in->pivot().z());
    const semvs::PivotMode mode =
        in->mode() == pb::PIVOT_FIXED ? semvs::PivotMode::kFixed : semvs::PivotMode::kRelative;
    toProto(stage_.setPivot(c, mode), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status IsPoseReachable(ServerContext*, const pb::Pose* in, pb::ReachableReply* out) override {
    latency_.wait();
    out->set_reachable(stage_.isPoseReachable(fromProto(*in)));
    toProto(semvs::Status::ok(), out->mutable_status());
    return grpc::Status::OK;
  }

 private:
  semvs::Stage& stage_;
  const Latency& latency_;
};

class MicroscopeService final : public pb::Microscope::Service {
 public:
  MicroscopeService(semvs::Microscope& sem, const Latency& latency) : sem_(sem), latency_(latency) {}

  grpc::Status GetLimits(ServerContext*, const pb::Empty*, pb::LimitsReply* out) override {
    latency_.wait();
    const semvs::MicroscopeLimits& l = sem_.limits();
    pb::MicroscopeLimits* o = out->mutable_limits();
    o->set_working_distance_min(l.working_distance_min);
    o->set_working_distance_max(l.working_distance_max);
    o->set_magnification_min(l.magnification_min);
    o->set_magnification_max(l.magnification_max);
    o->set_scan_speed_min(l.scan_speed_min);
    o->set_scan_speed_max(l.scan_speed_max);
    o->set_frame_timeout(l.frame_timeout);
    toProto(semvs::Status::ok(), out->mutable_status());
    return grpc::Status::OK;
  }
  grpc::Status GetSettings(ServerContext*, const pb::Empty*, pb::SettingsReply* out) override {
    latency_.wait();
    return answer(semvs::Status::ok(), out);
  }
  grpc::Status Acquire(ServerContext*, const pb::Empty*, pb::FrameReply* out) override {
    latency_.wait();
    semvs::Frame f;
    const semvs::Status st = sem_.acquire(&f);
    toProto(st, out->mutable_status());
    if (!st) return grpc::Status::OK;
    out->set_width(f.image.getWidth());
    out->set_height(f.image.getHeight());
    out->set_image(reinterpret_cast<const char*>(f.image.bitmap), f.image.getSize());
    if (f.image16.getSize() > 0)
      out->set_image16(reinterpret_cast<const char*>(f.image16.bitmap), 2 * f.image16.getSize());
    out->set_timestamp(f.timestamp);
    out->set_scan_start(f.scan_start);
    out->set_index(f.index);
    out->set_working_distance(f.working_distance);
    out->set_magnification(f.magnification);
    out->set_scan_speed(f.scan_speed);
    out->set_pixel_size(f.pixel_size);
    return grpc::Status::OK;
  }
  grpc::Status SetWorkingDistance(ServerContext*, const pb::Value* in, pb::SettingsReply* out) override {
    latency_.wait();
    return answer(sem_.setWorkingDistance(in->value()), out);
  }
  grpc::Status SetMagnification(ServerContext*, const pb::Value* in, pb::SettingsReply* out) override {
    latency_.wait();
    return answer(sem_.setMagnification(in->value()), out);
  }
  grpc::Status SetScanSpeed(ServerContext*, const pb::Value* in, pb::SettingsReply* out) override {
    latency_.wait();
    const double v = in->value();
    if (v != std::floor(v))
      return answer(semvs::Status(semvs::StatusCode::kInvalidArgument, "scan speed must be a whole number"),
                    out);
    return answer(sem_.setScanSpeed(static_cast<int>(v)), out);
  }

 private:
  grpc::Status answer(const semvs::Status& st, pb::SettingsReply* out) {
    toProto(st, out->mutable_status());
    pb::Settings* s = out->mutable_settings();
    s->set_working_distance(sem_.workingDistance());
    s->set_magnification(sem_.magnification());
    s->set_scan_speed(sem_.scanSpeed());
    s->set_frame_time(sem_.frameTime());
    s->set_pixel_size_x(sem_.pixelSizeX());
    s->set_pixel_size_y(sem_.pixelSizeY());
    s->set_width(sem_.width());
    s->set_height(sem_.height());
    return grpc::Status::OK;
  }

  semvs::Microscope& sem_;
  const Latency& latency_;
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Serves the simulated stage and SEM of a scene over gRPC (proto/semvs_devices.proto).",
               kProgram};
  std::string scene_file, address = "127.0.0.1:50051";
  double latency_ms = 0;
  app.add_option("--scene", scene_file, "scene file (YAML, see docs/scene-file.md)")
      ->required()
      ->check(semvs::cli::inputFile("scene"));
  app.add_option("--address", address,
                 "HOST:PORT to listen on (port 0: any free port; the chosen one is printed)");
  app.add_option("--latency-ms", latency_ms, "delay every answer by this many milliseconds (0 to 10000)")
      ->check(semvs::cli::finiteIn(0, 10000));
  app.footer(
      "Prints 'listening on HOST:PORT' once it serves; stops the stage and exits on SIGINT or SIGTERM. The "
      "simulation runs on its simulated clock (frames and moves take no wall time); --latency-ms is wall "
      "time.");
  const int parsed = semvs::cli::parse(app, argc, argv);
  if (parsed >= 0) return parsed;

  return semvs::cli::run(kProgram, [&]() -> int {
    semvs::Simulation sim = semvs::makeSimulation(semvs::loadScene(scene_file));
    // SIGINT and SIGTERM are taken by sigwait() below, not by a handler (gRPC's threads inherit the mask).
    sigset_t stop_signals;
    sigemptyset(&stop_signals);
    sigaddset(&stop_signals, SIGINT);
    sigaddset(&stop_signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

    const Latency latency(latency_ms * 1e-3);
    StageService stage_service(*sim.stage, latency);
    MicroscopeService microscope_service(*sim.sem, latency);
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort(address, grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(&stage_service);
    builder.RegisterService(&microscope_service);
    std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
    if (!server || port == 0) throw semvs::UsageError("--address " + address + ": cannot listen there");
    const std::string host = address.substr(0, address.rfind(':'));
    std::printf("%s: listening on %s:%d\n", kProgram, host.c_str(), port);
    std::fflush(stdout);

    int sig = 0;
    sigwait(&stop_signals, &sig);
    server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
    sim.stage->stop();
    std::printf("%s: stopped (%s)\n", kProgram, strsignal(sig));
    return semvs::cli::kExitOk;
  });
}
