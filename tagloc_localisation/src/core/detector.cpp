#include "tagloc_localisation/detector.h"

#include <apriltag/apriltag.h>
#include <apriltag/common/image_u8.h>
#include <apriltag/common/zarray.h>
extern "C"  // the family headers of AprilTag 3 as Debian bullseye ships it have no extern "C" of their own
{
#include <apriltag/tag16h5.h>
#include <apriltag/tag25h9.h>
#include <apriltag/tag36h11.h>
#include <apriltag/tagCircle21h7.h>
#include <apriltag/tagCircle49h12.h>
#include <apriltag/tagCustom48h12.h>
#include <apriltag/tagStandard41h12.h>
#include <apriltag/tagStandard52h13.h>
}

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <memory>
#include <mutex>
#include <sstream>
#include <unordered_map>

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

/// A grey level where the sensor no longer follows the light: its full scale (255) or 0.
inline bool saturatedGrey(uint8_t v)
{
  return v == 0 || v == 255;
}

/// Bilinear grey value at (x, y), OpenCV pixel centres; false outside the image (and for NaN). *saturated
/// (optional) is set when one of the four pixels read is saturatedGrey(); *noise_share (optional) is the share of
/// one pixel's noise variance the read keeps, the sum of its four weights squared (1 on a pixel's centre, 1/4 midway
/// between four).
inline bool bilinear(const cv::Mat& gray, double x, double y, double* value, bool* saturated = nullptr,
                     double* noise_share = nullptr)
{
  if (!(x >= 0.0 && y >= 0.0 && x < gray.cols - 1.0 && y < gray.rows - 1.0))
  {
    return false;
  }
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const double fx = x - x0, fy = y - y0;
  const uint8_t* r0 = gray.ptr<uint8_t>(y0) + x0;
  const uint8_t* r1 = r0 + gray.step[0];
  *value = (1.0 - fy) * ((1.0 - fx) * r0[0] + fx * r0[1]) + fy * ((1.0 - fx) * r1[0] + fx * r1[1]);
  if (noise_share)
  {
    *noise_share = ((1.0 - fx) * (1.0 - fx) + fx * fx) * ((1.0 - fy) * (1.0 - fy) + fy * fy);
  }
  if (saturated && (saturatedGrey(r0[0]) || saturatedGrey(r0[1]) || saturatedGrey(r1[0]) || saturatedGrey(r1[1])))
  {
    *saturated = true;
  }
  return true;
}

/// A line through `point` along the unit vector `direction`; with a fit, the variances of its perpendicular offset
/// at `point` and of its angle (fit-plane units), from the scatter of the fitted points.
struct Line2
{
  Eigen::Vector2d point, direction;
  double var_offset = 0.0, var_angle = 0.0;
};

/// Intersection of two lines; false when they are (nearly) parallel.
bool intersect(const Line2& a, const Line2& b, Eigen::Vector2d* p)
{
  // a.point + s a.direction = b.point + r b.direction
  const double det = -a.direction.x() * b.direction.y() + b.direction.x() * a.direction.y();
  if (std::abs(det) < 1e-3)
  {
    return false;
  }
  const Eigen::Vector2d rhs = b.point - a.point;
  const double s = (-rhs.x() * b.direction.y() + b.direction.x() * rhs.y()) / det;
  *p = a.point + s * a.direction;
  return true;
}

// Corner refinement constants (refineCorners()).
constexpr int kEdgeSamples = 32;                     // points per edge (libapriltag uses max(16, length / 8))
constexpr double kEdgeEndFraction = 0.15;            // no samples this close to a corner (fraction of the edge)
constexpr double kProfileStepPx = 0.5;               // step of the grey profile across the edge
constexpr double kMaxSearchPx = 2.0;                 // half-range of the profile (also at most half a bit)
constexpr int kMaxFitSteps = 4;                      // the edge fit's largest half-range, steps
constexpr int kMaxWidthSteps = 8;                    // the edge-width measurement's largest half-range, steps (4 px)
constexpr int kMaxProfile = 2 * kMaxWidthSteps + 3;  // profile samples for the largest half-range
constexpr double kConvergedPx = 1e-6;                // stop when no corner moves more than this
constexpr int kMaxIterations = 60;
constexpr double kMaxCornerMotionPx = 2.0;     // farther from libapriltag's corner: refinement rejected
constexpr double kStripHalfWidth = 0.75;       // fitClippedEdges(): pixels this close to a profile line take part (px)
constexpr double kMinClippedFitMass = 48.0;    // fitClippedEdges(): the least summed pixel weight of a fit
constexpr int kMaxClippedFitIterations = 30;   // fitClippedEdges(): Levenberg-Marquardt steps at most (a fit that
                                               // has not settled by then creeps along a flat blur: given up)
constexpr double kClippedFitSettledPx = 1e-3;  // fitClippedEdges(): converged when no line would move more at its
                                               // pixels, nor a blur by this fraction (20 times below corner noise)

/**
 * The plane the edges are straight in, and its map to pixels: the undistorted normalised image plane of a camera
 * with distortion, else the pixels themselves (identity, exactly).
 */
struct FitPlane
{
  const CameraModel* camera = nullptr;  // nullptr: identity

  Eigen::Vector2d toPixel(const Eigen::Vector2d& m) const
  {
    return camera ? camera->distortNormalised(m) : m;
  }
  Eigen::Vector2d fromPixel(const Eigen::Vector2d& px) const
  {
    return camera ? camera->undistortToNormalised(px) : px;
  }
  /// d pixel / d m at m (the camera's distortion Jacobian; the identity without a camera)
  Eigen::Matrix2d jacobian(const Eigen::Vector2d& m) const
  {
    return camera ? camera->distortionJacobian(m) : Eigen::Matrix2d::Identity();
  }
};

/// Unit normal of the edge a -> b pointing away from `centre` (all in one plane).
Eigen::Vector2d outwardNormal(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& centre)
{
  const Eigen::Vector2d d = (b - a).normalized();
  Eigen::Vector2d n(d.y(), -d.x());
  if (n.dot(0.5 * (a + b) - centre) < 0.0)
  {
    n = -n;
  }
  return n;
}

/// Where one profile across an edge was read: the fit-plane point m, its pixel p, d pixel / d m there, and the
/// edge's outward normal in pixels.
struct ProfileSample
{
  Eigen::Vector2d m, p, normal;
  Eigen::Matrix2d J;
};

/// Distance between neighbouring profiles of kEdgeSamples along the edge a -> b of the fit plane, pixels.
double profileSpacingPx(const FitPlane& plane, const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  return (1.0 - 2.0 * kEdgeEndFraction) * (plane.toPixel(b) - plane.toPixel(a)).norm() / kEdgeSamples;
}

/// Where the profile j of kEdgeSamples across the edge a -> b of the fit plane (outward normal n) is read.
ProfileSample profileSample(const FitPlane& plane, const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                            const Eigen::Vector2d& n, int j)
{
  ProfileSample s;
  const double f = kEdgeEndFraction + (1.0 - 2.0 * kEdgeEndFraction) * (j + 0.5) / kEdgeSamples;
  s.m = a + f * (b - a);
  s.p = plane.toPixel(s.m);
  s.J = plane.jacobian(s.m);
  // the edge's normal in pixels: perpendicular to its pixel tangent, on the outer side
  const Eigen::Vector2d tangent = (s.J * (b - a).normalized()).normalized();
  s.normal = Eigen::Vector2d(tangent.y(), -tangent.x());
  if (s.normal.dot(s.J * n) < 0.0)
  {
    s.normal = -s.normal;
  }
  return s;
}

/**
 * The grey profile across the edge a -> b of the fit plane (outward normal n) at sample j of kEdgeSamples: 2 steps + 3
 * bilinear reads at t_i = (i - steps - 1) kProfileStepPx along the edge's outward normal in pixels; *where (optional)
 * says where it was read; *saturated (optional) is set when a read touched a saturated pixel. False when a read
 * leaves the image.
 */
bool readProfile(const cv::Mat& gray, const FitPlane& plane, const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                 const Eigen::Vector2d& n, int j, int steps, double* profile, ProfileSample* where = nullptr,
                 bool* saturated = nullptr)
{
  const ProfileSample s = profileSample(plane, a, b, n, j);
  for (int i = 0; i < 2 * steps + 3; ++i)
  {
    const double t = (i - steps - 1) * kProfileStepPx;
    if (!bilinear(gray, s.p.x() + t * s.normal.x(), s.p.y() + t * s.normal.y(), &profile[i], saturated))
    {
      return false;
    }
  }
  if (where)
  {
    *where = s;
  }
  return true;
}

/**
 * Fits the edge a -> b of the fit plane (outward normal n there): at kEdgeSamples points the grey profile across
 * the edge, in pixels (t in [-steps h, steps h] along the edge's pixel normal), gives the centroid of the gradient
 * of sign `polarity` (+1: brighter outside); the points, mapped back to the fit plane, get a line weighted by each
 * one's gradient mass. With polarity 0, only measures the contrast: *contrast_out = the summed grey difference
 * outside - inside. *saturated_share (optional): the share of the profiles read that touched a saturated pixel
 * (0-1).
 */
bool fitEdge(const cv::Mat& gray, const FitPlane& plane, const Eigen::Vector2d& a, const Eigen::Vector2d& b,
             const Eigen::Vector2d& n, int steps, int polarity, Line2* line, double* contrast_out = nullptr,
             double* saturated_share = nullptr)
{
  const double h = kProfileStepPx;
  const int np = 2 * steps + 3;  // profile at t_i = (i - steps - 1) h, i = 0 .. np - 1
  double profile[kMaxProfile];
  double sw = 0.0, contrast = 0.0;
  Eigen::Vector2d sp = Eigen::Vector2d::Zero();
  Eigen::Matrix2d spp = Eigen::Matrix2d::Zero();
  int used = 0, read = 0, touched = 0;
  for (int j = 0; j < kEdgeSamples; ++j)
  {
    ProfileSample at;
    bool clipped = false;
    if (!readProfile(gray, plane, a, b, n, j, steps, profile, &at, saturated_share ? &clipped : nullptr))
    {
      continue;
    }
    ++read;
    touched += clipped;
    contrast += profile[np - 1] - profile[0];
    if (polarity == 0)
    {
      continue;
    }
    double w_sum = 0.0, wt_sum = 0.0;
    for (int i = 1; i < np - 1; ++i)
    {
      const double w = std::max(0.0, polarity * (profile[i + 1] - profile[i - 1]));
      w_sum += w;
      wt_sum += w * (i - steps - 1) * h;
    }
    if (w_sum <= 0.0)
    {
      continue;
    }
    const Eigen::Vector2d offset_px = (wt_sum / w_sum) * at.normal;
    const Eigen::Vector2d q =
        plane.camera ? Eigen::Vector2d(at.m + at.J.inverse() * offset_px) : Eigen::Vector2d(at.p + offset_px);
    sw += w_sum;
    sp += w_sum * q;
    spp += w_sum * q * q.transpose();
    ++used;
  }
  if (contrast_out)
  {
    *contrast_out = contrast;
  }
  if (saturated_share)
  {
    *saturated_share = read > 0 ? static_cast<double>(touched) / read : 0.0;
  }
  if (polarity == 0)
  {
    return true;
  }
  if (used < 4 || sw <= 0.0)
  {
    return false;
  }
  const Eigen::Vector2d mean = sp / sw;
  const Eigen::Matrix2d cov = spp / sw - mean * mean.transpose();
  // Direction: the eigenvector of the larger eigenvalue of the 2x2 covariance, in closed form.
  const double tr = cov.trace(), det = cov(0, 0) * cov(1, 1) - cov(0, 1) * cov(1, 0);
  const double big = 0.5 * tr + std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
  Eigen::Vector2d dir = std::abs(cov(0, 1)) > 1e-300
                            ? Eigen::Vector2d(big - cov(1, 1), cov(0, 1))
                            : (cov(0, 0) >= cov(1, 1) ? Eigen::Vector2d(1.0, 0.0) : Eigen::Vector2d(0.0, 1.0));
  dir.normalize();
  if (dir.dot(b - a) < 0.0)
  {
    dir = -dir;
  }
  line->point = mean;
  line->direction = dir;
  // Scatter about the line: perpendicular (the eigenvalue left over) and along it; points closer than a pixel
  // apart read the same pixels, so at most one independent point per pixel of the sampled length counts.
  const double var_perp = std::max(0.0, tr - big);
  const double var_along = std::max(1e-12, big);
  const double sampled_px = (1.0 - 2.0 * kEdgeEndFraction) * (plane.toPixel(b) - plane.toPixel(a)).norm();
  const double n_eff = std::max(2.0, std::min(static_cast<double>(used), sampled_px));
  const double s2 = var_perp * used / std::max(1, used - 2);
  line->var_offset = s2 / n_eff;
  line->var_angle = s2 / (n_eff * var_along);
  return true;
}

/**
 * The standard normal distribution function *P and density *p at x: cubic Hermite interpolation of a table of both
 * (and of their derivatives, the density and -x times it) every 1/256 over [-8, 8] (error below 1e-12); outside, 0 or
 * 1 and 0. The clipped-edge fit evaluates them millions of times a second.
 */
inline void normalTerms(double x, double* P, double* p)
{
  constexpr int kPerUnit = 256;
  constexpr double kRange = 8.0;
  constexpr int kSize = static_cast<int>(2 * kRange * kPerUnit) + 1;
  struct Table
  {
    std::vector<double> P, p;
    Table() : P(kSize), p(kSize)
    {
      for (int i = 0; i < kSize; ++i)
      {
        const double x = -kRange + static_cast<double>(i) / kPerUnit;
        P[i] = 0.5 * std::erfc(-x * M_SQRT1_2);
        p[i] = std::exp(-0.5 * x * x) * (0.5 * M_2_SQRTPI * M_SQRT1_2);
      }
    }
  };
  static const Table table;
  if (!(x > -kRange))
  {
    *P = 0.0;
    *p = 0.0;
    return;
  }
  if (!(x < kRange))
  {
    *P = 1.0;
    *p = 0.0;
    return;
  }
  const double u = (x + kRange) * kPerUnit;
  const int i = std::min(static_cast<int>(u), kSize - 2);
  const double s = u - i, h = 1.0 / kPerUnit;
  const double x0 = -kRange + static_cast<double>(i) / kPerUnit, x1 = x0 + h;
  // Hermite basis on [0, 1]
  const double s2 = s * s, s3 = s2 * s;
  const double h00 = 2.0 * s3 - 3.0 * s2 + 1.0, h10 = s3 - 2.0 * s2 + s, h01 = -2.0 * s3 + 3.0 * s2, h11 = s3 - s2;
  const double p0 = table.p[i], p1 = table.p[i + 1];
  *P = h00 * table.P[i] + h10 * h * p0 + h01 * table.P[i + 1] + h11 * h * p1;
  *p = h00 * p0 + h10 * h * (-x0 * p0) + h01 * p1 + h11 * h * (-x1 * p1);
}

/**
 * The grey of a pixel at distance t (px) from a straight step edge, as a fraction of the step (*F), its derivative in
 * t (*f) and in log sigma (*g): the step blurred by a Gaussian of `sigma` px and averaged over the pixel's square,
 * whose widths along the edge's normal are `wide` and `narrow` (|n_x| and |n_y|, the larger first). The square's
 * narrow width is folded into the Gaussian (variance narrow^2 / 12; it is at most 0.71 px, where the two differ by
 * under 1 % of the step), the wide one kept as a box: F = s / wide (Phi1((t + wide / 2) / s) - Phi1((t - wide / 2) /
 * s)), s^2 = sigma^2 + narrow^2 / 12, Phi1 = x Phi + phi the integral of the normal distribution function.
 */
void pixelFootprintStep(double t, double sigma, double wide, double narrow, double* F, double* f, double* g)
{
  const double s = std::sqrt(sigma * sigma + narrow * narrow / 12.0);
  const double h = 0.5 * wide;
  const double x0 = (t + h) / s, x1 = (t - h) / s;
  double P0, p0, P1, p1;
  normalTerms(x0, &P0, &p0);
  normalTerms(x1, &P1, &p1);
  *F = s / wide * ((x0 * P0 + p0) - (x1 * P1 + p1));
  *f = (P0 - P1) / wide;
  // d [s Phi1(u / s)] / d s = phi(u / s); d s / d log sigma = sigma^2 / s
  *g = (p0 - p1) / wide * sigma * sigma / s;
}

/// One pixel read by fitClippedEdges(): its distance along the profile's normal from the edge's current line (px),
/// d distance / d offset and d distance / d angle of the line, its place along the edge (-1 .. 1), its grey, and its
/// square's widths across the edge (pixelFootprintStep()).
struct EdgePixel
{
  double t, c, cu, v, grey, wide, narrow;
  // per profile strip 1 - the distance from the profile line / kStripHalfWidth, tapered over the reach's last half
  // pixel; summed over the strips that reach the pixel (t, c, cu, v, wide and narrow are their weighted means)
  double weight;
};

/// The pixels of one edge for fitClippedEdges(), and what they say about it.
struct EdgePixels
{
  std::vector<EdgePixel> pixels;              // saturated ones included (the model knows the clip)
  int saturated_low = 0, saturated_high = 0;  // pixels at 0, at 255
  Eigen::Vector2d normal;                     // the line's outward normal, fit plane
  double shared = 1.0;                        // profile strips per pixel along the edge (at least 1)
  double max_c = 0.0, max_cu = 0.0;           // the largest |c| and |cu| of the pixels (px per unit offset, angle)
};

/**
 * The pixels within kStripHalfWidth of each of the kEdgeSamples profile lines across the edge a -> b of the fit
 * plane (outward normal n; *line its fitEdge() line, through a and b) and within the profile's reach of it (steps h +
 * 0.5 px), weighted 1 - their distance from the profile line / kStripHalfWidth and tapered to 0 over the reach's
 * last half pixel (so that the fit changes continuously with the corners); a pixel that several strips reach (a
 * short edge's strips overlap) is one entry with their weights summed, which gives the fit's cost the same value to
 * first order at fewer pixels. False when a strip leaves the image.
 */
bool gatherEdgePixels(const cv::Mat& gray, const FitPlane& plane, const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                      const Eigen::Vector2d& n, int steps, const Line2& line, EdgePixels* out)
{
  const double reach = steps * kProfileStepPx + 0.5;
  out->normal = Eigen::Vector2d(-line.direction.y(), line.direction.x());
  if (out->normal.dot(n) < 0.0)
  {
    out->normal = -out->normal;
  }
  out->pixels.clear();
  out->pixels.reserve(kEdgeSamples * 12);
  std::unordered_map<long, int> index;  // pixel (row-major) -> its entry
  index.reserve(kEdgeSamples * 12);
  out->saturated_low = 0;
  out->saturated_high = 0;
  out->max_c = 0.0;
  out->max_cu = 0.0;
  for (int j = 0; j < kEdgeSamples; ++j)
  {
    const ProfileSample at = profileSample(plane, a, b, n, j);
    const double c = at.normal.dot(at.J * out->normal);
    const double u = (at.m - line.point).dot(line.direction);
    const double v = (2.0 * j + 1.0) / kEdgeSamples - 1.0;
    const double wide = std::max(std::abs(at.normal.x()), std::abs(at.normal.y()));
    const double narrow = std::min(std::abs(at.normal.x()), std::abs(at.normal.y()));
    const Eigen::Vector2d tangent(-at.normal.y(), at.normal.x());
    const int x0 = static_cast<int>(std::floor(at.p.x() - reach - 1.0));
    const int y0 = static_cast<int>(std::floor(at.p.y() - reach - 1.0));
    const int x1 = static_cast<int>(std::ceil(at.p.x() + reach + 1.0));
    const int y1 = static_cast<int>(std::ceil(at.p.y() + reach + 1.0));
    if (x0 < 0 || y0 < 0 || x1 >= gray.cols || y1 >= gray.rows)
    {
      return false;
    }
    for (int y = y0; y <= y1; ++y)
    {
      const uint8_t* row = gray.ptr<uint8_t>(y);
      for (int x = x0; x <= x1; ++x)
      {
        const Eigen::Vector2d d(x - at.p.x(), y - at.p.y());
        const double t = d.dot(at.normal);
        // weights that go to 0 at the strip's borders: the fit is a continuous function of the corners
        const double weight = std::min(1.0 - std::abs(d.dot(tangent)) / kStripHalfWidth, 2.0 * (reach - std::abs(t)));
        if (!(weight > 0.0))
        {
          continue;
        }
        // a pixel within reach of several profile lines is one entry, its weights summed and its place averaged
        const double w = std::min(1.0, weight);
        const auto found = index.emplace(static_cast<long>(y) * gray.cols + x, static_cast<int>(out->pixels.size()));
        if (found.second)
        {
          out->saturated_low += row[x] == 0;
          out->saturated_high += row[x] == 255;
          out->pixels.push_back({w * t, w * c, w * c * u, w * v, static_cast<double>(row[x]), w * wide, w * narrow, w});
        }
        else
        {
          EdgePixel& e = out->pixels[found.first->second];
          e.t += w * t;
          e.c += w * c;
          e.cu += w * c * u;
          e.v += w * v;
          e.wide += w * wide;
          e.narrow += w * narrow;
          e.weight += w;
        }
        out->max_c = std::max(out->max_c, std::abs(c));
        out->max_cu = std::max(out->max_cu, std::abs(c * u));
      }
    }
  }
  for (EdgePixel& e : out->pixels)
  {
    const double inv = 1.0 / e.weight;
    e.t *= inv;
    e.c *= inv;
    e.cu *= inv;
    e.v *= inv;
    e.wide *= inv;
    e.narrow *= inv;
  }
  out->shared = std::max(1.0, 1.0 / std::max(profileSpacingPx(plane, a, b), 1e-3));
  return true;
}

/**
 * The edges of one tag fitted to their pixels (gatherEdgePixels()), for the edges whose profiles read saturated
 * pixels (a white above the sensor's full scale, a black at 0). There the gradient's saturated half is cut off and
 * its centroid moves toward the other side; the blurred step is symmetric about the edge, so a model of it keeps
 * the edge where it is. Each pixel's grey is modelled as the expected value of mu + noise clipped to 0-255, mu = dark +
 * contrast Phi(polarity (t - t0)) with Phi the step blurred by a Gaussian of sigma and averaged over the pixel's
 * square (pixelFootprintStep()), t0 the edge's line moved by (offset, angle) in the fit plane as seen along the
 * pixel's profile normal, dark and contrast each varying linearly along the edge, each pixel weighted as gathered;
 * the noise is the spread of the grey on the dark sides, weights rising from 1 to 2 px from the edges. One sigma for
 * each pair of opposite edges: the lower part of a step alone does not tell its blur from its height, and the less
 * saturated edge of the pair measures it (opposite edges are nearly parallel, so a motion blur widens both alike);
 * all four edges take part; an edge saturated on both sides (its black at 0 and its white at 255) is left out, as
 * nothing tells its step's height. Levenberg-Marquardt from the lines, the grey levels either side and sigma 0.7 px,
 * until the Gauss-Newton step moves no line by more than kClippedFitSettledPx at its pixels and no blur by that
 * fraction, or no damped step lowers the cost (at most kMaxClippedFitIterations). A line is replaced (variances: the
 * fit's residual variance times the inverse normal matrix, times EdgePixels::shared) when its edge read a saturated
 * pixel and its white is above full scale (or its black below 0) by more than twice the noise: even a step clipped in
 * its top few per cent moves the centroid toward the dark side by 0.03-0.05 px, by more where the light on the tag is
 * brighter, which skews a small tag's outline as a tilt of degrees does. False (lines unchanged) when the pixels'
 * weights sum to less than kMinClippedFitMass, or the fit does not converge to a sigma of 0.2-3 px, positive
 * contrasts and edges within a pixel of their lines.
 */
bool fitClippedEdges(const std::array<EdgePixels, 4>& edges, int polarity, std::array<Line2, 4>* lines)
{
  constexpr int kPerEdge = 6;           // offset, angle, dark and its slope along the edge, contrast and its slope
  constexpr int kSigma = 4 * kPerEdge;  // then log sigma of edges 0 and 2, of edges 1 and 3
  constexpr int kParams = kSigma + 2;
  using Vector = Eigen::Matrix<double, kParams, 1>;
  using Matrix = Eigen::Matrix<double, kParams, kParams>;
  Vector x = Vector::Zero();
  double side = 0.0, side2 = 0.0, n_side = 0.0, mass = 0.0;
  // an edge saturated on both sides says nothing of its step's height: left out
  std::array<bool, 4> used{};
  for (int k = 0; k < 4; ++k)
  {
    used[k] = !edges[k].pixels.empty() && (edges[k].saturated_low == 0 || edges[k].saturated_high == 0);
  }
  for (int k = 0; k < 4; ++k)
  {
    if (!used[k])
    {
      continue;
    }
    double inner = 0.0, outer = 0.0;
    int n_inner = 0, n_outer = 0;
    for (const auto& p : edges[k].pixels)
    {
      if (polarity * p.t < -1.0)
      {
        inner += p.grey;
        ++n_inner;
        // the noise where the step has settled, weights rising from 1 to 2 px inside
        const double w = p.weight * std::min(1.0, -polarity * p.t - 1.0);
        if (p.grey > 0.0 && p.grey < 255.0)
        {
          side += w * p.grey;
          side2 += w * p.grey * p.grey;
          n_side += w;
        }
      }
      else if (polarity * p.t > 1.0)
      {
        outer += p.grey;
        ++n_outer;
      }
      mass += p.weight;
    }
    const double dark0 = n_inner ? inner / n_inner : 0.0;
    const double bright0 = n_outer ? outer / n_outer : 255.0;
    x[kPerEdge * k + 2] = dark0;
    x[kPerEdge * k + 4] = std::max(1.0, bright0 - dark0);
  }
  x[kSigma] = x[kSigma + 1] = std::log(0.7);
  if (mass < kMinClippedFitMass)
  {
    return false;
  }
  const double noise =
      n_side >= 4.0 ? std::max(0.5, std::sqrt(std::max(0.0, side2 / n_side - (side / n_side) * (side / n_side)))) : 2.0;
  const auto evaluate = [&](const Vector& v, Matrix* H, Vector* g)
  {
    const double sigmas[2] = {std::exp(v[kSigma]), std::exp(v[kSigma + 1])};
    double cost = 0.0;
    if (H)
    {
      H->setZero();
      g->setZero();
    }
    for (int k = 0; k < 4; ++k)
    {
      const int o = kPerEdge * k, os = kSigma + k % 2;
      const double sigma = sigmas[k % 2];
      if (!used[k])
      {
        if (H)
        {
          H->block<kPerEdge, kPerEdge>(o, o).setIdentity();
        }
        continue;
      }
      for (const auto& p : edges[k].pixels)
      {
        const double t0 = p.c * v[o] + p.cu * v[o + 1];
        const double z = polarity * (p.t - t0);
        double F, f, dF;
        pixelFootprintStep(z, sigma, p.wide, p.narrow, &F, &f, &dF);
        const double contrast = v[o + 4] + v[o + 5] * p.v;
        const double mu = v[o + 2] + v[o + 3] * p.v + contrast * F;
        // the expected grey of mu + noise clipped to 0 .. 255 (clip(X) = max(X, 0) - max(X - 255, 0)), and its
        // derivative in mu (mu itself more than 8 noise sigmas inside)
        double expected = mu, dmu = 1.0;
        const double q0 = mu / noise, q1 = (mu - 255.0) / noise;
        if (q0 < 8.0 || q1 > -8.0)
        {
          double Q0, p0, Q1, p1;
          normalTerms(q0, &Q0, &p0);
          normalTerms(q1, &Q1, &p1);
          expected = mu * Q0 + noise * p0 - ((mu - 255.0) * Q1 + noise * p1);
          dmu = Q0 - Q1;
        }
        const double r = p.grey - expected;
        cost += p.weight * r * r;
        if (H)
        {
          const double dt0 = -polarity * contrast * f;
          Eigen::Matrix<double, kPerEdge, 1> J;
          J << dt0 * p.c, dt0 * p.cu, 1.0, p.v, F, F * p.v;
          J *= dmu;
          const double Js = dmu * contrast * dF;
          H->block<kPerEdge, kPerEdge>(o, o) += p.weight * J * J.transpose();
          H->block<kPerEdge, 1>(o, os) += p.weight * J * Js;
          (*H)(os, os) += p.weight * Js * Js;
          g->segment<kPerEdge>(o) += p.weight * J * r;
          (*g)[os] += p.weight * Js * r;
        }
      }
    }
    if (H)
    {
      H->block<2, kSigma>(kSigma, 0) = H->block<kSigma, 2>(0, kSigma).transpose();
      for (int i = kSigma; i < kParams; ++i)
      {
        if (!((*H)(i, i) > 0.0))
        {
          (*H)(i, i) = 1.0;  // no edge of that direction in the fit
        }
      }
    }
    return cost;
  };
  Matrix H;
  Vector g;
  double cost = evaluate(x, &H, &g);
  double lambda = 1e-3;
  bool converged = false;
  // converged when the undamped (Gauss-Newton) step would move no line by more than kClippedFitSettledPx at its
  // pixels (offset and angle are in the fit plane's units: d t / d offset = c, d t / d angle = c u) and no blur by
  // that fraction
  const auto settled = [&]()
  {
    Matrix A = H;
    A.diagonal().array() += 1e-12;
    const Vector step = A.ldlt().solve(g);
    double moved = std::max(std::abs(step[kSigma]), std::abs(step[kSigma + 1]));
    for (int k = 0; k < 4; ++k)
    {
      moved = std::max(
          moved, edges[k].max_c * std::abs(step[kPerEdge * k]) + edges[k].max_cu * std::abs(step[kPerEdge * k + 1]));
    }
    return step.allFinite() && moved < kClippedFitSettledPx;
  };
  for (int iteration = 0; iteration < kMaxClippedFitIterations && !converged; ++iteration)
  {
    Matrix A = H;
    A.diagonal() *= 1.0 + lambda;
    A.diagonal().array() += 1e-12;
    const Vector step = A.ldlt().solve(g);
    if (!step.allFinite())
    {
      return false;
    }
    const Vector next = x + step;
    Matrix H_next;
    Vector g_next;
    const double next_cost = evaluate(next, &H_next, &g_next);
    if (next_cost <= cost)
    {
      x = next;
      cost = next_cost;
      H = H_next;
      g = g_next;
      lambda = std::max(1e-9, 0.1 * lambda);
    }
    else
    {
      lambda *= 10.0;
    }
    // settled, or at a minimum that no damped step improves (the cost's resolution; a flat direction there shows in
    // the covariance)
    converged = settled() || lambda > 1e8;
  }
  for (int k = 0; k < 4; ++k)
  {
    const double sigma = std::exp(x[kSigma + k % 2]);
    if (!converged || (used[k] && !(sigma >= 0.2 && sigma <= 3.0)))
    {
      return false;
    }
  }
  const Matrix C = H.ldlt().solve(Matrix::Identity()) * (cost / std::max(1.0, mass - kParams));
  std::array<Line2, 4> out = *lines;
  bool any = false;
  for (int k = 0; k < 4; ++k)
  {
    const int o = kPerEdge * k;
    if (!used[k])
    {
      continue;
    }
    if (!(std::abs(x[o + 5]) < x[o + 4]) || !(std::abs(x[o] * edges[k].max_c) <= 1.0))
    {
      return false;
    }
    const double margin = 2.0 * noise;
    const bool clipped =
        x[o + 2] + x[o + 4] + std::abs(x[o + 5]) > 255.0 + margin || x[o + 2] - std::abs(x[o + 3]) < -margin;
    if (edges[k].saturated_low + edges[k].saturated_high == 0 || !clipped)
    {
      continue;
    }
    out[k].point += x[o] * edges[k].normal;
    out[k].direction = (out[k].direction + x[o + 1] * edges[k].normal).normalized();
    out[k].var_offset = C(o, o) * edges[k].shared;
    out[k].var_angle = C(o + 1, o + 1) * edges[k].shared;
    any = true;
  }
  if (any)
  {
    *lines = out;
  }
  return any;
}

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

namespace
{
/// Family `name` opened, when it has a code `id`; nullptr otherwise.
std::unique_ptr<FamilyHandle> familyWithCode(const std::string& name, int id)
{
  const FamilyEntry* e = findFamily(name);
  if (!e)
  {
    return nullptr;
  }
  auto h = std::make_unique<FamilyHandle>(e);
  if (!h->family || id < 0 || id >= static_cast<int>(h->family->ncodes))
  {
    return nullptr;
  }
  return h;
}

/// The printed image of code `id` of family f (tagBitmap()).
cv::Mat drawBitmap(const apriltag_family_t* f, int id)
{
  // Drawn from the family's layout rather than with apriltag_to_image, whose output differs between libapriltag
  // releases (bullseye's draws the black border white and the white ring black). Black everywhere, a one-bit white ring
  // just outside the black border (normal families) or just inside the data ring (reversed-border families), then
  // the code's 1-bits in white at (bit_x, bit_y) from the border's top-left corner. Bit coordinates of
  // reversed-border families can be negative; libapriltag stores them in unsigned fields.
  const int total = f->total_width;
  const int border = f->width_at_border;
  cv::Mat out(total, total, CV_8UC1, cv::Scalar(0));
  const int ring = border + (f->reversed_border ? 0 : 2);
  const int ring_start = (total - ring) / 2;
  const int ring_end = ring_start + ring - 1;
  for (int r = ring_start; r <= ring_end; ++r)
  {
    for (int c = ring_start; c <= ring_end; ++c)
    {
      if (r == ring_start || r == ring_end || c == ring_start || c == ring_end)
      {
        out.at<uint8_t>(r, c) = 255;
      }
    }
  }
  const int border_start = (total - border) / 2;
  const uint64_t code = f->codes[id];
  for (uint32_t i = 0; i < f->nbits; ++i)
  {
    if ((code >> (f->nbits - 1 - i)) & 1u)
    {
      const int x = static_cast<int32_t>(f->bit_x[i]) + border_start;
      const int y = static_cast<int32_t>(f->bit_y[i]) + border_start;
      if (x >= 0 && x < total && y >= 0 && y < total)
      {
        out.at<uint8_t>(y, x) = 255;
      }
    }
  }
  return out;
}

/// A tag's printed image and the bits of it that a quarter, half or three-quarter turn changes (only those tell the
/// turns apart: the border and the margin read the same in all four).
struct TagImage
{
  cv::Mat bitmap, informative;
};

TagImage makeTagImage(const apriltag_family_t* f, int id)
{
  TagImage t;
  t.bitmap = drawBitmap(f, id);
  cv::Mat r90, r180, r270;
  cv::rotate(t.bitmap, r90, cv::ROTATE_90_CLOCKWISE);
  cv::rotate(t.bitmap, r180, cv::ROTATE_180);
  cv::rotate(t.bitmap, r270, cv::ROTATE_90_COUNTERCLOCKWISE);
  t.informative = (t.bitmap != r90) | (t.bitmap != r180) | (t.bitmap != r270);
  return t;
}

/**
 * The cyclic shift s for which corners[(k + s) % 4] is the detection's corner k as the tag's printed image says: the
 * grey level at the centre of every bit of the image's bitmap that a turn changes, mapped into the image through the
 * homography of the border's corners, is compared with the bitmap for the four shifts, and the shift with the largest
 * contrast (mean grey of the white bits less that of the black ones) wins. libapriltag's own order is kept unless
 * another shift has more than twice its contrast (bullseye's libapriltag returns some views' corners turned by 180
 * deg).
 */
int shiftFromBitmap(const cv::Mat& gray, const std::array<Eigen::Vector2d, 4>& corners, const TagImage& image,
                    int width_at_border)
{
  const cv::Mat& bitmap = image.bitmap;
  const int total = bitmap.cols;
  const double lo = 0.5 * (total - width_at_border) - 0.5, hi = 0.5 * (total + width_at_border) - 0.5;
  // bitmap corners (cell-centre coordinates, y down) of the tag-frame corners (-h,-h), (h,-h), (h,h), (-h,h)
  const cv::Point2f src[4] = {{static_cast<float>(lo), static_cast<float>(hi)},
                              {static_cast<float>(hi), static_cast<float>(hi)},
                              {static_cast<float>(hi), static_cast<float>(lo)},
                              {static_cast<float>(lo), static_cast<float>(lo)}};
  double contrast[4] = {0.0, 0.0, 0.0, 0.0};
  for (int shift = 0; shift < 4; ++shift)
  {
    cv::Point2f dst[4];
    for (int k = 0; k < 4; ++k)
    {
      dst[k] = cv::Point2f(static_cast<float>(corners[(k + shift) % 4].x()),
                           static_cast<float>(corners[(k + shift) % 4].y()));
    }
    const cv::Mat H = cv::getPerspectiveTransform(src, dst);
    double sum[2] = {0.0, 0.0};
    int n[2] = {0, 0};
    for (int by = 0; by < total; ++by)
    {
      for (int bx = 0; bx < total; ++bx)
      {
        if (!image.informative.at<uint8_t>(by, bx))
        {
          continue;
        }
        const double w = H.at<double>(2, 0) * bx + H.at<double>(2, 1) * by + H.at<double>(2, 2);
        const double x = (H.at<double>(0, 0) * bx + H.at<double>(0, 1) * by + H.at<double>(0, 2)) / w;
        const double y = (H.at<double>(1, 0) * bx + H.at<double>(1, 1) * by + H.at<double>(1, 2)) / w;
        double v = 0.0;
        if (w > 0.0 && bilinear(gray, x, y, &v))
        {
          const int white = bitmap.at<uint8_t>(by, bx) > 127 ? 1 : 0;
          sum[white] += v;
          ++n[white];
        }
      }
    }
    contrast[shift] = n[0] > 0 && n[1] > 0 ? sum[1] / n[1] - sum[0] / n[0] : 0.0;
  }
  int best = 0;
  for (int shift = 1; shift < 4; ++shift)
  {
    best = contrast[shift] > contrast[best] ? shift : best;
  }
  return best != 0 && contrast[best] > 2.0 * std::max(0.0, contrast[0]) ? best : 0;
}
}  // namespace

int cornerOrderShift(const cv::Mat& gray, const std::array<Eigen::Vector2d, 4>& corners, const std::string& family,
                     int id)
{
  const auto h = familyWithCode(family, id);
  if (!h || gray.empty() || gray.type() != CV_8UC1)
  {
    return 0;
  }
  return shiftFromBitmap(gray, corners, makeTagImage(h->family, id), h->family->width_at_border);
}

cv::Mat tagBitmap(const std::string& family, int id)
{
  const auto h = familyWithCode(family, id);
  return h ? drawBitmap(h->family, id) : cv::Mat();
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
  std::mutex mutex;  // libapriltag's detector is not re-entrant; also guards images
  mutable cv::Mat scratch;
  std::unordered_map<int, TagImage> images;  ///< each detected id's printed image, made the first time it is seen

  const TagImage& imageOf(int id)
  {
    auto it = images.find(id);
    if (it == images.end())
    {
      it = images.emplace(id, makeTagImage(family.family, id)).first;
    }
    return it->second;
  }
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

std::vector<Detection> Detector::detect(const cv::Mat& gray, const cv::Rect& roi_in, const CameraModel* camera) const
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
  cv::Size quad_input = view.size();  // what libapriltag gets: the view, or the view padded (below)
#ifdef TAGLOC_APRILTAG_SMALL_CLUSTER_POOL
  // This libapriltag (Debian bullseye's 0.10.0) keeps its gradient clusters in pools of 2048 whose table, on the
  // stack, has 0.04 x (quad image area) / 2048 entries, rounded down, where every later release adds one: on a small
  // image (a tracking window) a busy view overruns the table and corrupts the stack ("free(): invalid size" in
  // apriltag_quad_thresh). It gets an image of at least kMinQuadArea quad-image pixels (a table of 8 pools),
  // padded below and to the right with flat grey, where no cluster forms: the detections keep the image's
  // coordinates (only the local threshold of the tiles along the right and bottom edge sees the grey), at the cost
  // of the padding's pixels.
  constexpr double kMinQuadArea = 409600.0;
  const double quad_area = kMinQuadArea * params_.quad_decimate * params_.quad_decimate;
  if (view.cols * static_cast<double>(view.rows) < quad_area)
  {
    quad_input.width = std::max(view.cols, static_cast<int>(std::ceil(std::sqrt(quad_area))));
    quad_input.height = std::max(view.rows, static_cast<int>(std::ceil(quad_area / quad_input.width)));
  }
#endif
  if (blurs_in_place || quad_input != view.size())
  {
    impl_->scratch.create(quad_input, CV_8UC1);
    if (quad_input != view.size())
    {
      impl_->scratch.setTo(cv::Scalar(128));
    }
    view.copyTo(impl_->scratch(cv::Rect(cv::Point(0, 0), view.size())));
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
    // The corner order from the tag's printed image (libapriltag's rotation is not trusted on every release).
    const int shift = shiftFromBitmap(gray, d.corners, impl_->imageOf(d.id), impl_->family.family->width_at_border);
    if (shift != 0)
    {
      const std::array<Eigen::Vector2d, 4> c = d.corners;
      for (int k = 0; k < 4; ++k)
      {
        d.corners[k] = c[(k + shift) % 4];
      }
    }
    // On the whole image, not the window: the refinement must read the same pixels whatever the crop.
    if (params_.refine_corners && refineCorners(gray, &d.corners, impl_->family.family->width_at_border, camera,
                                                &d.fit_covariance, &d.edge_width, &d.saturation, &d.contrast_to_noise))
    {
      d.refined = true;
      // the centre follows the corners: intersection of the diagonals
      Line2 d02{d.corners[0], (d.corners[2] - d.corners[0]).normalized()};
      Line2 d13{d.corners[1], (d.corners[3] - d.corners[1]).normalized()};
      Eigen::Vector2d c;
      if (intersect(d02, d13, &c))
      {
        d.center = c;
      }
    }
    out.push_back(d);
  }
  apriltag_detections_destroy(detections);
  std::sort(out.begin(), out.end(), [](const Detection& a, const Detection& b) { return a.id < b.id; });
  return out;
}

namespace
{
/**
 * Blur of the edge a -> b of the fit plane (outward normal n): the grey profiles across it at kEdgeSamples points,
 * t in [-steps h, steps h] about the edge, averaged along the edge (which cancels the image noise), give the gradient
 * of sign `polarity`; its RMS spread about its centroid, pixels^2. Negative when no profile lies in the image.
 */
double edgeSpread2(const cv::Mat& gray, const FitPlane& plane, const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                   const Eigen::Vector2d& n, int steps, int polarity)
{
  const double h = kProfileStepPx;
  const int np = 2 * steps + 3;
  double sum[kMaxProfile] = {};
  double profile[kMaxProfile];
  int used = 0;
  for (int j = 0; j < kEdgeSamples; ++j)
  {
    if (!readProfile(gray, plane, a, b, n, j, steps, profile))
    {
      continue;
    }
    for (int i = 0; i < np; ++i)
    {
      sum[i] += profile[i];
    }
    ++used;
  }
  if (used == 0)
  {
    return -1.0;
  }
  double w_sum = 0.0, wt_sum = 0.0, wtt_sum = 0.0;
  for (int i = 1; i < np - 1; ++i)
  {
    const double w = std::max(0.0, polarity * (sum[i + 1] - sum[i - 1]));
    const double t = (i - steps - 1) * h;
    w_sum += w;
    wt_sum += w * t;
    wtt_sum += w * t * t;
  }
  if (w_sum <= 0.0)
  {
    return -1.0;
  }
  const double centroid = wt_sum / w_sum;
  return std::max(0.0, wtt_sum / w_sum - centroid * centroid);
}
/**
 * The border's contrast-to-noise ratio at each corner of a converged quad (fit-plane corners c, outward normals from
 * `centre`): along each edge, at profiles at least 2 px apart (so that no two reads share a pixel), the grey at the
 * two ends of the fit's profile (t = +-(steps + 1) kProfileStepPx about the edge) gives that profile's contrast
 * (outside - inside, times the polarity). The contrast of an edge is their mean; the image noise, one figure for the
 * tag, is the profiles' scatter about a line along each edge (which takes out shading along the edge), over the
 * share of a pixel's noise variance its bilinear reads keep. Corner k's ratio is the mean contrast of its two edges
 * over that noise (at least 0.3 grey levels, the 8-bit quantisation's own). Ratios 0 when too few profiles can be
 * read.
 */
void borderContrastToNoise(const cv::Mat& gray, const FitPlane& plane, const std::array<Eigen::Vector2d, 4>& c,
                           int steps, int polarity, std::array<double, 4>* contrast_to_noise)
{
  contrast_to_noise->fill(0.0);
  const Eigen::Vector2d centre = 0.25 * (c[0] + c[1] + c[2] + c[3]);
  const double t_end = (steps + 1) * kProfileStepPx;
  std::array<double, 4> contrast{};
  double rss = 0.0, dof = 0.0;
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::Vector2d& a = c[k];
    const Eigen::Vector2d& b = c[(k + 1) % 4];
    const Eigen::Vector2d n = outwardNormal(a, b, centre);
    const int stride = std::max(1, static_cast<int>(std::ceil(2.0 / std::max(profileSpacingPx(plane, a, b), 1e-3))));
    // least squares of the profiles' contrast d against their place j along the edge
    double s1 = 0.0, sj = 0.0, sjj = 0.0, sd = 0.0, sjd = 0.0, sdd = 0.0, share = 0.0;
    for (int j = stride / 2; j < kEdgeSamples; j += stride)
    {
      const ProfileSample at = profileSample(plane, a, b, n, j);
      const Eigen::Vector2d out = at.p + t_end * at.normal, in = at.p - t_end * at.normal;
      double grey_out = 0.0, grey_in = 0.0, share_out = 0.0, share_in = 0.0;
      if (!bilinear(gray, out.x(), out.y(), &grey_out, nullptr, &share_out) ||
          !bilinear(gray, in.x(), in.y(), &grey_in, nullptr, &share_in))
      {
        continue;
      }
      const double d = polarity * (grey_out - grey_in);
      s1 += 1.0;
      sj += j;
      sjj += static_cast<double>(j) * j;
      sd += d;
      sjd += j * d;
      sdd += d * d;
      share += share_out + share_in;
    }
    if (s1 < 3.0)
    {
      return;
    }
    contrast[k] = sd / s1;
    const double vj = sjj - sj * sj / s1, cjd = sjd - sj * sd / s1, vd = sdd - sd * sd / s1;
    rss += std::max(0.0, vj > 0.0 ? vd - cjd * cjd / vj : vd);
    dof += (share / s1) * (s1 - 2.0);
  }
  if (!(dof > 0.0))
  {
    return;
  }
  const double noise = std::max(0.3, std::sqrt(rss / dof));
  for (int k = 0; k < 4; ++k)
  {
    // corner k: edges (k + 3) % 4 and k
    (*contrast_to_noise)[k] = std::max(0.0, 0.5 * (contrast[(k + 3) % 4] + contrast[k])) / noise;
  }
}
}  // namespace

bool refineCorners(const cv::Mat& gray, std::array<Eigen::Vector2d, 4>* corners_io, int bits_across,
                   const CameraModel* camera, std::array<Eigen::Matrix2d, 4>* fit_covariance,
                   std::array<double, 4>* edge_width, std::array<double, 4>* saturation,
                   std::array<double, 4>* contrast_to_noise)
{
  if (gray.empty() || gray.type() != CV_8UC1 || bits_across < 1)
  {
    return false;
  }
  FitPlane plane;
  if (camera && camera->model() != DistortionModel::kNone &&
      std::any_of(camera->distortion().begin(), camera->distortion().end(), [](double k) { return k != 0.0; }))
  {
    plane.camera = camera;
  }
  const std::array<Eigen::Vector2d, 4> start = *corners_io;
  double perimeter = 0.0;
  for (int k = 0; k < 4; ++k)
  {
    const double len = (start[(k + 1) % 4] - start[k]).norm();
    if (!(len >= 8.0))
    {
      return false;
    }
    perimeter += len;
  }
  std::array<Eigen::Vector2d, 4> c;  // in the fit plane
  for (int k = 0; k < 4; ++k)
  {
    c[k] = plane.fromPixel(start[k]);
  }
  // Half-range of the profile: kMaxSearchPx, or half a bit on small tags (the bit edges next to the border stay out
  // of reach), on the profile's grid.
  const double bit = perimeter / (4.0 * bits_across);
  const int steps =
      std::max(2, std::min(static_cast<int>(std::min(kMaxSearchPx, 0.5 * bit) / kProfileStepPx), kMaxFitSteps));
  // Polarity of the border from the start (the same for all four edges, else this is not a tag's border).
  Eigen::Vector2d centre = 0.25 * (c[0] + c[1] + c[2] + c[3]);
  int polarity = 0;
  for (int k = 0; k < 4; ++k)
  {
    double contrast = 0.0;
    Line2 unused;
    fitEdge(gray, plane, c[k], c[(k + 1) % 4], outwardNormal(c[k], c[(k + 1) % 4], centre), steps, 0, &unused,
            &contrast);
    const int p = contrast > 0.0 ? 1 : (contrast < 0.0 ? -1 : 0);
    if (p == 0 || (polarity != 0 && p != polarity))
    {
      return false;
    }
    polarity = p;
  }
  if (edge_width)
  {
    // The blur, through a wider profile (up to a bit each side: the neighbouring edges there, the margin's
    // outer edge and the data bits' edges, have the opposite polarity and do not count) about the start's edges
    // (the spread is about the gradient's own centroid: a start a little off the edge reads the same). Measured
    // before the fit, so that a corner the fit gives up on (a smear wider than its reach) still has it.
    const int wide = std::max(steps, std::min(static_cast<int>(bit / kProfileStepPx), kMaxWidthSteps));
    std::array<double, 4> spread2{};
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector2d& a = c[k];
      const Eigen::Vector2d& b = c[(k + 1) % 4];
      spread2[k] = edgeSpread2(gray, plane, a, b, outwardNormal(a, b, centre), wide, polarity);
      if (spread2[k] < 0.0)
      {
        spread2[k] = kMaxWidthSteps * kMaxWidthSteps * kProfileStepPx * kProfileStepPx;
      }
    }
    for (int k = 0; k < 4; ++k)
    {
      // corner k: the wider of its edges (k + 3) % 4 and k
      (*edge_width)[k] = std::sqrt(std::max(spread2[(k + 3) % 4], spread2[k]));
    }
  }
  std::array<Eigen::Vector2d, 4> pixels = start;
  for (int iteration = 0; iteration < kMaxIterations; ++iteration)
  {
    centre = 0.25 * (c[0] + c[1] + c[2] + c[3]);
    std::array<Line2, 4> lines;
    std::array<double, 4> saturated_share{};  // per edge (fitEdge)
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector2d& a = c[k];
      const Eigen::Vector2d& b = c[(k + 1) % 4];
      if (!fitEdge(gray, plane, a, b, outwardNormal(a, b, centre), steps, polarity, &lines[k], nullptr,
                   &saturated_share[k]))
      {
        return false;
      }
    }
    // The corners from the lines (corner k starts edge k and ends edge k - 1); false when two lines do not meet or a
    // corner leaves kMaxCornerMotionPx of the start; *moved: the largest move.
    const auto placeCorners = [&](double* moved)
    {
      *moved = 0.0;
      for (int k = 0; k < 4; ++k)
      {
        if (!intersect(lines[(k + 3) % 4], lines[k], &c[k]))
        {
          return false;
        }
        const Eigen::Vector2d px = plane.toPixel(c[k]);
        if (!((px - start[k]).norm() <= kMaxCornerMotionPx))
        {
          return false;
        }
        *moved = std::max(*moved, (px - pixels[k]).norm());
        pixels[k] = px;
      }
      return true;
    };
    double moved = 0.0;
    if (!placeCorners(&moved))
    {
      return false;
    }
    if (moved < kConvergedPx)
    {
      // Edges that read saturated pixels: the tag's edges fitted again to their pixels, from the converged corners.
      bool refitted = false;
      if (std::any_of(saturated_share.begin(), saturated_share.end(), [](double v) { return v > 0.0; }))
      {
        std::array<EdgePixels, 4> edges;
        bool read = true;
        for (int k = 0; k < 4 && read; ++k)
        {
          // only the pairs of opposite edges with a saturated one take part (the other pair's blur is not needed)
          const Eigen::Vector2d& a = c[k];
          const Eigen::Vector2d& b = c[(k + 1) % 4];
          read = !(saturated_share[k] > 0.0 || saturated_share[(k + 2) % 4] > 0.0) ||
                 gatherEdgePixels(gray, plane, a, b, outwardNormal(a, b, centre), steps, lines[k], &edges[k]);
        }
        refitted = read && fitClippedEdges(edges, polarity, &lines);
      }
      if (refitted && !placeCorners(&moved))
      {
        return false;
      }
      *corners_io = pixels;
      if (contrast_to_noise)
      {
        borderContrastToNoise(gray, plane, c, steps, polarity, contrast_to_noise);
      }
      if (saturation)
      {
        for (int k = 0; k < 4; ++k)
        {
          // corner k: the more saturated of its edges (k + 3) % 4 and k
          (*saturation)[k] = std::max(saturated_share[(k + 3) % 4], saturated_share[k]);
        }
      }
      if (fit_covariance)
      {
        for (int k = 0; k < 4; ++k)
        {
          // corner k = lines (k + 3) % 4 and k; each line's perpendicular variance at the corner
          const Line2& la = lines[(k + 3) % 4];
          const Line2& lb = lines[k];
          const auto perpVar = [&](const Line2& l)
          {
            const double s = (c[k] - l.point).dot(l.direction);
            return l.var_offset + s * s * l.var_angle;
          };
          Eigen::Matrix2d N;
          N.row(0) = Eigen::Vector2d(-la.direction.y(), la.direction.x()).transpose();
          N.row(1) = Eigen::Vector2d(-lb.direction.y(), lb.direction.x()).transpose();
          const Eigen::Matrix2d Ni = N.inverse();
          const Eigen::Matrix2d C = Ni * Eigen::Vector2d(perpVar(la), perpVar(lb)).asDiagonal() * Ni.transpose();
          const Eigen::Matrix2d J = plane.jacobian(c[k]);
          (*fit_covariance)[k] = J * C * J.transpose();
        }
      }
      return true;
    }
  }
  return false;
}

std::array<Eigen::Vector3d, 4> tagCornersInTagFrame(double size)
{
  const double h = 0.5 * size;
  return {Eigen::Vector3d(-h, -h, 0), Eigen::Vector3d(h, -h, 0), Eigen::Vector3d(h, h, 0), Eigen::Vector3d(-h, h, 0)};
}

}  // namespace tagloc
