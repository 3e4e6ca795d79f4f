#pragma once
// Small line plots written as PNG, for the tools' --plots outputs (sharpness curves, residuals, errors
// per iteration). Drawn with OpenCV so that no plotting package is needed.

#include <opencv2/core/types.hpp>

#include <string>
#include <vector>

namespace semvs {

class OutputSet;

struct PlotSeries {
  std::string label;
  std::vector<double> x, y;
  cv::Scalar color = cv::Scalar(-1, -1, -1);  // BGR; negative picks the next colour of the palette
  bool markers = false;                       // draw points as well as the line
  bool line = true;
};

struct PlotOptions {
  std::string title;
  std::string x_label;
  std::string y_label;
  int width = 960;
  int height = 600;
  bool log_y = false;  // log10 axis for y (non-positive values are skipped)
  // Optional horizontal and vertical guide lines (e.g. +-DOF/2).
  std::vector<double> h_lines;
  std::vector<double> v_lines;
};

// Renders the plot to an 8-bit BGR image.
cv::Mat renderPlot(const std::vector<PlotSeries>& series, const PlotOptions& options);
// Renders and writes the PNG atomically.
void savePlot(const std::string& path, const std::vector<PlotSeries>& series, const PlotOptions& options);
// Renders and stages the PNG in `outputs` (io/output_set.hpp), written when the set is committed.
void savePlot(OutputSet& outputs, const std::string& path, const std::vector<PlotSeries>& series,
              const PlotOptions& options);

}  // namespace semvs
