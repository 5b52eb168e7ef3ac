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
};

struct Detection
{
  int id = -1;
  int hamming = 0;
  double decision_margin = 0.0;
  std::array<Eigen::Vector2d, 4> corners;  ///< pixels, order of tagCornersInTagFrame()
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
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
   * Detections with hamming > max_hamming are dropped. Sorted by id.
   */
  std::vector<Detection> detect(const cv::Mat& gray, const cv::Rect& roi = cv::Rect()) const;

private:
  explicit Detector(const DetectorParams& params);
  struct Impl;
  DetectorParams params_;
  std::unique_ptr<Impl> impl_;
};

/// Tag-frame corners for a tag of edge `size` (metres), in the Detection corner order.
std::array<Eigen::Vector3d, 4> tagCornersInTagFrame(double size);

}  // namespace tagloc

namespace tagloc
{
/**
 * @brief The printed image of a tag (libapriltag's apriltag_to_image): total_width x total_width pixels, one per bit,
 * 0 = black, 255 = white, row 0 at the top of the upright tag. For tag36h11 it is 10x10: the 8x8 black-border square
 * (the tag size) inside a one-bit white margin. Empty for an unknown family or an id out of range.
 */
cv::Mat tagBitmap(const std::string& family, int id);
}  // namespace tagloc
