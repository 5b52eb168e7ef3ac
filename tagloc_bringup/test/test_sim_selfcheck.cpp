/**
 * Self-check of the synthetic camera against the core library: render known tag poses, detect them with
 * tagloc::Detector, estimate their poses with estimateTagPose, and compare with the truth. These tests pin the frame
 * conventions (INTERFACE.md's tag frame, REP-103 optical camera, OpenCV pixel centres) for every other component.
 */
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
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
[[maybe_unused]] Eigen::Isometry3d viewFrom(double distance, double angle, double azimuth, double roll,
                                            const Eigen::Vector3d& aim = Eigen::Vector3d::Zero())
{
  const Eigen::Vector3d p = distance * Eigen::Vector3d(std::sin(angle) * std::cos(azimuth),
                                                       std::sin(angle) * std::sin(azimuth), std::cos(angle));
  Eigen::Isometry3d T = lookAt(p, aim, Eigen::Vector3d::UnitY());
  T.linear() = T.linear() * Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return T;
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

// The tag frame of INTERFACE.md seen frontally: x right, y up, z out of the face toward the camera. Seen from +z with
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

// Every lab pair's registration viewpoint shows both tags; the detector finds them and the relative pose
// T_parent_child from one frame agrees with the truth.
TEST(SimSelfCheck, LabRegistrationViewsShowBothTags)
{
  Scene scene;
  std::string error;
  ASSERT_TRUE(loadScene(resolveScenePath("lab"), &scene, &error)) << error;
  auto reg = RegistrationSequence::create(scene, &error);
  ASSERT_TRUE(reg) << error;
  ASSERT_EQ(reg->viewpoints().size(), 10u);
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
    ASSERT_TRUE(a && b) << "pair " << vp.parent << "-" << vp.child << ": " << dets.size() << " detections";
    const auto oa = estimateTagPose(*a, scene.tag_size, renderer.camera());
    const auto ob = estimateTagPose(*b, scene.tag_size, renderer.camera());
    ASSERT_TRUE(oa && ob);
    const Eigen::Isometry3d measured = invert(oa->T_cam_tag) * ob->T_cam_tag;
    const Eigen::Isometry3d truth = invert(scene.tag(vp.parent)->T_scene_tag) * scene.tag(vp.child)->T_scene_tag;
    const double terr = (measured.translation() - truth.translation()).norm();
    const double rerr = rotationDistance(measured, truth);
    std::printf("pair %d-%d: |t| truth %.3f m, single-frame error %.1f mm, %.2f deg\n", vp.parent, vp.child,
                truth.translation().norm(), 1e3 * terr, rerr * 180 / M_PI);
    EXPECT_LT(terr, 0.05);
    EXPECT_LT(rerr, 0.05);
  }
}

}  // namespace sim
}  // namespace tagloc

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
