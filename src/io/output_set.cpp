#include "semvs/io/output_set.hpp"

#include "semvs/io/atomic_file.hpp"
#include "semvs/io/usage_error.hpp"

#include <opencv2/imgcodecs.hpp>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <random>
#include <stdexcept>
#include <unordered_map>

namespace semvs {
namespace fs = std::filesystem;
namespace {

// Absolute, with symlinks and ".." resolved as far as the path exists; no trailing separator.
std::string resolve(const std::string& path) {
  std::error_code ec;
  fs::path r = fs::weakly_canonical(fs::absolute(path), ec);
  if (ec) r = fs::absolute(path).lexically_normal();
  if (r.filename().empty() && r.has_parent_path()) r = r.parent_path();
  return r.string();
}

bool statPath(const std::string& path, struct stat* st) {
  return ::stat(path.c_str(), st) == 0;  // follows symlinks: the file that would be replaced
}

const char* kindOf(mode_t mode) {
  if (S_ISREG(mode)) return "a regular file";
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISSOCK(mode)) return "a socket";
  return "a special file";
}

std::string named(const std::string& what, const std::string& path) {
  return what.empty() ? "'" + path + "'" : what + " '" + path + "'";
}

bool isWithin(const std::string& path, const std::string& dir) {
  const fs::path rel = fs::path(path).lexically_relative(dir);
  return !rel.empty() && *rel.begin() != "..";
}

std::string randomSuffix() {
  static thread_local std::mt19937_64 rng(std::random_device{}() ^ static_cast<uint64_t>(::getpid()));
  char suffix[32];
  std::snprintf(suffix, sizeof suffix, ".tmp%016llx", static_cast<unsigned long long>(rng()));
  return suffix;
}

// The temporaries of every OutputSet, for unlinkTemporariesNow() in a signal handler: fixed storage and
// lock-free states only (0 free, 1 being filled, 2 a path), so the handler never reads a half-written one.
struct TemporarySlot {
  std::atomic<int> state{0};
  char path[1024];
};
TemporarySlot g_temporaries[1024];
static_assert(std::atomic<int>::is_always_lock_free, "a signal handler reads the slots");

int registerTemporary(const std::string& path) {
  if (path.size() >= sizeof(TemporarySlot::path)) return -1;
  for (int i = 0; i < static_cast<int>(std::size(g_temporaries)); ++i) {
    int expected = 0;
    if (!g_temporaries[i].state.compare_exchange_strong(expected, 1)) continue;
    std::memcpy(g_temporaries[i].path, path.c_str(), path.size() + 1);
    g_temporaries[i].state.store(2);
    return i;
  }
  return -1;
}
void unregisterTemporary(int* slot) {
  if (*slot >= 0) g_temporaries[*slot].state.store(0);
  *slot = -1;
}

// Creates `path` with O_EXCL, entered in the table *before* it exists: a handler that ends the process may
// run at any instruction, most often right after open(2) returns (a signal that comes during a system call
// is delivered on its return), and must find every file this process made. The price: should the random
// name already exist (EEXIST, odds 2^-64) and the handler run in that instant, it unlinks a file this
// process did not make. Returns the descriptor, or -1 with errno set and *slot -1.
int createRegistered(const std::string& path, mode_t mode, int* slot) {
  *slot = registerTemporary(path);
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
  if (fd < 0) {
    const int e = errno;
    unregisterTemporary(slot);
    errno = e;
  }
  return fd;
}

// A symlink whose target does not exist, or a loop of links: a rename onto it would silently replace the
// link by a regular file, and a directory cannot be made through it. Refused: the user named a link, and
// where its content should go (a new file where it points? the link replaced?) is a guess.
void refuseBrokenLink(const std::string& name, const std::string& path) {
  struct stat lst, st;
  if (::lstat(path.c_str(), &lst) != 0 || !S_ISLNK(lst.st_mode) || ::stat(path.c_str(), &st) == 0) return;
  if (errno == ELOOP) throw UsageError(name + ": '" + path + "' is a symlink loop; refusing to replace it");
  std::error_code ec;
  const std::string target = fs::read_symlink(path, ec).string();
  throw UsageError(name + ": '" + path + "' is a symlink to '" + target +
                   "', which does not exist; refusing to replace the link (name the target itself)");
}

// The nearest existing ancestor of `path` (or `path` itself), which must be a directory: the directories
// still missing are made there when the first file is staged.
std::string nearestExistingDirectory(const std::string& name, const std::string& path) {
  for (fs::path p(path);; p = p.parent_path()) {
    struct stat lst, st;
    if (::lstat(p.c_str(), &lst) == 0) {
      refuseBrokenLink(name, p.string());
      if (::stat(p.c_str(), &st) == 0 && !S_ISDIR(st.st_mode))
        throw UsageError(name + ": '" + p.string() + "' is " + kindOf(st.st_mode) +
                         ", not a directory: the output cannot be made under it");
      return p.string();
    }
    if (p == p.parent_path()) return p.string();
  }
}

// Makes and removes a file in `dir`: write permission, a read-only file system or a directory the user may
// not enter all show before the run instead of when its first output is staged (access() would not: it
// says yes to root on every directory of a read-only /sys).
void probeWritable(const std::string& name, const std::string& dir) {
  for (int attempt = 0; attempt < 100; ++attempt) {
    const std::string probe = (fs::path(dir) / (".semvs-probe" + randomSuffix())).string();
    int slot = -1;
    const int fd = createRegistered(probe, 0600, &slot);
    if (fd >= 0) {
      ::close(fd);
      ::unlink(probe.c_str());
      unregisterTemporary(&slot);
      return;
    }
    if (errno != EEXIST)
      throw UsageError(name + ": cannot write in directory '" + dir + "' (" + std::strerror(errno) + ")");
  }
  throw UsageError(name + ": cannot create a file in directory '" + dir + "'");
}

// An image output's extension must name a format OpenCV writes: known before the run, not at its end.
void checkImageExtension(const std::string& name, const std::string& path) {
  const std::string ext = fs::path(path).extension().string();
  bool writable = false;
  try {
    writable = !ext.empty() && cv::haveImageWriter(path);
  } catch (const cv::Exception&) {
    writable = false;
  }
  if (!writable)
    throw UsageError(name +
                     ": expected an image file name ending in .png, .pgm, .tif or another extension "
                     "OpenCV writes, got '" +
                     ext + "'");
}

void writeAll(int fd, const std::string& bytes, const std::string& what) {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int e = errno;
      ::close(fd);
      throw Error(what + ": write failed (" + std::strerror(e) + ")");
    }
    done += static_cast<size_t>(n);
  }
  if (::close(fd) != 0) throw Error(what + ": write failed (" + std::strerror(errno) + ")");
}

}  // namespace

int OutputSet::unlinkTemporariesNow() noexcept {
  int n = 0;
  for (TemporarySlot& t : g_temporaries)
    if (t.state.load() == 2 && ::unlink(t.path) == 0) ++n;
  return n;
}

OutputSet::~OutputSet() {
  std::error_code ec;
  for (Output& o : outputs_) {
    if (!o.temporary.empty()) fs::remove(o.temporary, ec);
    unregisterTemporary(&o.temporary_slot);
  }
  if (committed_) return;
  // Innermost first; fs::remove leaves a directory that is not empty.
  for (auto it = created_directories_.rbegin(); it != created_directories_.rend(); ++it) fs::remove(*it, ec);
}

void OutputSet::addInput(const std::string& path, const std::string& what) {
  inputs_.push_back({path, what});
  checked_ = false;
}

void OutputSet::addOutput(const std::string& path, const std::string& what) {
  Output o;
  o.path = path, o.what = what;
  outputs_.push_back(o);
  checked_ = false;
}

void OutputSet::addImageOutput(const std::string& path, const std::string& what) {
  addOutput(path, what);
  outputs_.back().image = true;
}

void OutputSet::addOutputDirectory(const std::string& path, const std::string& what) {
  Output o;
  o.path = path, o.what = what, o.directory = true;
  outputs_.push_back(o);
  checked_ = false;
}

void OutputSet::check() {
  std::vector<size_t> directories;
  for (size_t k = 0; k < outputs_.size(); ++k) {
    Output& o = outputs_[k];
    if (o.path.empty()) throw UsageError((o.what.empty() ? "output" : o.what) + ": expected a path, got ''");
    o.resolved = resolve(o.path);
    if (o.directory) directories.push_back(k);
  }
  // Indexed, not searched: a focus sweep declares one output per frame (and probes its directory once).
  by_path_.clear(), by_resolved_.clear();
  std::unordered_map<std::string, bool> probed;
  auto writableDirectory = [&](const std::string& name, const std::string& path) {
    const std::string dir = nearestExistingDirectory(name, path);
    if (probed.emplace(dir, true).second) probeWritable(name, dir);
  };
  for (size_t k = 0; k < outputs_.size(); ++k) {
    const Output& o = outputs_[k];
    const std::string name = named(o.what, o.path);
    refuseBrokenLink(name, o.resolved);
    struct stat st;
    const bool exists = statPath(o.resolved, &st);
    if (o.directory) {
      if (exists && !S_ISDIR(st.st_mode))
        throw UsageError(name + " exists and is " + kindOf(st.st_mode) + ", not a directory");
      writableDirectory(name, o.resolved);
      continue;
    }
    if (o.image) checkImageExtension(name, o.path);
    for (const size_t d : directories) {
      const Output& dir = outputs_[d];
      if (dir.resolved == o.resolved || isWithin(dir.resolved, o.resolved))
        throw UsageError(name + " is a file and " + named(dir.what, dir.path) +
                         " a directory at the same path; expected two different paths");
    }
    if (exists && S_ISDIR(st.st_mode)) throw UsageError(name + " is a directory, expected a file");
    if (exists && !S_ISREG(st.st_mode))
      throw UsageError(name + " exists and is " + kindOf(st.st_mode) +
                       ", not a regular file; refusing to replace it");
    if (exists) {
      for (const Input& in : inputs_) {
        struct stat si;
        // Device and inode: the same file through a symlink, "..", or a hard link.
        if (statPath(in.path, &si) && si.st_dev == st.st_dev && si.st_ino == st.st_ino)
          throw UsageError(name + " is the input " + named(in.what, in.path) +
                           "; refusing to overwrite an input");
      }
    }
    const std::string parent = fs::path(o.resolved).parent_path().string();
    if (!exists) {
      bool in_declared_directory = false;
      for (const size_t d : directories) {
        const std::string& dir = outputs_[d].resolved;
        in_declared_directory |= parent == dir || isWithin(parent, dir);
      }
      if (!in_declared_directory && !fs::is_directory(parent))
        throw UsageError(name + ": directory '" + parent + "' does not exist");
    }
    writableDirectory(name, parent);
    const auto same = by_resolved_.find(o.resolved);
    if (same != by_resolved_.end()) {
      const Output& p = outputs_[same->second];
      throw UsageError(name + " and " + named(p.what, p.path) + " are the same file");
    }
    by_resolved_.emplace(o.resolved, k);
    by_path_.emplace(o.path, k);
  }
  checked_ = true;
}

OutputSet::Output& OutputSet::declared(const std::string& path) {
  if (!checked_) check();
  auto it = by_path_.find(path);
  if (it != by_path_.end()) return outputs_[it->second];
  it = by_resolved_.find(resolve(path));
  if (it != by_resolved_.end()) return outputs_[it->second];
  // A programming error of the tool, not of its user: every output is declared before the run.
  throw std::logic_error("output '" + path + "' was not declared before it was staged");
}

int OutputSet::reserveTemporary(Output& o) {
  if (!o.temporary.empty()) throw std::logic_error("output '" + o.path + "' staged twice");
  const fs::path target(o.resolved);
  // Create the missing directories (inside a declared output directory, as check() made sure), recording
  // them so that a run that fails removes them again.
  std::vector<fs::path> missing;
  for (fs::path d = target.parent_path(); !d.empty() && !fs::exists(d); d = d.parent_path()) {
    missing.push_back(d);
    if (d == d.parent_path()) break;
  }
  for (auto it = missing.rbegin(); it != missing.rend(); ++it) {
    std::error_code ec;
    if (!fs::create_directory(*it, ec) && !fs::is_directory(*it))
      throw Error(named(o.what, o.path) + ": cannot create directory '" + it->string() + "' (" +
                  ec.message() + ")");
    created_directories_.push_back(it->string());
  }
  // Beside the target, so that the rename stays on one file system (and is atomic there). O_EXCL: never
  // reuse a file someone else made.
  for (int attempt = 0; attempt < 100; ++attempt) {
    const std::string tmp =
        (target.parent_path() / ("." + target.filename().string() + randomSuffix())).string();
    const int fd = createRegistered(tmp, 0666, &o.temporary_slot);
    if (fd >= 0) {
      o.temporary = tmp;
      // A file that is replaced keeps its permissions: a private file must not become world-readable.
      struct stat existing;
      if (::stat(target.c_str(), &existing) == 0 && S_ISREG(existing.st_mode))
        (void)::fchmod(fd, existing.st_mode & 07777);
      return fd;
    }
    if (errno != EEXIST) throw Error(named(o.what, o.path) + ": cannot write (" + std::strerror(errno) + ")");
  }
  throw Error(named(o.what, o.path) + ": cannot create a temporary file beside it");
}

void OutputSet::stage(const std::string& path, const std::string& bytes) {
  Output& o = declared(path);
  const int fd = reserveTemporary(o);
  writeAll(fd, bytes, named(o.what, o.path));
}

void OutputSet::stageImage(const std::string& path, const cv::Mat& image) {
  stage(path, encodeImage(path, image));
}

void OutputSet::stageWith(const std::string& path, const std::function<void(const std::string&)>& write) {
  Output& o = declared(path);
  ::close(reserveTemporary(o));
  write(o.temporary);
  struct stat st;
  if (!statPath(o.temporary, &st) || !S_ISREG(st.st_mode))
    throw Error(named(o.what, o.path) + ": the writer left no file");
}

std::vector<std::string> OutputSet::commit() {
  if (!checked_) check();
  // Again, just before the renames: a target may have become a device or a FIFO since check().
  for (const Output& o : outputs_) {
    struct stat st;
    if (!o.temporary.empty() && statPath(o.resolved, &st) && !S_ISREG(st.st_mode))
      throw UsageError(named(o.what, o.path) + " exists and is " + kindOf(st.st_mode) +
                       ", not a regular file; refusing to replace it");
  }
  std::vector<std::string> written;
  for (Output& o : outputs_) {
    if (o.temporary.empty()) continue;
    if (::rename(o.temporary.c_str(), o.resolved.c_str()) != 0)
      throw Error(named(o.what, o.path) + ": cannot write (rename failed: " + std::strerror(errno) + ")");
    o.temporary.clear();
    unregisterTemporary(&o.temporary_slot);
    written.push_back(o.path);
  }
  committed_ = true;
  return written;
}

}  // namespace semvs
