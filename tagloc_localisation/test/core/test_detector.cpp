#include <apriltag/apriltag.h>
extern "C"  // apriltag_pose.h and the family headers of Debian bullseye's AprilTag 3 have no extern "C"
{
#include <apriltag/apriltag_pose.h>
#include <apriltag/tag36h11.h>
}
#include <apriltag/common/zarray.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <opencv2/imgproc.hpp>
#include <random>

#include "tagloc_localisation/corner_noise.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"
#include "test_poses.h"

using tagloc::CameraModel;

namespace
{
using tagloc_test::facing;

constexpr double kSize = 0.224;

CameraModel camera()
{
  return CameraModel::pinhole(1280, 720, 523.9381, 523.9381, 643.8251, 340.0925);
}

/**
 * A minimal pinhole renderer for these tests: the tag bitmap warped through its exact homography at `ss` times the
 * resolution, then area-averaged (anti-aliasing). Bitmap cell (bx, by) has its centre at integer (bx, by); the black
 * border square spans cells 1..8 of the 10x10 tag36h11 image, i.e. bitmap coordinates 0.5..8.5, which is +-size/2 in
 * the tag frame (x right, y up).
 */
cv::Mat render(const Eigen::Isometry3d& T_cam_tag, const CameraModel& cam, int id = 7, int ss = 4, uint8_t bg = 128)
{
  const cv::Mat bitmap = tagloc::tagBitmap("tag36h11", id);
  const double cell = kSize / 8.0;
  // Tag-plane point (X, Y) of bitmap coordinates (bx, by).
  Eigen::Matrix3d B;
  B << cell, 0, -4.5 * cell, 0, -cell, 4.5 * cell, 0, 0, 1;
  Eigen::Matrix3d Rt;
  Rt.col(0) = T_cam_tag.linear().col(0);
  Rt.col(1) = T_cam_tag.linear().col(1);
  Rt.col(2) = T_cam_tag.translation();
  // High-resolution pixel of low-resolution pixel u: ss * (u + 0.5) - 0.5.
  Eigen::Matrix3d K;
  K << cam.fx() * ss, 0, ss * (cam.cx() + 0.5) - 0.5, 0, cam.fy() * ss, ss * (cam.cy() + 0.5) - 0.5, 0, 0, 1;
  const Eigen::Matrix3d H = K * Rt * B;
  cv::Mat Hcv(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
  {
    for (int c = 0; c < 3; ++c)
    {
      Hcv.at<double>(r, c) = H(r, c);
    }
  }
  cv::Mat hi(cam.height() * ss, cam.width() * ss, CV_8UC1, cv::Scalar(bg));
  cv::warpPerspective(bitmap, hi, Hcv, hi.size(), cv::INTER_NEAREST, cv::BORDER_TRANSPARENT);
  cv::Mat lo;
  cv::resize(hi, lo, cv::Size(cam.width(), cam.height()), 0, 0, cv::INTER_AREA);
  return lo;
}

std::unique_ptr<tagloc::Detector> makeDetector(double decimate, double sigma = 0.0, bool refine_corners = true)
{
  tagloc::DetectorParams p;
  p.quad_decimate = decimate;
  p.quad_sigma = sigma;
  p.refine_corners = refine_corners;
  std::string error;
  auto d = tagloc::Detector::create(p, &error);
  EXPECT_TRUE(d) << error;
  return d;
}
}  // namespace

TEST(Detector, RejectsUnknownFamilyAndBadParameters)
{
  std::string error;
  tagloc::DetectorParams p;
  p.family = "tag37h11";
  EXPECT_FALSE(tagloc::Detector::create(p, &error));
  EXPECT_NE(error.find("unknown tag family 'tag37h11'"), std::string::npos) << error;
  EXPECT_NE(error.find("tag36h11"), std::string::npos) << "the message lists the known families";
  p = tagloc::DetectorParams();
  p.quad_decimate = 0.5;
  EXPECT_FALSE(tagloc::Detector::create(p, &error));
  EXPECT_NE(error.find("quad_decimate"), std::string::npos);
  p = tagloc::DetectorParams();
  p.nthreads = 0;
  EXPECT_FALSE(tagloc::Detector::create(p, &error));
  EXPECT_NE(error.find("nthreads"), std::string::npos);
  p = tagloc::DetectorParams();
  p.max_hamming = 4;
  EXPECT_FALSE(tagloc::Detector::create(p, &error));
  p = tagloc::DetectorParams();
  p.quad_sigma = -1;
  EXPECT_FALSE(tagloc::Detector::create(p, &error));
}

TEST(Detector, FamilyFacts)
{
  EXPECT_EQ(tagloc::familyMaxId("tag36h11"), 586);
  EXPECT_EQ(tagloc::familyMaxId("tag16h5"), 29);
  EXPECT_EQ(tagloc::familyMaxId("nope"), -1);
  EXPECT_DOUBLE_EQ(tagloc::familyTotalWidthRatio("tag36h11"), 10.0 / 8.0);
  const cv::Mat b = tagloc::tagBitmap("tag36h11", 0);
  ASSERT_EQ(b.rows, 10);
  ASSERT_EQ(b.cols, 10);
  // White margin outside, black border inside.
  for (int i = 0; i < 10; ++i)
  {
    EXPECT_EQ(b.at<uint8_t>(0, i), 255);
    EXPECT_EQ(b.at<uint8_t>(i, 9), 255);
  }
  for (int i = 1; i < 9; ++i)
  {
    EXPECT_EQ(b.at<uint8_t>(1, i), 0);
    EXPECT_EQ(b.at<uint8_t>(i, 8), 0);
  }
  EXPECT_TRUE(tagloc::tagBitmap("tag36h11", 587).empty());
  EXPECT_TRUE(tagloc::tagBitmap("nope", 0).empty());
}

// The printed image of every family decodes as its own id (seeded ids): the bitmap is drawn from the family's
// layout, the same on every libapriltag release.
TEST(Detector, EveryFamilysBitmapDecodesAsItsId)
{
  std::mt19937 rng(20261216);
  for (const std::string& family : tagloc::knownFamilies())
  {
    tagloc::DetectorParams p;
    p.family = family;
    p.quad_decimate = 1.0;
    p.refine_corners = false;
    std::string error;
    auto detector = tagloc::Detector::create(p, &error);
    ASSERT_TRUE(detector) << family << ": " << error;
    const int max_id = tagloc::familyMaxId(family);
    std::uniform_int_distribution<int> pick(0, max_id);
    for (int k = 0; k < 4; ++k)
    {
      const int id = k == 0 ? 0 : pick(rng);
      const cv::Mat bitmap = tagloc::tagBitmap(family, id);
      ASSERT_FALSE(bitmap.empty()) << family << " " << id;
      cv::Mat big;
      cv::resize(bitmap, big, cv::Size(), 24, 24, cv::INTER_NEAREST);
      cv::Mat image(big.rows + 96, big.cols + 96, CV_8UC1, cv::Scalar(128));
      big.copyTo(image(cv::Rect(48, 48, big.cols, big.rows)));
      const auto found = detector->detect(image);
      ASSERT_EQ(found.size(), 1u) << family << " id " << id;
      EXPECT_EQ(found[0].id, id) << family;
      EXPECT_EQ(found[0].hamming, 0) << family << " id " << id;
    }
  }
}

// The refinement measures each corner's edge blur: sharp rendered tags read under a pixel, the same tags smeared by
// a camera motion during the exposure (a box blur along a seeded direction, 4.5-6.5 px) read wider at every corner,
// also where the corner fit gives up on the smear (libapriltag's corners are kept then), and the corner-noise
// model's blur term grows for them.
TEST(Detector, EdgeWidthGrowsWithMotionBlur)
{
  const CameraModel cam = camera();
  auto det = makeDetector(1.0);
  std::mt19937 rng(4242);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  for (int view = 0; view < 6; ++view)
  {
    const Eigen::Isometry3d truth =
        facing(0.2 * (U(rng) - 0.5), 0.2 * (U(rng) - 0.5), 1.2 + U(rng), 0.4 * U(rng), 0.4 * (U(rng) - 0.5));
    const cv::Mat sharp = render(truth, cam);
    const double smear = 4.5 + 2.0 * U(rng), phi = 3.14159265358979 * U(rng);
    const int n = static_cast<int>(std::ceil(smear)) | 1;
    cv::Mat kernel = cv::Mat::zeros(n, n, CV_32F);
    cv::line(kernel, cv::Point2d(0.5 * (n - 1) * (1 - std::cos(phi)), 0.5 * (n - 1) * (1 - std::sin(phi))),
             cv::Point2d(0.5 * (n - 1) * (1 + std::cos(phi)), 0.5 * (n - 1) * (1 + std::sin(phi))), cv::Scalar(1.0));
    kernel /= cv::sum(kernel)[0];
    cv::Mat blurred;
    cv::filter2D(sharp, blurred, -1, kernel);
    const auto a = det->detect(sharp);
    const auto b = det->detect(blurred);
    ASSERT_EQ(a.size(), 1u) << "view " << view;
    ASSERT_TRUE(a[0].refined) << "view " << view;
    double sharp_max = 0.0;
    for (int k = 0; k < 4; ++k)
    {
      EXPECT_GT(a[0].edge_width[k], 0.2) << "view " << view << " corner " << k;
      EXPECT_LT(a[0].edge_width[k], 1.0) << "view " << view << " corner " << k;
      sharp_max = std::max(sharp_max, a[0].edge_width[k]);
    }
    ASSERT_EQ(b.size(), 1u) << "view " << view;
    const tagloc::CornerNoiseModel model;
    const double size_px = tagloc::quadSizePx(a[0].corners);
    for (int k = 0; k < 4; ++k)
    {
      EXPECT_GT(b[0].edge_width[k], sharp_max + 0.3)
          << "view " << view << " corner " << k << " smear " << smear << " px at " << phi << " rad";
      EXPECT_GT(model.blurSigma(size_px, b[0].edge_width[k]), model.blurSigma(size_px, a[0].edge_width[k]));
    }
  }
}

// The refinement measures the border's contrast over the image noise: a tag whose black and white are 127.5 grey
// levels apart under seeded Gaussian noise of 2, 4 and 8 levels reads within 25 % of 127.5 / sigma at every corner
// (the noise is measured from the tag's own edges), falling by about 4 times from the least noise to the most; a
// corner with a lower ratio gets a wider corner-noise model when its contrast term is on.
TEST(Detector, ContrastToNoiseFollowsTheImageNoise)
{
  const CameraModel cam = camera();
  auto det = makeDetector(1.0);
  std::mt19937 rng(5151);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  tagloc::CornerNoiseParams params;
  params.low_contrast_px = 0.507;
  const tagloc::CornerNoiseModel model(params);
  for (int view = 0; view < 4; ++view)
  {
    const Eigen::Isometry3d truth =
        facing(0.2 * (U(rng) - 0.5), 0.2 * (U(rng) - 0.5), 1.2 + U(rng), 0.6 * U(rng), 0.4 * (U(rng) - 0.5));
    cv::Mat clean;
    render(truth, cam).convertTo(clean, CV_64F, 0.5, 60.0);  // black 60, white 187.5
    std::array<double, 4> last{};
    for (const double sigma : {2.0, 4.0, 8.0})
    {
      cv::Mat noise(clean.size(), CV_64F);
      cv::theRNG().state = rng();
      cv::randn(noise, 0.0, sigma);
      cv::Mat img;
      cv::Mat(clean + noise).convertTo(img, CV_8U);
      const auto d = det->detect(img);
      ASSERT_EQ(d.size(), 1u) << "view " << view << " sigma " << sigma;
      ASSERT_TRUE(d[0].refined) << "view " << view << " sigma " << sigma;
      for (int k = 0; k < 4; ++k)
      {
        const double expected = 127.5 / sigma;
        EXPECT_NEAR(d[0].contrast_to_noise[k], expected, 0.25 * expected)
            << "view " << view << " sigma " << sigma << " corner " << k;
        if (sigma > 2.0)
        {
          EXPECT_LT(d[0].contrast_to_noise[k], last[k]) << "view " << view << " sigma " << sigma << " corner " << k;
          const double size_px = tagloc::quadSizePx(d[0].corners);
          EXPECT_GT(model.biasSigma(size_px, 0.0, 0.0, d[0].contrast_to_noise[k]),
                    model.biasSigma(size_px, 0.0, 0.0, last[k]));
        }
        last[k] = d[0].contrast_to_noise[k];
      }
    }
  }
}

// The corner-noise model's contrast term: low_contrast_px * 50 / (size_px * ratio) added in quadrature, twice as
// large on a tag of half the size or at half the ratio, and none for a ratio that was not measured (0).
TEST(CornerNoise, LowContrastTermGrowsAsTheRatioAndTheTagShrink)
{
  tagloc::CornerNoiseParams params;
  params.low_contrast_px = 0.507;  // the value the calibration fits with the other constants
  const tagloc::CornerNoiseModel model(params);
  const tagloc::CornerNoiseParams& p = model.params();
  const auto extra = [&](double size_px, double ratio)
  {
    return std::sqrt(std::pow(model.biasSigma(size_px, 0.2, 0.0, ratio), 2) -
                     std::pow(model.biasSigma(size_px, 0.2, 0.0, 0.0), 2));
  };
  EXPECT_NEAR(extra(50.0, 10.0), p.low_contrast_px / 10.0, 1e-9);
  EXPECT_NEAR(extra(25.0, 10.0), 2.0 * p.low_contrast_px / 10.0, 1e-9);
  EXPECT_NEAR(extra(50.0, 5.0), 2.0 * p.low_contrast_px / 10.0, 1e-9);
  EXPECT_DOUBLE_EQ(model.biasSigma(50.0, 0.2, 0.0, std::nan("")), model.biasSigma(50.0, 0.2, 0.0, 0.0));
  tagloc::Detection d;
  d.refined = true;
  d.corners = {Eigen::Vector2d(0, 0), Eigen::Vector2d(40, 0), Eigen::Vector2d(40, 40), Eigen::Vector2d(0, 40)};
  d.contrast_to_noise = {5.0, 80.0, 0.0, 20.0};
  const auto c = model.cornerCovariances(d, nullptr);
  EXPECT_GT(c[0](0, 0), c[3](0, 0));
  EXPECT_GT(c[3](1, 1), c[1](1, 1));
  EXPECT_GT(c[1](0, 0), c[2](0, 0));
}

// The corner-noise model: blur below blur_width0_px adds nothing, above it the sigma grows with the width and
// faster on smaller tags; a sharp and a blurred detection differ only by it.
TEST(CornerNoise, BlurTermGrowsWithEdgeWidthAndOnSmallTags)
{
  const tagloc::CornerNoiseModel model;
  const tagloc::CornerNoiseParams& p = model.params();
  const double w0 = p.blur_width0_px;
  EXPECT_DOUBLE_EQ(model.biasSigma(50.0, 0.3, 0.0), model.biasSigma(50.0, 0.3, w0));
  double last = model.biasSigma(50.0, 0.3, w0);
  for (double w = w0 + 0.1; w < w0 + 2.0; w += 0.1)
  {
    const double s = model.biasSigma(50.0, 0.3, w);
    EXPECT_GT(s, last) << "width " << w;
    last = s;
  }
  const double extra50 =
      std::sqrt(std::pow(model.biasSigma(50.0, 0.0, w0 + 1.0), 2) - std::pow(model.biasSigma(50.0, 0.0, 0.0), 2));
  const double extra25 =
      std::sqrt(std::pow(model.biasSigma(25.0, 0.0, w0 + 1.0), 2) - std::pow(model.biasSigma(25.0, 0.0, 0.0), 2));
  EXPECT_NEAR(extra50, p.blur_px, 1e-9);
  EXPECT_NEAR(extra25, 4.0 * p.blur_px, 1e-9);
  EXPECT_DOUBLE_EQ(model.biasSigma(50.0, 0.0, std::nan("")), model.biasSigma(50.0, 0.0, 0.0));

  tagloc::Detection d;
  d.refined = true;
  d.corners = {Eigen::Vector2d(0, 0), Eigen::Vector2d(40, 0), Eigen::Vector2d(40, 40), Eigen::Vector2d(0, 40)};
  const auto sharp = model.cornerCovariances(d, nullptr);
  d.edge_width = {w0 + 1.5, 0.0, w0 + 0.5, 0.0};
  const auto blurred = model.cornerCovariances(d, nullptr);
  EXPECT_GT(blurred[0](0, 0), blurred[2](0, 0));
  EXPECT_GT(blurred[2](0, 0), sharp[2](0, 0));
  EXPECT_DOUBLE_EQ(blurred[1](0, 0), sharp[1](0, 0));
  EXPECT_DOUBLE_EQ(blurred[3](1, 1), sharp[3](1, 1));
}

// The corner order is read back from the tag's printed image: the detected corners give shift 0, the same corners
// turned by 1, 2 or 3 places give the shift that undoes it (seeded views and ids).
TEST(Detector, CornerOrderIsReadFromTheTagImage)
{
  const CameraModel cam = camera();
  auto det = makeDetector(2.0);
  std::mt19937 rng(808);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  int checked = 0;
  for (int view = 0; view < 8; ++view)
  {
    const int id = static_cast<int>(U(rng) * 586);
    const Eigen::Isometry3d truth =
        facing(0.3 * (U(rng) - 0.5), 0.2 * (U(rng) - 0.5), 1.0 + 2.0 * U(rng), 0.9 * U(rng), 3.0 * (U(rng) - 0.5));
    const cv::Mat img = render(truth, cam, id);
    const auto dets = det->detect(img);
    if (dets.size() != 1)
    {
      continue;
    }
    ++checked;
    EXPECT_EQ(tagloc::cornerOrderShift(img, dets[0].corners, "tag36h11", id), 0) << "view " << view;
    for (int turn = 1; turn < 4; ++turn)
    {
      std::array<Eigen::Vector2d, 4> turned;
      for (int k = 0; k < 4; ++k)
      {
        turned[k] = dets[0].corners[(k + turn) % 4];
      }
      EXPECT_EQ(tagloc::cornerOrderShift(img, turned, "tag36h11", id), (4 - turn) % 4)
          << "view " << view << " turned by " << turn;
    }
  }
  EXPECT_GE(checked, 6);
}

TEST(Detector, RenderedTagIsFoundWithCornersInTheTagFrameOrder)
{
  const CameraModel cam = camera();
  const Eigen::Isometry3d truth = facing(0.05, 0.02, 1.0, 0.3, -0.2);
  const cv::Mat img = render(truth, cam);
  auto det = makeDetector(1.0);
  const auto dets = det->detect(img);
  ASSERT_EQ(dets.size(), 1u);
  EXPECT_EQ(dets[0].id, 7);
  EXPECT_EQ(dets[0].hamming, 0);
  const auto corners = tagloc::tagCornersInTagFrame(kSize);
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::Vector2d expected = cam.project(truth * corners[k]);
    EXPECT_LT((dets[0].corners[k] - expected).norm(), 0.3) << "corner " << k;
  }
}

TEST(Detector, CornersHaveNoHalfPixelBias)
{
  // Over many rendered poses the mean corner error (detected - projected truth) is ~0 in x and y at decimate 1
  // and 2: libapriltag's +0.5 px convention is removed in the wrapper.
  const CameraModel cam = camera();
  std::mt19937 rng(61);
  std::uniform_real_distribution<double> xy(-0.3, 0.3), z(0.8, 1.6), tilt(-0.5, 0.5);
  for (double decimate : {1.0, 2.0})
  {
    auto det = makeDetector(decimate);
    Eigen::Vector2d bias = Eigen::Vector2d::Zero();
    int n = 0;
    for (int i = 0; i < 12; ++i)
    {
      const Eigen::Isometry3d truth = facing(xy(rng), xy(rng), z(rng), tilt(rng), tilt(rng));
      const auto dets = det->detect(render(truth, cam, 7, 3));
      ASSERT_EQ(dets.size(), 1u);
      const auto corners = tagloc::tagCornersInTagFrame(kSize);
      for (int k = 0; k < 4; ++k)
      {
        bias += dets[0].corners[k] - cam.project(truth * corners[k]);
        ++n;
      }
    }
    bias /= n;
    EXPECT_LT(std::abs(bias.x()), 0.1) << "decimate " << decimate << " bias " << bias.transpose();
    EXPECT_LT(std::abs(bias.y()), 0.1) << "decimate " << decimate << " bias " << bias.transpose();
  }
}

TEST(Detector, PoseFromRenderedTagMatchesTruth)
{
  const CameraModel cam = camera();
  const Eigen::Isometry3d truth = facing(-0.1, 0.05, 1.0, 0.5, 0.3);
  auto det = makeDetector(1.0);
  const auto dets = det->detect(render(truth, cam));
  ASSERT_EQ(dets.size(), 1u);
  auto obs = tagloc::estimateTagPose(dets[0], kSize, cam);
  ASSERT_TRUE(obs.has_value());
  EXPECT_LT((obs->T_cam_tag.translation() - truth.translation()).norm(), 0.005);
  EXPECT_LT(tagloc::rotationDistance(obs->T_cam_tag, truth), 0.02);
}

TEST(Detector, AgreesWithLibapriltagsOwnPoseUpToTheFrameConvention)
{
  // libapriltag's estimate_tag_pose uses a tag frame with y down and z into the tag; ours has y up and z out of
  // the face: T_cam_ours = T_cam_apriltag * Rx(pi).
  const CameraModel cam = camera();
  const Eigen::Isometry3d truth = facing(0.1, -0.05, 1.2, 0.4, -0.3);
  const cv::Mat img = render(truth, cam);
  apriltag_family_t* tf = tag36h11_create();
  apriltag_detector_t* td = apriltag_detector_create();
  apriltag_detector_add_family(td, tf);
  td->quad_decimate = 1.0;
  image_u8_t im{img.cols, img.rows, static_cast<int32_t>(img.step[0]), const_cast<uint8_t*>(img.ptr<uint8_t>(0))};
  zarray_t* dets = apriltag_detector_detect(td, &im);
  ASSERT_EQ(zarray_size(dets), 1);
  apriltag_detection_t* d = nullptr;
  zarray_get(dets, 0, &d);
  // libapriltag's pose takes its own corners (pixel centres at +0.5), so give it cx, cy shifted by +0.5.
  apriltag_detection_info_t info{d, kSize, cam.fx(), cam.fy(), cam.cx() + 0.5, cam.cy() + 0.5};
  apriltag_pose_t pose;
  estimate_tag_pose(&info, &pose);
  Eigen::Isometry3d T_apriltag = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r)
  {
    for (int c = 0; c < 3; ++c)
    {
      T_apriltag.linear()(r, c) = pose.R->data[r * 3 + c];
    }
    T_apriltag.translation()(r) = pose.t->data[r];
  }
  const Eigen::Isometry3d converted = T_apriltag * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX());
  EXPECT_LT((converted.translation() - truth.translation()).norm(), 0.005);
  EXPECT_LT(tagloc::rotationDistance(converted, truth), 0.03);
  // And ours agrees with it.
  auto ours = makeDetector(1.0)->detect(img);
  ASSERT_EQ(ours.size(), 1u);
  auto obs = tagloc::estimateTagPose(ours[0], kSize, cam);
  ASSERT_TRUE(obs.has_value());
  EXPECT_LT((obs->T_cam_tag.translation() - converted.translation()).norm(), 0.005);
  EXPECT_LT(tagloc::rotationDistance(obs->T_cam_tag, converted), 0.03);
  // Debian's libapriltag does not export matd_destroy; a matd_t is one calloc'd block.
  free(pose.R);
  free(pose.t);
  apriltag_detections_destroy(dets);
  apriltag_detector_destroy(td);
  tag36h11_destroy(tf);
}

TEST(Detector, DoesNotModifyTheImageAndHonoursStrideAndRoi)
{
  const CameraModel cam = camera();
  const Eigen::Isometry3d truth = facing(0.3, 0.1, 1.2, 0.2, 0.2);
  cv::Mat img = render(truth, cam);
  cv::Mat noisy = img.clone();
  cv::Mat noise(img.size(), CV_16SC1);
  cv::randn(noise, 0, 4);
  cv::Mat tmp;
  img.convertTo(tmp, CV_16SC1);
  tmp += noise;
  tmp.convertTo(noisy, CV_8UC1);
  const cv::Mat before = noisy.clone();
  auto blurring = makeDetector(1.0, 0.8);  // libapriltag would blur this image in place
  const auto full = blurring->detect(noisy);
  ASSERT_EQ(full.size(), 1u);
  EXPECT_EQ(cv::norm(noisy, before, cv::NORM_INF), 0.0) << "the caller's image was modified";

  // A sub-image (non-contiguous stride) and an ROI give the same corners in full-image pixels.
  auto det = makeDetector(1.0);
  const auto ref = det->detect(img);
  ASSERT_EQ(ref.size(), 1u);
  const cv::Rect roi(500, 200, 500, 400);
  const cv::Mat sub = img(roi);
  ASSERT_FALSE(sub.isContinuous());
  const auto in_sub = det->detect(sub);
  ASSERT_EQ(in_sub.size(), 1u);
  const auto in_roi = det->detect(img, roi);
  ASSERT_EQ(in_roi.size(), 1u);
  // (libapriltag computes in float: 1e-3 px is the same corner.)
  for (int k = 0; k < 4; ++k)
  {
    EXPECT_LT((in_sub[0].corners[k] + Eigen::Vector2d(roi.x, roi.y) - ref[0].corners[k]).norm(), 1e-3);
    EXPECT_LT((in_roi[0].corners[k] - ref[0].corners[k]).norm(), 1e-3);
  }
  // An ROI without the tag finds nothing; an empty or non-8-bit image gives nothing.
  EXPECT_TRUE(det->detect(img, cv::Rect(0, 0, 200, 200)).empty());
  EXPECT_TRUE(det->detect(cv::Mat()).empty());
  EXPECT_TRUE(det->detect(cv::Mat(100, 100, CV_16UC1, cv::Scalar(0))).empty());
}

namespace
{
/// RMS distance of detected corners from the projected truth over seeded random views, and the largest corner
/// difference between two detectors (same views).
struct CornerStats
{
  double rms_a = 0.0, rms_b = 0.0;
  int views = 0;
};

CornerStats compareOnRenderedViews(const tagloc::Detector& a, const tagloc::Detector& b, unsigned seed, double blur,
                                   double noise)
{
  const CameraModel cam = camera();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> xy(-0.4, 0.4), z(0.8, 2.5), tilt(-0.7, 0.7);
  cv::RNG grey_rng(seed);
  CornerStats st;
  double sa = 0.0, sb = 0.0;
  int n = 0;
  for (int i = 0; i < 16; ++i)
  {
    const Eigen::Isometry3d truth = facing(xy(rng), xy(rng), z(rng), tilt(rng), tilt(rng));
    cv::Mat img = render(truth, cam, 7 + i, 3, 150);
    if (blur > 0.0)
    {
      cv::GaussianBlur(img, img, cv::Size(0, 0), blur);
    }
    if (noise > 0.0)
    {
      cv::Mat f, n(img.size(), CV_32F);
      img.convertTo(f, CV_32F);
      grey_rng.fill(n, cv::RNG::NORMAL, 0.0, noise);
      f += n;
      f.convertTo(img, CV_8U);
    }
    const auto da = a.detect(img);
    const auto db = b.detect(img);
    if (da.size() != 1 || db.size() != 1)
    {
      ADD_FAILURE() << "view " << i << ": " << da.size() << " and " << db.size() << " detections";
      continue;
    }
    const auto corners = tagloc::tagCornersInTagFrame(kSize);
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector2d c = cam.project(truth * corners[k]);
      sa += (da[0].corners[k] - c).squaredNorm();
      sb += (db[0].corners[k] - c).squaredNorm();
      ++n;
    }
    ++st.views;
  }
  st.rms_a = std::sqrt(sa / std::max(n, 1));
  st.rms_b = std::sqrt(sb / std::max(n, 1));
  return st;
}

}  // namespace

TEST(RefineCorners, MoreAccurateThanLibapriltagAlone)
{
  // Rendered views 0.8-2.5 m, up to 40 degrees off the normal, sharp and blurred + noisy: the refined corners are
  // nearer the truth than libapriltag's own (refine_edges) corners, at decimate 1 and 2. This file's renderer puts
  // edges on a 1/3 px grid (nearest-neighbour warp at 3x), which is most of both errors here (measured refined
  // 0.06-0.09 px, libapriltag 0.11-0.14 px): the absolute accuracy is checked with the exact anti-aliased renderer
  // of the synthetic scenes (tagloc_bringup's tagloc_sim-test, CornerPixelBiasIsZero).
  for (double decimate : {1.0, 2.0})
  {
    auto refined = makeDetector(decimate, 0.0, true);
    auto plain = makeDetector(decimate, 0.0, false);
    for (const auto& [blur, noise] : std::vector<std::pair<double, double>>{{0.0, 0.0}, {0.8, 2.0}})
    {
      const CornerStats st =
          compareOnRenderedViews(*refined, *plain, 90u + static_cast<unsigned>(decimate), blur, noise);
      std::printf("decimate %.0f, blur %.1f, noise %.0f: corner RMS error refined %.4f px, libapriltag %.4f px\n",
                  decimate, blur, noise, st.rms_a, st.rms_b);
      EXPECT_EQ(st.views, 16);
      EXPECT_LT(st.rms_a, 0.8 * st.rms_b) << "decimate " << decimate << " blur " << blur;
    }
  }
}

TEST(RefineCorners, ConvergesToTheSameCornersFromAnyNearbyStart)
{
  // The fixed point does not depend on the start: corners perturbed by up to 0.6 px come back to the same place to
  // 1e-5 px (libapriltag's crop dependence is a few tenths of a pixel).
  const CameraModel cam = camera();
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> xy(-0.3, 0.3), z(0.9, 2.0), tilt(-0.6, 0.6), jitter(-0.6, 0.6);
  for (int view = 0; view < 8; ++view)
  {
    const Eigen::Isometry3d truth = facing(xy(rng), xy(rng), z(rng), tilt(rng), tilt(rng));
    cv::Mat img = render(truth, cam, 3 + view, 3, 140);
    cv::GaussianBlur(img, img, cv::Size(0, 0), 0.6);
    const auto corners = tagloc::tagCornersInTagFrame(kSize);
    std::array<Eigen::Vector2d, 4> reference;
    for (int k = 0; k < 4; ++k)
    {
      reference[k] = cam.project(truth * corners[k]);
    }
    ASSERT_TRUE(tagloc::refineCorners(img, &reference)) << "view " << view;
    for (int trial = 0; trial < 6; ++trial)
    {
      std::array<Eigen::Vector2d, 4> c;
      for (int k = 0; k < 4; ++k)
      {
        c[k] = cam.project(truth * corners[k]) + Eigen::Vector2d(jitter(rng), jitter(rng));
      }
      ASSERT_TRUE(tagloc::refineCorners(img, &c)) << "view " << view << " trial " << trial;
      for (int k = 0; k < 4; ++k)
      {
        EXPECT_LT((c[k] - reference[k]).norm(), 1e-5) << "view " << view << " trial " << trial << " corner " << k;
        // near the truth too (within this renderer's 1/3 px edge grid)
        EXPECT_LT((c[k] - cam.project(truth * corners[k])).norm(), 0.3) << "view " << view << " corner " << k;
      }
    }
  }
}

TEST(RefineCorners, RejectsWhatIsNotATagBorder)
{
  const CameraModel cam = camera();
  const Eigen::Isometry3d truth = facing(0.0, 0.0, 1.2, 0.2, -0.1);
  const cv::Mat img = render(truth, cam);
  const auto corners = tagloc::tagCornersInTagFrame(kSize);
  std::array<Eigen::Vector2d, 4> good;
  for (int k = 0; k < 4; ++k)
  {
    good[k] = cam.project(truth * corners[k]);
  }
  // Too small, outside the image, and a quad on a uniform background: refused, corners left as they were.
  std::array<Eigen::Vector2d, 4> tiny = {Eigen::Vector2d(10, 10), Eigen::Vector2d(14, 10), Eigen::Vector2d(14, 14),
                                         Eigen::Vector2d(10, 14)};
  const auto tiny_before = tiny;
  EXPECT_FALSE(tagloc::refineCorners(img, &tiny));
  EXPECT_EQ(tiny, tiny_before);
  std::array<Eigen::Vector2d, 4> outside = good;
  for (auto& c : outside)
  {
    c.x() += 2000.0;
  }
  EXPECT_FALSE(tagloc::refineCorners(img, &outside));
  std::array<Eigen::Vector2d, 4> flat = {Eigen::Vector2d(50, 500), Eigen::Vector2d(150, 500), Eigen::Vector2d(150, 600),
                                         Eigen::Vector2d(50, 600)};
  EXPECT_FALSE(tagloc::refineCorners(img, &flat));
  EXPECT_FALSE(tagloc::refineCorners(cv::Mat(), &flat));
  // And the real border is accepted.
  EXPECT_TRUE(tagloc::refineCorners(img, &good));
}
