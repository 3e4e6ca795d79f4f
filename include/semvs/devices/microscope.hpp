#pragma once
// What semvs needs from a microscope. A lab implements this for its SEM (or optical microscope); the
// simulated SEM in devices/sim implements it too. Methods return a Status instead of throwing, so a loop
// can stop its stage and report.

#include "semvs/core/status.hpp"
#include "semvs/devices/frame.hpp"

namespace semvs {

struct MicroscopeLimits {
  double working_distance_min = 1e-3;  // metres
  double working_distance_max = 50e-3;
  double magnification_min = 10;
  double magnification_max = 500000;
  int scan_speed_min = 1;
  int scan_speed_max = 8;
  // Seconds past the frame's own scan time after which acquire() gives up with kTimeout. Short, because a
  // loop cannot stop its stage while acquire() blocks: the stage keeps its last velocity until then.
  double frame_timeout = 2.0;
};

// Not copyable, like Stage: one object per instrument.
class Microscope {
 public:
  Microscope() = default;
  Microscope(const Microscope&) = delete;
  Microscope& operator=(const Microscope&) = delete;
  virtual ~Microscope() = default;

  // Scans one frame with the current settings. Blocks for the frame time.
  virtual Status acquire(Frame* frame) = 0;

  virtual double workingDistance() const = 0;  // metres
  // Refused with kInvalidArgument outside the limits; the setting is then unchanged.
  virtual Status setWorkingDistance(double metres) = 0;
  virtual double magnification() const = 0;
  virtual Status setMagnification(double magnification) = 0;
  virtual int scanSpeed() const = 0;
  virtual Status setScanSpeed(int speed) = 0;

  // Time one frame takes at the current scan speed, seconds.
  virtual double frameTime() const = 0;
  // Metres per pixel on the sample at the current magnification (x, y).
  virtual double pixelSizeX() const = 0;
  virtual double pixelSizeY() const = 0;
  virtual unsigned width() const = 0;
  virtual unsigned height() const = 0;

  virtual const MicroscopeLimits& limits() const = 0;

 protected:
  // Shared limit checks for implementations: kOk, or kInvalidArgument naming the value and the range.
  static Status checkWorkingDistance(const MicroscopeLimits& l, double wd);
  static Status checkMagnification(const MicroscopeLimits& l, double m);
  static Status checkScanSpeed(const MicroscopeLimits& l, int s);
};

// A starting point for a lab's microscope: settings it cannot change answer kNotSupported (the capability
// query), unless asked for the value it already has. A driver implements acquire(), the getters and
// limits(); workingDistance() must be settable for autofocus and the servo's focus wobble, so it has no
// default.
class MicroscopeBase : public Microscope {
 public:
  Status setMagnification(double magnification) override;
  Status setScanSpeed(int speed) override;
};

}  // namespace semvs
