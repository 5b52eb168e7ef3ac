/**
 * tagloc_corner_noise: measures the detector's corner errors against the renderer's exact corners over seeded random
 * views of a scene's tags (distance, angle off the normal, roll and place in the image drawn at random), next to
 * what the corner-noise model of the localiser predicts for them (corner_noise.h).
 *
 *   tagloc_corner_noise --scene NAME|FILE.yaml [--views N] [--seed S] [--decimate D] [--blur-px B] [--csv FILE]
 *
 * Prints, per bin of tag size in the image and of viewing angle, the corners measured, their RMS error per axis, the
 * RMS the model predicts and the mean normalised squared error e^T C^-1 e (2 for a consistent 2-d model). --csv writes
 * one line per corner (scene, view, id, distance m, viewing angle deg, size px, refined, error x y px, edge-fit
 * covariance xx xy yy px^2, model covariance xx xy yy px^2, motion blur px, edge width of the corner, its saturation
 * share, its border's contrast-to-noise ratio, the NEES of the tag pose error its four corners' errors imply under the
 * model (linearised at the exact pose; 6 = consistent), the corner's two rows of d pixel / d pose there, ju0-5 and
 * jv0-5, perturbation of tagCornerJacobian()). Still frames by default; with --blur-px B, half of the views are taken
 * while the camera turns so that the image moves by up to B px during the exposure (uniform; about a random axis across
 * the view, the exact corners those of mid-exposure), rendered as the bags render motion blur (one sub-frame per 1.5
 * px, at most 8). No ROS master needed.
 */
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <string>

#include "tagloc_bringup/renderer.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/corner_noise.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"

using namespace tagloc;
using namespace tagloc::sim;

namespace
{
constexpr double kPi = 3.14159265358979323846;

struct Bin
{
  int n = 0;
  double err2 = 0.0, pred2 = 0.0, nees = 0.0;
};

int sizeBin(double px)
{
  return px < 30 ? 0 : px < 45 ? 1 : px < 70 ? 2 : px < 110 ? 3 : 4;
}
int angleBin(double deg)
{
  return deg < 20 ? 0 : deg < 40 ? 1 : deg < 55 ? 2 : deg < 65 ? 3 : 4;
}
const char* kSizeNames[] = {"< 30 px", "30-45 px", "45-70 px", "70-110 px", ">= 110 px"};
const char* kAngleNames[] = {"0-20 deg", "20-40 deg", "40-55 deg", "55-65 deg", "65-80 deg"};
}  // namespace

int main(int argc, char** argv)
{
  std::string scene_arg, csv;
  int views = 400;
  unsigned seed = 1;
  double decimate = 2.0, blur_px = 0.0;
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    const bool has = i + 1 < argc;
    if (a == "--scene" && has)
      scene_arg = argv[++i];
    else if (a == "--views" && has)
      views = std::atoi(argv[++i]);
    else if (a == "--seed" && has)
      seed = static_cast<unsigned>(std::atoi(argv[++i]));
    else if (a == "--decimate" && has)
      decimate = std::atof(argv[++i]);
    else if (a == "--csv" && has)
      csv = argv[++i];
    else if (a == "--blur-px" && has)
      blur_px = std::atof(argv[++i]);
    else
    {
      std::cerr
          << "usage: tagloc_corner_noise --scene NAME|FILE.yaml [--views N] [--seed S] [--decimate D] [--blur-px B] "
             "[--csv FILE]\n";
      return 2;
    }
  }
  if (scene_arg.empty() || views < 1)
  {
    std::cerr << "tagloc_corner_noise: --scene is required\n";
    return 2;
  }
  Scene scene;
  std::string error;
  if (!loadScene(resolveScenePath(scene_arg), &scene, &error))
  {
    std::cerr << "tagloc_corner_noise: " << error << "\n";
    return 1;
  }
  Renderer renderer(scene);
  const CameraModel& camera = renderer.camera();
  DetectorParams dp;
  dp.family = scene.family;
  dp.quad_decimate = decimate;
  auto detector = Detector::create(dp, &error);
  if (!detector)
  {
    std::cerr << "tagloc_corner_noise: " << error << "\n";
    return 1;
  }
  std::ofstream out;
  if (!csv.empty())
  {
    out.open(csv);
    out << "scene,view,id,distance,angle_deg,size_px,refined,ex,ey,fxx,fxy,fyy,mxx,mxy,myy,blur_px,edge_width,"
           "saturation,contrast_to_noise,pose_nees,ju0,ju1,ju2,ju3,ju4,ju5,jv0,jv1,jv2,jv3,jv4,jv5\n";
  }
  std::mt19937 rng(seed);
  const auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  std::map<std::pair<int, int>, Bin> bins;
  Bin all;
  int rendered = 0, detected = 0, missed = 0;
  const double half_fov = std::atan(0.5 * camera.height() / camera.fy());
  const CornerNoiseModel model;
  for (int v = 0; v < views; ++v)
  {
    const SceneTag& tag = scene.tags[std::uniform_int_distribution<std::size_t>(0, scene.tags.size() - 1)(rng)];
    const double d = std::exp(U(std::log(0.6), std::log(6.5)));
    const double angle = U(0.0, 78.0) * kPi / 180.0, az = U(0.0, 2.0 * kPi);
    const Eigen::Vector3d dir =
        tag.T_scene_tag.linear() *
        Eigen::Vector3d(std::sin(angle) * std::cos(az), std::sin(angle) * std::sin(az), std::cos(angle));
    const Eigen::Vector3d c = tag.T_scene_tag.translation();
    const Eigen::Vector3d p = c + d * dir;
    if (std::abs(dir.z()) > 0.95)
    {
      continue;
    }
    Eigen::Isometry3d T = lookAt(p, c);
    // the tag anywhere in the image, any roll
    const Eigen::Matrix3d turn = (Eigen::AngleAxisd(U(-0.7, 0.7) * half_fov, Eigen::Vector3d::UnitY()) *
                                  Eigen::AngleAxisd(U(-0.6, 0.6) * half_fov, Eigen::Vector3d::UnitX()) *
                                  Eigen::AngleAxisd(U(-kPi, kPi), Eigen::Vector3d::UnitZ()))
                                     .toRotationMatrix();
    T.linear() = T.linear() * turn;
    const auto tv = tagViews(scene, camera, T, 4.0);
    const TagView* truth = nullptr;
    for (const TagView& t : tv)
    {
      truth = t.id == tag.id ? &t : truth;
    }
    if (!truth || !truth->fully_visible)
    {
      continue;
    }
    // Motion blur: a turn about an axis across the view (through the camera centre), mid-exposure at T.
    const double blur = blur_px > 0.0 && U(0.0, 1.0) < 0.5 ? U(0.0, blur_px) : 0.0;
    std::vector<Eigen::Isometry3d> exposure{T};
    if (blur > 0.0)
    {
      const double phi = U(0.0, 2.0 * kPi);
      const Eigen::Vector3d axis(std::cos(phi), std::sin(phi), 0.0);
      const double turn_rad = blur / camera.fx();
      const int n = std::clamp(static_cast<int>(std::ceil(blur / 1.5)), 1, 8);
      exposure.clear();
      for (int s = 0; s < n; ++s)
      {
        Eigen::Isometry3d Ts = T;
        Ts.linear() = T.linear() * Eigen::AngleAxisd(turn_rad * ((s + 0.5) / n - 0.5), axis).toRotationMatrix();
        exposure.push_back(Ts);
      }
    }
    const cv::Mat img = renderer.render(exposure, 5000000 + static_cast<std::uint64_t>(v));
    ++rendered;
    bool found = false;
    for (const Detection& det : detector->detect(img, cv::Rect(), &camera))
    {
      if (det.id != tag.id)
      {
        continue;
      }
      found = true;
      ++detected;
      const auto obs = estimateTagPose(det, tag.size, camera);
      const std::array<Eigen::Matrix2d, 4> cov = model.cornerCovariances(det, obs ? &*obs : nullptr);
      // the pose-level consistency of the model (impliedPoseNees) and d corners / d pose at the exact pose
      std::array<Eigen::Vector2d, 4> errors;
      for (int k = 0; k < 4; ++k)
      {
        errors[k] = det.corners[k] - truth->corners[k];
      }
      const double pose_nees = impliedPoseNees(truth->T_cam_tag, tag.size, camera, cov, errors).value_or(-1.0);
      const auto J = tagCornerJacobian(truth->T_cam_tag, tag.size, camera);
      for (int k = 0; k < 4; ++k)
      {
        const Eigen::Vector2d& e = errors[k];
        const Eigen::Matrix2d& F = det.fit_covariance[k];
        const Eigen::Matrix2d& M = cov[k];
        const double nees = e.dot(M.inverse() * e);
        Bin& b = bins[{sizeBin(truth->size_px), angleBin(truth->viewing_angle * 180.0 / kPi)}];
        for (Bin* x : {&b, &all})
        {
          ++x->n;
          x->err2 += 0.5 * e.squaredNorm();
          x->pred2 += 0.5 * M.trace();
          x->nees += nees;
        }
        if (out)
        {
          out << scene.name << "," << v << "," << det.id << "," << truth->distance << ","
              << truth->viewing_angle * 180.0 / kPi << "," << truth->size_px << "," << det.refined << "," << e.x()
              << "," << e.y() << "," << F(0, 0) << "," << F(0, 1) << "," << F(1, 1) << "," << M(0, 0) << "," << M(0, 1)
              << "," << M(1, 1) << "," << blur << "," << det.edge_width[k] << "," << det.saturation[k] << ","
              << det.contrast_to_noise[k] << "," << pose_nees;
          for (int r = 0; r < 2; ++r)
          {
            for (int c = 0; c < 6; ++c)
            {
              out << "," << (J ? (*J)(2 * k + r, c) : 0.0);
            }
          }
          out << "\n";
        }
      }
    }
    missed += found ? 0 : 1;
  }
  std::printf("tagloc_corner_noise: scene %s, %d views rendered, tag detected in %d (missed %d), decimate %.0f\n",
              scene.name.c_str(), rendered, detected, missed, decimate);
  std::printf("| size | angle | corners | RMS error px | model RMS px | mean e'C^-1e (2 = consistent) |\n");
  std::printf("|---|---|---|---|---|---|\n");
  for (const auto& [key, b] : bins)
  {
    std::printf("| %s | %s | %d | %.3f | %.3f | %.2f |\n", kSizeNames[key.first], kAngleNames[key.second], b.n,
                std::sqrt(b.err2 / b.n), std::sqrt(b.pred2 / b.n), b.nees / b.n);
  }
  if (all.n > 0)
  {
    std::printf("| all | all | %d | %.3f | %.3f | %.2f |\n", all.n, std::sqrt(all.err2 / all.n),
                std::sqrt(all.pred2 / all.n), all.nees / all.n);
  }
  return 0;
}
