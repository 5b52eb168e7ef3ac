#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <random>

#include "tagloc_localisation/numeric.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"
#include "test_poses.h"

using tagloc::CameraModel;

namespace
{
using tagloc_test::facing;

CameraModel zed()
{
  return CameraModel::pinhole(1280, 720, 523.9381, 523.9381, 643.8251, 340.0925);
}

CameraModel distorted()
{
  std::string error;
  return *CameraModel::create(1280, 720, {600, 0, 640, 0, 600, 360, 0, 0, 1}, "plumb_bob",
                              {-0.25, 0.07, 0.0008, -0.0012, -0.008}, &error);
}

tagloc::Detection project(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& cam)
{
  tagloc::Detection d;
  d.id = 3;
  const auto corners = tagloc::tagCornersInTagFrame(size);
  for (int k = 0; k < 4; ++k)
  {
    d.corners[k] = cam.project(T_cam_tag * corners[k]);
  }
  d.center = cam.project(T_cam_tag.translation());
  return d;
}

}  // namespace

TEST(TagPose, FrontalTagCornersAreWhereTheFrameSays)
{
  // A frontal upright tag 1 m ahead: corner 0 (-s/2, -s/2) is bottom-left in the image (smaller u, larger v),
  // corner 2 (s/2, s/2) top-right.
  const CameraModel cam = zed();
  const tagloc::Detection d = project(facing(0, 0, 1, 0, 0), 0.224, cam);
  EXPECT_LT(d.corners[0].x(), cam.cx());
  EXPECT_GT(d.corners[0].y(), cam.cy());
  EXPECT_GT(d.corners[2].x(), cam.cx());
  EXPECT_LT(d.corners[2].y(), cam.cy());
  EXPECT_NEAR(d.corners[1].x() - d.corners[0].x(), 523.9381 * 0.224, 1e-9);
}

TEST(TagPose, RecoversExactPoseFromExactCorners)
{
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> xy(-0.6, 0.6), z(0.6, 4.0), tilt(-0.9, 0.9);
  for (const CameraModel& cam : {zed(), distorted()})
  {
    for (int i = 0; i < 100; ++i)
    {
      const double zz = z(rng);
      const Eigen::Isometry3d truth = facing(xy(rng) * zz, xy(rng) * zz * 0.5, zz, tilt(rng), tilt(rng));
      auto obs = tagloc::estimateTagPose(project(truth, 0.224, cam), 0.224, cam);
      ASSERT_TRUE(obs.has_value());
      EXPECT_LT((obs->T_cam_tag.translation() - truth.translation()).norm(), 1e-6);
      EXPECT_LT(tagloc::rotationDistance(obs->T_cam_tag, truth), 1e-6);
      EXPECT_LT(obs->reprojection_error, 1e-5);
      EXPECT_NEAR(obs->distance, truth.translation().norm(), 1e-6);
      EXPECT_NEAR(obs->viewing_angle, tagloc::viewingAngle(truth), 1e-6);
    }
  }
}

TEST(TagPose, FrontalPoseIsTheInterfaceFrame)
{
  const CameraModel cam = zed();
  auto obs = tagloc::estimateTagPose(project(facing(0.1, -0.05, 1.5, 0.3, 0.0), 0.224, cam), 0.224, cam);
  ASSERT_TRUE(obs.has_value());
  // Tag z points back toward the camera (negative camera z), tag x along image right.
  EXPECT_LT(obs->T_cam_tag.linear().col(2).z(), -0.9);
  EXPECT_GT(obs->T_cam_tag.linear().col(0).x(), 0.9);
  EXPECT_NEAR(obs->viewing_angle, tagloc::viewingAngle(facing(0.1, -0.05, 1.5, 0.3, 0.0)), 1e-6);
}

TEST(TagPose, ViewingAngleIsZeroForAFrontalTagOnAxis)
{
  EXPECT_NEAR(tagloc::viewingAngle(facing(0, 0, 2, 0, 0)), 0.0, 1e-12);
  EXPECT_NEAR(tagloc::viewingAngle(facing(0, 0, 2, 0.5, 0)), 0.5, 1e-12);
}

TEST(TagPose, ObliqueViewIsUnambiguousAndTheAlternativeIsTheFlip)
{
  const CameraModel cam = zed();
  const Eigen::Isometry3d truth = facing(0.2, 0.1, 1.2, 0.6, 0.2);
  auto obs = tagloc::estimateTagPose(project(truth, 0.224, cam), 0.224, cam);
  ASSERT_TRUE(obs.has_value());
  EXPECT_LT(obs->ambiguity_ratio, 0.05);
  EXPECT_GT(obs->reprojection_error_alt, 1.0);
  // The alternative solution is the mirrored tilt: a large rotation away from the truth.
  EXPECT_GT(tagloc::rotationDistance(obs->T_cam_tag_alt, truth), 0.5);
}

TEST(TagPose, NoisyCornersGiveSmallErrorsThatGrowWithDistance)
{
  const CameraModel cam = zed();
  std::mt19937 rng(22);
  std::normal_distribution<double> noise(0.0, 0.2);
  double previous = 0.0;
  for (double z : {1.0, 2.0, 4.0})
  {
    double sum = 0.0;
    const int n = 200;
    for (int i = 0; i < n; ++i)
    {
      const Eigen::Isometry3d truth = facing(0.1, 0.0, z, 0.5, 0.2);
      tagloc::Detection d = project(truth, 0.224, cam);
      for (auto& c : d.corners)
      {
        c += Eigen::Vector2d(noise(rng), noise(rng));
      }
      auto obs = tagloc::estimateTagPose(d, 0.224, cam);
      ASSERT_TRUE(obs.has_value());
      sum += (obs->T_cam_tag.translation() - truth.translation()).squaredNorm();
    }
    const double rms = std::sqrt(sum / n);
    EXPECT_LT(rms, 0.004 * z * z) << "z " << z;  // 0.2 px noise: millimetres at 1 m, ~z^2 growth
    EXPECT_GT(rms, previous);
    previous = rms;
  }
}

TEST(TagPose, BothSolutionsAreTheLeastSquaresOfTheNormalisedCorners)
{
  // The refinement's objective: the squared distances of the undistorted corners (normalised image plane) to the
  // pose's projections. Against OpenCV's solvePnPRefineLM run to convergence from the same IPPE solutions, on seeded
  // views (0.3-4.8 m, 0-75 deg off the tag's normal, corner noise 0.05-0.55 px, the distorted camera): the best
  // solution reaches the same least squares (cost within 1e-5 of each other) at the same pose (0.2 mm, 0.1 deg: the
  // far frontal views' valley is that flat).
  const CameraModel cam = distorted();
  const double size = 0.224, h = 0.5 * size;
  const auto corners = tagloc::tagCornersInTagFrame(size);
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const std::vector<cv::Point3d> object{{-h, h, 0}, {h, h, 0}, {h, -h, 0}, {-h, -h, 0}};  // corners 3, 2, 1, 0
  int views = 0;
  for (int i = 0; i < 2000; ++i)
  {
    const double z = 0.3 + 4.5 * std::abs(u(rng)), angle = 1.3 * std::abs(u(rng));
    Eigen::Isometry3d truth = facing(0.35 * z * u(rng), 0.2 * z * u(rng), z, 0.0, 0.0);
    truth.linear() =
        truth.linear() * Eigen::AngleAxisd(angle, Eigen::Vector3d(u(rng), u(rng), 0.0).normalized()).toRotationMatrix();
    std::normal_distribution<double> noise(0.0, 0.05 + 0.5 * std::abs(u(rng)));
    tagloc::Detection d = project(truth, size, cam);
    // views more than 75 deg off the tag's normal, or with a corner out of the image, are not views
    bool inside = tagloc::viewingAngle(truth) < 75.0 * M_PI / 180.0;
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector3d p = truth * corners[k];
      inside = inside && p.z() > 0.1 && std::abs(p.x() / p.z()) < 0.8 && std::abs(p.y() / p.z()) < 0.5 &&
               d.corners[k].x() > 0.0 && d.corners[k].x() < cam.width() - 1.0 && d.corners[k].y() > 0.0 &&
               d.corners[k].y() < cam.height() - 1.0;
    }
    if (!inside)
    {
      continue;
    }
    for (auto& c : d.corners)
    {
      c += Eigen::Vector2d(noise(rng), noise(rng));
    }
    const auto obs = tagloc::estimateTagPose(d, size, cam);
    ASSERT_TRUE(obs) << "view " << i << " z " << z << " angle " << angle << " t " << truth.translation().transpose()
                     << " normal " << truth.linear().col(2).transpose();
    std::array<Eigen::Vector2d, 4> n;
    std::vector<cv::Point2d> image;
    for (int k = 0; k < 4; ++k)
    {
      n[k] = cam.undistortToNormalised(d.corners[k]);
    }
    for (int k : {3, 2, 1, 0})
    {
      image.emplace_back(n[k].x(), n[k].y());
    }
    const auto cost = [&](const Eigen::Isometry3d& T)
    {
      double sum = 0.0;
      for (int k = 0; k < 4; ++k)
      {
        const Eigen::Vector3d p = T * corners[k];
        sum += (n[k] - p.head<2>() / p.z()).squaredNorm();
      }
      return sum;
    };
    // OpenCV's refinement of both IPPE solutions, to convergence; the better by the pixel reprojection error
    std::vector<cv::Mat> rvecs, tvecs;
    const int m = cv::solvePnPGeneric(object, image, cv::Matx33d::eye(), cv::noArray(), rvecs, tvecs, false,
                                      cv::SOLVEPNP_IPPE_SQUARE);
    double best_err = std::numeric_limits<double>::infinity();
    Eigen::Isometry3d reference = Eigen::Isometry3d::Identity();
    for (int b = 0; b < m; ++b)
    {
      cv::Mat rvec = rvecs[b].clone(), tvec = tvecs[b].clone();
      cv::solvePnPRefineLM(object, image, cv::Matx33d::eye(), cv::noArray(), rvec, tvec,
                           cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-15));
      // the rotation vector read independently of tag_pose.cpp's conversion
      const Eigen::Vector3d w(rvec.at<double>(0), rvec.at<double>(1), rvec.at<double>(2));
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      if (w.norm() > 0.0)
      {
        T.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
      }
      T.translation() = Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
      const double err = tagloc::reprojectionError(T, size, cam, d.corners);
      if (T.translation().z() > 0.0 && err < best_err)
      {
        best_err = err;
        reference = T;
      }
    }
    ASSERT_TRUE(std::isfinite(best_err)) << "view " << i;
    ++views;
    const double c_best = cost(obs->T_cam_tag), c_reference = cost(reference);
    EXPECT_LE(std::abs(c_best - c_reference), 1e-5 * std::max(c_best, c_reference) + 1e-20)
        << "view " << i << ": cost " << c_best << " against OpenCV's " << c_reference;
    EXPECT_LT((obs->T_cam_tag.translation() - reference.translation()).norm(), 2e-4) << "view " << i;
    EXPECT_LT(tagloc::rotationDistance(obs->T_cam_tag, reference), 0.1 * M_PI / 180.0) << "view " << i;
  }
  EXPECT_GT(views, 1500);
}

TEST(TagPose, RejectsDegenerateInput)
{
  const CameraModel cam = zed();
  tagloc::Detection d = project(facing(0, 0, 1, 0, 0), 0.224, cam);
  EXPECT_FALSE(tagloc::estimateTagPose(d, 0.0, cam).has_value());
  for (auto& c : d.corners)
  {
    c = Eigen::Vector2d(100, 100);
  }
  EXPECT_FALSE(tagloc::estimateTagPose(d, 0.224, cam).has_value());
}

TEST(TagPose, CornerJacobianIsTheDerivativeOfTheProjectedCorners)
{
  // Against central differences of the corners projected through the distortion, at the projected corners; with
  // the corners themselves as the linearisation point the same (they are where the projection puts them).
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-0.4, 0.4);
  for (const CameraModel& cam : {zed(), distorted()})
  {
    for (int trial = 0; trial < 10; ++trial)
    {
      const double x = u(rng), y = u(rng), z = 1.0 + 2.0 * std::abs(u(rng)), tx = u(rng), ty = u(rng);
      const Eigen::Isometry3d T = facing(x, y, z, tx, ty);
      const auto corners = tagloc::tagCornersInTagFrame(0.2);
      const auto pixels = [&](const tagloc::Vector6d& d)
      {
        Eigen::Matrix<double, 8, 1> p;
        for (int k = 0; k < 4; ++k)
        {
          p.segment<2>(2 * k) = cam.project(T * tagloc::fromVector(d) * corners[k]);
        }
        return p;
      };
      const Eigen::Matrix<double, 8, 6> numeric =
          tagloc::centralDifference<8, 6>(pixels, tagloc::Vector6d::Zero(), 1e-6);
      const auto J = tagloc::tagCornerJacobian(T, 0.2, cam);
      ASSERT_TRUE(J);
      EXPECT_LT((*J - numeric).cwiseAbs().maxCoeff(), 1e-4 * numeric.cwiseAbs().maxCoeff()) << "trial " << trial;
      const auto at = project(T, 0.2, cam).corners;
      const auto J_at = tagloc::tagCornerJacobian(T, 0.2, cam, &at);
      ASSERT_TRUE(J_at);
      EXPECT_LT((*J_at - *J).cwiseAbs().maxCoeff(), 1e-4 * numeric.cwiseAbs().maxCoeff()) << "trial " << trial;
      // Information with isotropic noise sigma is J^T J / sigma^2.
      std::array<Eigen::Matrix2d, 4> C;
      C.fill(0.09 * Eigen::Matrix2d::Identity());
      const auto I = tagloc::tagPoseInformation(T, 0.2, cam, C);
      ASSERT_TRUE(I);
      EXPECT_LT((*I - J->transpose() * *J / 0.09).cwiseAbs().maxCoeff(), 1e-9 * I->cwiseAbs().maxCoeff());
    }
  }
  // A tag behind the camera has none.
  Eigen::Isometry3d behind = Eigen::Isometry3d::Identity();
  behind.translation().z() = -1.0;
  EXPECT_FALSE(tagloc::tagCornerJacobian(behind, 0.2, zed()));
}

// The pose NEES that corner errors imply: seeded errors drawn from the corners' own covariances (anisotropic, one per
// corner) give a mean of 6 over 3000 draws (the chi-square of the pose's 6 dof, standard error 0.06), the same errors
// under covariances twice as wide in sigma 6 / 4, and errors along the pose's own directions (J d) the NEES of d
// under the information.
TEST(TagPose, ImpliedPoseNeesIsChiSquareWithSixDof)
{
  const CameraModel cam = zed();
  std::mt19937 rng(8080);
  std::normal_distribution<double> n01(0.0, 1.0);
  const Eigen::Isometry3d T = facing(0.2, -0.1, 2.0, 0.5, 0.3);
  std::array<Eigen::Matrix2d, 4> C, wide;
  for (int k = 0; k < 4; ++k)
  {
    Eigen::Matrix2d A;
    A << 0.05 + 0.02 * k, 0.01, -0.02, 0.03;
    C[k] = A * A.transpose();
    wide[k] = 4.0 * C[k];
  }
  double sum = 0.0, sum_wide = 0.0;
  constexpr int kDraws = 3000;
  for (int i = 0; i < kDraws; ++i)
  {
    std::array<Eigen::Vector2d, 4> e;
    for (int k = 0; k < 4; ++k)
    {
      e[k] = C[k].llt().matrixL() * Eigen::Vector2d(n01(rng), n01(rng));
    }
    const auto q = tagloc::impliedPoseNees(T, 0.2, cam, C, e);
    const auto q_wide = tagloc::impliedPoseNees(T, 0.2, cam, wide, e);
    ASSERT_TRUE(q && q_wide);
    sum += *q;
    sum_wide += *q_wide;
  }
  EXPECT_NEAR(sum / kDraws, 6.0, 0.3);
  EXPECT_NEAR(sum_wide / kDraws, 1.5, 0.075);
  const auto J = tagloc::tagCornerJacobian(T, 0.2, cam);
  const auto I = tagloc::tagPoseInformation(T, 0.2, cam, C);
  ASSERT_TRUE(J && I);
  tagloc::Vector6d d;
  d << 0.002, -0.001, 0.004, 0.01, -0.02, 0.005;
  std::array<Eigen::Vector2d, 4> e;
  for (int k = 0; k < 4; ++k)
  {
    e[k] = J->block<2, 6>(2 * k, 0) * d;
  }
  const auto q = tagloc::impliedPoseNees(T, 0.2, cam, C, e);
  ASSERT_TRUE(q);
  EXPECT_NEAR(*q, d.dot(*I * d), 1e-9 * d.dot(*I * d));
}

TEST(TagPose, ReprojectionErrorMeasuresPixels)
{
  const CameraModel cam = zed();
  const Eigen::Isometry3d truth = facing(0, 0, 1, 0.2, 0.1);
  tagloc::Detection d = project(truth, 0.224, cam);
  EXPECT_NEAR(tagloc::reprojectionError(truth, 0.224, cam, d.corners), 0.0, 1e-12);
  for (auto& c : d.corners)
  {
    c.x() += 3.0;
  }
  EXPECT_NEAR(tagloc::reprojectionError(truth, 0.224, cam, d.corners), 3.0, 1e-12);
}
