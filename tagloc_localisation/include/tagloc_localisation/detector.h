/**
 * @file detector.h
 * @brief RAII wrapper over libapriltag's detector (ROS-free).
 *
 * Corners are returned in OpenCV pixel convention (the centre of pixel (u, v) is at (u, v)); libapriltag's
 * own half-pixel offset is removed here, in this one place. Corner order is the tag frame's
 * (-s/2,-s/2), (s/2,-s/2), (s/2,s/2), (-s/2,s/2) of tagCornersInTagFrame() (tag frame: x right, y up, z out
 * of the face), i.e. bottom-left, bottom-right, top-right, top-left as the tag is seen upright.
 */
#pragma once

#include <Eigen/Core>
#include <array>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_localisation/camera_model.h"

namespace tagloc
{
struct DetectorParams
{
  std::string family = "tag36h11";  ///< tag36h11, tag25h9, tag16h5, tagCircle21h7, tagCircle49h12, tagStandard41h12,
                                    ///< tagStandard52h13, tagCustom48h12
  double quad_decimate = 2.0;       ///< >= 1; quads are found on an image decimated by this factor
  double quad_sigma = 0.0;          ///< Gaussian blur sigma (pixels) before quad finding; 0 = none
  bool refine_edges = true;         ///< snap edges to the full-resolution gradients
  double decode_sharpening = 0.25;  ///< sharpening of the decoded image
  int nthreads = 1;                 ///< >= 1
  int max_hamming = 0;              ///< accept detections with at most this many corrected bits (0..3)
  /// After libapriltag, re-fit each edge of the black border to the full-resolution image (bilinear samples,
  /// gradient centroid across the edge) and iterate until the corners move less than 1e-6 px. The corners are then
  /// the fixed point of that fit, which does not depend on where libapriltag's quad started: a detection in a
  /// window and one in the full frame give the same corners (libapriltag's own result depends on the crop by up to
  /// a few tenths of a pixel). See refineCorners().
  bool refine_corners = true;
};

struct Detection
{
  int id = -1;
  int hamming = 0;
  double decision_margin = 0.0;
  std::array<Eigen::Vector2d, 4> corners;  ///< pixels, order of tagCornersInTagFrame()
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  /// The corners came from the converged edge fit (refine_corners); false: libapriltag's own corners.
  bool refined = false;
  /// With `refined`: covariance of each corner (pixels^2, image axes) that the scatter of the edge points about
  /// their fitted lines implies (EdgeFitCovariance in refineCorners()); zero otherwise. The localiser's corner-noise
  /// model starts from it (corner_noise.h).
  std::array<Eigen::Matrix2d, 4> fit_covariance{Eigen::Matrix2d::Zero(), Eigen::Matrix2d::Zero(),
                                                Eigen::Matrix2d::Zero(), Eigen::Matrix2d::Zero()};
  /// With refine_corners on (even when that corner fit gave up): how blurred the border's edges are at each corner,
  /// pixels (the wider of its two edges; see refineCorners()): about 0.7 for a sharp rendered edge, more with defocus,
  /// turbid water and above all motion blur (1.5-1.9 for a smear of 6-12 px). The corner-noise model grows with it.
  std::array<double, 4> edge_width{0.0, 0.0, 0.0, 0.0};
  /// With `refined`: per corner, the share (0-1) of the profiles across the more saturated of its two edges that read
  /// a pixel at 0 or 255 (a tag lit above the sensor's full scale). Where the white is clipped the edge's place rests
  /// on a model of the blurred step (refineCorners()), which a lens whose blur is not that model's shifts by
  /// hundredths to tenths of a pixel. Reported by the evaluation tools (tagloc_corner_noise,
  /// tagloc_evaluate_localiser); the corner-noise model does not use it (its calibration found such corners within its
  /// figures).
  std::array<double, 4> saturation{0.0, 0.0, 0.0, 0.0};
  /// With `refined`: per corner, the border's contrast (grey outside less inside at the ends of the edge fit's
  /// profiles, the mean of the corner's two edges) over the image noise measured along the tag's four edges (grey
  /// levels; see refineCorners()): about 60-120 for a lit tag in clear water, 5-20 for a far one in turbid water. The
  /// corner-noise model grows as it falls (the edge fit under-reports its own scatter at a low ratio). 0: not
  /// measured.
  std::array<double, 4> contrast_to_noise{0.0, 0.0, 0.0, 0.0};
};

/// Names of the families the detector knows.
std::vector<std::string> knownFamilies();

/// Highest id of a family (e.g. 586 for tag36h11), or -1 for an unknown family.
int familyMaxId(const std::string& family);

/// Width in bits of the printed square, border included, over the width of the black border square
/// (10/8 for tag36h11: the tag size is the black border's edge, the white margin lies outside it).
/// Returns 0 for an unknown family.
double familyTotalWidthRatio(const std::string& family);

class Detector
{
public:
  /**
   * @brief Makes a detector.
   * @param error set when nothing is returned: unknown family or a parameter out of range (named with its value).
   */
  static std::unique_ptr<Detector> create(const DetectorParams& params, std::string* error);
  ~Detector();
  Detector(const Detector&) = delete;
  Detector& operator=(const Detector&) = delete;

  const DetectorParams& params() const
  {
    return params_;
  }

  /**
   * @brief Detects tags in an 8-bit grey image (any stride; the image is never modified: when libapriltag would
   * blur in place, a private copy is made first).
   * @param roi optional region of interest; corners are still in full-image pixels.
   * @param camera the image's camera, optional: with refine_corners and a distorting camera, the edges are fitted
   * as straight lines in its undistorted image plane (where they are straight) instead of in pixels
   * Detections with hamming > max_hamming are dropped. Sorted by id.
   */
  std::vector<Detection> detect(const cv::Mat& gray, const cv::Rect& roi = cv::Rect(),
                                const CameraModel* camera = nullptr) const;

private:
  explicit Detector(const DetectorParams& params);
  struct Impl;
  DetectorParams params_;
  std::unique_ptr<Impl> impl_;
};

/// Tag-frame corners for a tag of edge `size` (metres), in the Detection corner order.
std::array<Eigen::Vector3d, 4> tagCornersInTagFrame(double size);

/**
 * @brief Refines the four corners of a detected quad on the full-resolution image (what Detector does with
 * DetectorParams::refine_corners).
 *
 * Each edge is sampled at points between its corners; at each point the grey profile across the edge is read with
 * bilinear interpolation and the edge is put at the centroid of its gradient (of the edge's own polarity, so the
 * neighbouring bit edges of the opposite polarity do not pull it), within +-`search_px` of the current edge.
 * A weighted line is fitted to each edge's points and the corners are the intersections of neighbouring lines.
 * This is repeated until no corner moves by more than 1e-6 px (at most 60 times).
 * @param gray the whole 8-bit image the quad was found in (pixels are read around the quad only)
 * @param corners pixels (OpenCV convention), a convex quad in any orientation; refined in place
 * @param bits_across the black border square's width in bits (8 for tag36h11): sets the search range to at most
 * half a bit (measured best on 23-39 px tags: RMS pose error at 5 m 4.9 mm, against 10.7 mm at 0.75 bit), so that the
 * next edge inside or outside the border stays out of reach
 * @param camera optional: when it distorts, the edges are straight lines of its undistorted normalised image plane
 * (sampled and fitted there, the profiles still read across the curved edge in pixels), so that the corners of a
 * tag whose edges distortion curves are right too; without (or for an undistorted camera), lines in pixels
 * @param fit_covariance optional: the covariance of each refined corner in pixels^2 implied by the edge points'
 * scatter about their lines: per line, the weighted perpendicular residual s over n_eff independent points (n_eff =
 * the points used, at most one per pixel of the sampled edge length) gives the variance of the line's offset
 * s^2 / n_eff and of its angle s^2 / (n_eff var_along); a corner, the intersection of two lines, takes both lines'
 * perpendicular variances at the corner through the inverse of the 2x2 matrix of their normals (a wider spread along
 * the more oblique direction when the edges meet at a sharp angle)
 * @param edge_width optional: per corner, the blur of the wider of its two edges, pixels: the RMS spread about its
 * centroid of the grey gradient across the edge (of the border's polarity) in the profile averaged along the edge,
 * read over up to a bit (at most 4 px) each side; 4 px when an edge cannot be read. Measured about the starting
 * corners, and written whenever the border's polarity can be read, even when the refinement then fails
 * @param saturation optional: per refined corner, the share of the profiles across the more saturated of its two
 * edges that touched a pixel at 0 or 255 (Detection::saturation); written only when the refinement succeeds
 * @param contrast_to_noise optional: per refined corner, the border's contrast over the image noise
 * (Detection::contrast_to_noise): at profiles at least 2 px apart along each edge, the grey at the two ends of the
 * edge fit's profile about the converged edge gives the profile's contrast; an edge's contrast is their mean, the
 * noise (one figure for the tag, at least 0.3 grey levels) their scatter about a line along each edge over the share
 * of a pixel's noise variance the bilinear reads keep; a corner's ratio is the mean contrast of its two edges over
 * the noise. Written only when the refinement succeeds (0 when too few profiles can be read)
 * @return false (corners unchanged) when the quad is too small (edges under 8 px), an edge runs out of the image,
 * has no contrast of one sign, or the corners do not converge or move by more than 2 px
 */
bool refineCorners(const cv::Mat& gray, std::array<Eigen::Vector2d, 4>* corners, int bits_across = 8,
                   const CameraModel* camera = nullptr, std::array<Eigen::Matrix2d, 4>* fit_covariance = nullptr,
                   std::array<double, 4>* edge_width = nullptr, std::array<double, 4>* saturation = nullptr,
                   std::array<double, 4>* contrast_to_noise = nullptr);

}  // namespace tagloc

namespace tagloc
{
/**
 * @brief The printed image of a tag, drawn from the family's bit layout (what bookworm's apriltag_to_image gives;
 * bullseye's draws the border ring inverted): total_width x total_width pixels, one per bit,
 * 0 = black, 255 = white, row 0 at the top of the upright tag. For tag36h11 it is 10x10: the 8x8 black-border square
 * (the tag size) inside a one-bit white margin. Empty for an unknown family or an id out of range.
 */
cv::Mat tagBitmap(const std::string& family, int id);

/**
 * @brief The cyclic shift s for which corners[(k + s) % 4] is corner k of the tag (order of tagCornersInTagFrame()),
 * read from the image: the grey level at every bit of the tag's printed image (tagBitmap()), mapped through the
 * corners' homography, against the bitmap, for the four shifts; the one with the largest contrast wins, and 0 is
 * kept unless another has more than twice its contrast. Detector::detect() applies it to libapriltag's corners
 * (bullseye's libapriltag returns the corners of some views turned by 180 deg). 0 for an unknown family or id.
 */
int cornerOrderShift(const cv::Mat& gray, const std::array<Eigen::Vector2d, 4>& corners, const std::string& family,
                     int id);
}  // namespace tagloc
