#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <random>

#include "tagloc_localisation/camera_model.h"

using tagloc::CameraModel;

namespace
{
const std::vector<double> kK{523.9381, 0, 643.8251, 0, 523.9381, 340.0925, 0, 0, 1};

CameraModel make(const std::string& model, const std::vector<double>& D)
{
  std::string error;
  auto cam = CameraModel::create(1280, 720, kK, model, D, &error);
  EXPECT_TRUE(cam.has_value()) << error;
  return *cam;
}

std::vector<cv::Point2d> opencvProject(const CameraModel& cam, const std::vector<cv::Point3d>& pts)
{
  const cv::Matx33d K(cam.fx(), 0, cam.cx(), 0, cam.fy(), cam.cy(), 0, 0, 1);
  std::vector<cv::Point2d> out;
  if (cam.model() == tagloc::DistortionModel::kEquidistant)
  {
    std::vector<cv::Point3d> p = pts;
    cv::fisheye::projectPoints(p, out, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, cam.distortion());
  }
  else
  {
    cv::projectPoints(pts, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, cam.distortion(), out);
  }
  return out;
}

std::vector<cv::Point3d> randomPoints(std::mt19937& rng, int n)
{
  std::uniform_real_distribution<double> x(-1.1, 1.1), y(-0.6, 0.6), z(0.5, 5.0);
  std::vector<cv::Point3d> pts;
  for (int i = 0; i < n; ++i)
  {
    const double zz = z(rng);
    pts.emplace_back(x(rng) * zz, y(rng) * zz, zz);
  }
  return pts;
}
}  // namespace

TEST(CameraModel, RejectsUncalibratedK)
{
  std::string error;
  EXPECT_FALSE(CameraModel::create(1280, 720, std::vector<double>(9, 0.0), "plumb_bob", {}, &error));
  EXPECT_NE(error.find("not calibrated"), std::string::npos) << error;
}

TEST(CameraModel, RejectsMalformedInput)
{
  std::string error;
  EXPECT_FALSE(CameraModel::create(1280, 720, {1, 2, 3}, "plumb_bob", {}, &error));
  EXPECT_NE(error.find("9"), std::string::npos) << error;
  EXPECT_FALSE(CameraModel::create(1280, 720, kK, "plumb_bob", {0.1, 0.2, 0.3}, &error));
  EXPECT_NE(error.find("plumb_bob"), std::string::npos) << error;
  EXPECT_FALSE(CameraModel::create(1280, 720, kK, "equidistant", {0.1, 0.2, 0.3, 0.4, 0.5}, &error));
  EXPECT_NE(error.find("equidistant"), std::string::npos) << error;
  EXPECT_FALSE(CameraModel::create(1280, 720, kK, "kannala_brandt8", {0.1, 0.2, 0.3, 0.4}, &error));
  EXPECT_NE(error.find("kannala_brandt8"), std::string::npos) << error;
  EXPECT_FALSE(CameraModel::create(0, 720, kK, "plumb_bob", {}, &error));
  std::vector<double> nan_k = kK;
  nan_k[2] = std::nan("");
  EXPECT_FALSE(CameraModel::create(1280, 720, nan_k, "plumb_bob", {}, &error));
}

TEST(CameraModel, ZeroDistortionIsPinhole)
{
  const CameraModel cam = make("plumb_bob", {0, 0, 0, 0, 0});
  EXPECT_EQ(cam.model(), tagloc::DistortionModel::kNone);
  const Eigen::Vector2d px = cam.project(Eigen::Vector3d(1.0, -0.5, 2.0));
  EXPECT_NEAR(px.x(), 643.8251 + 523.9381 * 0.5, 1e-9);
  EXPECT_NEAR(px.y(), 340.0925 - 523.9381 * 0.25, 1e-9);
}

class DistortionTest : public ::testing::TestWithParam<std::pair<std::string, std::vector<double>>>
{
};

TEST_P(DistortionTest, ProjectionMatchesOpenCV)
{
  const CameraModel cam = make(GetParam().first, GetParam().second);
  std::mt19937 rng(11);
  const auto pts = randomPoints(rng, 200);
  const auto ref = opencvProject(cam, pts);
  for (std::size_t i = 0; i < pts.size(); ++i)
  {
    const Eigen::Vector2d px = cam.project(Eigen::Vector3d(pts[i].x, pts[i].y, pts[i].z));
    EXPECT_NEAR(px.x(), ref[i].x, 1e-7);
    EXPECT_NEAR(px.y(), ref[i].y, 1e-7);
  }
}

TEST_P(DistortionTest, UndistortInvertsDistort)
{
  const CameraModel cam = make(GetParam().first, GetParam().second);
  std::mt19937 rng(12);
  const auto pts = randomPoints(rng, 500);
  for (const auto& p : pts)
  {
    const Eigen::Vector2d xy(p.x / p.z, p.y / p.z);
    const Eigen::Vector2d px = cam.distortNormalised(xy);
    const Eigen::Vector2d back = cam.undistortToNormalised(px);
    EXPECT_LT((back - xy).norm() * cam.fx(), 1e-8) << "pixel " << px.transpose();
    // And the ideal pixel is K * xy.
    const Eigen::Vector2d ideal = cam.undistortPixel(px);
    EXPECT_NEAR(ideal.x(), cam.fx() * xy.x() + cam.cx(), 1e-7);
    EXPECT_NEAR(ideal.y(), cam.fy() * xy.y() + cam.cy(), 1e-7);
  }
}

INSTANTIATE_TEST_SUITE_P(
    Models, DistortionTest,
    ::testing::Values(std::make_pair(std::string("plumb_bob"),
                                     std::vector<double>{-0.28, 0.09, 0.001, -0.0015, -0.012}),
                      std::make_pair(std::string("rational_polynomial"),
                                     std::vector<double>{0.3, -0.1, 0.0005, 0.001, 0.02, 0.6, -0.05, 0.04}),
                      std::make_pair(std::string("equidistant"), std::vector<double>{-0.02, 0.01, -0.004, 0.0007})));
