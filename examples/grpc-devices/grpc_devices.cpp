// A semvs device plugin that talks to a device server over gRPC (semvs_devices.proto): the lab's server on
// the microscope's PC, or semvs-device-server with the simulated pair. Config (YAML):
//   address: 127.0.0.1:50051   # the server, required
//   deadline_s: 1.0            # every query, setting and velocity command (default 1 s)
//   move_deadline_s: 120       # a blocking move or referencing (default 120 s)
//   connect_timeout_s: 5       # opening waits this long for the server (default 5 s)
// Every call has a deadline. A missed deadline answers kTimeout, any other failure of the link
// kCommunicationFailed, and a motion command that fails on the link is followed by a stop() attempt; a
// server whose client is gone stops the stage by its velocity watchdog (the proto's rules).
#include "semvs/devices/plugin.hpp"

#include "semvs_devices.grpc.pb.h"

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>

namespace pb = semvs::devices::v1;

namespace {

using semvs::Status;
using semvs::StatusCode;

struct LinkOptions {
  std::string address;
  double deadline = 1.0;
  double move_deadline = 120.0;
  double connect_timeout = 5.0;
};

std::chrono::system_clock::time_point after(double seconds) {
  return std::chrono::system_clock::now() + std::chrono::duration_cast<std::chrono::system_clock::duration>(
                                                std::chrono::duration<double>(seconds));
}

// The answer of a call: the link's failure, else the device's Status.
Status answer(const grpc::Status& rpc, const pb::Status& device, const char* call,
              const std::string& address) {
  if (!rpc.ok()) {
    const StatusCode code = rpc.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED
                                ? StatusCode::kTimeout
                                : StatusCode::kCommunicationFailed;
    return Status(code, std::string(call) + " to " + address + ": " + rpc.error_message());
  }
  const int c = device.code();
  if (c < 0 || c > static_cast<int>(StatusCode::kNumericalFailure))
    return Status(StatusCode::kCommunicationFailed,
                  std::string(call) + " to " + address + ": unknown status code " + std::to_string(c));
  return Status(static_cast<StatusCode>(c), device.message());
}

void toProto(const semvs::StagePose& p, pb::Pose* out) {
  out->set_x(p.x), out->set_y(p.y), out->set_z(p.z);
  out->set_rx_deg(p.rx_deg), out->set_ry_deg(p.ry_deg), out->set_rz_deg(p.rz_deg);
}

semvs::StagePose fromProto(const pb::Pose& p) {
  return {p.x(), p.y(), p.z(), p.rx_deg(), p.ry_deg(), p.rz_deg()};
}

// One unary call with its deadline; the reply's Status or the link's failure.
template <class Stub, class Request, class Reply>
Status call(Stub& stub, grpc::Status (Stub::*method)(grpc::ClientContext*, const Request&, Reply*),
            const char* name, const Request& q, Reply* r, const LinkOptions& link, double deadline) {
  grpc::ClientContext context;
  context.set_deadline(after(deadline));
  const grpc::Status rpc = (stub.*method)(&context, q, r);
  return answer(rpc, r->status(), name, link.address);
}

class GrpcStage : public semvs::Stage {
 public:
  GrpcStage(const std::shared_ptr<grpc::Channel>& channel, LinkOptions link)
      : stub_(pb::Stage::NewStub(channel)), link_(std::move(link)) {}

  // Reads the limits and the state once; the client keeps them (they change only through this client).
  Status open() {
    pb::StageLimitsReply l;
    Status st =
        call(*stub_, &pb::Stage::Stub::GetLimits, "GetLimits", pb::Empty(), &l, link_, link_.deadline);
    if (!st) return st;
    const pb::StageLimits& p = l.limits();
    limits_.min = fromProto(p.min());
    limits_.max = fromProto(p.max());
    limits_.max_linear_speed = p.max_linear_speed();
    limits_.max_angular_speed = p.max_angular_speed();
    limits_.max_linear_acceleration = p.max_linear_acceleration();
    limits_.max_angular_acceleration = p.max_angular_acceleration();
    limits_.linear_resolution = p.linear_resolution();
    limits_.angular_resolution = p.angular_resolution();
    pb::StageState s;
    return state(&s);
  }

  bool isReferenced() const override {
    pb::StageState s;
    return state(&s) && s.referenced();
  }
  Status reference() override {
    pb::StatusReply r;
    return motion(
        call(*stub_, &pb::Stage::Stub::Reference, "Reference", pb::Empty(), &r, link_, link_.move_deadline));
  }
  Status getPose(semvs::StagePose* pose) override {
    pb::PoseReply r;
    const Status st =
        call(*stub_, &pb::Stage::Stub::GetPose, "GetPose", pb::Empty(), &r, link_, link_.deadline);
    if (st || st.code() == StatusCode::kNotReferenced || st.code() == StatusCode::kEndstopReached)
      *pose = fromProto(r.pose());
    return st;
  }
  Status move(const semvs::StagePose& target, const semvs::MoveOptions& options = {}) override {
    pb::MoveRequest q;
    toProto(target, q.mutable_target());
    q.set_wait(options.wait);
    q.set_hold_time(options.hold_time);
    pb::StatusReply r;
    return motion(call(*stub_, &pb::Stage::Stub::Move, "Move", q, &r, link_,
                       options.wait ? link_.move_deadline : link_.deadline));
  }
  Status setVelocity(const vpColVector& twist, semvs::TwistFrame frame,
                     vpColVector* applied = nullptr) override {
    pb::VelocityRequest q;
    for (unsigned i = 0; i < twist.size(); ++i) q.add_twist(twist[i]);
    q.set_frame(frame == semvs::TwistFrame::kPlatform ? pb::PLATFORM : pb::BASE);
    pb::VelocityReply r;
    const Status st =
        motion(call(*stub_, &pb::Stage::Stub::SetVelocity, "SetVelocity", q, &r, link_, link_.deadline));
    if (st && applied) {
      applied->resize(r.applied_size());
      for (int i = 0; i < r.applied_size(); ++i) (*applied)[i] = r.applied(i);
    }
    return st;
  }
  Status stop() override {
    pb::StatusReply r;
    return call(*stub_, &pb::Stage::Stub::Stop, "Stop", pb::Empty(), &r, link_, link_.deadline);
  }
  Status setCommandTimeout(double seconds) override {
    if (!(seconds > 0)) return Status(StatusCode::kInvalidArgument, "command timeout must be > 0 s");
    pb::Seconds q;
    q.set_seconds(std::isinf(seconds) ? 0.0 : seconds);
    pb::StatusReply r;
    const Status st =
        call(*stub_, &pb::Stage::Stub::SetCommandTimeout, "SetCommandTimeout", q, &r, link_, link_.deadline);
    if (st) {
      std::lock_guard<std::mutex> lock(mutex_);
      command_timeout_ = seconds;
    }
    return st;
  }
  double commandTimeout() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return command_timeout_;
  }
  Eigen::Vector3d pivot() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return pivot_;
  }
  semvs::PivotMode pivotMode() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    return pivot_mode_;
  }
  Status setPivot(const Eigen::Vector3d& c, semvs::PivotMode mode) override {
    pb::PivotRequest q;
    q.mutable_pivot()->set_x(c.x());
    q.mutable_pivot()->set_y(c.y());
    q.mutable_pivot()->set_z(c.z());
    q.set_mode(mode == semvs::PivotMode::kFixed ? pb::PIVOT_FIXED : pb::PIVOT_RELATIVE);
    pb::StatusReply r;
    const Status st = call(*stub_, &pb::Stage::Stub::SetPivot, "SetPivot", q, &r, link_, link_.deadline);
    if (st) {
      std::lock_guard<std::mutex> lock(mutex_);
      pivot_ = c, pivot_mode_ = mode;
    }
    return st;
  }
  // Unreachable when the server cannot be asked: a move is then not attempted.
  bool isPoseReachable(const semvs::StagePose& pose) const override {
    pb::Pose q;
    toProto(pose, &q);
    pb::ReachableReply r;
    return call(*stub_, &pb::Stage::Stub::IsPoseReachable, "IsPoseReachable", q, &r, link_, link_.deadline) &&
           r.reachable();
  }
  // The last status the server gave when it cannot be asked now (the next command reports the link).
  semvs::MoveStatus moveStatus() override {
    pb::StageState s;
    state(&s);
    std::lock_guard<std::mutex> lock(mutex_);
    return move_status_;
  }
  const semvs::StageLimits& limits() const override { return limits_; }

 private:
  // GetState, remembered for the queries that cannot report a failure.
  Status state(pb::StageState* s) const {
    const Status st =
        call(*stub_, &pb::Stage::Stub::GetState, "GetState", pb::Empty(), s, link_, link_.deadline);
    if (!st) return st;
    std::lock_guard<std::mutex> lock(mutex_);
    move_status_ = static_cast<semvs::MoveStatus>(s->move_status());
    pivot_ = Eigen::Vector3d(s->pivot().x(), s->pivot().y(), s->pivot().z());
    pivot_mode_ = s->pivot_mode() == pb::PIVOT_FIXED ? semvs::PivotMode::kFixed : semvs::PivotMode::kRelative;
    command_timeout_ =
        s->command_timeout() > 0 ? s->command_timeout() : std::numeric_limits<double>::infinity();
    return st;
  }
  // A motion command lost on the link: try to stop (the server's watchdog stops it if this fails too).
  Status motion(const Status& st) {
    if (st.code() == StatusCode::kTimeout || st.code() == StatusCode::kCommunicationFailed) stop();
    return st;
  }

  std::unique_ptr<pb::Stage::Stub> stub_;  // thread-safe
  LinkOptions link_;
  semvs::StageLimits limits_;
  mutable std::mutex mutex_;  // the state below, cached from the server
  mutable semvs::MoveStatus move_status_ = semvs::MoveStatus::kStopped;
  mutable Eigen::Vector3d pivot_ = Eigen::Vector3d::Zero();
  mutable semvs::PivotMode pivot_mode_ = semvs::PivotMode::kRelative;
  mutable double command_timeout_ = std::numeric_limits<double>::infinity();
};

class GrpcMicroscope : public semvs::Microscope {
 public:
  GrpcMicroscope(const std::shared_ptr<grpc::Channel>& channel, LinkOptions link)
      : stub_(pb::Microscope::NewStub(channel)), link_(std::move(link)) {}

  Status open() {
    pb::LimitsReply l;
    const Status st =
        call(*stub_, &pb::Microscope::Stub::GetLimits, "GetLimits", pb::Empty(), &l, link_, link_.deadline);
    if (!st) return st;
    const pb::MicroscopeLimits& p = l.limits();
    limits_.working_distance_min = p.working_distance_min();
    limits_.working_distance_max = p.working_distance_max();
    limits_.magnification_min = p.magnification_min();
    limits_.magnification_max = p.magnification_max();
    limits_.scan_speed_min = p.scan_speed_min();
    limits_.scan_speed_max = p.scan_speed_max();
    limits_.frame_timeout = p.frame_timeout();
    return setting("GetSettings", &pb::Microscope::Stub::GetSettings, pb::Empty());
  }

  // The deadline is the frame time plus the device's own frame timeout plus the link's deadline, so that
  // the device's kTimeout comes first while the link is fine.
  Status acquire(semvs::Frame* frame) override {
    pb::FrameReply r;
    const double deadline = frameTime() + limits_.frame_timeout + link_.deadline;
    const Status st =
        call(*stub_, &pb::Microscope::Stub::Acquire, "Acquire", pb::Empty(), &r, link_, deadline);
    if (!st) return st;
    const size_t n = size_t(r.width()) * r.height();
    if (n == 0 || r.image().size() != n || (!r.image16().empty() && r.image16().size() != 2 * n))
      return Status(StatusCode::kCommunicationFailed, "Acquire to " + link_.address + ": malformed frame (" +
                                                          std::to_string(r.width()) + " x " +
                                                          std::to_string(r.height()) + ", " +
                                                          std::to_string(r.image().size()) + " bytes)");
    frame->image.resize(r.height(), r.width());
    std::memcpy(frame->image.bitmap, r.image().data(), n);
    if (r.image16().empty()) {
      frame->image16.destroy();
    } else {
      frame->image16.resize(r.height(), r.width());
      std::memcpy(frame->image16.bitmap, r.image16().data(), 2 * n);
    }
    frame->timestamp = r.timestamp();
    frame->scan_start = r.scan_start();
    frame->index = r.index();
    frame->working_distance = r.working_distance();
    frame->magnification = r.magnification();
    frame->scan_speed = r.scan_speed();
    frame->pixel_size = r.pixel_size();
    return Status::ok();
  }
  double workingDistance() const override { return settings().working_distance(); }
  Status setWorkingDistance(double metres) override {
    pb::Value q;
    q.set_value(metres);
    return setting("SetWorkingDistance", &pb::Microscope::Stub::SetWorkingDistance, q);
  }
  double magnification() const override { return settings().magnification(); }
  Status setMagnification(double m) override {
    pb::Value q;
    q.set_value(m);
    return setting("SetMagnification", &pb::Microscope::Stub::SetMagnification, q);
  }
  int scanSpeed() const override { return settings().scan_speed(); }
  Status setScanSpeed(int speed) override {
    pb::Value q;
    q.set_value(speed);
    return setting("SetScanSpeed", &pb::Microscope::Stub::SetScanSpeed, q);
  }
  double frameTime() const override { return settings().frame_time(); }
  double pixelSizeX() const override { return settings().pixel_size_x(); }
  double pixelSizeY() const override { return settings().pixel_size_y(); }
  unsigned width() const override { return settings().width(); }
  unsigned height() const override { return settings().height(); }
  const semvs::MicroscopeLimits& limits() const override { return limits_; }

 private:
  // A setting's call: the server answers the settings as they are after it (also when it refused).
  template <class Request>
  Status setting(const char* name,
                 grpc::Status (pb::Microscope::Stub::*method)(grpc::ClientContext*, const Request&,
                                                              pb::SettingsReply*),
                 const Request& q) {
    pb::SettingsReply r;
    const Status st = call(*stub_, method, name, q, &r, link_, link_.deadline);
    if (r.has_settings()) {
      std::lock_guard<std::mutex> lock(mutex_);
      settings_ = r.settings();
    }
    return st;
  }
  pb::Settings settings() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return settings_;
  }

  std::unique_ptr<pb::Microscope::Stub> stub_;  // thread-safe
  LinkOptions link_;
  semvs::MicroscopeLimits limits_;
  mutable std::mutex mutex_;  // settings_, read by queries from any thread
  pb::Settings settings_;
};

// The config's keys; an unknown key is refused (a misspelt deadline must not pass unnoticed).
Status parseLink(const YAML::Node& config, LinkOptions* out) {
  if (!config.IsMap()) return Status(StatusCode::kInvalidArgument, "expected a map with the key 'address'");
  for (const auto& kv : config) {
    const std::string key = kv.first.as<std::string>();
    double* seconds = key == "deadline_s"          ? &out->deadline
                      : key == "move_deadline_s"   ? &out->move_deadline
                      : key == "connect_timeout_s" ? &out->connect_timeout
                                                   : nullptr;
    try {
      if (key == "address") {
        out->address = kv.second.as<std::string>();
      } else if (seconds) {
        *seconds = kv.second.as<double>();
        if (!std::isfinite(*seconds) || *seconds <= 0 || *seconds > 3600)
          return Status(StatusCode::kInvalidArgument, "key '" + key + "': expected seconds in (0, 3600]");
      } else {
        return Status(StatusCode::kInvalidArgument,
                      "unknown key '" + key + "' (address, deadline_s, move_deadline_s, connect_timeout_s)");
      }
    } catch (const YAML::Exception&) {
      return Status(StatusCode::kInvalidArgument,
                    "key '" + key + "': expected " + (seconds ? "a number of seconds" : "HOST:PORT"));
    }
  }
  if (out->address.empty()) return Status(StatusCode::kInvalidArgument, "key 'address': expected HOST:PORT");
  return Status::ok();
}

Status openGrpcDevices(const YAML::Node& config, const std::string&, semvs::DevicePair* out) {
  LinkOptions link;
  Status st = parseLink(config, &link);
  if (!st) return st;
  auto channel = grpc::CreateChannel(link.address, grpc::InsecureChannelCredentials());
  if (!channel->WaitForConnected(after(link.connect_timeout))) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%g", link.connect_timeout);
    return Status(StatusCode::kCommunicationFailed,
                  "key 'address': no device server answers at " + link.address + " within " + buf + " s");
  }
  auto stage = std::make_shared<GrpcStage>(channel, link);
  if (!(st = stage->open())) return st;
  auto microscope = std::make_shared<GrpcMicroscope>(channel, link);
  if (!(st = microscope->open())) return st;
  out->stage = std::move(stage);
  out->microscope = std::move(microscope);
  return Status::ok();
}

}  // namespace

SEMVS_DEVICES_PLUGIN("grpc devices", openGrpcDevices)
