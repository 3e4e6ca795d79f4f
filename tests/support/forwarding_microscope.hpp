#pragma once
// A Microscope that forwards every call to another one: tests derive from it and override only the calls
// they watch or break (a refused setting, a fault armed after some frames).

#include "semvs/devices/microscope.hpp"

namespace semvs::test {

class ForwardingMicroscope : public Microscope {
 public:
  explicit ForwardingMicroscope(Microscope& inner) : inner_(inner) {}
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

}  // namespace semvs::test
