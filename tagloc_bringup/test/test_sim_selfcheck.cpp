/**
 * Self-check of the synthetic camera against the core library: render known tag poses, detect them with
 * tagloc::Detector, estimate their poses with estimateTagPose, and compare with the truth. These tests pin the frame
 * conventions (the tag frame of docs/FRAMES.md, REP-103 optical camera, OpenCV pixel centres) for every other
 * component.
 */
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <tuple>
#include <vector>

#include "tagloc_bringup/renderer.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"

namespace tagloc
{
namespace sim
{
namespace
{
/// A scene with one tag at the scene origin (tag frame = scene frame), lab camera, plain background far behind.
std::string oneTagScene(double noise, double blur, const std::string& distortion = "plumb_bob",
                        const std::string& D = "[0, 0, 0, 0, 0]", int supersample = 32)
{
  char buf[2048];
  std::snprintf(buf, sizeof(buf),
                "format: tagloc_scene/1\n"
                "name: selfcheck\n"
                "seed: 5\n"
                "camera: {width: 1280, height: 720, fx: 523.9381, fy: 523.9381, cx: 643.8251, cy: 340.0925,\n"
                "         distortion_model: %s, D: %s, fps: 60, exposure: 0.0}\n"
                "family: tag36h11\n"
                "tag_size: 0.224\n"
                "tags:\n"
                "  - {id: 0, position: [0, 0, 0], rpy: [0, 0, 0]}\n"
                "surfaces:\n"
                "  - {type: box_inside, min: [-30, -30, -30], max: [30, 30, 30], albedo: 0.5, texture: 0.2}\n"
                "effects: {noise_sigma: %g, blur_sigma: %g, vignetting: 0.0, motion_blur: false, supersample: %d}\n",
                distortion.c_str(), D.c_str(), noise, blur, supersample);
  return buf;
}

Scene parse(const std::string& yaml)
{
  Scene s;
  std::string error;
  EXPECT_TRUE(sceneFromYaml(yaml, "test", &s, &error)) << error;
  return s;
}

std::unique_ptr<Detector> makeDetector(double decimate)
{
  DetectorParams p;
  p.quad_decimate = decimate;
  p.quad_sigma = 0.0;
  p.refine_edges = true;
  std::string error;
  auto d = Detector::create(p, &error);
  EXPECT_TRUE(d) << error;
  return d;
}

/// Camera pose looking at the tag (scene origin, facing +z) from `distance`, off-normal by `angle` radians
/// in direction `azimuth`, rolled by `roll` about the optical axis, aimed at `aim` (scene frame).
Eigen::Isometry3d viewFrom(double distance, double angle, double azimuth, double roll,
                           const Eigen::Vector3d& aim = Eigen::Vector3d::Zero())
{
  const Eigen::Vector3d p = distance * Eigen::Vector3d(std::sin(angle) * std::cos(azimuth),
                                                       std::sin(angle) * std::sin(azimuth), std::cos(angle));
  Eigen::Isometry3d T = lookAt(p, aim, Eigen::Vector3d::UnitY());
  T.linear() = T.linear() * Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return T;
}

/// Camera pose (scene frame, the tag at the scene origin) that puts the tag centre on `pixel` at `distance`, tilted
/// by `tilt` radians about an in-plane axis at `azimuth`, rolled by `roll` about the ray.
Eigen::Isometry3d viewPlacingTagAt(const CameraModel& camera, const Eigen::Vector2d& pixel, double distance,
                                   double tilt, double azimuth, double roll)
{
  const Eigen::Vector2d xy = camera.undistortToNormalised(pixel);
  Eigen::Isometry3d T_cam_tag = Eigen::Isometry3d::Identity();
  T_cam_tag.translation() = distance * Eigen::Vector3d(xy.x(), xy.y(), 1.0).normalized();
  T_cam_tag.linear() =
      Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix() * Eigen::Vector3d(1, -1, -1).asDiagonal() *
      Eigen::AngleAxisd(tilt, Eigen::Vector3d(std::cos(azimuth), std::sin(azimuth), 0.0)).toRotationMatrix();
  return invert(T_cam_tag);
}

const Detection* findId(const std::vector<Detection>& dets, int id)
{
  for (const auto& d : dets)
  {
    if (d.id == id)
    {
      return &d;
    }
  }
  return nullptr;
}
}  // namespace

// The tag frame (docs/FRAMES.md) seen frontally: x right, y up, z out of the face toward the camera. Seen from +z with
// the image upright, T_cam_tag's rotation is diag(1, -1, -1), and the corners come in the order bottom-left,
// bottom-right, top-right, top-left.
TEST(SimSelfCheck, FrontalTagFrameConvention)
{
  const Scene scene = parse(oneTagScene(0.0, 0.0));
  Renderer renderer(scene);
  // camera 1 m in front of the tag (+z), upright: camera y (down) = -scene y, camera z (forward) = -scene z
  Eigen::Isometry3d T_scene_cam = Eigen::Isometry3d::Identity();
  T_scene_cam.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();
  T_scene_cam.translation() = Eigen::Vector3d(0, 0, 1.0);
  const cv::Mat img = renderer.render(T_scene_cam, 1);
  auto det = makeDetector(1.0);
  const auto dets = det->detect(img);
  ASSERT_EQ(dets.size(), 1u);
  EXPECT_EQ(dets[0].id, 0);
  const auto& c = dets[0].corners;
  const Eigen::Vector2d ctr = dets[0].center;
  EXPECT_LT(c[0].x(), ctr.x());  // bottom-left
  EXPECT_GT(c[0].y(), ctr.y());
  EXPECT_GT(c[1].x(), ctr.x());  // bottom-right
  EXPECT_GT(c[1].y(), ctr.y());
  EXPECT_GT(c[2].x(), ctr.x());  // top-right
  EXPECT_LT(c[2].y(), ctr.y());
  EXPECT_LT(c[3].x(), ctr.x());  // top-left
  EXPECT_LT(c[3].y(), ctr.y());
  const auto obs = estimateTagPose(dets[0], 0.224, renderer.camera());
  ASSERT_TRUE(obs);
  const Eigen::Matrix3d expected = Eigen::Vector3d(1, -1, -1).asDiagonal();
  EXPECT_LT(rotationAngle(obs->T_cam_tag.linear().transpose() * expected), 0.02) << "R_cam_tag =\n"
                                                                                 << obs->T_cam_tag.linear();
  EXPECT_NEAR(obs->T_cam_tag.translation().x(), 0.0, 0.002);
  EXPECT_NEAR(obs->T_cam_tag.translation().y(), 0.0, 0.002);
  EXPECT_NEAR(obs->T_cam_tag.translation().z(), 1.0, 0.003);
  // the truth the sim reports for the same view
  const auto views = tagViews(scene, renderer.camera(), T_scene_cam);
  ASSERT_EQ(views.size(), 1u);
  EXPECT_TRUE(views[0].fully_visible);
  EXPECT_LT((views[0].T_cam_tag.linear() - expected).norm(), 1e-12);
  for (int k = 0; k < 4; ++k)
  {
    EXPECT_LT((views[0].corners[k] - c[k]).norm(), 0.3) << "corner " << k;
  }
}

namespace
{
/// Every pair of a bundled scene's registration sequence: its viewpoint (mid-dwell frame, with the scene's effects)
/// shows both tags to the detector at decimate 2, and T_parent_child from that one frame is close to the truth.
void checkRegistrationViews(const std::string& name, std::size_t pairs)
{
  Scene scene;
  std::string error;
  ASSERT_TRUE(loadScene(resolveScenePath(name), &scene, &error)) << error;
  auto reg = RegistrationSequence::create(scene, &error);
  ASSERT_TRUE(reg) << error;
  ASSERT_EQ(reg->viewpoints().size(), pairs);
  Renderer renderer(scene);
  auto det = makeDetector(2.0);
  for (std::size_t k = 0; k < reg->viewpoints().size(); ++k)
  {
    const auto d = reg->dwell(k);
    const double t = 0.5 * (d.first + d.second);
    const Viewpoint& vp = reg->viewpoints()[k];
    const PairState ps = reg->pairAt(t);
    EXPECT_EQ(ps.parent, vp.parent);
    EXPECT_EQ(ps.child, vp.child);
    EXPECT_TRUE(ps.settled);
    const cv::Mat img =
        renderer.render(exposurePoses(*reg, t, scene.exposure, renderer.camera(), scene.effects.motion_blur), k);
    const auto dets = det->detect(img);
    const Detection* a = findId(dets, vp.parent);
    const Detection* b = findId(dets, vp.child);
    ASSERT_TRUE(a && b) << name << " pair " << vp.parent << "-" << vp.child << ": " << dets.size() << " detections";
    const auto oa = estimateTagPose(*a, scene.tag(vp.parent)->size, renderer.camera());
    const auto ob = estimateTagPose(*b, scene.tag(vp.child)->size, renderer.camera());
    ASSERT_TRUE(oa && ob);
    const Eigen::Isometry3d measured = invert(oa->T_cam_tag) * ob->T_cam_tag;
    const Eigen::Isometry3d truth = invert(scene.tag(vp.parent)->T_scene_tag) * scene.tag(vp.child)->T_scene_tag;
    const double terr = (measured.translation() - truth.translation()).norm();
    const double rerr = rotationDistance(measured, truth);
    std::printf("%s pair %d-%d: |t| truth %.3f m, tags %.0f px, single-frame error %.1f mm, %.2f deg\n", name.c_str(),
                vp.parent, vp.child, truth.translation().norm(), vp.min_size_px, 1e3 * terr, rerr * 180 / M_PI);
    EXPECT_LT(terr, 0.05);
    EXPECT_LT(rerr, 0.05);
  }
}
}  // namespace

// Every pair's registration viewpoint shows both tags; the detector finds them and the relative pose
// T_parent_child from one frame agrees with the truth.
TEST(SimSelfCheck, LabRegistrationViewsShowBothTags)
{
  checkRegistrationViews("lab", 10);
}

TEST(SimSelfCheck, TankRegistrationViewsShowBothTags)
{
  checkRegistrationViews("tank", 12);
}

TEST(SimSelfCheck, NetpenRegistrationViewsShowBothTags)
{
  checkRegistrationViews("netpen_frame", 12);
}

namespace
{
struct CornerStats
{
  int n = 0;
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  double sum_sq = 0.0;
  int missed = 0;
  int saturated = 0;  // corners whose edge profiles read a saturated pixel
  void add(const Eigen::Vector2d& e)
  {
    ++n;
    sum += e;
    sum_sq += e.squaredNorm();
  }
  Eigen::Vector2d mean() const
  {
    return n ? Eigen::Vector2d(sum / n) : Eigen::Vector2d::Zero();
  }
  double rms() const
  {
    return n ? std::sqrt(sum_sq / n) : 0.0;
  }
};

/// Random views of the one-tag scene: distance in [d0, d1], up to max_angle off the normal, the tag anywhere in
/// the central part of the image (aim point offset), any roll. Seeded.
std::vector<Eigen::Isometry3d> randomViews(int n, double d0, double d1, double max_angle, unsigned seed,
                                           double aim_spread = 0.35)
{
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::vector<Eigen::Isometry3d> out;
  for (int k = 0; k < n; ++k)
  {
    const double d = d0 + (d1 - d0) * uni(rng);
    const double angle = max_angle * std::sqrt(uni(rng));
    const double az = 2 * M_PI * uni(rng);
    const double roll = 2 * M_PI * uni(rng);
    const Eigen::Vector3d aim((uni(rng) - 0.5) * aim_spread * d, (uni(rng) - 0.5) * aim_spread * 0.6 * d, 0.0);
    out.push_back(viewFrom(d, angle, az, roll, aim));
  }
  return out;
}

/// Detected corners minus the projected truth, for every view where the tag is fully visible.
CornerStats cornerErrors(Renderer& renderer, const Scene& scene, const std::vector<Eigen::Isometry3d>& views,
                         double decimate)
{
  auto det = makeDetector(decimate);
  CornerStats st;
  for (std::size_t k = 0; k < views.size(); ++k)
  {
    const auto truth = tagViews(scene, renderer.camera(), views[k], 4.0);
    if (!truth[0].fully_visible)
    {
      continue;
    }
    const cv::Mat img = renderer.render(views[k], 100 + k);
    const auto dets = det->detect(img);
    const Detection* d = findId(dets, 0);
    if (!d)
    {
      ++st.missed;
      continue;
    }
    for (int c = 0; c < 4; ++c)
    {
      st.add(d->corners[c] - truth[0].corners[c]);
      st.saturated += d->saturation[c] > 0.0;
    }
  }
  return st;
}
}  // namespace

// The detector's corners, in OpenCV's pixel convention (pixel centres at integers), land on the projected truth:
// the mean error over many random views is ~0 at quad_decimate 1 and 2. A wrong half-pixel correction in the
// detector wrapper shows here as a mean of about +-0.5 px in x and y.
TEST(SimSelfCheck, CornerPixelBiasIsZero)
{
  for (const bool noisy : {false, true})
  {
    const Scene scene = parse(oneTagScene(noisy ? 2.0 : 0.0, noisy ? 0.5 : 0.0));
    Renderer renderer(scene);
    const auto views = randomViews(30, 0.7, 2.5, 0.9, 42);
    for (const double decimate : {1.0, 2.0})
    {
      const CornerStats st = cornerErrors(renderer, scene, views, decimate);
      std::printf(
          "corner error vs projected truth (%s, decimate %.0f): mean (%+.4f, %+.4f) px, rms %.3f px over %d "
          "corners, %d views missed\n",
          noisy ? "noise 2, blur 0.5" : "noise-free", decimate, st.mean().x(), st.mean().y(), st.rms(), st.n,
          st.missed);
      ASSERT_GE(st.n, 100);  // 30 views, 4 corners each
      EXPECT_EQ(st.missed, 0);
      EXPECT_EQ(st.saturated, 0);  // the white paper at 0.88 of full scale
      EXPECT_LT(std::abs(st.mean().x()), 0.05);
      EXPECT_LT(std::abs(st.mean().y()), 0.05);
      // refine_corners (the default): measured 0.015 px noise-free, 0.018 px with noise and blur (libapriltag's
      // corners alone: 0.067-0.086 px)
      EXPECT_LT(st.rms(), 0.04);
    }
  }
}

// A tag lit above the sensor's full scale, unevenly (the white paper clipped at 255 over part of the tag, more on one
// side): the corners stay on the projected truth. A gradient centroid that took the clipped profiles as they are
// would move each edge toward the black by more where the clip is stronger, skewing the outline as a tilt does.
TEST(SimSelfCheck, CornersStayOnTheTruthWhereTheWhiteIsClipped)
{
  // paper 0.88 of full scale (the default): gain 1.15 + 0.2 puts the white at 0.84-1.19 x 255 across the tag (as the
  // lab's tag 8), 1.3 + 0.3 at 0.88-1.41 x 255 (clipped over more than half of it), 1.15 + 0.1 at 0.91-1.11 x 255 (as
  // the lab's tag 2: its edges clipped by a few per cent of their step over much of their length; blur 0.7, within
  // 17 deg of the normal). Measured corner RMS 0.039, 0.082 and 0.041 px (the gradient centroid alone on the first
  // two: 0.191 and 0.306 px; the third with its edges clipped by under 5 % of their step left on the centroid: 0.078
  // px; an unclipped tag: 0.018 px, CornerPixelBiasIsZero): where most of an edge's bright side is clipped the fit
  // has only the lower part of the step to go by.
  for (const auto& [gain, gradient, blur, max_angle, bound] :
       std::vector<std::tuple<double, double, double, double, double>>{
           {1.15, 0.2, 0.5, 0.9, 0.06}, {1.3, 0.3, 0.5, 0.9, 0.09}, {1.15, 0.1, 0.7, 0.3, 0.05}})
  {
    std::string yaml = oneTagScene(2.0, blur);
    char illumination[128];
    std::snprintf(illumination, sizeof(illumination), "rpy: [0, 0, 0], illumination: {gain: %g, gradient: %g}}", gain,
                  gradient);
    yaml.replace(yaml.find("rpy: [0, 0, 0]}"), 15, illumination);
    const Scene scene = parse(yaml);
    Renderer renderer(scene);
    const auto views = randomViews(30, 0.7, 3.0, max_angle, 43);
    const CornerStats st = cornerErrors(renderer, scene, views, 1.0);
    std::printf(
        "clipped white (gain %.2f, gradient %.2f, blur %.1f, up to %.1f rad off the normal): corner error mean "
        "(%+.4f, %+.4f) px, rms %.3f px over %d corners, %d views missed\n",
        gain, gradient, blur, max_angle, st.mean().x(), st.mean().y(), st.rms(), st.n, st.missed);
    ASSERT_GE(st.n, 100);
    EXPECT_EQ(st.missed, 0);
    EXPECT_LT(std::abs(st.mean().x()), 0.05);
    EXPECT_LT(std::abs(st.mean().y()), 0.05);
    EXPECT_LT(st.rms(), bound);
    // the detections say that their edges read saturated pixels (Detection::saturation)
    EXPECT_GT(st.saturated, st.n / 4) << "corners with saturated edge profiles";
  }
}

// Pose error against distance with the lab camera and sensor noise: a few millimetres at 1 m, growing about with
// the square of the distance (a corner error of e pixels moves the depth by z^2 e / (f s)).
TEST(SimSelfCheck, PoseErrorGrowsWithDistance)
{
  const Scene scene = parse(oneTagScene(2.0, 0.5));
  Renderer renderer(scene);
  auto det = makeDetector(1.0);
  const std::vector<double> distances{1.0, 1.5, 2.0, 3.0, 4.0, 5.0};
  std::vector<double> rms_t, rms_r;
  for (std::size_t i = 0; i < distances.size(); ++i)
  {
    const double d = distances[i];
    const auto views = randomViews(16, d, d, 0.6, 7 + i, 0.2);
    double sum_t = 0.0, sum_r = 0.0, sum_corner = 0.0;
    int n = 0, corners = 0;
    for (std::size_t k = 0; k < views.size(); ++k)
    {
      const auto truth = tagViews(scene, renderer.camera(), views[k], 4.0);
      ASSERT_TRUE(truth[0].fully_visible);
      const cv::Mat img = renderer.render(views[k], 500 + 100 * i + k);
      // detect in a window around the tag (same detector, less time than the full frame)
      cv::Rect roi(cvFloor(truth[0].corners[0].x()), cvFloor(truth[0].corners[0].y()), 1, 1);
      for (int c = 1; c < 4; ++c)
      {
        roi |= cv::Rect(cvFloor(truth[0].corners[c].x()), cvFloor(truth[0].corners[c].y()), 1, 1);
      }
      roi.x -= 60;
      roi.y -= 60;
      roi.width += 120;
      roi.height += 120;
      const auto dets = det->detect(img, roi);
      const Detection* dd = findId(dets, 0);
      ASSERT_TRUE(dd) << "tag not detected at " << d << " m";
      const auto obs = estimateTagPose(*dd, 0.224, renderer.camera());
      ASSERT_TRUE(obs);
      sum_t += (obs->T_cam_tag.translation() - truth[0].T_cam_tag.translation()).squaredNorm();
      const double r = rotationDistance(obs->T_cam_tag, truth[0].T_cam_tag);
      sum_r += r * r;
      for (int c = 0; c < 4; ++c)
      {
        sum_corner += (dd->corners[c] - truth[0].corners[c]).squaredNorm();
        ++corners;
      }
      ++n;
    }
    rms_t.push_back(std::sqrt(sum_t / n));
    rms_r.push_back(std::sqrt(sum_r / n));
    std::printf(
        "distance %.1f m: tag %.0f px, position error rms %.2f mm, rotation error rms %.3f deg, corner rms "
        "%.3f px (%d views)\n",
        d, 523.9381 * 0.224 / d, 1e3 * rms_t.back(), rms_r.back() * 180 / M_PI, std::sqrt(sum_corner / corners), n);
  }
  // least-squares slope of log(error) against log(distance)
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  const double m = static_cast<double>(distances.size());
  for (std::size_t i = 0; i < distances.size(); ++i)
  {
    const double x = std::log(distances[i]), y = std::log(rms_t[i]);
    sx += x;
    sy += y;
    sxx += x * x;
    sxy += x * y;
  }
  const double slope = (m * sxy - sx * sy) / (m * sxx - sx * sx);
  std::printf("position error ~ distance^%.2f (physics: ~2 for a fixed corner noise)\n", slope);
  EXPECT_LT(rms_t.front(), 0.005);  // a few mm at 1 m
  EXPECT_GT(rms_t.back(), 2.0 * rms_t.front());
  EXPECT_GT(slope, 1.3);
  EXPECT_LT(slope, 3.0);
}

// A strongly distorted camera (plumb_bob, wide lens) with the tag near the image corners: the rendered tag lands
// where CameraModel::project puts it, and the pose from the undistorted corners is right.
TEST(SimSelfCheck, DistortedCameraPlumbBob)
{
  const Scene scene = parse(oneTagScene(1.0, 0.0, "plumb_bob", "[-0.2, 0.04, 0.0006, -0.0004, 0.0]"));
  Renderer renderer(scene);
  auto det = makeDetector(1.0);
  CornerStats st;
  double worst_t = 0.0;
  int n = 0;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  for (int k = 0; k < 24; ++k)
  {
    // the tag towards one of the corners of the image, where the distortion is strongest
    const double d = 1.0 + uni(rng);
    const Eigen::Vector2d pixel((k % 2 ? 0.85 : 0.15) * 1280 + 40 * (uni(rng) - 0.5),
                                ((k / 2) % 2 ? 0.8 : 0.2) * 720 + 40 * (uni(rng) - 0.5));
    const Eigen::Isometry3d T =
        viewPlacingTagAt(renderer.camera(), pixel, d, 0.5 * uni(rng), 2 * M_PI * uni(rng), 0.6 * (uni(rng) - 0.5));
    const auto truth = tagViews(scene, renderer.camera(), T, 4.0);
    if (!truth[0].fully_visible)
    {
      continue;
    }
    const Eigen::Vector2d c =
        0.25 * (truth[0].corners[0] + truth[0].corners[1] + truth[0].corners[2] + truth[0].corners[3]);
    const double r = std::hypot(c.x() - 640, c.y() - 360);
    const cv::Mat img = renderer.render(T, 900 + k);
    const Detection* dd = nullptr;
    const auto dets = det->detect(img, cv::Rect(), &renderer.camera());
    dd = findId(dets, 0);
    ASSERT_TRUE(dd) << "view " << k << " (tag centre at " << c.transpose() << ")";
    for (int q = 0; q < 4; ++q)
    {
      st.add(dd->corners[q] - truth[0].corners[q]);
    }
    const auto obs = estimateTagPose(*dd, 0.224, renderer.camera());
    ASSERT_TRUE(obs);
    const double et = (obs->T_cam_tag.translation() - truth[0].T_cam_tag.translation()).norm();
    worst_t = std::max(worst_t, et);
    ++n;
    EXPECT_LT(et, 0.01 * d) << "view " << k << " at " << r << " px from the centre";
  }
  std::printf(
      "distorted camera: %d views near the corners, corner error mean (%+.3f, %+.3f) px rms %.3f px, worst "
      "position error %.1f mm\n",
      n, st.mean().x(), st.mean().y(), st.rms(), 1e3 * worst_t);
  EXPECT_GE(n, 20);
  EXPECT_LT(std::abs(st.mean().x()), 0.1);
  EXPECT_LT(std::abs(st.mean().y()), 0.1);
  // Edges fitted as straight lines in the camera's undistorted plane (refine_corners with the camera): measured
  // 0.014 px; straight lines in pixels (libapriltag alone) give 0.64 px here, as distortion curves the edges.
  EXPECT_LT(st.rms(), 0.05);
  EXPECT_LT(worst_t, 0.002);
}

// An equidistant (fisheye) camera: same check, fewer views.
TEST(SimSelfCheck, DistortedCameraEquidistant)
{
  const Scene scene = parse(oneTagScene(1.0, 0.0, "equidistant", "[0.05, -0.02, 0.004, -0.001]"));
  Renderer renderer(scene);
  auto det = makeDetector(1.0);
  CornerStats st;
  int n = 0;
  for (int k = 0; k < 8; ++k)
  {
    const Eigen::Vector2d pixel((k % 2 ? 0.85 : 0.15) * 1280, ((k / 2) % 2 ? 0.8 : 0.2) * 720);
    const Eigen::Isometry3d T = viewPlacingTagAt(renderer.camera(), pixel, 1.2, 0.2 + 0.05 * k, 0.7 * k, 0.1 * k);
    const auto truth = tagViews(scene, renderer.camera(), T, 4.0);
    if (!truth[0].fully_visible)
    {
      continue;
    }
    const auto dets = det->detect(renderer.render(T, 950 + k), cv::Rect(), &renderer.camera());
    const Detection* dd = findId(dets, 0);
    ASSERT_TRUE(dd) << "view " << k;
    for (int q = 0; q < 4; ++q)
    {
      st.add(dd->corners[q] - truth[0].corners[q]);
    }
    const auto obs = estimateTagPose(*dd, 0.224, renderer.camera());
    ASSERT_TRUE(obs);
    EXPECT_LT((obs->T_cam_tag.translation() - truth[0].T_cam_tag.translation()).norm(), 0.012) << "view " << k;
    ++n;
  }
  std::printf("equidistant camera: %d views, corner error mean (%+.3f, %+.3f) px rms %.3f px\n", n, st.mean().x(),
              st.mean().y(), st.rms());
  EXPECT_GE(n, 6);
  EXPECT_LT(st.rms(), 0.06);  // measured 0.022 px (1.13 px with straight lines in pixels)
}

/// Noise-free check of the drawing itself: the centre of every bit cell of the printed tag, projected with
/// CameraModel::project (distortion included), lands on a pixel of that cell's grey level. Returns the number of cells
/// checked; counts wrong ones in *wrong.
int checkCells(Renderer& renderer, const Scene& scene, const Eigen::Isometry3d& T_scene_cam, int* wrong)
{
  const cv::Mat img = renderer.render(T_scene_cam, 1);
  const cv::Mat bitmap = tagBitmap(scene.family, 0);
  const double cell = scene.tag_size * familyTotalWidthRatio(scene.family) / bitmap.cols;
  const Eigen::Isometry3d T_cam_tag = invert(T_scene_cam) * scene.tags[0].T_scene_tag;
  const double white = scene.effects.exposure_gain * scene.effects.paper;
  const double black = scene.effects.exposure_gain * scene.effects.ink;
  int checked = 0;
  for (int r = 0; r < bitmap.rows; ++r)
  {
    for (int c = 0; c < bitmap.cols; ++c)
    {
      const Eigen::Vector3d p_tag((c + 0.5) * cell - 0.5 * bitmap.cols * cell,
                                  0.5 * bitmap.rows * cell - (r + 0.5) * cell, 0.0);
      const Eigen::Vector2d px = renderer.camera().project(T_cam_tag * p_tag);
      const int u = static_cast<int>(std::lround(px.x())), v = static_cast<int>(std::lround(px.y()));
      if (u < 0 || v < 0 || u >= img.cols || v >= img.rows)
      {
        continue;
      }
      const double expected = bitmap.at<uint8_t>(r, c) > 127 ? white : black;
      ++checked;
      if (std::abs(img.at<uint8_t>(v, u) - expected) > 2.0)
      {
        ++*wrong;
      }
    }
  }
  return checked;
}

// Distortion is exact: every bit cell is drawn where CameraModel::project puts it, for plumb_bob and equidistant
// cameras, with the tag near the image corners where the distortion is strongest.
TEST(SimSelfCheck, DistortionIsExactCellByCell)
{
  for (const auto& cam : std::vector<std::pair<std::string, std::string>>{
           {"plumb_bob", "[-0.2, 0.04, 0.0006, -0.0004, 0.0]"}, {"equidistant", "[0.05, -0.02, 0.004, -0.001]"}})
  {
    const Scene scene = parse(oneTagScene(0.0, 0.0, cam.first, cam.second));
    Renderer renderer(scene);
    EXPECT_EQ(renderer.invalidRays(), 0) << cam.first;
    int checked = 0, wrong = 0, views = 0;
    for (int k = 0; k < 8; ++k)
    {
      // tag ~140 px: cells ~14 px, so the nearest pixel to a cell centre lies inside the cell
      const Eigen::Vector2d pixel((k % 2 ? 0.82 : 0.18) * 1280, ((k / 2) % 2 ? 0.75 : 0.25) * 720);
      const Eigen::Isometry3d T = viewPlacingTagAt(renderer.camera(), pixel, 1.0, 0.08 * k, 0.9 * k, 0.1 * k);
      if (!tagViews(scene, renderer.camera(), T, 0.0)[0].fully_visible)
      {
        continue;
      }
      ++views;
      checked += checkCells(renderer, scene, T, &wrong);
    }
    std::printf("%s: %d cells in %d views near the image corners, %d drawn with the wrong grey\n", cam.first.c_str(),
                checked, views, wrong);
    EXPECT_GE(views, 6);
    EXPECT_EQ(wrong, 0) << cam.first;
  }
}

// Underwater image formation: the grey of a white and a black cell is J exp(-c d) + B (1 - exp(-c d)) with d the range
// to the cell, so the contrast decays with distance and both tend to the backscatter level.
TEST(SimSelfCheck, WaterAttenuationAndBackscatter)
{
  std::string yaml = oneTagScene(0.0, 0.0);
  yaml.replace(yaml.find("supersample: 32}"), 16, "supersample: 32, water: {attenuation: 0.3, backscatter: 80}}");
  const Scene scene = parse(yaml);
  Renderer renderer(scene);
  const cv::Mat bitmap = tagBitmap("tag36h11", 0);
  const double cell = 0.224 / 8.0;
  double last_contrast = 1e9;
  for (const double d : {1.0, 2.0, 4.0, 6.0})
  {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();
    T.translation() = Eigen::Vector3d(0, 0, d);
    const cv::Mat img = renderer.render(T, 3);
    double white = -1, black = -1;
    for (int r = 1; r < 9 && (white < 0 || black < 0); ++r)
    {
      for (int c = 1; c < 9; ++c)
      {
        const Eigen::Vector3d p_tag((c + 0.5) * cell - 5 * cell, 5 * cell - (r + 0.5) * cell, 0.0);
        const Eigen::Vector3d p_cam = invert(T) * p_tag;
        const Eigen::Vector2d px = renderer.camera().project(p_cam);
        const double t = std::exp(-0.3 * p_cam.norm());
        const bool is_white = bitmap.at<uint8_t>(r, c) > 127;
        const double J = 255.0 * (is_white ? scene.effects.paper : scene.effects.ink);
        const double expected = J * t + 80.0 * (1.0 - t);
        const double got =
            img.at<uint8_t>(static_cast<int>(std::lround(px.y())), static_cast<int>(std::lround(px.x())));
        EXPECT_NEAR(got, expected, 1.5) << "distance " << d << " cell " << r << "," << c;
        (is_white ? white : black) = got;
      }
    }
    ASSERT_GE(white, 0.0);
    ASSERT_GE(black, 0.0);
    const double contrast = white - black;
    std::printf("water c = 0.3/m, B = 80: at %.0f m white %.0f, black %.0f, contrast %.0f (exp(-c d) = %.3f)\n", d,
                white, black, contrast, std::exp(-0.3 * d));
    EXPECT_LT(contrast, last_contrast);
    last_contrast = contrast;
  }
}

namespace
{
/// Camera sliding sideways past the tag at `speed` m/s, 1 m in front of it.
class Slide : public Trajectory
{
public:
  explicit Slide(double speed) : speed_(speed) {}
  Eigen::Isometry3d cameraPose(double t) const override
  {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();
    T.translation() = Eigen::Vector3d(speed_ * (t - 1.0), 0, 1.0);
    return T;
  }
  double duration() const override
  {
    return 2.0;
  }

private:
  double speed_;
};

double maxHorizontalGradient(const cv::Mat& img)
{
  double best = 0.0;
  for (int v = 0; v < img.rows; ++v)
  {
    for (int u = 1; u < img.cols; ++u)
    {
      best = std::max(best, std::abs(static_cast<double>(img.at<uint8_t>(v, u)) - img.at<uint8_t>(v, u - 1)));
    }
  }
  return best;
}
}  // namespace

// Motion blur comes from the camera's motion during the exposure: a fast slide smears the vertical edges (the
// steepest horizontal step drops) and splits the exposure into sub-frames; a still camera gets one pose.
TEST(SimSelfCheck, MotionBlurFromCameraMotion)
{
  Scene scene = parse(oneTagScene(0.0, 0.0));
  Renderer renderer(scene);
  const Slide still(0.0), fast(1.0);  // 1 m/s at 1 m over 8 ms: ~4 px of smear
  const auto p_still = exposurePoses(still, 1.0, 0.008, renderer.camera(), true);
  const auto p_fast = exposurePoses(fast, 1.0, 0.008, renderer.camera(), true);
  EXPECT_EQ(p_still.size(), 1u);
  EXPECT_GE(p_fast.size(), 2u);  // motion measured at a 1.5 m reference depth: 2.8 px
  EXPECT_EQ(exposurePoses(fast, 1.0, 0.008, renderer.camera(), false).size(), 1u);
  const double g_still = maxHorizontalGradient(renderer.render(p_still, 1));
  const double g_fast = maxHorizontalGradient(renderer.render(p_fast, 1));
  std::printf("steepest horizontal step: still %.0f, sliding at 1 m/s %.0f grey levels (%zu sub-frames)\n", g_still,
              g_fast, p_fast.size());
  EXPECT_LT(g_fast, 0.6 * g_still);
}

// Same scene, poses and seed give the same image; another seed changes only the noise.
TEST(SimSelfCheck, Deterministic)
{
  const Scene scene = parse(oneTagScene(2.0, 0.5));
  Renderer a(scene), b(scene);
  const Eigen::Isometry3d T = viewFrom(1.3, 0.4, 0.3, 0.2);
  const cv::Mat ia = a.render(T, 17), ib = b.render(T, 17), ic = a.render(T, 18);
  EXPECT_EQ(cv::norm(ia, ib, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(ia, ic, cv::NORM_INF), 0.0);
  EXPECT_LT(std::abs(cv::mean(ia)[0] - cv::mean(ic)[0]), 0.1);
}

// The bundled lab is the paper's: ten tag36h11 tags of 0.224 m, ZED 2i intrinsics, the room's size, tags on the walls
// and the floor facing into the room, consecutive distances as Table 3's measured column.
TEST(SimSelfCheck, LabSceneMatchesThePaper)
{
  Scene scene;
  std::string error;
  ASSERT_TRUE(loadScene(resolveScenePath("lab"), &scene, &error)) << error;
  EXPECT_EQ(scene.family, "tag36h11");
  EXPECT_EQ(scene.width, 1280);
  EXPECT_EQ(scene.height, 720);
  EXPECT_DOUBLE_EQ(scene.fx, 523.9381);
  EXPECT_DOUBLE_EQ(scene.fy, 523.9381);
  EXPECT_DOUBLE_EQ(scene.cx, 643.8251);
  EXPECT_DOUBLE_EQ(scene.cy, 340.0925);
  EXPECT_DOUBLE_EQ(scene.fps, 60.0);
  ASSERT_EQ(scene.tags.size(), 10u);
  const double table3[10] = {2.82, 3.73, 2.62, 3.40, 2.60, 3.56, 2.43, 1.91, 1.29, 1.97};
  const Eigen::Vector3d room(5.79, 8.67, 2.30);
  for (int i = 0; i < 10; ++i)
  {
    const SceneTag* t = scene.tag(i);
    ASSERT_TRUE(t);
    EXPECT_DOUBLE_EQ(t->size, 0.224);
    const SceneTag* u = scene.tag((i + 1) % 10);
    const double dist = (u->T_scene_tag.translation() - t->T_scene_tag.translation()).norm();
    std::printf("tags %d-%d: %.3f m (Table 3: %.2f m)\n", i, (i + 1) % 10, dist, table3[i]);
    EXPECT_NEAR(dist, table3[i], 0.01);
    const Eigen::Vector3d p = t->T_scene_tag.translation();
    const double to_surface = std::min({p.x(), room.x() - p.x(), p.y(), room.y() - p.y(), p.z()});
    EXPECT_LT(to_surface, 0.01) << "tag " << i << " is not on a wall or the floor";
    EXPECT_GT(t->T_scene_tag.linear().col(2).dot(0.5 * room - p), 0.0) << "tag " << i << " faces the wall";
  }
  const Eigen::Isometry3d T_base_cam_launch = fromXyzYawPitchRoll(0, 0, 0, -1.5708, 0, -1.5708);
  EXPECT_LT((scene.T_base_cam.matrix() - T_base_cam_launch.matrix()).norm(), 1e-12);
  // the truth map is in the reference tag's frame
  const TagMap map = scene.truthMap();
  EXPECT_EQ(map.reference_tag, 0);
  EXPECT_EQ(map.world_frame, "map");
  EXPECT_LT((map.tags.at(0).T_world_tag.matrix() - Eigen::Matrix4d::Identity()).norm(), 1e-15);
  for (int i = 0; i < 10; ++i)
  {
    const Eigen::Isometry3d expected = invert(scene.tag(0)->T_scene_tag) * scene.tag(i)->T_scene_tag;
    EXPECT_LT((map.tags.at(i).T_world_tag.matrix() - expected.matrix()).norm(), 1e-12);
  }
}

// The lab registration sequence fits the tests' budget: under 30 s, >= 20 settled frames per dwell at the fixture
// rate, pair -1/-1 while moving, dwell_remaining counting down, the closing pair 9-0 last.
TEST(SimSelfCheck, LabRegistrationTimeline)
{
  Scene scene;
  std::string error;
  ASSERT_TRUE(loadScene(resolveScenePath("lab"), &scene, &error)) << error;
  auto reg = RegistrationSequence::create(scene, &error);
  ASSERT_TRUE(reg) << error;
  EXPECT_LT(reg->duration(), 30.0);
  ASSERT_EQ(reg->viewpoints().size(), 10u);
  EXPECT_EQ(reg->viewpoints().back().parent, 9);
  EXPECT_EQ(reg->viewpoints().back().child, 0);
  const double fps = scene.registration_fps;
  std::vector<int> settled(10, 0);
  int moving = 0, blurred = 0;
  double last_remaining = 1e9;
  int last_pair = -2;
  for (int k = 0; k / fps <= reg->duration(); ++k)
  {
    const double t = k / fps;
    const PairState s = reg->pairAt(t);
    if (s.parent < 0)
    {
      EXPECT_EQ(s.child, -1);
      EXPECT_FALSE(s.settled);
      EXPECT_EQ(s.dwell_remaining, 0.0);
      ++moving;
      blurred += exposurePoses(*reg, t, scene.exposure, scene.camera(), true).size() > 1 ? 1 : 0;
      last_pair = -2;
      continue;
    }
    EXPECT_TRUE(s.settled);
    for (std::size_t i = 0; i < 10; ++i)
    {
      if (reg->viewpoints()[i].parent == s.parent && reg->viewpoints()[i].child == s.child)
      {
        settled[i]++;
      }
    }
    if (last_pair == s.parent)
    {
      EXPECT_LT(s.dwell_remaining, last_remaining);
    }
    last_pair = s.parent;
    last_remaining = s.dwell_remaining;
    // while dwelling, the hand-held jitter moves the image by less than the motion-blur threshold
    EXPECT_EQ(exposurePoses(*reg, t, scene.exposure, scene.camera(), true).size(), 1u) << "t = " << t;
  }
  for (int i = 0; i < 10; ++i)
  {
    EXPECT_GE(settled[i], 20) << "pair " << i;
  }
  EXPECT_GT(moving, 20);
  EXPECT_GT(blurred, moving / 2);  // moves are motion-blurred
}

// Along the lab localisation path, detections (decimate 2) agree with the truth: no tag detected that the truth
// says is not fully visible, every visible tag of >= 45 px found, some frames without tags and some with one.
TEST(SimSelfCheck, LabLocalisationDetectionsMatchTruth)
{
  Scene scene;
  std::string error;
  ASSERT_TRUE(loadScene(resolveScenePath("lab"), &scene, &error)) << error;
  auto path = LocalisationPath::create(scene, &error);
  ASSERT_TRUE(path) << error;
  Renderer renderer(scene);
  auto det = makeDetector(2.0);
  int frames_none = 0, frames_one = 0, frames_many = 0, large = 0, large_found = 0;
  for (double t = 0.25; t < path->duration(); t += 1.0)
  {
    const auto poses = exposurePoses(*path, t, scene.exposure, renderer.camera(), true);
    const auto views = tagViews(scene, renderer.camera(), path->cameraPose(t));
    const auto dets = det->detect(renderer.render(poses, static_cast<std::uint64_t>(t * 100)));
    int visible = 0;
    for (const auto& v : views)
    {
      visible += v.fully_visible ? 1 : 0;
      if (v.fully_visible && v.size_px >= 45)
      {
        ++large;
        large_found += findId(dets, v.id) ? 1 : 0;
      }
    }
    for (const auto& d : dets)
    {
      bool ok = false;
      for (const auto& v : views)
      {
        ok = ok || (v.id == d.id && v.facing);
      }
      EXPECT_TRUE(ok) << "t = " << t << ": tag " << d.id << " detected but not in view";
    }
    (visible == 0 ? frames_none : (visible == 1 ? frames_one : frames_many))++;
  }
  std::printf(
      "localisation path: %d sampled frames with no tag, %d with one, %d with several; %d of %d visible "
      "tags of >= 45 px detected\n",
      frames_none, frames_one, frames_many, large_found, large);
  EXPECT_GE(frames_none, 1);
  EXPECT_GE(frames_one, 5);
  EXPECT_GE(frames_many, 5);
  EXPECT_EQ(large_found, large);
}

// Scene files are checked key by key with the file and the key in the message.
TEST(SimSelfCheck, SceneErrorsNameTheKey)
{
  Scene s;
  std::string error;
  std::string yaml = oneTagScene(0, 0);
  std::string bad = yaml;
  bad.replace(bad.find("tag_size: 0.224"), 15, "tag_size: -1");
  EXPECT_FALSE(sceneFromYaml(bad, "bad.yaml", &s, &error));
  EXPECT_NE(error.find("bad.yaml: tag_size"), std::string::npos) << error;
  std::string dup = yaml;
  dup.replace(dup.find("surfaces:"), 0, "  - {id: 0, position: [1, 0, 0], rpy: [0, 0, 0]}\n");
  EXPECT_FALSE(sceneFromYaml(dup, "dup.yaml", &s, &error));
  EXPECT_NE(error.find("duplicate id 0"), std::string::npos) << error;
  std::string nocam = yaml;
  nocam.replace(nocam.find("fx: 523.9381"), 12, "fx: 0");
  EXPECT_FALSE(sceneFromYaml(nocam, "cam.yaml", &s, &error));
  EXPECT_NE(error.find("camera.fx"), std::string::npos) << error;
  EXPECT_FALSE(loadScene("/nonexistent/scene.yaml", &s, &error));
  EXPECT_NE(error.find("/nonexistent/scene.yaml"), std::string::npos);
}

}  // namespace sim
}  // namespace tagloc

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
