#include "semvs/io/plot.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/atomic_file.hpp"
#include "semvs/io/output_set.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace semvs {
namespace {

const cv::Scalar kPalette[] = {{180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
                               {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127}};

// "Nice" tick step covering span in about n steps (1, 2 or 5 times a power of ten).
double niceStep(double span, int n) {
  const double raw = span / n;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (raw <= m * p) return m * p;
  return 10 * p;
}

std::string tickLabel(double v, double step) {
  char buf[32];
  const double a = std::max(std::abs(v), std::abs(step));
  if (std::abs(v) < step * 1e-6) v = 0;
  if (a >= 1e5 || a < 1e-3)
    std::snprintf(buf, sizeof buf, "%.2g", v);
  else if (step >= 1)
    std::snprintf(buf, sizeof buf, "%.0f", v);
  else {
    const int digits = std::min(6, static_cast<int>(std::ceil(-std::log10(step))));
    std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  }
  return buf;
}

}  // namespace

cv::Mat renderPlot(const std::vector<PlotSeries>& series, const PlotOptions& o) {
  cv::Mat img(o.height, o.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 90, right = 20, top = o.title.empty() ? 20 : 45, bottom = 60;
  const cv::Rect area(left, top, o.width - left - right, o.height - top - bottom);
  auto ty = [&](double y) {
    return o.log_y ? (y > 0 ? std::log10(y) : std::numeric_limits<double>::quiet_NaN()) : y;
  };

  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& s : series)
    for (size_t i = 0; i < std::min(s.x.size(), s.y.size()); ++i) {
      const double y = ty(s.y[i]);
      if (!std::isfinite(s.x[i]) || !std::isfinite(y)) continue;
      x0 = std::min(x0, s.x[i]), x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
  for (double h : o.h_lines)
    if (std::isfinite(ty(h))) y0 = std::min(y0, ty(h)), y1 = std::max(y1, ty(h));
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (x1 - x0 <= 0) x0 -= 0.5, x1 += 0.5;
  if (y1 - y0 <= 0) y0 -= std::max(0.5, std::abs(y0) * 0.1), y1 += std::max(0.5, std::abs(y1) * 0.1);
  const double pad = 0.05 * (y1 - y0);
  y0 -= pad, y1 += pad;

  auto px = [&](double x) { return area.x + (x - x0) / (x1 - x0) * area.width; };
  auto py = [&](double y) { return area.y + area.height - (y - y0) / (y1 - y0) * area.height; };
  const cv::Scalar grid(230, 230, 230), ink(40, 40, 40);
  const int font = cv::FONT_HERSHEY_SIMPLEX;

  const double xs = niceStep(x1 - x0, 8), ys = niceStep(y1 - y0, 6);
  for (double x = std::ceil(x0 / xs) * xs; x <= x1 + 1e-9 * xs; x += xs) {
    const int X = static_cast<int>(std::lround(px(x)));
    cv::line(img, {X, area.y}, {X, area.y + area.height}, grid, 1);
    const std::string l = tickLabel(x, xs);
    int base = 0;
    const cv::Size sz = cv::getTextSize(l, font, 0.45, 1, &base);
    cv::putText(img, l, {X - sz.width / 2, area.y + area.height + 18}, font, 0.45, ink, 1, cv::LINE_AA);
  }
  for (double y = std::ceil(y0 / ys) * ys; y <= y1 + 1e-9 * ys; y += ys) {
    const int Y = static_cast<int>(std::lround(py(y)));
    cv::line(img, {area.x, Y}, {area.x + area.width, Y}, grid, 1);
    const std::string l = o.log_y ? tickLabel(std::pow(10.0, y), std::pow(10.0, y)) : tickLabel(y, ys);
    int base = 0;
    const cv::Size sz = cv::getTextSize(l, font, 0.45, 1, &base);
    cv::putText(img, l, {area.x - sz.width - 6, Y + 5}, font, 0.45, ink, 1, cv::LINE_AA);
  }
  for (double h : o.h_lines) {
    const double y = ty(h);
    if (!std::isfinite(y)) continue;
    const int Y = static_cast<int>(std::lround(py(y)));
    cv::line(img, {area.x, Y}, {area.x + area.width, Y}, cv::Scalar(150, 150, 150), 1, cv::LINE_AA);
  }
  for (double v : o.v_lines) {
    if (v < x0 || v > x1) continue;
    const int X = static_cast<int>(std::lround(px(v)));
    cv::line(img, {X, area.y}, {X, area.y + area.height}, cv::Scalar(150, 150, 150), 1, cv::LINE_AA);
  }
  cv::rectangle(img, area, ink, 1);

  // The legend sits inside the top right corner, as wide as its longest label.
  int legend_w = 0;
  for (const auto& s : series) {
    int base = 0;
    legend_w = std::max(legend_w, cv::getTextSize(s.label, font, 0.45, 1, &base).width);
  }
  const int legend_x = area.x + area.width - legend_w - 48;
  int colour = 0, legend_y = area.y + 18;
  for (const auto& s : series) {
    const cv::Scalar c = s.color[0] >= 0 ? s.color : kPalette[colour++ % 8];
    std::vector<cv::Point> pts;
    auto flush = [&]() {
      if (s.line && pts.size() > 1) cv::polylines(img, pts, false, c, 2, cv::LINE_AA);
      pts.clear();
    };
    for (size_t i = 0; i < std::min(s.x.size(), s.y.size()); ++i) {
      const double y = ty(s.y[i]);
      if (!std::isfinite(s.x[i]) || !std::isfinite(y)) {
        flush();
        continue;
      }
      const cv::Point p(static_cast<int>(std::lround(px(s.x[i]))), static_cast<int>(std::lround(py(y))));
      if (s.markers) cv::circle(img, p, 3, c, cv::FILLED, cv::LINE_AA);
      pts.push_back(p);
    }
    flush();
    if (!s.label.empty()) {
      cv::line(img, {legend_x, legend_y - 5}, {legend_x + 30, legend_y - 5}, c, 2);
      cv::putText(img, s.label, {legend_x + 38, legend_y}, font, 0.45, ink, 1, cv::LINE_AA);
      legend_y += 20;
    }
  }

  if (!o.title.empty()) {
    int base = 0;
    const cv::Size sz = cv::getTextSize(o.title, font, 0.6, 1, &base);
    cv::putText(img, o.title, {(o.width - sz.width) / 2, 28}, font, 0.6, ink, 1, cv::LINE_AA);
  }
  if (!o.x_label.empty()) {
    int base = 0;
    const cv::Size sz = cv::getTextSize(o.x_label, font, 0.5, 1, &base);
    cv::putText(img, o.x_label, {area.x + (area.width - sz.width) / 2, o.height - 15}, font, 0.5, ink, 1,
                cv::LINE_AA);
  }
  if (!o.y_label.empty()) {
    // Vertical label: draw horizontally on a strip, then rotate it into place.
    int base = 0;
    const cv::Size sz = cv::getTextSize(o.y_label, font, 0.5, 1, &base);
    cv::Mat strip(sz.height + base + 4, sz.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
    cv::putText(strip, o.y_label, {2, sz.height + 2}, font, 0.5, ink, 1, cv::LINE_AA);
    cv::Mat rotated;
    cv::rotate(strip, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int yy = std::max(0, area.y + (area.height - rotated.rows) / 2);
    if (yy + rotated.rows <= img.rows && rotated.cols + 4 <= left)
      rotated.copyTo(img(cv::Rect(4, yy, rotated.cols, rotated.rows)));
  }
  return img;
}

void savePlot(const std::string& path, const std::vector<PlotSeries>& series, const PlotOptions& options) {
  writeImageAtomically(path, renderPlot(series, options));
}

void savePlot(OutputSet& outputs, const std::string& path, const std::vector<PlotSeries>& series,
              const PlotOptions& options) {
  outputs.stageImage(path, renderPlot(series, options));
}

}  // namespace semvs
