#pragma once
// Time as the devices and the loops see it. Simulated devices share a SimulatedClock so that a whole
// closed loop runs faster than real time and is deterministic; real devices use SteadyClock.
// Thread safety: now() may be called from any thread; sleepFor() from any thread too (a SimulatedClock then
// advances by the sum of the sleeps).

#include <atomic>
#include <chrono>
#include <memory>

namespace semvs {

class Clock {
 public:
  virtual ~Clock() = default;
  // Seconds since the clock's epoch.
  virtual double now() const = 0;
  // Blocks (or, for a simulated clock, advances) for dt seconds.
  virtual void sleepFor(double dt) = 0;
};

class SteadyClock : public Clock {
 public:
  SteadyClock();
  double now() const override;
  void sleepFor(double dt) override;

 private:
  std::chrono::steady_clock::time_point start_;
};

class SimulatedClock : public Clock {
 public:
  explicit SimulatedClock(double start = 0.0) : t_(start) {}
  double now() const override { return t_.load(); }
  void sleepFor(double dt) override;
  void advance(double dt) { sleepFor(dt); }

 private:
  std::atomic<double> t_;  // a device polled from another thread reads the time while the loop advances it
};

}  // namespace semvs
