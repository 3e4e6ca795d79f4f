#include "interrupt.hpp"

#include "semvs/io/output_set.hpp"

#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <map>
#include <mutex>
#include <thread>

namespace semvs::cli {
namespace {

std::atomic<int> g_signal{0};  // the first signal; lock-free, so the handler may set it
int g_wake[2] = {-1, -1};      // the handler writes one byte, the watcher thread reads it
static_assert(std::atomic<int>::is_always_lock_free, "a signal handler sets it");

std::mutex g_mutex;  // the actions, and whether they have run
std::map<int, std::function<void()>> g_actions;
int g_next_id = 0;
bool g_fired = false;

// Only async-signal-safe calls: atomics, write, unlink (through unlinkTemporariesNow), signal, raise.
extern "C" void onSignal(int sig) {
  int none = 0;
  if (g_signal.compare_exchange_strong(none, sig)) {
    const int saved = errno;
    const char byte = 1;
    if (g_wake[1] >= 0) (void)!::write(g_wake[1], &byte, 1);
    errno = saved;
    return;
  }
  // The second signal: nothing more is waited for.
  OutputSet::unlinkTemporariesNow();
  _exit(128 + sig);
}

void watch() {
  char byte;
  while (::read(g_wake[0], &byte, 1) < 0 && errno == EINTR) {
  }
  std::lock_guard<std::mutex> lock(g_mutex);
  g_fired = true;
  for (auto& [id, action] : g_actions) action();
}

}  // namespace

void installInterruptHandlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    if (::pipe(g_wake) != 0) g_wake[0] = g_wake[1] = -1;
    if (g_wake[0] >= 0) {
      // The watcher blocks the signals, so the handler runs on another thread (the tool's, usually).
      sigset_t block, old;
      sigemptyset(&block);
      sigaddset(&block, SIGINT);
      sigaddset(&block, SIGTERM);
      pthread_sigmask(SIG_BLOCK, &block, &old);
      std::thread(watch).detach();
      pthread_sigmask(SIG_SETMASK, &old, nullptr);
    }
    struct sigaction sa {};
    sa.sa_handler = onSignal;
    // Both blocked while either runs: the second signal's handler starts after the first's has returned.
    sigemptyset(&sa.sa_mask);
    sigaddset(&sa.sa_mask, SIGINT);
    sigaddset(&sa.sa_mask, SIGTERM);
    sa.sa_flags = SA_RESTART;
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
  });
}

int interruptSignal() {
  return g_signal.load();
}

void checkInterrupted(const std::string& what) {
  if (interrupted()) throw Interrupted(what);
}

OnInterrupt::OnInterrupt(const std::string& what, std::function<void()> action) {
  std::lock_guard<std::mutex> lock(g_mutex);
  if (g_fired || interrupted()) throw Interrupted(what);
  id_ = g_next_id++;
  g_actions.emplace(id_, std::move(action));
}

std::string signalName(int sig) {
  if (sig == SIGINT) return "SIGINT";
  if (sig == SIGTERM) return "SIGTERM";
  return "signal " + std::to_string(sig);
}

namespace {
Status interruptedStatus() {
  return Status(StatusCode::kStopped, "interrupted by " + signalName(interruptSignal()));
}
}  // namespace

Status InterruptibleMicroscope::acquire(Frame* frame) {
  if (interrupted()) return interruptedStatus();
  return inner_.acquire(frame);
}

OnInterrupt::~OnInterrupt() {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_actions.erase(id_);
}

}  // namespace semvs::cli
