// libFuzzer target: an image of any size, stride, encoding and contents (optionally with a tag drawn into it under a
// random perspective) through the path of the nodelets' image callbacks: conversion to mono8, Detector::detect with
// a region of interest and a camera, then estimateTagPose on each detection; also refineCorners and estimateTagPose
// on arbitrary corners. Checks the documented properties of each result; a violation aborts (a finding).
//
// Input layout (fixed offsets, see kHeaderBytes; missing bytes read as zero), then the pixel bytes:
//   0 detector configuration         1 encoding and flags           2 width   4 height   6 row padding (elements)
//   7 tag id                         9 tag quad (4 corners, 16 bytes) 25 noise amplitude  26 region of interest
//   34 camera (flags, model, count, then fx fy cx cy and up to 8 distortion coefficients, 16-bit or raw doubles)
//   134 tag size   136 arbitrary corners (flags, 8 values, bits across)   204 the pixels
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <optional>
#include <vector>

#include "fuzz_input.h"
#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/tag_pose.h"

namespace
{
using tagloc_fuzz::FuzzInput;

constexpr int kMaxSide = 320;  // pixels: keeps one input well under a second with the sanitizers
constexpr std::size_t kHeaderBytes = 204;

struct Config
{
  tagloc::DetectorParams params;
  std::unique_ptr<tagloc::Detector> detector;
  int max_id = 0;
};

/// Detector configurations, made once (a detector's decode tables take a while to build).
std::vector<Config>& configs()
{
  static std::vector<Config> all = []
  {
    std::vector<Config> c;
    auto add = [&c](const char* family, double decimate, double sigma, bool refine_edges, bool refine_corners,
                    int max_hamming, int threads)
    {
      Config cfg;
      cfg.params.family = family;
      cfg.params.quad_decimate = decimate;
      cfg.params.quad_sigma = sigma;
      cfg.params.refine_edges = refine_edges;
      cfg.params.refine_corners = refine_corners;
      cfg.params.max_hamming = max_hamming;
      cfg.params.nthreads = threads;
      std::string error;
      cfg.detector = tagloc::Detector::create(cfg.params, &error);
      FUZZ_CHECK(cfg.detector != nullptr);
      cfg.max_id = tagloc::familyMaxId(family);
      c.push_back(std::move(cfg));
    };
    add("tag36h11", 2.0, 0.0, true, true, 0, 1);    // the nodelets' defaults
    add("tag36h11", 1.0, 0.8, true, true, 1, 1);    // full resolution with blur: libapriltag blurs in place
    add("tag36h11", 1.5, 0.0, false, false, 0, 2);  // fractional decimation, no refinement, two threads
    add("tag16h5", 1.0, 0.0, true, true, 2, 1);
    add("tagCircle21h7", 2.0, 0.0, true, true, 0, 1);
    add("tagStandard41h12", 3.0, 0.4, true, true, 0, 1);
    return c;
  }();
  return all;
}

enum Encoding
{
  kMono8,
  kMono16,
  kBgr8,
  kRgb8,
  kBgra8,
  kRgba8,
  kEncodings
};

/// The 8-bit scene: the pixel bytes repeated over the image, with a tag drawn in when asked.
cv::Mat scene(FuzzInput& in, int width, int height, const Config& cfg, bool draw_tag)
{
  cv::Mat gray(height, width, CV_8UC1, cv::Scalar(128));
  in.seek(kHeaderBytes);
  const uint8_t* pixels = in.rest();
  const std::size_t n = in.restSize();
  if (pixels)
  {
    std::size_t k = 0;
    for (int r = 0; r < height; ++r)
    {
      uint8_t* row = gray.ptr<uint8_t>(r);
      for (int c = 0; c < width; ++c, k = (k + 1 == n ? 0 : k + 1))
      {
        row[c] = pixels[k];
      }
    }
  }
  if (!draw_tag || width < 2 || height < 2)
  {
    return gray;
  }
  in.seek(7);
  const cv::Mat bitmap = tagloc::tagBitmap(cfg.params.family, in.u16() % (cfg.max_id + 1));
  FUZZ_CHECK(!bitmap.empty());
  // The bitmap's outer pixel edges go to four corners anywhere in (and a quarter beyond) the image.
  const float e = static_cast<float>(bitmap.cols) - 0.5f;
  const cv::Point2f src[4] = {{-0.5f, -0.5f}, {e, -0.5f}, {e, e}, {-0.5f, e}};
  cv::Point2f dst[4];
  for (cv::Point2f& p : dst)
  {
    p.x = static_cast<float>(in.range(-0.25, 1.25) * width);
    p.y = static_cast<float>(in.range(-0.25, 1.25) * height);
  }
  const double noise = in.u8() / 255.0;
  try
  {
    const cv::Mat H = cv::getPerspectiveTransform(src, dst);
    if (!cv::checkRange(H))
    {
      return gray;
    }
    cv::Mat warped, mask;
    cv::warpPerspective(bitmap, warped, H, gray.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::warpPerspective(cv::Mat(bitmap.size(), CV_8UC1, cv::Scalar(255)), mask, H, gray.size(), cv::INTER_NEAREST,
                        cv::BORDER_CONSTANT, cv::Scalar(0));
    for (int r = 0; r < height; ++r)
    {
      uint8_t* g = gray.ptr<uint8_t>(r);
      const uint8_t* w = warped.ptr<uint8_t>(r);
      const uint8_t* m = mask.ptr<uint8_t>(r);
      for (int c = 0; c < width; ++c)
      {
        if (m[c])
        {
          g[c] = cv::saturate_cast<uint8_t>(w[c] + noise * (g[c] - 128.0));
        }
      }
    }
  }
  catch (const cv::Exception&)
  {
    // a degenerate quad: no tag drawn (the harness's own drawing, not the code under test)
  }
  return gray;
}

/// The scene in `encoding`, in a buffer of exactly (height - 1) * step + width * pixel bytes (no slack after the
/// last row, so that a read past it is caught), each row padded by `pad` elements.
cv::Mat encode(const cv::Mat& gray, Encoding encoding, int pad, std::vector<uint8_t>* storage)
{
  const int type = encoding == kMono8    ? CV_8UC1
                   : encoding == kMono16 ? CV_16UC1
                   : encoding <= kRgb8   ? CV_8UC3
                                         : CV_8UC4;
  const std::size_t elem = CV_ELEM_SIZE(type), elem1 = CV_ELEM_SIZE1(type);
  const std::size_t row = gray.cols * elem;
  const std::size_t step = row + pad * elem1;
  if (gray.rows == 0 || gray.cols == 0)
  {
    return cv::Mat(gray.rows, gray.cols, type);
  }
  storage->assign((gray.rows - 1) * step + row, 0);
  cv::Mat out(gray.rows, gray.cols, type, storage->data(), step);
  for (int r = 0; r < gray.rows; ++r)
  {
    const uint8_t* g = gray.ptr<uint8_t>(r);
    uint8_t* o = out.ptr<uint8_t>(r);
    for (int c = 0; c < gray.cols; ++c)
    {
      switch (encoding)
      {
        case kMono8:
          o[c] = g[c];
          break;
        case kMono16:
          reinterpret_cast<uint16_t*>(o)[c] = static_cast<uint16_t>(g[c] * 257);
          break;
        default:
          for (std::size_t k = 0; k < elem; ++k)
          {
            o[c * elem + k] = k == 3 ? 255 : g[c];
          }
      }
    }
  }
  return out;
}

/// What the nodelets do to reach mono8 (cv_bridge's conversions); mono8 is used as it is, stride and all.
cv::Mat toMono8(const cv::Mat& image, Encoding encoding)
{
  if (encoding == kMono8 || image.empty())
  {
    return image;
  }
  cv::Mat out;
  switch (encoding)
  {
    case kMono16:
      image.convertTo(out, CV_8U, 1.0 / 256.0);
      break;
    case kBgr8:
      cv::cvtColor(image, out, cv::COLOR_BGR2GRAY);
      break;
    case kRgb8:
      cv::cvtColor(image, out, cv::COLOR_RGB2GRAY);
      break;
    case kBgra8:
      cv::cvtColor(image, out, cv::COLOR_BGRA2GRAY);
      break;
    default:
      cv::cvtColor(image, out, cv::COLOR_RGBA2GRAY);
  }
  return out;
}

std::optional<tagloc::CameraModel> camera(FuzzInput& in, int width, int height)
{
  in.seek(34);
  const uint8_t flags = in.u8();
  std::vector<double> K(9, 0.0), D;
  const bool raw = flags & 1;
  const char* models[] = {"", "plumb_bob", "rational_polynomial", "equidistant", "none", "unknown"};
  const std::string model = models[in.u8() % 6];
  const int n = in.u8() % 9;
  auto value = [&](double lo, double hi) { return raw ? in.rawDouble() : in.range(lo, hi); };
  K[0] = value(1.0, 2000.0);
  K[4] = value(1.0, 2000.0);
  K[2] = value(-0.5 * width, 1.5 * width);
  K[5] = value(-0.5 * height, 1.5 * height);
  K[8] = 1.0;
  for (int i = 0; i < n; ++i)
  {
    D.push_back(value(-0.6, 0.6));
  }
  std::string error;
  auto cam = tagloc::CameraModel::create(width, height, K, model, D, &error);
  FUZZ_CHECK(cam.has_value() || !error.empty());
  return cam;
}

bool finite(const Eigen::Vector2d& p)
{
  return p.allFinite();
}

void checkObservation(const tagloc::TagObservation& obs)
{
  FUZZ_CHECK(obs.T_cam_tag.matrix().allFinite());
  FUZZ_CHECK(obs.T_cam_tag.translation().z() > 0.0);
  FUZZ_CHECK(std::isfinite(obs.reprojection_error) && obs.reprojection_error >= 0.0);
  FUZZ_CHECK(!(obs.reprojection_error_alt < obs.reprojection_error));  // the better solution first
  FUZZ_CHECK(obs.ambiguity_ratio >= 0.0 && obs.ambiguity_ratio <= 1.0);
  FUZZ_CHECK(std::isfinite(obs.distance) && obs.distance > 0.0);
  FUZZ_CHECK(obs.viewing_angle >= 0.0 && obs.viewing_angle <= M_PI);
  for (const Eigen::Vector2d& m : obs.normalised)
  {
    FUZZ_CHECK(finite(m));
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size)
{
  static const bool verbose = std::getenv("TAGLOC_FUZZ_VERBOSE") != nullptr;
  FuzzInput in(data, size);
  const Config& cfg = configs()[in.u8() % configs().size()];
  const uint8_t flags = in.u8();
  const Encoding encoding = static_cast<Encoding>((flags & 7) % kEncodings);
  const bool detect_unconverted = flags & 8, use_roi = flags & 16, use_camera = flags & 32, draw_tag = flags & 128;
  const int width = in.u16() % (kMaxSide + 1);
  const int height = in.u16() % (kMaxSide + 1);
  const int pad = in.u8();

  const cv::Mat gray_scene = scene(in, width, height, cfg, draw_tag);
  std::vector<uint8_t> storage;
  const cv::Mat image = encode(gray_scene, encoding, pad, &storage);
  const cv::Mat gray = toMono8(image, encoding);
  const cv::Mat before = gray.clone();

  if (detect_unconverted && encoding != kMono8)
  {
    FUZZ_CHECK(cfg.detector->detect(image).empty());  // only mono8 is detected in
  }
  in.seek(26);
  cv::Rect roi;
  if (use_roi)
  {
    roi = cv::Rect(static_cast<int>(in.u16()) - 1000, static_cast<int>(in.u16()) - 1000, in.u16() % 1000,
                   in.u16() % 1000);
  }
  const std::optional<tagloc::CameraModel> cam =
      use_camera ? camera(in, std::max(width, 1), std::max(height, 1)) : std::nullopt;
  const tagloc::CameraModel pinhole =
      tagloc::CameraModel::pinhole(std::max(width, 1), std::max(height, 1), 500.0, 500.0, 0.5 * width, 0.5 * height);
  const tagloc::CameraModel& model = cam ? *cam : pinhole;

  const std::vector<tagloc::Detection> detections = cfg.detector->detect(gray, roi, cam ? &*cam : nullptr);
  // The caller's image is never modified.
  FUZZ_CHECK(gray.empty() || cv::norm(gray, before, cv::NORM_INF) == 0.0);
  in.seek(134);
  const double tag_size = in.range(0.0, 2.0);
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    const tagloc::Detection& d = detections[i];
    FUZZ_CHECK(d.id >= 0 && d.id <= cfg.max_id);
    FUZZ_CHECK(d.hamming >= 0 && d.hamming <= cfg.params.max_hamming);
    FUZZ_CHECK(i == 0 || detections[i - 1].id <= d.id);
    FUZZ_CHECK(finite(d.center));
    for (const Eigen::Vector2d& c : d.corners)
    {
      FUZZ_CHECK(finite(c));
    }
    const std::optional<tagloc::TagObservation> obs = tagloc::estimateTagPose(d, tag_size, model);
    if (obs)
    {
      checkObservation(*obs);
    }
  }

  if (verbose)
  {
    std::fprintf(stderr, "%s %dx%d encoding %d pad %d roi %dx%d+%d+%d camera %s: %zu detections",
                 cfg.params.family.c_str(), width, height, static_cast<int>(encoding), pad, roi.width, roi.height,
                 roi.x, roi.y, cam ? "fuzzed" : "pinhole", detections.size());
    for (const tagloc::Detection& d : detections)
    {
      std::fprintf(stderr, " [id %d at %.2f %.2f]", d.id, d.center.x(), d.center.y());
    }
    std::fprintf(stderr, "\n");
  }
  // Arbitrary corners (any double, or near the image) into the refinement and the pose.
  in.seek(136);
  const bool raw = in.u8() & 1;
  tagloc::Detection any;
  for (Eigen::Vector2d& c : any.corners)
  {
    c.x() = raw ? in.rawDouble() : in.range(-10.0, width + 10.0);
    c.y() = raw ? in.rawDouble() : in.range(-10.0, height + 10.0);
  }
  const std::array<Eigen::Vector2d, 4> start = any.corners;
  if (tagloc::refineCorners(gray, &any.corners, static_cast<int>(in.u8() % 12), cam ? &*cam : nullptr))
  {
    for (int k = 0; k < 4; ++k)
    {
      FUZZ_CHECK(finite(any.corners[k]) && (any.corners[k] - start[k]).norm() <= 2.0 + 1e-9);
    }
  }
  if (const std::optional<tagloc::TagObservation> obs = tagloc::estimateTagPose(any, tag_size, model))
  {
    if (verbose)
    {
      std::fprintf(stderr, "corners (%g %g) (%g %g) (%g %g) (%g %g), size %g, camera f %g %g c %g %g model %d",
                   any.corners[0].x(), any.corners[0].y(), any.corners[1].x(), any.corners[1].y(), any.corners[2].x(),
                   any.corners[2].y(), any.corners[3].x(), any.corners[3].y(), tag_size, model.fx(), model.fy(),
                   model.cx(), model.cy(), static_cast<int>(model.model()));
      for (double d : model.distortion())
      {
        std::fprintf(stderr, " %g", d);
      }
      const Eigen::Vector3d t = obs->T_cam_tag.translation();
      std::fprintf(stderr, ": t %g %g %g, errors %g %g\n", t.x(), t.y(), t.z(), obs->reprojection_error,
                   obs->reprojection_error_alt);
    }
    checkObservation(*obs);
  }
  return 0;
}
