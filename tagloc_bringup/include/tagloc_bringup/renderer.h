/**
 * @file renderer.h
 * @brief Synthetic camera (ROS-free): renders 8-bit grey images of a Scene by per-pixel inverse mapping.
 *
 * Every pixel's ray is precomputed once (undistorted normalised coordinates through
 * CameraModel::undistortToNormalised, so distortion is exact). Background surfaces are ray-cast at half resolution
 * and upsampled; each tag is drawn only over the image tiles its printed square can touch, by mapping the rays of the
 * pixel corners through the tag plane's homography into tag-plane coordinates and sampling the tag bitmap
 * (tagBitmap(), the printed square is familyTotalWidthRatio() * size wide). Pixels whose footprint crosses a bit
 * edge are supersampled (rank-1 lattice, Effects::supersample samples: a box filter over the pixel area).
 * Then: motion blur (tags composited at every sub-frame pose given; the background cast once, at the middle of the
 * exposure, and averaged over every sub-frame pose through the per-sample image flow), underwater attenuation and
 * backscatter, forward scatter, optical blur, vignetting and sensor noise. Deterministic: the same scene, poses and
 * frame seed give the same image.
 *
 * Speed: the inner loops (background ray cast, background motion blur, tag supersampling, the final per-pixel pass)
 * run four samples at a time with OpenCV's universal intrinsics (SSE2 on x86-64, NEON on ARM, plain C++ elsewhere).
 * Each lane performs exactly the float operations of the one-sample-at-a-time form, in the same order, with selects
 * in place of branches, so the images are bit-identical to those of the scalar code; only table and texture
 * look-ups (gathers) stay scalar.
 */
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "tagloc_bringup/scene.h"
#include "tagloc_localisation/camera_model.h"

namespace tagloc
{
namespace sim
{
/// Nearest hit of a ray with the scene's background surfaces.
struct SurfaceHit
{
  double t = 0.0;  ///< ray parameter: point = origin + t * direction (infinite = no hit)
  int surface = -1;
  int face = -1;
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();  ///< texture coordinates on the face, metres
};

/// Ray cast against the background surfaces (scene frame). Returns hit.t = +inf when nothing is hit.
SurfaceHit castRay(const std::vector<Surface>& surfaces, const Eigen::Vector3d& origin_scene,
                   const Eigen::Vector3d& direction_scene);

class Renderer
{
public:
  /// Builds the ray table (the slow part for a distorted camera), the surface textures and the noise table.
  explicit Renderer(const Scene& scene);
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /**
   * @brief Renders one frame.
   * @param T_scene_cam poses of the camera optical frame in the scene frame spread over the exposure (the first is
   * the shutter opening); one pose = no motion blur. Sub-frame images are averaged.
   * @param frame_seed seeds the sensor noise of this frame
   * @return CV_8UC1 image, width x height of the scene's camera
   */
  cv::Mat render(const std::vector<Eigen::Isometry3d>& T_scene_cam, std::uint64_t frame_seed);

  /// Same with one pose.
  cv::Mat render(const Eigen::Isometry3d& T_scene_cam, std::uint64_t frame_seed)
  {
    return render(std::vector<Eigen::Isometry3d>{T_scene_cam}, frame_seed);
  }

  const CameraModel& camera() const
  {
    return camera_;
  }
  const Scene& scene() const
  {
    return scene_;
  }
  /// Pixel corners without a ray (the distortion polynomial folds back there); rendered dark.
  int invalidRays() const
  {
    return invalid_rays_;
  }

private:
  struct TagTexture
  {
    const SceneTag* tag = nullptr;
    std::vector<float> reflectance;  ///< cells row-major, row 0 at the top of the upright tag
    int cells = 0;                   ///< bitmap width = height
    double cell = 0.0;               ///< metres per cell
  };
  /// A surface in float form for the per-pixel ray cast.
  struct FastSurface
  {
    int type = 0;                              ///< 0 box, 1 cylinder, 2 rectangle
    float a[3] = {0, 0, 0}, b[3] = {0, 0, 0};  ///< box min/max; cylinder (cx, cy, z0) / (r, -, z1); rect centre / -
    float n[3] = {0, 0, 0}, ex[3] = {0, 0, 0}, ey[3] = {0, 0, 0};  ///< rectangle normal and in-plane axes
    float hx = 0, hy = 0;                                          ///< rectangle half sizes
  };
  struct FaceTexture
  {
    cv::Mat albedo;  ///< CV_32F
    double texel = 0.01;
    float inv_texel = 100.0f;
  };

  void buildTextures();
  /// Ray-casts the background at half resolution into half_radiance_ / half_depth_.
  void castBackground(const Eigen::Isometry3d& T_scene_cam);
  /**
   * @brief Motion blur of the background: replaces half_radiance_ (cast at T_scene_mid) by its average over the
   * sub-frame poses. Each sample's point at its cast depth is seen from every sub-frame pose; the image motion
   * (flow) that gives is turned into half-resolution grid steps through the local Jacobian of the ray table, and
   * the cast image is sampled there (bilinear, clamped at the image border).
   */
  void blurBackground(const Eigen::Isometry3d& T_scene_mid, const std::vector<Eigen::Isometry3d>& T_scene_cam);
  /// Half resolution -> radiance_ (bilinear) and depth_ (nearest); keep_background: radiance_ also into bg_.
  void upsampleBackground(bool keep_background = false);
  /// Draws a tag into radiance_: weight <= 0 replaces the pixels (and their depth); weight > 0 adds weight times the
  /// change the tag makes over the background bg_ (one sub-frame of a motion-blurred exposure).
  void drawTag(const TagTexture& tex, const Eigen::Isometry3d& T_scene_cam, float weight);

  Scene scene_;
  CameraModel camera_;
  int W_ = 0, H_ = 0;
  int invalid_rays_ = 0;
  // normalised undistorted rays (x/z, y/z) of the pixel corners: (W+1) x (H+1), corner (i, j) at pixel (i-0.5, j-0.5)
  std::vector<float> corner_x_, corner_y_;
  double ray_xmin_ = 0, ray_xmax_ = 0, ray_ymin_ = 0, ray_ymax_ = 0;  ///< bounding box of the valid rays
  // half resolution background grid
  int W2_ = 0, H2_ = 0;
  std::vector<float> half_x_, half_y_;
  std::vector<int> up_j0_, up_j1_;              ///< vertical upsampling: the two half-resolution rows of each image row
  std::vector<float> up_wy_;                    ///< and the weight of the second
  std::vector<std::array<float, 4>> half_jac_;  ///< d(grid i, j) / d(ray x, y) per half-resolution sample, row-major
  std::vector<float> range_factor_;             ///< |(x, y, 1)| per pixel (camera z -> range), for water
  std::vector<float> vignette_u_,
      vignette_v_;            ///< squared distance from the image centre / that of a corner: x and y parts
  std::vector<float> noise_;  ///< standard normal table
  std::vector<float> transmission_, scatter_;  ///< water: exp(-c d) and 1 - exp(-turbidity d) over the range d
  /// Bilinear weights of the sub-samples in the pixel square on its corners 00, 10, 01, 11 (sample_w_[c][sample]),
  /// padded to a multiple of 4 samples.
  std::array<std::vector<float>, 4> sample_w_;
  std::size_t sample_count_ = 0;
  std::vector<TagTexture> tag_textures_;
  std::vector<FastSurface> fast_surfaces_;
  std::vector<std::vector<FaceTexture>> face_textures_;  ///< per surface, per face
  // buffers
  cv::Mat half_radiance_, half_depth_;  ///< CV_32F, H2 x W2 (depth = camera z)
  cv::Mat half_accum_, half_cast_;      ///< CV_32F, H2 x W2 (motion blur)
  cv::Mat radiance_, depth_, bg_;       ///< CV_32F, H x W
  cv::Mat scatter_half_;                ///< CV_32F, forward scatter at half resolution
};

}  // namespace sim
}  // namespace tagloc
