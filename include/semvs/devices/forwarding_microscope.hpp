#pragma once
// A Microscope that forwards every call to another one: decorators derive from it and override only the
// calls they change (a moving sample commanded before each scan, a scan refused after an interrupt, a fault
// armed in a test), so that a call added to Microscope is forwarded in one place.

#include "semvs/devices/microscope.hpp"

namespace semvs {

class ForwardingMicroscope : public Microscope {
 public:
  explicit ForwardingMicroscope(Microscope& inner) : inner_(inner) {}
  ForwardingMicroscope(const ForwardingMicroscope&) = delete;
  ForwardingMicroscope& operator=(const ForwardingMicroscope&) = delete;
  Status acquire(Frame* frame) override { return inner_.acquire(frame); }
  double workingDistance() const override { return inner_.workingDistance(); }
  Status setWorkingDistance(double m) override { return inner_.setWorkingDistance(m); }
  double magnification() const override { return inner_.magnification(); }
  Status setMagnification(double m) override { return inner_.setMagnification(m); }
  int scanSpeed() const override { return inner_.scanSpeed(); }
  Status setScanSpeed(int s) override { return inner_.setScanSpeed(s); }
  double frameTime() const override { return inner_.frameTime(); }
  double pixelSizeX() const override { return inner_.pixelSizeX(); }
  double pixelSizeY() const override { return inner_.pixelSizeY(); }
  unsigned width() const override { return inner_.width(); }
  unsigned height() const override { return inner_.height(); }
  const MicroscopeLimits& limits() const override { return inner_.limits(); }

 protected:
  Microscope& inner_;
};

}  // namespace semvs
