#include "interrupt.hpp"

#include "semvs/io/output_set.hpp"

#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <ctime>
#include <map>
#include <mutex>
#include <thread>

namespace semvs::cli {
namespace {

std::atomic<int> g_signal{0};  // the first signal; lock-free, so the handler may set it
int g_wake[2] = {-1, -1};      // the handler writes one byte, the watcher thread reads it
static_assert(std::atomic<int>::is_always_lock_free, "a signal handler sets it");

// Who sent the first signal and when, to tell a copy of it from a second request (isCopyOfFirst).
std::atomic<bool> g_first_recorded{false};
std::atomic<int> g_first_code{0};
std::atomic<pid_t> g_first_pid{0};
std::atomic<long long> g_first_ns{0};
static_assert(std::atomic<pid_t>::is_always_lock_free && std::atomic<long long>::is_always_lock_free &&
                  std::atomic<bool>::is_always_lock_free,
              "a signal handler sets them");
// 1 s: far longer than the time between timeout's two kill() calls, shorter than a person's second try.
constexpr long long kCopyWindowNs = 1000000000;

std::mutex g_mutex;  // the actions, and whether they have run
std::map<int, std::function<void()>> g_actions;
int g_next_id = 0;
bool g_fired = false;

long long monotonicNs() {  // clock_gettime is async-signal-safe
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

// timeout(1) sends its signal to the tool and then to the tool's process group, which holds the tool: one
// request that arrives twice whenever the first copy was handled before the second was sent. The same signal
// from the same process by kill(2) within kCopyWindowNs of the first is that copy; a terminal's Ctrl-C
// (SI_KERNEL) reaches a process once, so a second Ctrl-C is always a second request, as is the other signal.
bool isCopyOfFirst(int sig, const siginfo_t* info) {
  if (sig != g_signal.load() || info == nullptr || info->si_code != SI_USER) return false;
  // The first is still being recorded on another thread: the two came microseconds apart.
  if (!g_first_recorded.load()) return true;
  return g_first_code.load() == SI_USER && g_first_pid.load() == info->si_pid &&
         monotonicNs() - g_first_ns.load() < kCopyWindowNs;
}

// Only async-signal-safe calls: atomics, clock_gettime, write, unlink (through unlinkTemporariesNow), _exit.
extern "C" void onSignal(int sig, siginfo_t* info, void*) {
  int none = 0;
  if (g_signal.compare_exchange_strong(none, sig)) {
    g_first_code.store(info ? info->si_code : 0);
    g_first_pid.store(info ? info->si_pid : 0);
    g_first_ns.store(monotonicNs());
    g_first_recorded.store(true);
    const int saved = errno;
    const char byte = 1;
    if (g_wake[1] >= 0) (void)!::write(g_wake[1], &byte, 1);
    errno = saved;
    return;
  }
  if (isCopyOfFirst(sig, info)) return;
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
    sa.sa_sigaction = onSignal;
    // Both blocked while either runs on a thread; another thread may still take the second at the same time.
    sigemptyset(&sa.sa_mask);
    sigaddset(&sa.sa_mask, SIGINT);
    sigaddset(&sa.sa_mask, SIGTERM);
    sa.sa_flags = SA_RESTART | SA_SIGINFO;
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

Status interruptedStatus() {
  return Status(StatusCode::kStopped, "interrupted by " + signalName(interruptSignal()));
}

Status InterruptibleMicroscope::acquire(Frame* frame) {
  if (interrupted()) return interruptedStatus();
  return inner_.acquire(frame);
}

OnInterrupt::~OnInterrupt() {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_actions.erase(id_);
}

}  // namespace semvs::cli
