#pragma once
// The beam measured (docs/stage-calibration.md, "The beam file"): the half-angle alpha of
// d(dz) = sqrt(d0^2 + (2 alpha dz)^2) (features/defocus.hpp) from frames at known working distances around
// focus.
//
// What a sweep of an unknown texture identifies: the blur of a frame relative to the frame at focus. Two
// frames per working distance give the texture's power spectrum without the scan noise (their cross
// spectrum: the noise of two scans is independent), and a Gaussian PSF of sigma pixels multiplies it by
// exp(-4 pi^2 sigma^2 f^2), so ln(C_k(f) / C_ref(f)) = -4 pi^2 (sigma_k^2 - sigma_ref^2) f^2 gives the
// variance difference of frame k. Over the sweep that difference is (2 alpha / (2.3548 p))^2 (w - w0)^2 + c:
// a parabola in the working distance w whose curvature is alpha. d0 is the blur at focus itself, which no
// relative measure gives (it cannot be told from the texture's own spectrum): it is not fitted.

#include "semvs/devices/microscope.hpp"

#include <opencv2/core/mat.hpp>

#include <string>
#include <vector>

namespace semvs {

struct BeamFitOptions {
  double span = 50e-6;          // metres: working distances from focus - span / 2 to focus + span / 2
  int steps = 11;               // working distances (odd: the focus itself is one of them)
  int settle_frames = 1;        // frames scanned and dropped after each working-distance change
  double min_frequency = 0.02;  // cycles per pixel: the band the spectra are compared over
  double max_frequency = 0.45;
  double min_signal_to_noise = 4;  // a frequency bin is used where the cross spectrum is this far above noise
  // The blur the span's ends must reach, PSF sigma in pixels (0: the span as given). Near focus the blur
  // differences are a small fraction of a pixel's variance and the fit reads alpha low (13 % low at 500x,
  // where the 50 um span is 0.4 DOF either side); when the first fit's alpha says the ends are sharper than
  // this, the sweep is repeated over the span that reaches it, at most max_span.
  double end_sigma = 1.5;
  double max_span = 400e-6;  // metres
  void validate() const;     // throws semvs::Error naming the bad field
};

// sigma_k^2 - sigma_ref^2 (pixels^2) of frame pair k against the reference pair, from their cross spectra.
// NaN if fewer than 3 frequency bins are usable. All four images CV_8U or CV_32F, the same size.
double relativeBlurVariance(const cv::Mat& ref_a, const cv::Mat& ref_b, const cv::Mat& a, const cv::Mat& b,
                            const BeamFitOptions& options = {});

struct BeamFitResult {
  bool ok = false;
  double alpha = 0, alpha_std = 0;  // radians
  double focus = 0;                 // metres: w0 of the parabola
  double rms = 0;                   // pixels^2: residual of the parabola
  std::vector<double> working_distance, variance_difference;
  std::string message;
};

// Fits the parabola above to (working distance, variance difference) pairs; pixel_size in metres.
BeamFitResult fitBeamParabola(const std::vector<double>& working_distance,
                              const std::vector<double>& variance_difference, double pixel_size);

// Scans two frames at each of options.steps working distances around `focus` (the reference pair at
// focus), fits alpha, widens the span once if its ends are sharper than options.end_sigma (within the
// microscope's working-distance limits), and sets the working distance back to `focus`. A device failure ends
// it with ok false and the device's message.
BeamFitResult measureBeam(Microscope& microscope, double focus, const BeamFitOptions& options = {});

}  // namespace semvs
