#include "tagloc_bringup/renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/se3.h"

namespace tagloc
{
namespace sim
{
namespace
{
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kTile = 16;
constexpr double kTwoPi = 6.283185307179586;
constexpr float kRangeStep = 0.002f;  ///< m, step of the water tables
using cv::v_float32x4;
using cv::v_int32x4;

/// Ray parameter of the hit with one surface (kInf = none), with face and uv.
double hitSurface(const Surface& s, const Eigen::Vector3d& o, const Eigen::Vector3d& d, int* face, Eigen::Vector2d* uv)
{
  switch (s.type)
  {
    case Surface::Type::kBoxInside:
    {
      double best = kInf;
      int axis = -1;
      bool upper = false;
      for (int a = 0; a < 3; ++a)
      {
        if (d[a] > 0.0)
        {
          const double t = (s.max[a] - o[a]) / d[a];
          if (t < best)
          {
            best = t;
            axis = a;
            upper = true;
          }
        }
        else if (d[a] < 0.0)
        {
          const double t = (s.min[a] - o[a]) / d[a];
          if (t < best)
          {
            best = t;
            axis = a;
            upper = false;
          }
        }
      }
      if (axis < 0 || !(best > 0.0))
      {
        return kInf;
      }
      const Eigen::Vector3d p = o + best * d - s.min;
      *face = 2 * axis + (upper ? 1 : 0);
      if (axis == 0)
      {
        *uv = Eigen::Vector2d(p.y(), p.z());
      }
      else if (axis == 1)
      {
        *uv = Eigen::Vector2d(p.x(), p.z());
      }
      else
      {
        *uv = Eigen::Vector2d(p.x(), p.y());
      }
      return best;
    }
    case Surface::Type::kCylinderInside:
    {
      const double cx = s.min.x(), cy = s.min.y(), r = s.max.x(), z0 = s.min.z(), z1 = s.max.z();
      double best = kInf;
      // wall: |o_xy + t d_xy - c|^2 = r^2, largest root (seen from inside)
      const double ox = o.x() - cx, oy = o.y() - cy;
      const double a = d.x() * d.x() + d.y() * d.y();
      if (a > 1e-18)
      {
        const double b = ox * d.x() + oy * d.y();
        const double c = ox * ox + oy * oy - r * r;
        const double disc = b * b - a * c;
        if (disc >= 0.0)
        {
          const double t = (-b + std::sqrt(disc)) / a;
          const double z = o.z() + t * d.z();
          if (t > 0.0 && z >= z0 && z <= z1)
          {
            best = t;
            const double ang = std::atan2(oy + t * d.y(), ox + t * d.x()) + M_PI;
            *face = 0;
            *uv = Eigen::Vector2d(ang * r, z - z0);
          }
        }
      }
      if (d.z() != 0.0)
      {
        const bool up = d.z() > 0.0;
        const double t = ((up ? z1 : z0) - o.z()) / d.z();
        if (t > 0.0 && t < best)
        {
          const double x = ox + t * d.x(), y = oy + t * d.y();
          if (x * x + y * y <= r * r * 1.0001)
          {
            best = t;
            *face = up ? 2 : 1;
            *uv = Eigen::Vector2d(x + r, y + r);
          }
        }
      }
      return best;
    }
    case Surface::Type::kRectangle:
    {
      const Eigen::Vector3d n = s.T_scene_surface.linear().col(2);
      const double den = n.dot(d);
      if (std::abs(den) < 1e-15)
      {
        return kInf;
      }
      const double t = n.dot(s.T_scene_surface.translation() - o) / den;
      if (!(t > 0.0))
      {
        return kInf;
      }
      const Eigen::Vector3d local =
          s.T_scene_surface.linear().transpose() * (o + t * d - s.T_scene_surface.translation());
      if (std::abs(local.x()) > 0.5 * s.size.x() || std::abs(local.y()) > 0.5 * s.size.y())
      {
        return kInf;
      }
      *face = 0;
      *uv = Eigen::Vector2d(local.x() + 0.5 * s.size.x(), local.y() + 0.5 * s.size.y());
      return t;
    }
  }
  return kInf;
}

/// atan2 to ~1e-5 rad (texture coordinates only), four at a time; each lane as the scalar polynomial would give.
inline v_float32x4 fastAtan2(const v_float32x4& y, const v_float32x4& x)
{
  const v_float32x4 zero = cv::v_setzero_f32();
  const v_float32x4 ax = cv::v_abs(x), ay = cv::v_abs(y);
  const v_float32x4 mx = cv::v_max(ax, ay), mn = cv::v_min(ax, ay);
  const v_float32x4 a = mn / mx, s = a * a;  // NaN for mx = 0, replaced by 0 at the end
  // minimax polynomial of atan on [0, 1]
  v_float32x4 r =
      (((((cv::v_setall_f32(-0.0117212f) * s + cv::v_setall_f32(0.05265332f)) * s - cv::v_setall_f32(0.11643287f)) * s +
         cv::v_setall_f32(0.19354346f)) *
            s -
        cv::v_setall_f32(0.33262347f)) *
           s * a +
       cv::v_setall_f32(0.99997726f) * a);
  r = cv::v_select(ay > ax, cv::v_setall_f32(1.57079637f) - r, r);
  r = cv::v_select(x < zero, cv::v_setall_f32(3.14159274f) - r, r);
  r = cv::v_select(y < zero, r ^ cv::v_setall_f32(-0.0f), r);  // -r
  return cv::v_select(mx == zero, zero, r);
}

/// Samples of the background cast handled together: one row of a cast tile (a multiple of the SIMD width, 4).
constexpr int kBgTile = 16;

/**
 * The rays of one row of a cast tile and the nearest hit found so far, as structure of arrays: each surface is
 * intersected with four rays at a time (OpenCV's universal intrinsics, selects instead of branches). Every lane goes
 * through exactly the float operations of a one-ray-at-a-time cast (IEEE add, multiply, divide and square root are
 * exact-rounded in SIMD as in scalar code), so the images do not change. Lanes past `n` repeat the last ray.
 */
struct CastRow
{
  int n = 0;                                    ///< samples in use, <= kBgTile
  float ox = 0, oy = 0, oz = 0;                 ///< ray origin (scene frame)
  float dx[kBgTile], dy[kBgTile], dz[kBgTile];  ///< ray directions (scene frame, camera z component 1)
  float t[kBgTile], u[kBgTile], v[kBgTile];     ///< nearest hit: ray parameter (= camera z), texture coordinates
  int surface[kBgTile], face[kBgTile];          ///< nearest hit: surface index (-1 = none), face
};

/// Stores a hit into lanes i..i+3 of the row where `take` is set.
inline void takeHit(CastRow* r, int i, const v_float32x4& take, const v_float32x4& t, int surface,
                    const v_int32x4& face, const v_float32x4& u, const v_float32x4& v)
{
  const v_int32x4 take_i = cv::v_reinterpret_as_s32(take);
  cv::v_store(r->t + i, cv::v_select(take, t, cv::v_load(r->t + i)));
  cv::v_store(r->u + i, cv::v_select(take, u, cv::v_load(r->u + i)));
  cv::v_store(r->v + i, cv::v_select(take, v, cv::v_load(r->v + i)));
  cv::v_store(r->surface + i, cv::v_select(take_i, cv::v_setall_s32(surface), cv::v_load(r->surface + i)));
  cv::v_store(r->face + i, cv::v_select(take_i, face, cv::v_load(r->face + i)));
}

/// Box seen from inside (min a, max b): the exit face (0/1 x min/max, 2/3 y, 4/5 z).
void hitBoxInside(const float* a, const float* b, int k, CastRow* r)
{
  const v_float32x4 ox = cv::v_setall_f32(r->ox), oy = cv::v_setall_f32(r->oy), oz = cv::v_setall_f32(r->oz);
  const v_float32x4 ax = cv::v_setall_f32(a[0]), ay = cv::v_setall_f32(a[1]), az = cv::v_setall_f32(a[2]);
  const v_float32x4 bx = cv::v_setall_f32(b[0]), by = cv::v_setall_f32(b[1]), bz = cv::v_setall_f32(b[2]);
  const v_float32x4 zero = cv::v_setzero_f32();
  for (int i = 0; i < r->n; i += 4)
  {
    const v_float32x4 dx = cv::v_load(r->dx + i), dy = cv::v_load(r->dy + i), dz = cv::v_load(r->dz + i);
    const v_float32x4 pos_x = dx > zero, pos_y = dy > zero, pos_z = dz > zero;
    const v_float32x4 tx = (cv::v_select(pos_x, bx, ax) - ox) / dx;
    const v_float32x4 ty = (cv::v_select(pos_y, by, ay) - oy) / dy;
    const v_float32x4 tz = (cv::v_select(pos_z, bz, az) - oz) / dz;
    // the nearest positive of tx, ty, tz; on_x / on_z: the exit is through an x / z face
    v_float32x4 t = tx;
    const v_float32x4 y_nearer = (~(t > zero)) | ((ty > zero) & (ty < t));
    t = cv::v_select(y_nearer, ty, t);
    const v_float32x4 z_nearer = (~(t > zero)) | ((tz > zero) & (tz < t));
    t = cv::v_select(z_nearer, tz, t);
    const v_float32x4 on_x = ~(y_nearer | z_nearer), on_z = z_nearer;
    const v_float32x4 take = (t > zero) & (t < cv::v_load(r->t + i));
    const v_float32x4 px = ox + t * dx - ax, py = oy + t * dy - ay, pz = oz + t * dz - az;
    // face = 2 axis + (1 on the max side)
    const v_int32x4 one = cv::v_setall_s32(1);
    const v_int32x4 face_x = cv::v_reinterpret_as_s32(pos_x) & one;
    const v_int32x4 face_y = cv::v_setall_s32(2) + (cv::v_reinterpret_as_s32(pos_y) & one);
    const v_int32x4 face_z = cv::v_setall_s32(4) + (cv::v_reinterpret_as_s32(pos_z) & one);
    const v_int32x4 face = cv::v_select(cv::v_reinterpret_as_s32(on_x), face_x,
                                        cv::v_select(cv::v_reinterpret_as_s32(on_z), face_z, face_y));
    takeHit(r, i, take, t, k, face, cv::v_select(on_x, py, px), cv::v_select(on_z, py, pz));
  }
}

/**
 * Rectangle of normal n, in-plane axes ex, ey and half sizes hx, hy; num = n . (centre - origin), rel = centre -
 * origin. t = num / den is accepted when positive and nearer than the hit so far (tested without the division).
 */
void hitRectangle(const float* n, const float* ex, const float* ey, float hx, float hy, float num, const float* rel,
                  int k, CastRow* r)
{
  const v_float32x4 n0 = cv::v_setall_f32(n[0]), n1 = cv::v_setall_f32(n[1]), n2 = cv::v_setall_f32(n[2]);
  const v_float32x4 ex0 = cv::v_setall_f32(ex[0]), ex1 = cv::v_setall_f32(ex[1]), ex2 = cv::v_setall_f32(ex[2]);
  const v_float32x4 ey0 = cv::v_setall_f32(ey[0]), ey1 = cv::v_setall_f32(ey[1]), ey2 = cv::v_setall_f32(ey[2]);
  const v_float32x4 rel0 = cv::v_setall_f32(rel[0]), rel1 = cv::v_setall_f32(rel[1]), rel2 = cv::v_setall_f32(rel[2]);
  const v_float32x4 vhx = cv::v_setall_f32(hx), vhy = cv::v_setall_f32(hy), vnum = cv::v_setall_f32(num);
  const v_float32x4 abs_num = cv::v_setall_f32(std::abs(num)), zero = cv::v_setzero_f32();
  for (int i = 0; i < r->n; i += 4)
  {
    const v_float32x4 dx = cv::v_load(r->dx + i), dy = cv::v_load(r->dy + i), dz = cv::v_load(r->dz + i);
    const v_float32x4 den = n0 * dx + n1 * dy + n2 * dz;
    const v_float32x4 nearer = (vnum * den > zero) & (abs_num < cv::v_load(r->t + i) * cv::v_abs(den));
    const v_float32x4 t = vnum / den;
    const v_float32x4 px = t * dx - rel0, py = t * dy - rel1, pz = t * dz - rel2;
    const v_float32x4 lu = ex0 * px + ex1 * py + ex2 * pz;
    const v_float32x4 lv = ey0 * px + ey1 * py + ey2 * pz;
    const v_float32x4 take = nearer & (cv::v_abs(lu) <= vhx) & (cv::v_abs(lv) <= vhy);
    takeHit(r, i, take, t, k, cv::v_setzero_s32(), lu + vhx, lv + vhy);
  }
}

/**
 * Vertical cylinder (centre cx, cy, radius rad, z0..z1) seen from inside: the wall (far root, face 0), then the
 * floor (face 1) or the top (face 2).
 */
void hitCylinderInside(float cx, float cy, float z0, float rad, float z1, int k, CastRow* r)
{
  const float qx = r->ox - cx, qy = r->oy - cy;
  const v_float32x4 vqx = cv::v_setall_f32(qx), vqy = cv::v_setall_f32(qy), oz = cv::v_setall_f32(r->oz);
  const v_float32x4 c = cv::v_setall_f32(qx * qx + qy * qy - rad * rad);
  const v_float32x4 cap_r2 = cv::v_setall_f32(rad * rad * 1.0001f);
  const v_float32x4 vz0 = cv::v_setall_f32(z0), vz1 = cv::v_setall_f32(z1), vr = cv::v_setall_f32(rad);
  const v_float32x4 zero = cv::v_setzero_f32(), far = cv::v_setall_f32(3e38f), pi = cv::v_setall_f32(M_PI);
  for (int i = 0; i < r->n; i += 4)
  {
    const v_float32x4 dx = cv::v_load(r->dx + i), dy = cv::v_load(r->dy + i), dz = cv::v_load(r->dz + i);
    const v_float32x4 a2 = dx * dx + dy * dy;
    const v_float32x4 b = vqx * dx + vqy * dy;
    const v_float32x4 disc = b * b - a2 * c;
    const v_float32x4 tw = (cv::v_sqrt(disc) - b) / a2;  // NaN where disc < 0: not taken
    const v_float32x4 z = oz + tw * dz;
    const v_float32x4 wall = (a2 > cv::v_setall_f32(1e-12f)) & (disc >= zero) & (tw > zero) & (z >= vz0) & (z <= vz1);
    v_float32x4 t = cv::v_select(wall, tw, far);
    v_float32x4 fu = (fastAtan2(vqy + tw * dy, vqx + tw * dx) + pi) * vr;
    v_float32x4 fv = z - vz0;
    const v_float32x4 up = dz > zero;
    const v_float32x4 tp = (cv::v_select(up, vz1, vz0) - oz) / dz;
    const v_float32x4 x = vqx + tp * dx, y = vqy + tp * dy;
    const v_float32x4 cap = (dz != zero) & (tp > zero) & (tp < t) & (x * x + y * y <= cap_r2);
    t = cv::v_select(cap, tp, t);
    fu = cv::v_select(cap, x + vr, fu);
    fv = cv::v_select(cap, y + vr, fv);
    const v_int32x4 cap_face = cv::v_setall_s32(1) - cv::v_reinterpret_as_s32(up);  // up: all ones = -1
    const v_int32x4 face = cv::v_select(cv::v_reinterpret_as_s32(cap), cap_face, cv::v_setzero_s32());
    takeHit(r, i, (wall | cap) & (t < cv::v_load(r->t + i)), t, k, face, fu, fv);
  }
}

/// Extent (metres) of a face's texture and the scene height z of a texel (for the height gradient).
struct FaceGeometry
{
  double U = 0, V = 0;
};

std::vector<FaceGeometry> facesOf(const Surface& s)
{
  switch (s.type)
  {
    case Surface::Type::kBoxInside:
    {
      const Eigen::Vector3d L = s.max - s.min;
      return {{L.y(), L.z()}, {L.y(), L.z()}, {L.x(), L.z()}, {L.x(), L.z()}, {L.x(), L.y()}, {L.x(), L.y()}};
    }
    case Surface::Type::kCylinderInside:
    {
      const double r = s.max.x(), h = s.max.z() - s.min.z();
      return {{kTwoPi * r, h}, {2 * r, 2 * r}, {2 * r, 2 * r}};
    }
    case Surface::Type::kRectangle:
      return {{s.size.x(), s.size.y()}};
  }
  return {};
}

double faceHeight(const Surface& s, int face, double u, double v)
{
  switch (s.type)
  {
    case Surface::Type::kBoxInside:
      return face < 4 ? s.min.z() + v : (face == 4 ? s.min.z() : s.max.z());
    case Surface::Type::kCylinderInside:
      return face == 0 ? s.min.z() + v : (face == 1 ? s.min.z() : s.max.z());
    case Surface::Type::kRectangle:
      return (s.T_scene_surface * Eigen::Vector3d(u - 0.5 * s.size.x(), v - 0.5 * s.size.y(), 0.0)).z();
  }
  return 0.0;
}

/// Smooth random field in [-1, 1] of a given size with features about `cells_u` x `cells_v` across.
cv::Mat smoothNoise(int rows, int cols, int cells_u, int cells_v, std::mt19937& rng)
{
  cv::Mat coarse(std::max(2, cells_v), std::max(2, cells_u), CV_32F);
  std::uniform_real_distribution<float> uni(-1.0f, 1.0f);
  for (int r = 0; r < coarse.rows; ++r)
  {
    for (int c = 0; c < coarse.cols; ++c)
    {
      coarse.at<float>(r, c) = uni(rng);
    }
  }
  cv::Mat fine;
  cv::resize(coarse, fine, cv::Size(cols, rows), 0, 0, cv::INTER_CUBIC);
  return fine;
}

/// Rank-1 lattice of n points in the unit square with the largest minimum (toroidal) distance.
std::vector<Eigen::Vector2d> latticeSamples(int n)
{
  if (n <= 1)
  {
    return {Eigen::Vector2d(0.5, 0.5)};
  }
  int best_g = 1;
  double best_d = -1.0;
  for (int g = 1; g < n; ++g)
  {
    if (std::gcd(g, n) != 1)
    {
      continue;
    }
    double dmin = kInf;
    for (int i = 1; i < n; ++i)
    {
      double dx = static_cast<double>(i) / n;
      double dy = static_cast<double>((static_cast<long>(i) * g) % n) / n;
      dx = std::min(dx, 1.0 - dx);
      dy = std::min(dy, 1.0 - dy);
      dmin = std::min(dmin, dx * dx + dy * dy);
    }
    if (dmin > best_d)
    {
      best_d = dmin;
      best_g = g;
    }
  }
  std::vector<Eigen::Vector2d> pts;
  for (int i = 0; i < n; ++i)
  {
    pts.emplace_back((i + 0.5) / n, ((static_cast<long>(i) * best_g) % n + 0.5) / n);
  }
  return pts;
}

/**
 * Bilinear 2x upsampling of one row, as the renderer's up tables give it: input sample i sits at output position
 * 2i + 0.5, so out[2m] = in[m-1] + 0.75 (in[m] - in[m-1]) and out[2m+1] = in[m] + 0.25 (in[m+1] - in[m]), the indices
 * clamped to [0, last].
 */
void upsampleRow2x(const float* __restrict in, int last, float* __restrict out, int n_out)
{
  auto at = [&](int u)
  {
    const int m = u >> 1;
    const int a = std::clamp((u & 1) ? m : m - 1, 0, last), b = std::clamp((u & 1) ? m + 1 : m, 0, last);
    const float w = (u & 1) ? 0.25f : 0.75f;
    return in[a] + w * (in[b] - in[a]);
  };
  // interior: 2m and 2m + 1 with 1 <= m and m + 1 <= last
  const int m_end = std::min(last, (n_out - 1) / 2);  // exclusive
  if (m_end <= 1)
  {
    for (int u = 0; u < n_out; ++u)
    {
      out[u] = at(u);
    }
    return;
  }
  out[0] = at(0);
  out[1] = at(1);
  for (int m = 1; m < m_end; ++m)
  {
    out[2 * m] = in[m - 1] + 0.75f * (in[m] - in[m - 1]);
    out[2 * m + 1] = in[m] + 0.25f * (in[m + 1] - in[m]);
  }
  for (int u = 2 * m_end; u < n_out; ++u)
  {
    out[u] = at(u);
  }
}

/// Index into the water tables of each pixel's range (camera z times the range factor), `last` beyond them.
void waterTableIndices(const float* __restrict depth, const float* __restrict range_factor, float inv_step,
                       float max_range, int last, int n, int* __restrict k)
{
  int u = 0;
  const v_float32x4 vinv = cv::v_setall_f32(inv_step), vmax = cv::v_setall_f32(max_range);
  const v_int32x4 vlast = cv::v_setall_s32(last);
  for (; u + 4 <= n; u += 4)
  {
    const v_float32x4 range = cv::v_load(depth + u) * cv::v_load(range_factor + u);
    const v_int32x4 inside = cv::v_reinterpret_as_s32(range < vmax);
    cv::v_store(k + u, cv::v_select(inside, cv::v_trunc(range * vinv), vlast));
  }
  for (; u < n; ++u)
  {
    const float range = depth[u] * range_factor[u];
    k[u] = range < max_range ? static_cast<int>(range * inv_step) : last;
  }
}

/**
 * Last step of a row: water (transmission t, backscatter B; forward-scatter weight s towards the blurred image bl),
 * vignetting, sensor noise and quantisation to 8 bits (rounded, clamped to 0..255). t == nullptr: no water;
 * s == nullptr: no forward scatter. Four pixels at a time with the scalar expression's exact operations.
 */
void finishRow(const float* __restrict rad, const float* __restrict t, const float* __restrict s,
               const float* __restrict bl, const float* __restrict vig, const float* __restrict nz, float B,
               float sigma, int n, uint8_t* __restrict o)
{
  auto pixel = [&](int u)
  {
    float I = rad[u];
    if (t)
    {
      I = rad[u] * t[u] + B * (1.0f - t[u]);
      if (s)
      {
        I += s[u] * (bl[u] - I);
      }
    }
    const float x = I * vig[u] + sigma * nz[u] + 0.5f;
    return static_cast<uint8_t>(std::min(std::max(x, 0.0f), 255.0f));
  };
  const v_float32x4 vB = cv::v_setall_f32(B), vsigma = cv::v_setall_f32(sigma), half = cv::v_setall_f32(0.5f);
  const v_float32x4 one = cv::v_setall_f32(1.0f), zero = cv::v_setzero_f32(), top = cv::v_setall_f32(255.0f);
  auto quad = [&](int u)
  {
    v_float32x4 I = cv::v_load(rad + u);
    if (t)
    {
      const v_float32x4 tu = cv::v_load(t + u);
      I = I * tu + vB * (one - tu);
      if (s)
      {
        I = I + cv::v_load(s + u) * (cv::v_load(bl + u) - I);
      }
    }
    const v_float32x4 x = I * cv::v_load(vig + u) + vsigma * cv::v_load(nz + u) + half;
    return cv::v_trunc(cv::v_min(cv::v_max(x, zero), top));
  };
  int u = 0;
  for (; u + 16 <= n; u += 16)
  {
    const cv::v_int16x8 lo = cv::v_pack(quad(u), quad(u + 4)), hi = cv::v_pack(quad(u + 8), quad(u + 12));
    cv::v_store(o + u, cv::v_pack_u(lo, hi));
  }
  for (; u < n; ++u)
  {
    o[u] = pixel(u);
  }
}
}  // namespace

SurfaceHit castRay(const std::vector<Surface>& surfaces, const Eigen::Vector3d& origin_scene,
                   const Eigen::Vector3d& direction_scene)
{
  SurfaceHit hit;
  hit.t = kInf;
  for (std::size_t i = 0; i < surfaces.size(); ++i)
  {
    int face = -1;
    Eigen::Vector2d uv;
    const double t = hitSurface(surfaces[i], origin_scene, direction_scene, &face, &uv);
    if (t < hit.t)
    {
      hit.t = t;
      hit.surface = static_cast<int>(i);
      hit.face = face;
      hit.uv = uv;
    }
  }
  return hit;
}

Renderer::Renderer(const Scene& scene) : scene_(scene), camera_(scene.camera())
{
  W_ = camera_.width();
  H_ = camera_.height();
  // Rays of the pixel corners.
  corner_x_.resize(static_cast<std::size_t>(W_ + 1) * (H_ + 1));
  corner_y_.resize(corner_x_.size());
  for (int j = 0; j <= H_; ++j)
  {
    for (int i = 0; i <= W_; ++i)
    {
      const Eigen::Vector2d px(i - 0.5, j - 0.5);
      Eigen::Vector2d xy = camera_.undistortToNormalised(px);
      // A distortion polynomial that folds back inside the image has no ray for some pixels: leave them dark.
      if (camera_.model() != DistortionModel::kNone &&
          (!xy.allFinite() || (camera_.distortNormalised(xy) - px).norm() > 1e-3))
      {
        xy = Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
        ++invalid_rays_;
      }
      corner_x_[j * (W_ + 1) + i] = static_cast<float>(xy.x());
      corner_y_[j * (W_ + 1) + i] = static_cast<float>(xy.y());
    }
  }
  // bounding box of the rays (tags inside it are projected directly to find their tiles)
  ray_xmin_ = ray_ymin_ = kInf;
  ray_xmax_ = ray_ymax_ = -kInf;
  for (std::size_t k = 0; k < corner_x_.size(); ++k)
  {
    if (std::isfinite(corner_x_[k]) && std::isfinite(corner_y_[k]))
    {
      ray_xmin_ = std::min(ray_xmin_, static_cast<double>(corner_x_[k]));
      ray_xmax_ = std::max(ray_xmax_, static_cast<double>(corner_x_[k]));
      ray_ymin_ = std::min(ray_ymin_, static_cast<double>(corner_y_[k]));
      ray_ymax_ = std::max(ray_ymax_, static_cast<double>(corner_y_[k]));
    }
  }
  // Half-resolution background grid: sample (i, j) at pixel position (2i + 0.5, 2j + 0.5) = corner (2i+1, 2j+1).
  W2_ = W_ / 2 + 1;
  H2_ = H_ / 2 + 1;
  half_x_.resize(static_cast<std::size_t>(W2_) * H2_);
  half_y_.resize(half_x_.size());
  for (int j = 0; j < H2_; ++j)
  {
    for (int i = 0; i < W2_; ++i)
    {
      const int ci = std::min(2 * i + 1, W_), cj = std::min(2 * j + 1, H_);
      half_x_[j * W2_ + i] = corner_x_[cj * (W_ + 1) + ci];
      half_y_[j * W2_ + i] = corner_y_[cj * (W_ + 1) + ci];
    }
  }
  // Inverse Jacobian of the ray table on the half-resolution grid (central differences, one-sided at the border):
  // turns a change of the normalised ray into grid steps for the background's motion blur. Zero where a neighbour
  // has no ray (no flow there).
  half_jac_.assign(half_x_.size(), {0.0f, 0.0f, 0.0f, 0.0f});
  for (int j = 0; j < H2_; ++j)
  {
    for (int i = 0; i < W2_; ++i)
    {
      const int il = std::max(i - 1, 0), ir = std::min(i + 1, W2_ - 1);
      const int ju = std::max(j - 1, 0), jd = std::min(j + 1, H2_ - 1);
      const double xi = (half_x_[j * W2_ + ir] - half_x_[j * W2_ + il]) / static_cast<double>(ir - il);
      const double yi = (half_y_[j * W2_ + ir] - half_y_[j * W2_ + il]) / static_cast<double>(ir - il);
      const double xj = (half_x_[jd * W2_ + i] - half_x_[ju * W2_ + i]) / static_cast<double>(jd - ju);
      const double yj = (half_y_[jd * W2_ + i] - half_y_[ju * W2_ + i]) / static_cast<double>(jd - ju);
      const double det = xi * yj - xj * yi;
      if (std::isfinite(det) && std::abs(det) > 1e-12)
      {
        half_jac_[j * W2_ + i] = {static_cast<float>(yj / det), static_cast<float>(-xj / det),
                                  static_cast<float>(-yi / det), static_cast<float>(xi / det)};
      }
    }
  }
  // vertical upsampling of the half-resolution background: row v blends sample rows up_j0_[v] and up_j1_[v]
  up_j0_.resize(H_);
  up_j1_.resize(H_);
  up_wy_.resize(H_);
  for (int v = 0; v < H_; ++v)
  {
    const double s = 0.5 * v - 0.25;  // sample j sits at pixel row 2j + 0.5
    const int a = static_cast<int>(std::floor(s));
    up_wy_[v] = static_cast<float>(s - a);
    up_j0_[v] = std::clamp(a, 0, H2_ - 1);
    up_j1_[v] = std::clamp(a + 1, 0, H2_ - 1);
  }
  // Range factor and vignetting per pixel (from the pixel-centre ray = mean of its corners).
  range_factor_.resize(static_cast<std::size_t>(W_) * H_);
  const double rmax2 = 0.25 * (static_cast<double>(W_) * W_ + static_cast<double>(H_) * H_);
  vignette_u_.resize(W_);
  vignette_v_.resize(H_);
  for (int u = 0; u < W_; ++u)
  {
    const double du = u - 0.5 * (W_ - 1);
    vignette_u_[u] = static_cast<float>(du * du / rmax2);
  }
  for (int v = 0; v < H_; ++v)
  {
    const double dv = v - 0.5 * (H_ - 1);
    vignette_v_[v] = static_cast<float>(dv * dv / rmax2);
  }
  for (int v = 0; v < H_; ++v)
  {
    for (int u = 0; u < W_; ++u)
    {
      const int k = v * (W_ + 1) + u;
      const double x = 0.25 * (corner_x_[k] + corner_x_[k + 1] + corner_x_[k + W_ + 1] + corner_x_[k + W_ + 2]);
      const double y = 0.25 * (corner_y_[k] + corner_y_[k + 1] + corner_y_[k + W_ + 1] + corner_y_[k + W_ + 2]);
      range_factor_[v * W_ + u] = std::isfinite(x + y) ? static_cast<float>(std::sqrt(x * x + y * y + 1.0)) : 1.0f;
    }
  }
  // Noise table.
  std::mt19937_64 rng(0x5eed0000ull + scene_.seed);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  noise_.resize((1u << 20) + W_);
  for (auto& n : noise_)
  {
    n = normal(rng);
  }
  // Sub-samples.
  const auto samples = latticeSamples(scene_.effects.supersample);
  sample_count_ = samples.size();
  for (auto& w : sample_w_)
  {
    w.assign((sample_count_ + 3) / 4 * 4, 0.0f);  // padded with zero weights (q2 = 0: never inside)
  }
  for (std::size_t k = 0; k < samples.size(); ++k)
  {
    const float a = static_cast<float>(samples[k].x()), b = static_cast<float>(samples[k].y());
    sample_w_[0][k] = (1 - a) * (1 - b);
    sample_w_[1][k] = a * (1 - b);
    sample_w_[2][k] = (1 - a) * b;
    sample_w_[3][k] = a * b;
  }
  // Tags.
  const double ratio = familyTotalWidthRatio(scene_.family);
  for (const auto& t : scene_.tags)
  {
    const cv::Mat bitmap = tagBitmap(scene_.family, t.id);
    if (bitmap.empty() || bitmap.rows != bitmap.cols)
    {
      continue;
    }
    TagTexture tex;
    tex.tag = &t;
    tex.cells = bitmap.cols;
    tex.cell = t.size * ratio / bitmap.cols;
    for (int r = 0; r < bitmap.rows; ++r)
    {
      for (int c = 0; c < bitmap.cols; ++c)
      {
        tex.reflectance.push_back(
            static_cast<float>(bitmap.at<uint8_t>(r, c) > 127 ? scene_.effects.paper : scene_.effects.ink));
      }
    }
    tag_textures_.push_back(std::move(tex));
  }
  // tex.tag points into scene_.tags, which does not move any more.
  buildTextures();
  for (const auto& surf : scene_.surfaces)
  {
    FastSurface f;
    if (surf.type == Surface::Type::kBoxInside)
    {
      f.type = 0;
    }
    else if (surf.type == Surface::Type::kCylinderInside)
    {
      f.type = 1;
    }
    else
    {
      f.type = 2;
    }
    for (int k = 0; k < 3; ++k)
    {
      f.a[k] = static_cast<float>(surf.type == Surface::Type::kRectangle ? surf.T_scene_surface.translation()[k]
                                                                         : surf.min[k]);
      f.b[k] = static_cast<float>(surf.max[k]);
      f.ex[k] = static_cast<float>(surf.T_scene_surface.linear()(k, 0));
      f.ey[k] = static_cast<float>(surf.T_scene_surface.linear()(k, 1));
      f.n[k] = static_cast<float>(surf.T_scene_surface.linear()(k, 2));
    }
    f.hx = static_cast<float>(0.5 * surf.size.x());
    f.hy = static_cast<float>(0.5 * surf.size.y());
    fast_surfaces_.push_back(f);
  }
  // water tables over range: transmission exp(-c d) and forward-scatter weight 1 - exp(-turbidity d)
  if (scene_.effects.water.attenuation > 0.0 || scene_.effects.water.backscatter > 0.0)
  {
    transmission_.resize(40000);
    scatter_.resize(transmission_.size());
    for (std::size_t k = 0; k < transmission_.size(); ++k)
    {
      transmission_[k] = static_cast<float>(std::exp(-scene_.effects.water.attenuation * k * kRangeStep));
      scatter_[k] = static_cast<float>(1.0 - std::exp(-scene_.effects.water.turbidity * k * kRangeStep));
    }
  }
  half_radiance_.create(H2_, W2_, CV_32F);
  half_depth_.create(H2_, W2_, CV_32F);
  radiance_.create(H_, W_, CV_32F);
  depth_.create(H_, W_, CV_32F);
  bg_.create(H_, W_, CV_32F);
}

void Renderer::buildTextures()
{
  face_textures_.clear();
  for (std::size_t si = 0; si < scene_.surfaces.size(); ++si)
  {
    const Surface& s = scene_.surfaces[si];
    std::mt19937 rng(scene_.seed * 7919u + static_cast<unsigned>(si) * 104729u + 17u);
    const auto faces = facesOf(s);
    double total_area = 0.0;
    for (const auto& f : faces)
    {
      total_area += f.U * f.V;
    }
    std::vector<FaceTexture> out;
    for (std::size_t fi = 0; fi < faces.size(); ++fi)
    {
      const FaceGeometry& f = faces[fi];
      FaceTexture ft;
      ft.texel = std::max(s.texel, std::sqrt(f.U * f.V / 4.0e6));
      const int cols = static_cast<int>(std::ceil(f.U / ft.texel)) + 2;
      const int rows = static_cast<int>(std::ceil(f.V / ft.texel)) + 2;
      cv::Mat a(rows, cols, CV_32F, cv::Scalar(s.albedo));
      if (s.texture > 0.0)
      {
        const cv::Mat n1 =
            smoothNoise(rows, cols, static_cast<int>(f.U / 0.6) + 2, static_cast<int>(f.V / 0.6) + 2, rng);
        const cv::Mat n2 =
            smoothNoise(rows, cols, static_cast<int>(f.U / 0.15) + 2, static_cast<int>(f.V / 0.15) + 2, rng);
        const cv::Mat n3 =
            smoothNoise(rows, cols, static_cast<int>(f.U / 0.03) + 2, static_cast<int>(f.V / 0.03) + 2, rng);
        a += s.texture * (0.55 * n1 + 0.3 * n2 + 0.15 * n3);
      }
      // clutter: rectangles (posters, boxes, doors) and lines (cables, seams)
      const int items = total_area > 0 ? static_cast<int>(std::round(s.clutter * f.U * f.V / total_area)) : 0;
      std::uniform_real_distribution<double> uni(0.0, 1.0);
      for (int k = 0; k < items; ++k)
      {
        const double cu = uni(rng) * f.U, cv_ = uni(rng) * f.V;
        const float value = static_cast<float>(0.05 + 0.9 * uni(rng));
        if (uni(rng) < 0.7)
        {
          const double w = 0.05 + 0.6 * uni(rng) * uni(rng) * 2.0, h = 0.05 + 0.6 * uni(rng) * uni(rng) * 2.0;
          const double ang = (uni(rng) < 0.7 ? 0.0 : (uni(rng) - 0.5) * 0.6);
          const cv::RotatedRect rr(cv::Point2f(static_cast<float>(cu / ft.texel), static_cast<float>(cv_ / ft.texel)),
                                   cv::Size2f(static_cast<float>(w / ft.texel), static_cast<float>(h / ft.texel)),
                                   static_cast<float>(ang * 180.0 / M_PI));
          cv::Point2f pts[4];
          rr.points(pts);
          std::vector<cv::Point> poly;
          for (const auto& p : pts)
          {
            poly.emplace_back(cvRound(p.x), cvRound(p.y));
          }
          cv::fillConvexPoly(a, poly, cv::Scalar(value), cv::LINE_AA);
          if (uni(rng) < 0.4)  // a poster with stripes of text
          {
            const float ink = static_cast<float>(0.05 + 0.3 * uni(rng));
            for (double y = 0.2; y < 0.9; y += 0.12)
            {
              cv::line(a, cv::Point(cvRound((cu - 0.35 * w) / ft.texel), cvRound((cv_ + (y - 0.5) * h) / ft.texel)),
                       cv::Point(cvRound((cu + (0.1 + 0.25 * uni(rng)) * w) / ft.texel),
                                 cvRound((cv_ + (y - 0.5) * h) / ft.texel)),
                       cv::Scalar(ink), std::max(1, cvRound(0.012 / ft.texel)), cv::LINE_AA);
            }
          }
        }
        else
        {
          const double len = 0.3 + 2.0 * uni(rng), ang = uni(rng) * M_PI;
          cv::line(a, cv::Point(cvRound(cu / ft.texel), cvRound(cv_ / ft.texel)),
                   cv::Point(cvRound((cu + len * std::cos(ang)) / ft.texel),
                             cvRound((cv_ + len * std::sin(ang)) / ft.texel)),
                   cv::Scalar(value * 0.4), std::max(1, cvRound((0.006 + 0.02 * uni(rng)) / ft.texel)), cv::LINE_AA);
        }
      }
      if (s.mesh > 0.0)
      {
        const int thick = std::max(1, cvRound(0.012 / ft.texel));
        for (double u = 0.0; u < f.U; u += s.mesh)
        {
          cv::line(a, cv::Point(cvRound(u / ft.texel), 0), cv::Point(cvRound(u / ft.texel), rows - 1), cv::Scalar(0.06),
                   thick, cv::LINE_AA);
        }
        for (double v = 0.0; v < f.V; v += s.mesh)
        {
          cv::line(a, cv::Point(0, cvRound(v / ft.texel)), cv::Point(cols - 1, cvRound(v / ft.texel)), cv::Scalar(0.06),
                   thick, cv::LINE_AA);
        }
      }
      if (s.gradient != 0.0)
      {
        for (int r = 0; r < rows; ++r)
        {
          for (int c = 0; c < cols; ++c)
          {
            a.at<float>(r, c) +=
                static_cast<float>(s.gradient * faceHeight(s, static_cast<int>(fi), c * ft.texel, r * ft.texel));
          }
        }
      }
      cv::max(a, 0.005, a);
      cv::min(a, 1.0, a);
      ft.albedo = a;
      ft.inv_texel = static_cast<float>(1.0 / ft.texel);
      out.push_back(ft);
    }
    face_textures_.push_back(std::move(out));
  }
}

void Renderer::castBackground(const Eigen::Isometry3d& T_scene_cam)
{
  const Eigen::Matrix3f R = T_scene_cam.linear().cast<float>();
  const float ox = static_cast<float>(T_scene_cam.translation().x());
  const float oy = static_cast<float>(T_scene_cam.translation().y());
  const float oz = static_cast<float>(T_scene_cam.translation().z());
  const float E = static_cast<float>(scene_.effects.exposure_gain);
  const std::size_t ns = fast_surfaces_.size();
  // Rectangles are culled per tile of 16 x 16 half-resolution samples through their plane homography (as the tags).
  const Eigen::Isometry3d T_cam_scene = invert(T_scene_cam);
  std::vector<Eigen::Matrix3f> rect_inv(ns, Eigen::Matrix3f::Zero());
  std::vector<bool> rect_ok(ns, false);
  for (std::size_t k = 0; k < ns; ++k)
  {
    const Surface& surf = scene_.surfaces[k];
    if (surf.type != Surface::Type::kRectangle)
    {
      continue;
    }
    const Eigen::Isometry3d T_cam_rect = T_cam_scene * surf.T_scene_surface;
    Eigen::Matrix3d M;
    M.col(0) = T_cam_rect.linear().col(0);
    M.col(1) = T_cam_rect.linear().col(1);
    M.col(2) = T_cam_rect.translation();
    if (std::abs(M.determinant()) > 1e-12)
    {
      rect_inv[k] = M.inverse().cast<float>();
      rect_ok[k] = true;
    }
  }
  // per-frame constants of the rectangles: n . (centre - origin) and centre - origin
  std::vector<float> rect_num(ns, 0.0f);
  std::vector<std::array<float, 3>> rect_rel(ns, {0.0f, 0.0f, 0.0f});
  for (std::size_t k = 0; k < ns; ++k)
  {
    const FastSurface& f = fast_surfaces_[k];
    rect_rel[k] = {f.a[0] - ox, f.a[1] - oy, f.a[2] - oz};
    rect_num[k] = f.n[0] * rect_rel[k][0] + f.n[1] * rect_rel[k][1] + f.n[2] * rect_rel[k][2];
  }
  std::vector<int> active;
  active.reserve(ns);
  CastRow row;
  row.ox = ox;
  row.oy = oy;
  row.oz = oz;
  for (int tj = 0; tj < H2_; tj += kBgTile)
  {
    for (int ti = 0; ti < W2_; ti += kBgTile)
    {
      const int tj1 = std::min(tj + kBgTile, H2_) - 1, ti1 = std::min(ti + kBgTile, W2_) - 1;
      active.clear();
      for (std::size_t k = 0; k < ns; ++k)
      {
        if (fast_surfaces_[k].type != 2)
        {
          active.push_back(static_cast<int>(k));
          continue;
        }
        if (!rect_ok[k])
        {
          continue;
        }
        const Eigen::Matrix3f& Mi = rect_inv[k];
        int n_front = 0;
        float xmin = 1e30f, xmax = -1e30f, ymin = 1e30f, ymax = -1e30f;
        for (int c = 0; c < 4; ++c)
        {
          const int idx = ((c & 2) ? tj1 : tj) * W2_ + ((c & 1) ? ti1 : ti);
          const Eigen::Vector3f q = Mi * Eigen::Vector3f(half_x_[idx], half_y_[idx], 1.0f);
          if (q.z() > 0.0f)
          {
            ++n_front;
            xmin = std::min(xmin, q.x() / q.z());
            xmax = std::max(xmax, q.x() / q.z());
            ymin = std::min(ymin, q.y() / q.z());
            ymax = std::max(ymax, q.y() / q.z());
          }
        }
        if (n_front == 0)
        {
          continue;
        }
        const FastSurface& f = fast_surfaces_[k];
        if (n_front == 4)
        {
          const float m = 0.25f * std::max(xmax - xmin, ymax - ymin) + 1e-3f;
          if (xmin - m > f.hx || xmax + m < -f.hx || ymin - m > f.hy || ymax + m < -f.hy)
          {
            continue;
          }
        }
        active.push_back(static_cast<int>(k));
      }
      for (int j = tj; j <= tj1; ++j)
      {
        float* rad = half_radiance_.ptr<float>(j) + ti;
        float* dep = half_depth_.ptr<float>(j) + ti;
        const float* hx = &half_x_[j * W2_ + ti];
        const float* hy = &half_y_[j * W2_ + ti];
        row.n = ti1 - ti + 1;
        for (int i = 0; i < kBgTile; ++i)
        {
          const int c = std::min(i, row.n - 1);  // lanes past n repeat the last ray
          row.dx[i] = R(0, 0) * hx[c] + R(0, 1) * hy[c] + R(0, 2);
          row.dy[i] = R(1, 0) * hx[c] + R(1, 1) * hy[c] + R(1, 2);
          row.dz[i] = R(2, 0) * hx[c] + R(2, 1) * hy[c] + R(2, 2);
          row.t[i] = 3e38f;
          row.u[i] = row.v[i] = 0.0f;
          row.surface[i] = -1;
          row.face[i] = 0;
        }
        for (const int k : active)
        {
          const FastSurface& f = fast_surfaces_[k];
          if (f.type == 0)
          {
            hitBoxInside(f.a, f.b, k, &row);
          }
          else if (f.type == 2)
          {
            hitRectangle(f.n, f.ex, f.ey, f.hx, f.hy, rect_num[k], rect_rel[k].data(), k, &row);
          }
          else
          {
            hitCylinderInside(f.a[0], f.a[1], f.a[2], f.b[0], f.b[2], k, &row);
          }
        }
        // albedo of the hit texel (bilinear), one sample at a time (a gather)
        for (int i = 0; i < row.n; ++i)
        {
          if (row.surface[i] < 0)
          {
            rad[i] = 0.0f;
            dep[i] = 1e6f;
            continue;
          }
          const FaceTexture& ft = face_textures_[row.surface[i]][row.face[i]];
          const cv::Mat& a = ft.albedo;
          const float x = std::min(std::max(row.u[i] * ft.inv_texel, 0.0f), a.cols - 1.001f);
          const float y = std::min(std::max(row.v[i] * ft.inv_texel, 0.0f), a.rows - 1.001f);
          const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
          const float fx = x - x0, fy = y - y0;
          const float* r0 = a.ptr<float>(y0) + x0;
          const float* r1 = a.ptr<float>(y0 + 1) + x0;
          const float top = r0[0] + fx * (r0[1] - r0[0]), bot = r1[0] + fx * (r1[1] - r1[0]);
          rad[i] = E * (top + fy * (bot - top));
          dep[i] = row.t[i];  // ray (x, y, 1): t is the camera-frame z
        }
      }
    }
  }
}

void Renderer::blurBackground(const Eigen::Isometry3d& T_scene_mid, const std::vector<Eigen::Isometry3d>& T_scene_cam)
{
  half_radiance_.copyTo(half_cast_);
  const std::size_t n = T_scene_cam.size();
  // Over one exposure the image motion is a straight line, run at constant speed, to well under a pixel: the grid
  // position of the first sub-frame is computed exactly, the last one mirrored about the cast (the middle of the
  // exposure), the ones in between spaced evenly on the line joining them.
  const Eigen::Isometry3d T_mid_0 = invert(T_scene_mid) * T_scene_cam[0];  // first sub-frame in the cast's frame
  const Eigen::Matrix3f R = T_mid_0.linear().cast<float>();
  const Eigen::Vector3f t = T_mid_0.translation().cast<float>();
  const float imax = static_cast<float>(W2_ - 1), jmax = static_cast<float>(H2_ - 1);
  // (n + 1) / 2 taps (3 px of image motion apart, the background being smooth), centred in equal parts of the
  // exposure; tap k lies at exposure fraction (k + 0.5) / taps, sub-frame 0 at 0.5 / n and n - 1 at 1 - 0.5 / n
  const std::size_t taps = (n + 1) / 2;
  const float w = 1.0f / static_cast<float>(taps);
  const float span = static_cast<float>(n) / static_cast<float>(n - 1);  // exposure fraction -> segment fraction
  std::vector<float> tap_at(taps);
  for (std::size_t k = 0; k < taps; ++k)
  {
    tap_at[k] = ((k + 0.5f) / taps - 0.5f / n) * span;
  }
  // One sample (the scalar form of the loop below, used at the row ends).
  auto blurSample = [&](int i, int j) -> float
  {
    const float x = half_x_[j * W2_ + i], y = half_y_[j * W2_ + i], z = half_depth_.ptr<float>(j)[i];
    // the point seen by this sample at the first sub-frame at the cast depth z: z * ray in frame 0 -> the cast's frame
    float gi0 = static_cast<float>(i), gj0 = static_cast<float>(j);
    const float px = z * (R(0, 0) * x + R(0, 1) * y + R(0, 2)) + t.x();
    const float py = z * (R(1, 0) * x + R(1, 1) * y + R(1, 2)) + t.y();
    const float pz = z * (R(2, 0) * x + R(2, 1) * y + R(2, 2)) + t.z();
    if (pz > 1e-6f)
    {
      const float dx = px / pz - x, dy = py / pz - y;
      const std::array<float, 4>& a = half_jac_[j * W2_ + i];
      const float si = gi0 + a[0] * dx + a[1] * dy, sj = gj0 + a[2] * dx + a[3] * dy;
      // a sample without a ray (NaN) keeps its own value
      if (si == si && sj == sj)
      {
        gi0 = si;
        gj0 = sj;
      }
    }
    const float di = (2.0f * static_cast<float>(i) - gi0) - gi0, dj = (2.0f * static_cast<float>(j) - gj0) - gj0;
    float sum = 0.0f;
    for (std::size_t k = 0; k < taps; ++k)
    {
      const float si = std::min(imax, std::max(0.0f, gi0 + tap_at[k] * di));
      const float sj = std::min(jmax, std::max(0.0f, gj0 + tap_at[k] * dj));
      const int i0 = std::min(static_cast<int>(si), W2_ - 2), j0 = std::min(static_cast<int>(sj), H2_ - 2);
      const float fx = si - i0, fy = sj - j0;
      const float* r0 = half_cast_.ptr<float>(j0) + i0;
      const float* r1 = r0 + W2_;
      const float top = r0[0] + fx * (r0[1] - r0[0]), bot = r1[0] + fx * (r1[1] - r1[0]);
      sum += top + fy * (bot - top);
    }
    return w * sum;
  };
  // Four samples at a time: the same operations lane by lane (the taps summed in the same order); only the four
  // bilinear neighbours are fetched one at a time.
  const v_float32x4 r00 = cv::v_setall_f32(R(0, 0)), r01 = cv::v_setall_f32(R(0, 1)), r02 = cv::v_setall_f32(R(0, 2));
  const v_float32x4 r10 = cv::v_setall_f32(R(1, 0)), r11 = cv::v_setall_f32(R(1, 1)), r12 = cv::v_setall_f32(R(1, 2));
  const v_float32x4 r20 = cv::v_setall_f32(R(2, 0)), r21 = cv::v_setall_f32(R(2, 1)), r22 = cv::v_setall_f32(R(2, 2));
  const v_float32x4 tx = cv::v_setall_f32(t.x()), ty = cv::v_setall_f32(t.y()), tz = cv::v_setall_f32(t.z());
  const v_float32x4 zero = cv::v_setzero_f32(), two = cv::v_setall_f32(2.0f), vw = cv::v_setall_f32(w);
  const v_float32x4 vimax = cv::v_setall_f32(imax), vjmax = cv::v_setall_f32(jmax);
  const v_int32x4 ilast = cv::v_setall_s32(W2_ - 2), jlast = cv::v_setall_s32(H2_ - 2);
  const v_float32x4 lane = cv::v_float32x4(0.0f, 1.0f, 2.0f, 3.0f);
  const float* cast = half_cast_.ptr<float>(0);
  alignas(16) int idx[4];
  alignas(16) float c00[4], c10[4], c01[4], c11[4];
  for (int j = 0; j < H2_; ++j)
  {
    const float* hx = &half_x_[j * W2_];
    const float* hy = &half_y_[j * W2_];
    const float* jac = half_jac_[j * W2_].data();
    const float* dep = half_depth_.ptr<float>(j);
    float* out = half_radiance_.ptr<float>(j);
    const v_float32x4 gj = cv::v_setall_f32(static_cast<float>(j));
    int i = 0;
    for (; i + 4 <= W2_; i += 4)
    {
      const v_float32x4 x = cv::v_load(hx + i), y = cv::v_load(hy + i), z = cv::v_load(dep + i);
      const v_float32x4 gi = cv::v_setall_f32(static_cast<float>(i)) + lane;  // exact: small integers
      const v_float32x4 px = z * (r00 * x + r01 * y + r02) + tx;
      const v_float32x4 py = z * (r10 * x + r11 * y + r12) + ty;
      const v_float32x4 pz = z * (r20 * x + r21 * y + r22) + tz;
      v_float32x4 a0, a1, a2, a3;
      cv::v_load_deinterleave(jac + 4 * i, a0, a1, a2, a3);
      const v_float32x4 dx = px / pz - x, dy = py / pz - y;
      const v_float32x4 si = gi + a0 * dx + a1 * dy, sj = gj + a2 * dx + a3 * dy;
      const v_float32x4 moved = (pz > cv::v_setall_f32(1e-6f)) & (si == si) & (sj == sj);
      const v_float32x4 gi0 = cv::v_select(moved, si, gi), gj0 = cv::v_select(moved, sj, gj);
      const v_float32x4 di = (two * gi - gi0) - gi0, dj = (two * gj - gj0) - gj0;
      v_float32x4 sum = zero;
      for (std::size_t k = 0; k < taps; ++k)
      {
        const v_float32x4 at = cv::v_setall_f32(tap_at[k]);
        const v_float32x4 ti = cv::v_min(cv::v_max(gi0 + at * di, zero), vimax);
        const v_float32x4 tj = cv::v_min(cv::v_max(gj0 + at * dj, zero), vjmax);
        const v_int32x4 i0 = cv::v_min(cv::v_trunc(ti), ilast), j0 = cv::v_min(cv::v_trunc(tj), jlast);
        cv::v_store(idx, j0 * cv::v_setall_s32(W2_) + i0);
        for (int l = 0; l < 4; ++l)
        {
          const float* r0 = cast + idx[l];
          c00[l] = r0[0];
          c10[l] = r0[1];
          c01[l] = r0[W2_];
          c11[l] = r0[W2_ + 1];
        }
        const v_float32x4 fx = ti - cv::v_cvt_f32(i0), fy = tj - cv::v_cvt_f32(j0);
        const v_float32x4 v00 = cv::v_load(c00), v10 = cv::v_load(c10), v01 = cv::v_load(c01), v11 = cv::v_load(c11);
        const v_float32x4 top = v00 + fx * (v10 - v00), bot = v01 + fx * (v11 - v01);
        sum = sum + (top + fy * (bot - top));
      }
      cv::v_store(out + i, vw * sum);
    }
    for (; i < W2_; ++i)
    {
      out[i] = blurSample(i, j);
    }
  }
}

void Renderer::upsampleBackground(bool keep_background)
{
  // bilinear radiance (rows first, on the half-resolution row, then across), nearest depth
  std::vector<float> row(W2_);
  for (int v = 0; v < H_; ++v)
  {
    const float* __restrict r0 = half_radiance_.ptr<float>(up_j0_[v]);
    const float* __restrict r1 = half_radiance_.ptr<float>(up_j1_[v]);
    const float* dn = half_depth_.ptr<float>(up_wy_[v] < 0.5f ? up_j0_[v] : up_j1_[v]);
    const float wy = up_wy_[v];
    float* __restrict rw = row.data();
    for (int i = 0; i < W2_; ++i)
    {
      rw[i] = r0[i] + wy * (r1[i] - r0[i]);
    }
    float* out = radiance_.ptr<float>(v);
    float* __restrict dout = depth_.ptr<float>(v);
    upsampleRow2x(rw, W2_ - 1, out, W_);
    // nearest: pixel 2m and 2m + 1 -> sample m
    for (int u = 0; u < W_; ++u)
    {
      dout[u] = dn[std::min(u >> 1, W2_ - 1)];
    }
    if (keep_background)
    {
      std::copy(out, out + W_, bg_.ptr<float>(v));
    }
  }
}

void Renderer::drawTag(const TagTexture& tex, const Eigen::Isometry3d& T_scene_cam, float weight)
{
  const bool add = weight > 0.0f;
  const Eigen::Isometry3d T_cam_tag = invert(T_scene_cam) * tex.tag->T_scene_tag;
  const Eigen::Isometry3d T_tag_cam = invert(T_cam_tag);
  if (!(T_tag_cam.translation().z() > 1e-6))
  {
    return;  // the camera sees the back of the tag
  }
  Eigen::Matrix3d M;
  M.col(0) = T_cam_tag.linear().col(0);
  M.col(1) = T_cam_tag.linear().col(1);
  M.col(2) = T_cam_tag.translation();
  if (std::abs(M.determinant()) < 1e-12)
  {
    return;  // camera in the tag plane
  }
  const Eigen::Matrix3d Mi = M.inverse();
  const float m00 = Mi(0, 0), m01 = Mi(0, 1), m02 = Mi(0, 2);
  const float m10 = Mi(1, 0), m11 = Mi(1, 1), m12 = Mi(1, 2);
  const float m20 = Mi(2, 0), m21 = Mi(2, 1), m22 = Mi(2, 2);
  const float half = static_cast<float>(0.5 * tex.cells * tex.cell);
  const float inv_cell = static_cast<float>(1.0 / tex.cell);
  const int cells = tex.cells;
  const float E = static_cast<float>(scene_.effects.exposure_gain);
  const float gain = static_cast<float>(tex.tag->illumination.gain);
  const float grad = static_cast<float>(tex.tag->illumination.gradient / (0.5 * tex.tag->size));
  const float offset = static_cast<float>(tex.tag->illumination.offset);
  const float* refl = tex.reflectance.data();
  auto shade = [&](int code, float X) { return E * refl[code] * (gain + grad * X) + offset; };
  auto cellCode = [&](float X, float Y) -> int
  {
    const float cf = (X + half) * inv_cell, rf = (half - Y) * inv_cell;
    if (!(cf >= 0.0f) || !(rf >= 0.0f) || cf >= cells || rf >= cells)
    {
      return -1;
    }
    return static_cast<int>(rf) * cells + static_cast<int>(cf);
  };

  const int stride = W_ + 1;
  const int tiles_x = (W_ + kTile - 1) / kTile, tiles_y = (H_ + kTile - 1) / kTile;
  // corner grid of one tile
  const int gn = (kTile + 1) * (kTile + 1);
  std::vector<float> gq0(gn), gq1(gn), gq2(gn), gX(gn), gY(gn);
  std::vector<int> gcode(gn), gflags(gn);
  const std::size_t ns = sample_count_;
  const float* sw0 = sample_w_[0].data();
  const float* sw1 = sample_w_[1].data();
  const float* sw2 = sample_w_[2].data();
  const float* sw3 = sample_w_[3].data();
  std::vector<float> values_buffer(sample_w_[0].size());
  float* values = values_buffer.data();
  alignas(16) int code4[4];
  const v_float32x4 zero = cv::v_setzero_f32();
  const v_float32x4 vhalf = cv::v_setall_f32(half), vminus_half = cv::v_setall_f32(-half);
  const v_float32x4 vinv_cell = cv::v_setall_f32(inv_cell), vcells = cv::v_setall_f32(static_cast<float>(cells));
  const v_float32x4 vcell_max = cv::v_setall_f32(static_cast<float>(cells) - 0.5f);
  const v_int32x4 vcells_i = cv::v_setall_s32(cells);
  const v_float32x4 vE = cv::v_setall_f32(E), vgain = cv::v_setall_f32(gain), vgrad = cv::v_setall_f32(grad);
  const v_float32x4 voffset = cv::v_setall_f32(offset);
  const float taken = static_cast<float>(ns);
  // Culls a block of pixels by the rays of its corners: false when the printed square cannot touch it.
  auto mayTouch = [&](int u0, int v0, int u1, int v1)
  {
    int n_front = 0;
    float xmin = 1e30f, xmax = -1e30f, ymin = 1e30f, ymax = -1e30f;
    for (int c = 0; c < 4; ++c)
    {
      const int ci = (c & 1) ? u1 : u0, cj = (c & 2) ? v1 : v0;
      const float x = corner_x_[cj * stride + ci], y = corner_y_[cj * stride + ci];
      const float q2 = m20 * x + m21 * y + m22;
      if (q2 > 0.0f)
      {
        ++n_front;
        const float X = (m00 * x + m01 * y + m02) / q2, Y = (m10 * x + m11 * y + m12) / q2;
        xmin = std::min(xmin, X);
        xmax = std::max(xmax, X);
        ymin = std::min(ymin, Y);
        ymax = std::max(ymax, Y);
      }
    }
    if (n_front == 0)
    {
      return false;
    }
    if (n_front == 4)
    {
      const float m = 0.25f * std::max(xmax - xmin, ymax - ymin) + 1e-4f;
      if (xmin - m > half || xmax + m < -half || ymin - m > half || ymax + m < -half)
      {
        return false;
      }
    }
    return true;
  };
  // draws the tag into the pixels [u0, u1) x [v0, v1) of one tile
  auto drawTile = [&](int u0, int v0, int u1, int v1)
  {
    // tag-plane coordinates of the tile's pixel corners
    const int nx = u1 - u0 + 1, ny = v1 - v0 + 1;
    for (int j = 0; j < ny; ++j)
    {
      for (int i = 0; i < nx; ++i)
      {
        const int k = j * nx + i;
        const float x = corner_x_[(v0 + j) * stride + u0 + i], y = corner_y_[(v0 + j) * stride + u0 + i];
        const float q0 = m00 * x + m01 * y + m02, q1 = m10 * x + m11 * y + m12, q2 = m20 * x + m21 * y + m22;
        gq0[k] = q0;
        gq1[k] = q1;
        gq2[k] = q2;
        if (q2 > 0.0f)
        {
          const float X = q0 / q2, Y = q1 / q2;
          gX[k] = X;
          gY[k] = Y;
          gcode[k] = cellCode(X, Y);
          gflags[k] = (X < -half ? 1 : 0) | (X > half ? 2 : 0) | (Y < -half ? 4 : 0) | (Y > half ? 8 : 0);
        }
        else
        {
          gcode[k] = -2;  // behind the camera
          gflags[k] = 0;
        }
      }
    }
    for (int j = 0; j < ny - 1; ++j)
    {
      float* rad = radiance_.ptr<float>(v0 + j);
      float* dep = depth_.ptr<float>(v0 + j);
      const float* bg = bg_.ptr<float>(v0 + j);
      for (int i = 0; i < nx - 1; ++i)
      {
        const int k00 = j * nx + i, k10 = k00 + 1, k01 = k00 + nx, k11 = k01 + 1;
        const int c00 = gcode[k00];
        if ((gflags[k00] & gflags[k10] & gflags[k01] & gflags[k11]) != 0)
        {
          continue;  // the pixel lies entirely outside one edge of the printed square
        }
        const float q2c = 0.25f * (gq2[k00] + gq2[k10] + gq2[k01] + gq2[k11]);
        if (!(q2c > 0.0f))
        {
          continue;
        }
        const float depth = 1.0f / q2c;
        const int u = u0 + i;
        if (depth > dep[u] * 1.02f + 0.01f)
        {
          continue;  // occluded by a background surface
        }
        if (c00 >= 0 && c00 == gcode[k10] && c00 == gcode[k01] && c00 == gcode[k11])
        {
          const float Xc = 0.25f * (gX[k00] + gX[k10] + gX[k01] + gX[k11]);
          if (add)
          {
            rad[u] += weight * (shade(c00, Xc) - bg[u]);
          }
          else
          {
            rad[u] = shade(c00, Xc);
            dep[u] = depth;
          }
          continue;
        }
        // supersample the pixel square, four samples at a time (a sample off the printed square or behind the
        // camera adds 0); the values are then summed in sample order, as one sample at a time would
        const v_float32x4 g2[4] = {cv::v_setall_f32(gq2[k00]), cv::v_setall_f32(gq2[k10]), cv::v_setall_f32(gq2[k01]),
                                   cv::v_setall_f32(gq2[k11])};
        const v_float32x4 g0[4] = {cv::v_setall_f32(gq0[k00]), cv::v_setall_f32(gq0[k10]), cv::v_setall_f32(gq0[k01]),
                                   cv::v_setall_f32(gq0[k11])};
        const v_float32x4 g1[4] = {cv::v_setall_f32(gq1[k00]), cv::v_setall_f32(gq1[k10]), cv::v_setall_f32(gq1[k01]),
                                   cv::v_setall_f32(gq1[k11])};
        v_int32x4 on4 = cv::v_setzero_s32();
        for (std::size_t s = 0; s < ns; s += 4)
        {
          const v_float32x4 w0 = cv::v_load(sw0 + s), w1 = cv::v_load(sw1 + s), w2 = cv::v_load(sw2 + s),
                            w3 = cv::v_load(sw3 + s);
          const v_float32x4 q2 = w0 * g2[0] + w1 * g2[1] + w2 * g2[2] + w3 * g2[3];
          const v_float32x4 q0 = w0 * g0[0] + w1 * g0[1] + w2 * g0[2] + w3 * g0[3];
          const v_float32x4 q1 = w0 * g1[0] + w1 * g1[1] + w2 * g1[2] + w3 * g1[3];
          const v_float32x4 X = q0 / q2, Y = q1 / q2;
          const v_float32x4 cf = (X + vhalf) * vinv_cell, rf = (vhalf - Y) * vinv_cell;
          const v_float32x4 inside = (q2 > zero) & (cf >= zero) & (rf >= zero) & (cf < vcells) & (rf < vcells);
          // clamped so that the cell index stays in range for every sample (NaN -> 0)
          const v_int32x4 ci = cv::v_trunc(cv::v_min(cv::v_max(cf, zero), vcell_max));
          const v_int32x4 ri = cv::v_trunc(cv::v_min(cv::v_max(rf, zero), vcell_max));
          cv::v_store(code4, ri * vcells_i + ci);
          const v_float32x4 r = cv::v_float32x4(refl[code4[0]], refl[code4[1]], refl[code4[2]], refl[code4[3]]);
          const v_float32x4 Xc = cv::v_min(cv::v_max(X, vminus_half), vhalf);
          const v_float32x4 value = vE * r * (vgain + vgrad * Xc) + voffset;
          cv::v_store(values + s, cv::v_select(inside, value, zero));
          on4 = on4 - cv::v_reinterpret_as_s32(inside);  // inside lanes are all ones = -1
        }
        float sum = 0.0f;
        for (std::size_t s = 0; s < ns; ++s)
        {
          sum += values[s];
        }
        const int on = cv::v_reduce_sum(on4);
        if (on == 0)
        {
          continue;
        }
        const float cov = static_cast<float>(on) / taken;
        if (add)
        {
          rad[u] += weight * (sum / taken - cov * bg[u]);
          continue;
        }
        rad[u] = sum / taken + (1.0f - cov) * rad[u];
        if (cov >= 0.5f)
        {
          dep[u] = depth;
        }
      }
    }
  };
  // The tiles to visit. A printed square wholly in front of the camera and inside the ray table's field is
  // projected exactly (its border, 8 points per edge, through CameraModel::project): only the tiles of that
  // footprint, 3 px wider, can be touched. Otherwise every tile, culled by blocks of kBlock x kBlock tiles first.
  int tx0 = 0, ty0 = 0, tx1 = tiles_x, ty1 = tiles_y;
  {
    bool inside = true;
    double umin = kInf, umax = -kInf, vmin = kInf, vmax = -kInf;
    const double h = 0.5 * tex.cells * tex.cell;
    const Eigen::Vector3d corners[4] = {{-h, -h, 0.0}, {h, -h, 0.0}, {h, h, 0.0}, {-h, h, 0.0}};
    // Every ray lies in the frustum z > 0, xmin z <= x <= xmax z, ymin z <= y <= ymax z; a (convex) square with
    // all its corners outside one of these half-spaces is not seen at all.
    int outside_all = 0x1f;
    for (const Eigen::Vector3d& c : corners)
    {
      const Eigen::Vector3d p = T_cam_tag * c;
      outside_all &= (p.z() <= 0.0 ? 1 : 0) | (p.x() > ray_xmax_ * p.z() ? 2 : 0) |
                     (p.x() < ray_xmin_ * p.z() ? 4 : 0) | (p.y() > ray_ymax_ * p.z() ? 8 : 0) |
                     (p.y() < ray_ymin_ * p.z() ? 16 : 0);
    }
    if (outside_all != 0)
    {
      return;
    }
    for (int e = 0; e < 4 && inside; ++e)
    {
      for (int k = 0; k < 8 && inside; ++k)
      {
        const Eigen::Vector3d p_cam = T_cam_tag * (corners[e] + (k / 8.0) * (corners[(e + 1) % 4] - corners[e]));
        if (!(p_cam.z() > 1e-3))
        {
          inside = false;
          break;
        }
        const double x = p_cam.x() / p_cam.z(), y = p_cam.y() / p_cam.z();
        if (!(x >= ray_xmin_ && x <= ray_xmax_ && y >= ray_ymin_ && y <= ray_ymax_))
        {
          inside = false;
          break;
        }
        const Eigen::Vector2d px = camera_.project(p_cam);
        if (!px.allFinite())
        {
          inside = false;
          break;
        }
        umin = std::min(umin, px.x());
        umax = std::max(umax, px.x());
        vmin = std::min(vmin, px.y());
        vmax = std::max(vmax, px.y());
      }
    }
    if (inside)
    {
      // pixel (u, v) spans u - 0.5 .. u + 0.5
      tx0 = std::clamp(static_cast<int>(std::floor((umin - 3.0) / kTile)), 0, tiles_x);
      tx1 = std::clamp(static_cast<int>(std::floor((umax + 3.0) / kTile)) + 1, 0, tiles_x);
      ty0 = std::clamp(static_cast<int>(std::floor((vmin - 3.0) / kTile)), 0, tiles_y);
      ty1 = std::clamp(static_cast<int>(std::floor((vmax + 3.0) / kTile)) + 1, 0, tiles_y);
    }
  }
  constexpr int kBlock = 4;
  for (int by = ty0; by < ty1; by += kBlock)
  {
    for (int bx = tx0; bx < tx1; bx += kBlock)
    {
      const int bx1 = std::min(bx + kBlock, tx1), by1 = std::min(by + kBlock, ty1);
      if (!mayTouch(bx * kTile, by * kTile, std::min(bx1 * kTile, W_), std::min(by1 * kTile, H_)))
      {
        continue;
      }
      for (int ty = by; ty < by1; ++ty)
      {
        for (int tx = bx; tx < bx1; ++tx)
        {
          const int u0 = tx * kTile, v0 = ty * kTile;
          const int u1 = std::min(u0 + kTile, W_), v1 = std::min(v0 + kTile, H_);
          if (!mayTouch(u0, v0, u1, v1))
          {
            continue;
          }
          drawTile(u0, v0, u1, v1);
        }
      }
    }
  }
}

cv::Mat Renderer::render(const std::vector<Eigen::Isometry3d>& T_scene_cam, std::uint64_t frame_seed)
{
  cv::Mat out(H_, W_, CV_8UC1);
  if (T_scene_cam.empty())
  {
    out.setTo(0);
    return out;
  }
  const Effects& fx = scene_.effects;
  const bool water = fx.water.attenuation > 0.0 || fx.water.backscatter > 0.0;
  // transmission and forward-scatter tables over range (built once, kRangeStep apart)
  const std::vector<float>& transmission = transmission_;
  const float range_step = kRangeStep;
  const std::size_t n = T_scene_cam.size();
  auto drawTags = [&](const Eigen::Isometry3d& T, float weight)
  {
    // far tags first
    std::vector<std::pair<double, const TagTexture*>> order;
    for (const auto& tex : tag_textures_)
    {
      order.emplace_back(-(tex.tag->T_scene_tag.translation() - T.translation()).norm(), &tex);
    }
    std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    for (const auto& o : order)
    {
      drawTag(*o.second, T, weight);
    }
  };
  if (n == 1)
  {
    castBackground(T_scene_cam[0]);
    upsampleBackground();
    drawTags(T_scene_cam[0], 0.0f);
  }
  else
  {
    // Motion blur. The background (smooth, low contrast) is ray-cast once, at the middle of the exposure, and
    // averaged over every sub-frame pose through its per-sample image flow; each tag sub-frame adds its share of
    // the change it makes over that averaged background.
    Eigen::Isometry3d T_scene_mid = T_scene_cam[n / 2];
    if (n % 2 == 0)
    {
      const Eigen::Isometry3d& A = T_scene_cam[n / 2 - 1];
      const Eigen::Isometry3d& B = T_scene_cam[n / 2];
      T_scene_mid.linear() =
          Eigen::Quaterniond(A.linear()).slerp(0.5, Eigen::Quaterniond(B.linear())).toRotationMatrix();
      T_scene_mid.translation() = 0.5 * (A.translation() + B.translation());
    }
    castBackground(T_scene_mid);
    if (n > 2)
    {
      blurBackground(T_scene_mid, T_scene_cam);  // (two sub-frames: 3 px of motion or less, one cast)
    }
    upsampleBackground(true);
    // Every sub-frame of a tag is supersampled with the whole lattice.
    for (std::size_t p = 0; p < n; ++p)
    {
      drawTags(T_scene_cam[p], 1.0f / static_cast<float>(n));
    }
  }
  cv::Mat& img = radiance_;
  // Optical blur. It is applied to the scene radiance before the water terms: the transmission and the backscatter
  // vary slowly across the image, so blurring before or after them differs only at depth edges, by a fraction of
  // the blur.
  if (fx.blur_sigma > 0.0)
  {
    cv::GaussianBlur(img, img, cv::Size(0, 0), fx.blur_sigma);
  }
  const float B = static_cast<float>(fx.water.backscatter);
  const float inv_step = 1.0f / range_step;
  const int last = static_cast<int>(transmission.size()) - 1;
  const float max_range = last * range_step;
  // Forward scatter: a wide, smooth blur of the underwater image I = J T + B (1 - T), computed at half resolution
  // from 2 x 2 block means of the radiance and the range.
  const bool turbid = water && fx.water.turbidity > 0.0;
  const std::vector<float>& scatter = scatter_;
  if (turbid)
  {
    const int hw = W_ / 2, hh = H_ / 2;
    cv::Mat& half = scatter_half_;
    half.create(hh, hw, CV_32F);
    for (int j = 0; j < hh; ++j)
    {
      const float* r0 = img.ptr<float>(2 * j);
      const float* r1 = img.ptr<float>(2 * j + 1);
      const float* d0 = depth_.ptr<float>(2 * j);
      const float* d1 = depth_.ptr<float>(2 * j + 1);
      const float* f0 = &range_factor_[2 * j * W_];
      float* h = half.ptr<float>(j);
      for (int i = 0; i < hw; ++i)
      {
        const float J = 0.25f * (r0[2 * i] + r0[2 * i + 1] + r1[2 * i] + r1[2 * i + 1]);
        const float range = 0.25f * (d0[2 * i] + d0[2 * i + 1] + d1[2 * i] + d1[2 * i + 1]) * f0[2 * i];
        const float t = transmission[range < max_range ? static_cast<int>(range * inv_step) : last];
        h[i] = J * t + B * (1.0f - t);
      }
    }
    cv::GaussianBlur(half, half, cv::Size(0, 0), 0.5 * fx.water.scatter_sigma);
  }
  // The blurred image comes back to full resolution row by row in the pass below (bilinear, as cv::resize's
  // INTER_LINEAR: half-resolution sample i at pixel 2i + 0.5, clamped at the border).
  const int hw = W_ / 2, hh = H_ / 2;
  std::vector<float> half_row(turbid ? hw : 0), blurred_row(turbid ? W_ : 0);
  // one pass: water, forward scatter, vignetting, noise, quantisation
  std::mt19937_64 rng(frame_seed * 0x9E3779B97F4A7C15ull + scene_.seed);
  const std::size_t table = noise_.size() - W_;
  const float sigma = static_cast<float>(fx.noise_sigma);
  const float vignetting = static_cast<float>(fx.vignetting);
  // per-row buffers: vignetting factor, water-table index, transmission and forward-scatter weight
  std::vector<float> vig_row(W_), t_row(water ? W_ : 0), s_row(turbid ? W_ : 0);
  std::vector<int> k_row(water ? W_ : 0);
  for (int v = 0; v < H_; ++v)
  {
    const float* __restrict rad = img.ptr<float>(v);
    // vignetting 1 - v r^2 (2 - r^2), r^2 = vignette_u_[u] + vignette_v_[v]
    float* __restrict vig = vig_row.data();
    {
      const float rv = vignette_v_[v];
      const float* __restrict ru = vignette_u_.data();
      for (int u = 0; u < W_; ++u)
      {
        const float r2 = ru[u] + rv;
        vig[u] = 1.0f - vignetting * r2 * (2.0f - r2);
      }
    }
    const float* __restrict nz = &noise_[rng() % table];
    uint8_t* __restrict o = out.ptr<uint8_t>(v);
    if (!water)
    {
      finishRow(rad, nullptr, nullptr, nullptr, vig, nz, 0.0f, sigma, W_, o);
      continue;
    }
    const float* dep = depth_.ptr<float>(v);
    const float* rf = &range_factor_[v * W_];
    const float* bl = nullptr;
    if (turbid)
    {
      const float sy = 0.5f * v - 0.25f;
      const int a = static_cast<int>(std::floor(sy));
      const float wy = sy - a;
      const float* h0 = scatter_half_.ptr<float>(std::clamp(a, 0, hh - 1));
      const float* h1 = scatter_half_.ptr<float>(std::clamp(a + 1, 0, hh - 1));
      for (int i = 0; i < hw; ++i)
      {
        half_row[i] = h0[i] + wy * (h1[i] - h0[i]);
      }
      upsampleRow2x(half_row.data(), hw - 1, blurred_row.data(), W_);
      bl = blurred_row.data();
    }
    waterTableIndices(dep, rf, inv_step, max_range, last, W_, k_row.data());
    for (int u = 0; u < W_; ++u)  // table look-ups (gathers)
    {
      t_row[u] = transmission[k_row[u]];
    }
    if (turbid)
    {
      for (int u = 0; u < W_; ++u)
      {
        s_row[u] = scatter[k_row[u]];
      }
    }
    finishRow(rad, t_row.data(), turbid ? s_row.data() : nullptr, bl, vig, nz, B, sigma, W_, o);
  }
  return out;
}

}  // namespace sim
}  // namespace tagloc
