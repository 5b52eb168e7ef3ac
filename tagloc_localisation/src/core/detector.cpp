#include "tagloc_localisation/detector.h"

#include <apriltag/apriltag.h>
#include <apriltag/common/image_u8.h>
#include <apriltag/common/zarray.h>
#include <apriltag/tag16h5.h>
#include <apriltag/tag25h9.h>
#include <apriltag/tag36h11.h>
#include <apriltag/tagCircle21h7.h>
#include <apriltag/tagCircle49h12.h>
#include <apriltag/tagCustom48h12.h>
#include <apriltag/tagStandard41h12.h>
#include <apriltag/tagStandard52h13.h>

#include <algorithm>
#include <cmath>
#include <mutex>
#include <sstream>

namespace tagloc
{
namespace
{
struct FamilyEntry
{
  const char* name;
  apriltag_family_t* (*create)();
  void (*destroy)(apriltag_family_t*);
};

const FamilyEntry kFamilies[] = {
    {"tag36h11", tag36h11_create, tag36h11_destroy},
    {"tag25h9", tag25h9_create, tag25h9_destroy},
    {"tag16h5", tag16h5_create, tag16h5_destroy},
    {"tagCircle21h7", tagCircle21h7_create, tagCircle21h7_destroy},
    {"tagCircle49h12", tagCircle49h12_create, tagCircle49h12_destroy},
    {"tagStandard41h12", tagStandard41h12_create, tagStandard41h12_destroy},
    {"tagStandard52h13", tagStandard52h13_create, tagStandard52h13_destroy},
    {"tagCustom48h12", tagCustom48h12_create, tagCustom48h12_destroy},
};

const FamilyEntry* findFamily(const std::string& name)
{
  for (const auto& f : kFamilies)
  {
    if (name == f.name)
    {
      return &f;
    }
  }
  return nullptr;
}

/// Owns one family instance.
struct FamilyHandle
{
  explicit FamilyHandle(const FamilyEntry* e) : entry(e), family(e ? e->create() : nullptr) {}
  ~FamilyHandle()
  {
    if (family)
    {
      entry->destroy(family);
    }
  }
  FamilyHandle(const FamilyHandle&) = delete;
  FamilyHandle& operator=(const FamilyHandle&) = delete;
  const FamilyEntry* entry;
  apriltag_family_t* family;
};

/// libapriltag 3.3 puts pixel centres at +0.5 (its corner of pixel (0,0) is (0,0)); OpenCV and tagloc put them at
/// integers. Measured by the synthetic self-check (tagloc_bringup sim tests).
constexpr double kApriltagPixelOffset = 0.5;
}  // namespace

std::vector<std::string> knownFamilies()
{
  std::vector<std::string> names;
  for (const auto& f : kFamilies)
  {
    names.emplace_back(f.name);
  }
  return names;
}

int familyMaxId(const std::string& family)
{
  const FamilyEntry* e = findFamily(family);
  if (!e)
  {
    return -1;
  }
  FamilyHandle h(e);
  return static_cast<int>(h.family->ncodes) - 1;
}

double familyTotalWidthRatio(const std::string& family)
{
  const FamilyEntry* e = findFamily(family);
  if (!e)
  {
    return 0.0;
  }
  FamilyHandle h(e);
  return static_cast<double>(h.family->total_width) / h.family->width_at_border;
}

cv::Mat tagBitmap(const std::string& family, int id)
{
  const FamilyEntry* e = findFamily(family);
  if (!e)
  {
    return cv::Mat();
  }
  FamilyHandle h(e);
  if (id < 0 || id >= static_cast<int>(h.family->ncodes))
  {
    return cv::Mat();
  }
  image_u8_t* im = apriltag_to_image(h.family, id);
  cv::Mat out(im->height, im->width, CV_8UC1);
  for (int r = 0; r < im->height; ++r)
  {
    std::copy(im->buf + r * im->stride, im->buf + r * im->stride + im->width, out.ptr<uint8_t>(r));
  }
  image_u8_destroy(im);
  return out;
}

struct Detector::Impl
{
  explicit Impl(const FamilyEntry* e) : family(e) {}
  ~Impl()
  {
    if (detector)
    {
      apriltag_detector_destroy(detector);
    }
  }
  FamilyHandle family;
  apriltag_detector_t* detector = nullptr;
  std::mutex mutex;  // libapriltag's detector is not re-entrant
  mutable cv::Mat scratch;
};

Detector::Detector(const DetectorParams& params) : params_(params) {}

Detector::~Detector() = default;

std::unique_ptr<Detector> Detector::create(const DetectorParams& params, std::string* error)
{
  auto fail = [error](const std::string& msg) -> std::unique_ptr<Detector>
  {
    if (error)
    {
      *error = msg;
    }
    return nullptr;
  };
  const FamilyEntry* e = findFamily(params.family);
  if (!e)
  {
    std::ostringstream os;
    os << "unknown tag family '" << params.family << "' (known:";
    for (const auto& n : knownFamilies())
    {
      os << " " << n;
    }
    os << ")";
    return fail(os.str());
  }
  if (!(params.quad_decimate >= 1.0) || !std::isfinite(params.quad_decimate))
  {
    return fail("quad_decimate must be >= 1, got " + std::to_string(params.quad_decimate));
  }
  if (!(params.quad_sigma >= 0.0) || !std::isfinite(params.quad_sigma))
  {
    return fail("quad_sigma must be >= 0, got " + std::to_string(params.quad_sigma));
  }
  if (!(params.decode_sharpening >= 0.0) || !std::isfinite(params.decode_sharpening))
  {
    return fail("decode_sharpening must be >= 0, got " + std::to_string(params.decode_sharpening));
  }
  if (params.nthreads < 1 || params.nthreads > 64)
  {
    return fail("nthreads must be in 1..64, got " + std::to_string(params.nthreads));
  }
  if (params.max_hamming < 0 || params.max_hamming > 3)
  {
    return fail("max_hamming must be in 0..3, got " + std::to_string(params.max_hamming));
  }
  std::unique_ptr<Detector> d(new Detector(params));
  d->impl_.reset(new Impl(e));
  d->impl_->detector = apriltag_detector_create();
  if (!d->impl_->detector || !d->impl_->family.family)
  {
    return fail("libapriltag could not create the detector");
  }
  apriltag_detector_add_family_bits(d->impl_->detector, d->impl_->family.family, params.max_hamming);
  d->impl_->detector->quad_decimate = static_cast<float>(params.quad_decimate);
  d->impl_->detector->quad_sigma = static_cast<float>(params.quad_sigma);
  d->impl_->detector->refine_edges = params.refine_edges;
  d->impl_->detector->decode_sharpening = params.decode_sharpening;
  d->impl_->detector->nthreads = params.nthreads;
  return d;
}

std::vector<Detection> Detector::detect(const cv::Mat& gray, const cv::Rect& roi_in) const
{
  std::vector<Detection> out;
  if (gray.empty() || gray.type() != CV_8UC1)
  {
    return out;
  }
  cv::Rect roi =
      roi_in.area() > 0 ? (roi_in & cv::Rect(0, 0, gray.cols, gray.rows)) : cv::Rect(0, 0, gray.cols, gray.rows);
  if (roi.width < 8 || roi.height < 8)
  {
    return out;
  }
  std::lock_guard<std::mutex> lock(impl_->mutex);
  cv::Mat view = gray(roi);
  // At quad_decimate 1 with quad_sigma > 0, libapriltag blurs its input in place: give it a private copy.
  const bool blurs_in_place = params_.quad_decimate == 1.0 && params_.quad_sigma != 0.0;
  if (blurs_in_place)
  {
    view.copyTo(impl_->scratch);
    view = impl_->scratch;
  }
  image_u8_t im{view.cols, view.rows, static_cast<int32_t>(view.step[0]), const_cast<uint8_t*>(view.ptr<uint8_t>(0))};
  zarray_t* detections = apriltag_detector_detect(impl_->detector, &im);
  const int n = zarray_size(detections);
  out.reserve(n);
  for (int i = 0; i < n; ++i)
  {
    apriltag_detection_t* det = nullptr;
    zarray_get(detections, i, &det);
    if (det->hamming > params_.max_hamming)
    {
      continue;
    }
    Detection d;
    d.id = det->id;
    d.hamming = det->hamming;
    d.decision_margin = det->decision_margin;
    for (int k = 0; k < 4; ++k)
    {
      d.corners[k] =
          Eigen::Vector2d(det->p[k][0] - kApriltagPixelOffset + roi.x, det->p[k][1] - kApriltagPixelOffset + roi.y);
    }
    d.center = Eigen::Vector2d(det->c[0] - kApriltagPixelOffset + roi.x, det->c[1] - kApriltagPixelOffset + roi.y);
    out.push_back(d);
  }
  apriltag_detections_destroy(detections);
  std::sort(out.begin(), out.end(), [](const Detection& a, const Detection& b) { return a.id < b.id; });
  return out;
}

std::array<Eigen::Vector3d, 4> tagCornersInTagFrame(double size)
{
  const double h = 0.5 * size;
  return {Eigen::Vector3d(-h, -h, 0), Eigen::Vector3d(h, -h, 0), Eigen::Vector3d(h, h, 0), Eigen::Vector3d(-h, h, 0)};
}

}  // namespace tagloc
