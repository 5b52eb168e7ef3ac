/**
 * @file corner_noise.h
 * @brief Noise of each detected corner (ROS-free): the covariance, in pixels^2, that the localiser weights a corner
 * with and that its pose covariance comes from.
 *
 * A refined corner (DetectorParams::refine_corners) starts from what its own edge fit measured (the scatter of the
 * edge points about the two lines that meet there, Detection::fit_covariance): that grows with the image noise, the
 * blur and low contrast (turbid water), and along the sharper diagonal of a foreshortened corner. On top of it comes
 * what the scatter cannot see, a bias of the edge fit that grows as the tag gets small in the image and as it is
 * seen more obliquely (bit edges within reach of the profile, perspective across the profile, aliasing):
 *
 *   C = fit_scale^2 * C_fit + (floor_px^2 + (small_tag_px * 50 / size_px)^2
 *       + (oblique_px * tan^2(min(viewing angle, 75 deg)) * 50 / size_px)^2
 *       + (blur_px * max(0, edge_width - blur_width0_px)^3 * (50 / size_px)^2)^2
 *       + (low_contrast_px * 50 / (size_px * contrast_to_noise))^2) * I
 *
 * with size_px the square root of the tag's area in the image and edge_width the blur the refinement measured at
 * the corner (Detection::edge_width, pixels): motion blur wider than the edge fit's reach (half a bit) leaves the
 * edges where the fit starts them, a bias the scatter does not show, worst on small tags. A scene's optics alone
 * (0.7-1.2 px on the bundled cameras and water) adds little; a turn during the exposure that smears the image by
 * 6-12 px adds tenths of a pixel on a 30-60 px tag.
 * contrast_to_noise is the border's contrast over the image noise that the refinement measured at the corner
 * (Detection::contrast_to_noise): the edge fit's scatter shrinks with the noise itself at a low ratio (each profile's
 * window is centred on the fitted line, so the noise's share of the gradient pulls the centroids toward it), which
 * leaves far tags in turbid water under-reported; a corner whose ratio was not measured (0) gets no such term. The
 * term is off by default (low_contrast_px 0; see CornerNoiseParams).
 *
 * The constants are calibrated against the renderer's exact corners over distances, angles and the bundled scenes'
 * cameras and water (`tagloc_corner_noise`, docs/accuracy/localisation.md). A corner that was not refined gets the
 * isotropic `unrefined_sigma_px` and the blur term (the refinement measures the blur before it may give up).
 * `fixed_sigma_px` > 0 replaces the whole model by one sigma for every corner.
 */
#pragma once

#include <Eigen/Core>
#include <array>

#include "tagloc_localisation/detector.h"

namespace tagloc
{
struct TagObservation;

/// Covariance of each of a tag's four corners, pixels^2 (image axes).
using CornerCovariances = std::array<Eigen::Matrix2d, 4>;

struct CornerNoiseParams
{
  double fixed_sigma_px = 0.0;  ///< > 0: every corner gets this sigma (pixels, per axis) and the model is off
  // Calibrated by tagloc_corner_noise + fit_corner_noise.py over the bundled scenes (docs/accuracy/localisation.md).
  double fit_scale = 1.263;       ///< multiplies the edge fit's standard deviation
  double floor_px = 0.0395;       ///< isotropic floor, pixels
  double small_tag_px = 0.0;      ///< bias sigma of a 50 px tag, growing as 1 / size, pixels
  double oblique_px = 0.0071;     ///< bias sigma of a 50 px tag per tan^2 of its viewing angle, pixels
  double blur_px = 0.0803;        ///< bias sigma of a 50 px tag per cubed pixel of edge width above blur_width0_px
  double blur_width0_px = 0.377;  ///< edge width below which blur adds no bias, pixels
  /// sigma of a 50 px tag at a border contrast-to-noise ratio of 1, growing as 1 / (size_px * ratio), pixels
  /// (Detection::contrast_to_noise). Off by default: fitted with the other constants (0.507 px, the floor then 0) it
  /// makes the calibration's corners consistent at every ratio, but the lab's far face-on tags with their white
  /// clipped have corner errors several times that refit's sigma, which only the default floor covers; their single-
  /// tag poses got worse (docs/accuracy/localisation.md, "The corner model's contrast term").
  double low_contrast_px = 0.0;
  double unrefined_sigma_px = 0.3;  ///< libapriltag's corners without the edge fit, pixels
};

class CornerNoiseModel
{
public:
  explicit CornerNoiseModel(const CornerNoiseParams& params = {}) : params_(params) {}
  const CornerNoiseParams& params() const
  {
    return params_;
  }

  /**
   * @brief Covariance of each corner of a detection, pixels^2 (image axes, distorted pixels like the corners).
   * @param observation the tag's own pose solution (for its viewing angle); nullptr: taken as face-on
   */
  CornerCovariances cornerCovariances(const Detection& detection, const TagObservation* observation) const;

  /// The isotropic part (floor and bias), pixels, for a tag of `size_px` seen `viewing_angle` (rad) off its normal,
  /// at a corner whose edges are `edge_width` px wide (Detection::edge_width)
  /// and whose border's contrast-to-noise ratio is `contrast_to_noise` (Detection::contrast_to_noise; 0: not measured,
  /// no term).
  double biasSigma(double size_px, double viewing_angle, double edge_width = 0.0, double contrast_to_noise = 0.0) const;

  /// The blur part alone, pixels: blur_px * max(0, edge_width - blur_width0_px)^3 * (50 / size_px)^2.
  double blurSigma(double size_px, double edge_width) const;

private:
  CornerNoiseParams params_;
};

/// Size of a quad in the image: sqrt of its area, pixels.
double quadSizePx(const std::array<Eigen::Vector2d, 4>& corners);

}  // namespace tagloc
