// semvs-track on a recorded image sequence (--images, no device): a SIGINT during the tracking ends the run
// at the next frame, with the one line of the device path, exit 130 and no output written, not only after the
// sequence's last frame. The bound on "at the next frame" comes from an uninterrupted run of the same
// sequence.
#include "cli_test_support.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <signal.h>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

namespace semvs {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// The sequence: kFrames images, hard links to kDistinct of them (the PNG encoding is the costly part of
// making it, and the tool reads and tracks every frame all the same).
constexpr int kFrames = 300;
constexpr int kDistinct = 8;

std::string framePath(const std::string& dir, int k) {
  char name[32];
  std::snprintf(name, sizeof name, "/frame_%04d.png", k);
  return dir + name;
}

// DIR/frame_%04d.png: the gold texture moving to and fro by 0.4 px, 0.25 px a frame, in a cycle of
// 2 kDistinct - 2 frames, well within what the tracker follows from one frame to the next.
std::string writeSequence(const std::string& dir) {
  const cv::Mat gold = cv::imread(test::dataPath("textures/gold.png"), cv::IMREAD_GRAYSCALE);
  EXPECT_FALSE(gold.empty());
  cv::Mat base;
  cv::GaussianBlur(gold(cv::Rect(600, 700, 640, 480)), base, cv::Size(), 1.0);
  for (int k = 0; k < kDistinct; ++k) {
    const cv::Matx23d shift(1, 0, 0.4 * k, 0, 1, -0.25 * k);
    cv::Mat frame;
    cv::warpAffine(base, frame, shift, base.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
    EXPECT_TRUE(cv::imwrite(framePath(dir, k), frame));
  }
  const int cycle = 2 * kDistinct - 2;
  for (int k = kDistinct; k < kFrames; ++k) {
    const int phase = k % cycle;
    fs::create_hard_link(framePath(dir, phase < kDistinct ? phase : cycle - phase), framePath(dir, k));
  }
  return dir + "/frame_%04d.png";
}

struct TimedRun {
  test::SignalledRun run;
  double seconds_after_ready = -1;  // from the first frame's progress line to the tool's end
};

// semvs-track on `sequence` with its outputs in `dir`; once it has tracked its first frame, SIGINT is sent if
// `interrupt`, and the seconds from then to its end are measured either way.
TimedRun trackSequence(const std::string& dir, const std::string& sequence, bool interrupt) {
  std::optional<Clock::time_point> ready;
  TimedRun t;
  t.run = test::runAndSignal(
      dir,
      {test::app("semvs-track"), "--images", sequence, "--output", dir + "/t.csv", "--json", dir + "/t.json"},
      "semvs-track: 1 of " + std::to_string(kFrames - 1) + " (frame)", [&](pid_t pid) {
        ready = Clock::now();
        if (interrupt) kill(pid, SIGINT);
      });
  if (ready) t.seconds_after_ready = std::chrono::duration<double>(Clock::now() - *ready).count();
  return t;
}

std::vector<std::string> lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

TEST(TrackImagesInterruptCli, SigintEndsTheSequenceRunAtTheNextFrameWithOneLineExit130AndNoOutput) {
  const std::string dir = test::scratchDirectory("TrackImagesInterrupt");
  const std::string sequence_dir = dir + "/sequence", full_dir = dir + "/full",
                    stopped_dir = dir + "/stopped";
  for (const std::string& d : {sequence_dir, full_dir, stopped_dir}) fs::create_directories(d);
  const std::string sequence = writeSequence(sequence_dir);

  // The whole sequence, uninterrupted: every frame tracked, and how long the tracking takes here.
  const TimedRun full = trackSequence(full_dir, sequence, false);
  ASSERT_TRUE(full.run.exited) << full.run.err;
  ASSERT_EQ(full.run.exit_code, 0) << full.run.err;
  ASSERT_GT(full.seconds_after_ready, 0) << full.run.err;
  EXPECT_EQ(lines(test::readFile(full_dir + "/t.csv")).size(), static_cast<size_t>(kFrames) + 1);

  const TimedRun stopped = trackSequence(stopped_dir, sequence, true);
  ASSERT_TRUE(stopped.run.exited) << stopped.run.err;
  EXPECT_EQ(stopped.run.exit_code, 130) << stopped.run.err;
  // One line beside the progress lines (stderr is no terminal): the device path's, with no stage to stop.
  const std::vector<std::string> err = lines(stopped.run.err);
  ASSERT_FALSE(err.empty());
  for (size_t i = 0; i + 1 < err.size(); ++i)
    EXPECT_EQ(err[i].rfind("semvs-track: ", 0) == 0 && err[i].find(" (frame)") != std::string::npos, true)
        << "not a progress line: " << err[i];
  EXPECT_EQ(err.back().rfind("semvs-track: interrupted by SIGINT: tracking: stopped by request after ", 0),
            0u)
      << stopped.run.err;
  EXPECT_NE(err.back().find(" frames; no outputs written"), std::string::npos) << stopped.run.err;
  EXPECT_FALSE(fs::exists(stopped_dir + "/t.csv"));
  EXPECT_FALSE(fs::exists(stopped_dir + "/t.json"));
  for (const auto& e : fs::directory_iterator(stopped_dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();

  // Within a frame's time of the signal: one frame is 1/(kFrames - 2) of what the whole run took after its
  // first frame; the run that noticed the signal only after the last frame took about all of that again.
  std::printf("after the first frame: whole run %.3f s (%.1f ms a frame), interrupted run %.3f s\n",
              full.seconds_after_ready, 1e3 * full.seconds_after_ready / (kFrames - 2),
              stopped.seconds_after_ready);
  EXPECT_LT(stopped.seconds_after_ready, 0.25 * full.seconds_after_ready) << stopped.run.err;
}

}  // namespace
}  // namespace semvs
