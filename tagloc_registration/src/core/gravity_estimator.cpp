#include "tagloc_registration/gravity_estimator.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

namespace tagloc
{
namespace
{
Eigen::Matrix3d skew(const Eigen::Vector3d& v)
{
  Eigen::Matrix3d S;
  S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return S;
}

/// Orthonormal 3x2 basis of the plane normal to the unit vector m.
Eigen::Matrix<double, 3, 2> tangentBasis(const Eigen::Vector3d& m)
{
  const Eigen::Vector3d a = std::abs(m.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  const Eigen::Vector3d b1 = m.cross(a).normalized();
  const Eigen::Vector3d b2 = m.cross(b1);
  Eigen::Matrix<double, 3, 2> B;
  B << b1, b2;
  return B;
}

/// Log map of the unit vector v at m, in the basis B (2-vector, radians).
Eigen::Vector2d logAt(const Eigen::Vector3d& m, const Eigen::Matrix<double, 3, 2>& B, const Eigen::Vector3d& v)
{
  const Eigen::Vector2d p = B.transpose() * v;
  const double s = p.norm();
  if (s < 1e-15)
  {
    return Eigen::Vector2d::Zero();
  }
  return p * (std::atan2(s, m.dot(v)) / s);
}

/// Exp map: m moved by delta (basis B).
Eigen::Vector3d expAt(const Eigen::Vector3d& m, const Eigen::Matrix<double, 3, 2>& B, const Eigen::Vector2d& delta)
{
  const double a = delta.norm();
  if (a < 1e-15)
  {
    return m;
  }
  return (std::cos(a) * m + std::sin(a) * (B * delta) / a).normalized();
}

/// Number of distinct correlation_time bins among the stamps.
unsigned independentSamples(const std::vector<double>& stamps, double correlation_time)
{
  if (!(correlation_time > 0.0))
  {
    return static_cast<unsigned>(std::set<double>(stamps.begin(), stamps.end()).size());
  }
  std::set<long long> bins;
  for (double s : stamps)
  {
    bins.insert(static_cast<long long>(std::floor(s / correlation_time)));
  }
  return static_cast<unsigned>(bins.size());
}

double median(std::vector<double> v)
{
  if (v.empty())
  {
    return 0.0;
  }
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

/// One record in the world frame.
struct WorldRecord
{
  const GravityRecord* record;
  Eigen::Vector3d v;  ///< down in world
  Eigen::Vector3d u;  ///< down in the tag frame
  Eigen::Matrix3d R_world_tag;
  Eigen::Vector3d t_world_cam;
};
}  // namespace

double cameraDepth(double base_depth, const Eigen::Vector3d& down_cam, const Eigen::Isometry3d& T_cam_base)
{
  return base_depth - down_cam.dot(T_cam_base.translation());
}

std::string checkGravityMeasurement(const GravityMeasurement& m)
{
  if (!m.down.allFinite())
  {
    return "down is not finite";
  }
  const double n = m.down.norm();
  if (std::abs(n - 1.0) > 1e-2)
  {
    std::ostringstream os;
    os << "down is not a unit vector (norm " << n << ")";
    return os.str();
  }
  if (!(std::isfinite(m.sigma) && m.sigma >= 0.0 && m.sigma < 1.0))
  {
    std::ostringstream os;
    os << "sigma " << m.sigma << " is not in [0, 1) rad";
    return os.str();
  }
  return "";
}

bool GravityEstimator::add(const GravityRecord& record, std::string* why)
{
  auto refuse = [&](const std::string& what)
  {
    ++refused_;
    if (why)
    {
      *why = what;
    }
    return false;
  };
  if (!record.aiding.gravity)
  {
    return refuse("no gravity");
  }
  const std::string problem = checkGravityMeasurement(*record.aiding.gravity);
  if (!problem.empty())
  {
    return refuse("gravity: " + problem);
  }
  if (!std::isfinite(record.stamp) || !record.T_cam_tag.matrix().allFinite() || !record.rotation_covariance.allFinite())
  {
    return refuse("stamp, tag pose or its covariance not finite");
  }
  if (record.aiding.depth && !(std::isfinite(*record.aiding.depth) && std::isfinite(record.aiding.depth_sigma) &&
                               record.aiding.depth_sigma >= 0.0))
  {
    return refuse("depth or its sigma not finite, or the sigma negative");
  }
  GravityRecord r = record;
  r.aiding.gravity->down.normalize();
  records_.push_back(r);
  return true;
}

GravityEstimate GravityEstimator::estimate(const std::map<int, Eigen::Isometry3d>& T_world_tag,
                                           const std::map<int, Eigen::Matrix3d>& world_rotation_covariance) const
{
  GravityEstimate out;
  out.refused = refused_;
  std::vector<WorldRecord> all;
  for (const GravityRecord& r : records_)
  {
    const auto it = T_world_tag.find(r.tag);
    if (it == T_world_tag.end())
    {
      continue;
    }
    WorldRecord w;
    w.record = &r;
    w.R_world_tag = it->second.linear();
    w.u = r.T_cam_tag.linear().transpose() * r.aiding.gravity->down;
    w.v = (w.R_world_tag * w.u).normalized();
    w.t_world_cam = (it->second * r.T_cam_tag.inverse()).translation();
    all.push_back(w);
  }
  if (all.empty())
  {
    out.error = records_.empty() ? "no gravity measurements" : "no gravity measurement of a tag in the map";
    return out;
  }

  const double floor2 = params_.min_sigma * params_.min_sigma;
  std::vector<bool> used(all.size(), true);
  Eigen::Vector3d m = Eigen::Vector3d::Zero();
  for (const WorldRecord& w : all)
  {
    m += w.v;
  }
  if (!(m.norm() > 1e-9))
  {
    out.error = "the gravity measurements cancel out (they point in opposite directions)";
    return out;
  }
  m.normalize();

  // Per record: covariance parts in the tangent plane at m (IMU, tag pose in the image), weights.
  struct Terms
  {
    Eigen::Vector2d r;
    Eigen::Matrix2d P_imu, P_cam, W;
    Eigen::Matrix<double, 2, 3> S;  ///< sensitivity to the tag's world rotation error
  };
  std::vector<Terms> terms(all.size());
  Eigen::Matrix<double, 3, 2> B = tangentBasis(m);
  Eigen::Matrix2d H = Eigen::Matrix2d::Identity();
  const auto linearise = [&]()
  {
    B = tangentBasis(m);
    for (std::size_t k = 0; k < all.size(); ++k)
    {
      const WorldRecord& w = all[k];
      Terms& t = terms[k];
      const double s = w.record->aiding.gravity->sigma;
      t.r = logAt(m, B, w.v);
      t.P_imu = (s * s + floor2) * Eigen::Matrix2d::Identity();
      const Eigen::Matrix<double, 2, 3> J = B.transpose() * w.R_world_tag * skew(w.u);
      t.P_cam = J * w.record->rotation_covariance * J.transpose();
      t.S = -J;
      t.W = (t.P_imu + t.P_cam).inverse();
    }
  };
  const auto solve = [&]()
  {
    for (int iteration = 0; iteration < 6; ++iteration)
    {
      linearise();
      H.setZero();
      Eigen::Vector2d g = Eigen::Vector2d::Zero();
      for (std::size_t k = 0; k < all.size(); ++k)
      {
        if (used[k])
        {
          H += terms[k].W;
          g += terms[k].W * terms[k].r;
        }
      }
      const Eigen::Vector2d delta = H.ldlt().solve(g);
      m = expAt(m, B, delta);
      if (delta.norm() < 1e-12)
      {
        break;
      }
    }
    linearise();
  };

  // Robust: solve, gate at `gate` times the larger of the record's sigma and the records' robust spread, repeat.
  for (int round = 0; round < 3; ++round)
  {
    solve();
    std::vector<double> d(all.size());
    std::vector<double> d_used;
    for (std::size_t k = 0; k < all.size(); ++k)
    {
      d[k] = std::sqrt(std::max(0.0, terms[k].r.dot(terms[k].W * terms[k].r)));
      if (used[k])
      {
        d_used.push_back(d[k]);
      }
    }
    // Median of a 2-DoF Mahalanobis distance: sqrt(2 ln 2).
    const double scale = std::max(1.0, median(d_used) / std::sqrt(2.0 * std::log(2.0)));
    bool changed = false;
    for (std::size_t k = 0; k < all.size(); ++k)
    {
      const bool keep = d[k] <= params_.gate * scale;
      changed = changed || keep != used[k];
      used[k] = keep;
    }
    if (!changed)
    {
      break;
    }
  }
  if (std::none_of(used.begin(), used.end(), [](bool b) { return b; }))
  {
    out.error = "every gravity measurement was gated out";
    return out;
  }
  solve();

  // Covariance: white part (IMU inflated by the correlation), tags' world poses, bias.
  const Eigen::Matrix2d Hinv = H.inverse();
  Eigen::Matrix2d C_imu = Eigen::Matrix2d::Zero(), C_cam = Eigen::Matrix2d::Zero();
  std::map<int, Eigen::Matrix<double, 2, 3>> G;
  std::vector<double> stamps;
  std::set<double> frames;
  double chi2 = 0.0, sum_angle2 = 0.0;
  for (std::size_t k = 0; k < all.size(); ++k)
  {
    if (!used[k])
    {
      ++out.rejected;
      continue;
    }
    const Terms& t = terms[k];
    C_imu += Hinv * t.W * t.P_imu * t.W * Hinv;
    C_cam += Hinv * t.W * t.P_cam * t.W * Hinv;
    const int tag = all[k].record->tag;
    if (!G.count(tag))
    {
      G[tag].setZero();
    }
    G[tag] += Hinv * t.W * t.S;
    stamps.push_back(all[k].record->stamp);
    frames.insert(all[k].record->stamp);
    chi2 += t.r.dot(t.W * t.r);
    sum_angle2 += t.r.squaredNorm();
    ++out.records;
  }
  out.frames = static_cast<unsigned>(frames.size());
  out.independent = independentSamples(stamps, params_.correlation_time);
  out.rms_residual = std::sqrt(sum_angle2 / out.records);
  const double correlation = std::max(1.0, static_cast<double>(out.records) / std::max(1u, out.independent));
  const double dof = 2.0 * (static_cast<double>(out.records) - 1.0);
  const double spread = dof > 0.0 ? std::max(1.0, chi2 / dof) : 1.0;
  const Eigen::Matrix2d C_white = (C_imu * correlation + C_cam) * spread;
  Eigen::Matrix2d C_map = Eigen::Matrix2d::Zero();
  for (const auto& [tag, Gt] : G)
  {
    const auto it = world_rotation_covariance.find(tag);
    if (it != world_rotation_covariance.end() && it->second.allFinite())
    {
      C_map += Gt * it->second * Gt.transpose();
    }
  }
  const double b2 = params_.bias_sigma * params_.bias_sigma;
  out.covariance = C_white + C_map + b2 * Eigen::Matrix2d::Identity();
  const auto largest = [](const Eigen::Matrix2d& C)
  { return std::sqrt(std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(C).eigenvalues().maxCoeff())); };
  out.sigma = largest(out.covariance);
  out.white_sigma = largest(C_white);
  out.map_sigma = largest(C_map);
  out.down = m;
  out.ok = true;

  // Depth of the world origin: depth_cam - down . t_world_cam per record with a depth, weighted mean, gated.
  std::vector<std::size_t> with_depth;
  for (std::size_t k = 0; k < all.size(); ++k)
  {
    if (used[k] && all[k].record->aiding.depth)
    {
      with_depth.push_back(k);
    }
  }
  if (with_depth.empty())
  {
    return out;
  }
  std::vector<double> value(with_depth.size()), weight(with_depth.size());
  std::vector<bool> keep(with_depth.size(), true);
  for (std::size_t j = 0; j < with_depth.size(); ++j)
  {
    const WorldRecord& w = all[with_depth[j]];
    value[j] = *w.record->aiding.depth - m.dot(w.t_world_cam);
    const double s = std::max(w.record->aiding.depth_sigma, 1e-4);
    weight[j] = 1.0 / (s * s);
  }
  double mean = 0.0, sum_w = 0.0;
  for (int round = 0; round < 3; ++round)
  {
    mean = 0.0;
    sum_w = 0.0;
    std::vector<double> kept, dev;
    for (std::size_t j = 0; j < value.size(); ++j)
    {
      if (keep[j])
      {
        mean += weight[j] * value[j];
        sum_w += weight[j];
        kept.push_back(value[j]);
      }
    }
    mean /= sum_w;
    const double med = median(kept);
    for (double v : kept)
    {
      dev.push_back(std::abs(v - med));
    }
    const double mad = 1.4826 * median(dev);
    bool changed = false;
    for (std::size_t j = 0; j < value.size(); ++j)
    {
      const double allowed = params_.gate * std::max(mad, 1.0 / std::sqrt(weight[j]));
      const bool k = std::abs(value[j] - med) <= allowed;
      changed = changed || k != keep[j];
      keep[j] = k;
    }
    if (!changed)
    {
      break;
    }
  }
  mean = 0.0;
  sum_w = 0.0;
  Eigen::Vector3d t_mean = Eigen::Vector3d::Zero();
  std::vector<double> depth_stamps;
  for (std::size_t j = 0; j < value.size(); ++j)
  {
    if (keep[j])
    {
      mean += weight[j] * value[j];
      t_mean += weight[j] * all[with_depth[j]].t_world_cam;
      sum_w += weight[j];
      depth_stamps.push_back(all[with_depth[j]].record->stamp);
    }
  }
  if (!(sum_w > 0.0))
  {
    return out;
  }
  mean /= sum_w;
  t_mean /= sum_w;
  double depth_chi2 = 0.0;
  for (std::size_t j = 0; j < value.size(); ++j)
  {
    if (keep[j])
    {
      depth_chi2 += weight[j] * (value[j] - mean) * (value[j] - mean);
    }
  }
  const std::size_t n = depth_stamps.size();
  const double depth_correlation =
      std::max(1.0, static_cast<double>(n) / std::max(1u, independentSamples(depth_stamps, params_.correlation_time)));
  const double depth_spread = n > 1 ? std::max(1.0, depth_chi2 / static_cast<double>(n - 1)) : 1.0;
  // An error of down moves the depth by -delta_down . t_world_cam: the mean camera position's lever.
  const Eigen::RowVector2d lever = t_mean.transpose() * B;
  const double var = depth_correlation * depth_spread / sum_w + lever * out.covariance * lever.transpose();
  out.has_depth = true;
  out.depth = mean;
  out.depth_sigma = std::sqrt(std::max(0.0, var));
  out.depth_records = static_cast<unsigned>(n);
  return out;
}

}  // namespace tagloc
