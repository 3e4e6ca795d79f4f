#pragma once
// The outputs of one run, written all or nothing (docs/outputs.md). A tool declares up front the files it
// reads and the files and directories it writes; check() refuses, with a semvs::UsageError naming the
// argument, an empty path, an existing target that is not a regular file (a device, a FIFO, a directory),
// a target that is a dangling symlink or a symlink loop, an output that is one of the inputs (through
// symlinks, "..", or a hard link), two outputs that are one file, a file and a directory at one path, a
// directory that cannot be made (under a regular file) or written (permissions, a read-only file system:
// probed by making and removing a file) and an image output whose extension OpenCV does not write; all
// before the run. Staged files are written to temporaries beside their targets (on disk: a focus sweep may
// have hundreds of frames); commit() renames them all at the end. An OutputSet destroyed before commit()
// removes its temporaries and the directories it created, so a failed run leaves nothing new and nothing
// replaced.
//
// A target that is a symlink to an existing file is written through: the file it points to is replaced, the
// link stays. A dangling link or a loop is refused (docs/outputs.md).

#include <opencv2/core/mat.hpp>

#include <functional>
#include <string>
#include <unordered_map>
#include <vector>

namespace semvs {

class OutputSet {
 public:
  OutputSet() = default;
  ~OutputSet();
  OutputSet(const OutputSet&) = delete;
  OutputSet& operator=(const OutputSet&) = delete;

  // A file the run reads; `what` names it in messages ("--scene"). A path that does not exist is ignored
  // (reading it will fail on its own).
  void addInput(const std::string& path, const std::string& what);
  // A file the run may write. Its directory must exist, unless it is a declared output directory.
  void addOutput(const std::string& path, const std::string& what);
  // A file written with stageImage(): check() also refuses an extension OpenCV cannot write.
  void addImageOutput(const std::string& path, const std::string& what);
  // A directory the run writes files into, created (with its parents) when its first file is staged; its
  // files are declared with addOutput(dir + "/name", what).
  void addOutputDirectory(const std::string& path, const std::string& what);

  // Throws semvs::UsageError (one line naming the argument and the path) for the cases above.
  void check();

  // Write `path`'s content to a temporary beside it; `path` must have been declared. Checks first if
  // check() has not run. Throws semvs::Error if the temporary cannot be written.
  void stage(const std::string& path, const std::string& bytes);
  // The image in the format of path's extension (.png, .pgm, .tif), through OpenCV.
  void stageImage(const std::string& path, const cv::Mat& image);
  // For writers that take a file name: `write` is called with the temporary's path (an empty regular file)
  // and must leave the content there.
  void stageWith(const std::string& path, const std::function<void(const std::string& temporary)>& write);

  // Renames every staged temporary onto its target, after checking again that no target became a
  // non-regular file meanwhile. Returns the targets written, in the order they were declared.
  std::vector<std::string> commit();

  // Async-signal-safe: unlinks the temporaries of every OutputSet of the process, for a signal handler that
  // ends the process at once (docs/outputs.md, "Interrupting a tool"). They are kept in a fixed table (1024
  // paths of up to 1023 bytes); one that does not fit is removed only by the destructor. Returns the count.
  static int unlinkTemporariesNow() noexcept;

 private:
  struct Input {
    std::string path, what;
  };
  struct Output {
    std::string path, what;
    bool directory = false;
    bool image = false;
    std::string resolved;     // absolute, symlinks and ".." resolved: where the file is really written
    std::string temporary;    // staged content, "" until staged
    int temporary_slot = -1;  // its entry in unlinkTemporariesNow()'s table, -1: none
  };

  Output& declared(const std::string& path);
  int reserveTemporary(Output& out);  // an open descriptor of the new temporary

  std::vector<Input> inputs_;
  std::vector<Output> outputs_;
  std::unordered_map<std::string, size_t> by_path_, by_resolved_;  // file outputs, filled by check()
  std::vector<std::string> created_directories_;
  bool checked_ = false;
  bool committed_ = false;
};

}  // namespace semvs
