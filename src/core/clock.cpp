#include "semvs/core/clock.hpp"

#include <thread>

namespace semvs {

SteadyClock::SteadyClock() : start_(std::chrono::steady_clock::now()) {}

double SteadyClock::now() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void SteadyClock::sleepFor(double dt) {
  if (dt > 0) std::this_thread::sleep_for(std::chrono::duration<double>(dt));
}

void SimulatedClock::sleepFor(double dt) {
  if (!(dt > 0)) return;
  double t = t_.load();
  while (!t_.compare_exchange_weak(t, t + dt)) {
  }
}

}  // namespace semvs
