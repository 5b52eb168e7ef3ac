#include "tagloc_localisation/fused_pose.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "tagloc_localisation/detector.h"

namespace tagloc
{
namespace
{
/// One tag's corners, prepared for the residuals: world points, measured ideal (undistorted) pixels and the 2x2
/// whitening matrix W_k = D_k / sigma, D_k = d(distorted pixel) / d(ideal pixel) at the measured corner, so that
/// W_k * (ideal residual) is, to first order, the distorted-pixel residual over sigma.
struct TagCorners
{
  int obs_index = -1;
  std::array<Eigen::Vector3d, 4> p_world;
  std::array<Eigen::Vector2d, 4> ideal;
  std::array<Eigen::Matrix2d, 4> W;
};

bool prepareCorners(const MapTag& tag, const Detection& detection, const CameraModel& camera, double sigma,
                    TagCorners* out)
{
  const auto corners = tagCornersInTagFrame(tag.size);
  const double fx = camera.fx(), fy = camera.fy();
  for (int k = 0; k < 4; ++k)
  {
    out->p_world[k] = tag.T_world_tag * corners[k];
    const Eigen::Vector2d n = camera.undistortToNormalised(detection.corners[k]);
    if (!n.allFinite())
    {
      return false;
    }
    out->ideal[k] = Eigen::Vector2d(fx * n.x() + camera.cx(), fy * n.y() + camera.cy());
    // d(distorted pixel)/d(normalised) by central differences, then chain with d(normalised)/d(ideal pixel).
    Eigen::Matrix2d Jn;
    const double h = 1e-6;
    for (int a = 0; a < 2; ++a)
    {
      Eigen::Vector2d dn = Eigen::Vector2d::Zero();
      dn[a] = h;
      Jn.col(a) = (camera.distortNormalised(n + dn) - camera.distortNormalised(n - dn)) / (2.0 * h);
    }
    const Eigen::Matrix2d D = Jn * Eigen::Vector2d(1.0 / fx, 1.0 / fy).asDiagonal();
    if (!D.allFinite())
    {
      return false;
    }
    out->W[k] = D / sigma;
  }
  return true;
}

/// Whitened pixel residual of corner k of c for the point p (camera frame) through the ideal pinhole (fx, fy, cx, cy):
/// W_k (pinhole(p) - ideal_k). False when p is not in front of the camera.
template <typename T>
bool whitenedCornerResidual(const T* p, const TagCorners& c, int k, double fx, double fy, double cx, double cy,
                            T* residual)
{
  if (!(p[2] > T(1e-9)))
  {
    return false;
  }
  const T du = T(fx) * p[0] / p[2] + T(cx) - T(c.ideal[k].x());
  const T dv = T(fy) * p[1] / p[2] + T(cy) - T(c.ideal[k].y());
  const Eigen::Matrix2d& W = c.W[k];
  residual[0] = T(W(0, 0)) * du + T(W(0, 1)) * dv;
  residual[1] = T(W(1, 0)) * du + T(W(1, 1)) * dv;
  return true;
}

/// Whitened residuals of one tag's 4 corners for the pose parameters x = [angle-axis(3), t(3)] of T_cam_world
/// (p_cam = R(aa) p_world + t). Plain 6-vector: no local parameterisation, same code on Ceres 1.14 and 2.x.
struct TagResidual
{
  TagResidual(const TagCorners& c, const CameraModel& camera)
      : c_(c), fx_(camera.fx()), fy_(camera.fy()), cx_(camera.cx()), cy_(camera.cy())
  {
  }

  template <typename T>
  bool operator()(const T* const x, T* residual) const
  {
    for (int k = 0; k < 4; ++k)
    {
      const T pw[3] = {T(c_.p_world[k].x()), T(c_.p_world[k].y()), T(c_.p_world[k].z())};
      T p[3];
      ceres::AngleAxisRotatePoint(x, pw, p);
      p[0] += x[3];
      p[1] += x[4];
      p[2] += x[5];
      if (!whitenedCornerResidual(p, c_, k, fx_, fy_, cx_, cy_, residual + 2 * k))
      {
        return false;
      }
    }
    return true;
  }

  TagCorners c_;
  double fx_, fy_, cx_, cy_;
};

/// Same residuals as a function of the base perturbation e = [dp, dtheta] about T_world_base (file comment of
/// fused_pose.h): R_world_base = Exp(dtheta) R0, p_world_base = p0 + dp, T_world_cam = T_world_base * T_base_cam.
struct PerturbedTagResidual
{
  PerturbedTagResidual(const TagCorners& c, const CameraModel& camera, const Eigen::Isometry3d& T_world_base,
                       const Eigen::Isometry3d& T_base_cam)
      : c_(c), fx_(camera.fx()), fy_(camera.fy()), cx_(camera.cx()), cy_(camera.cy())
  {
    p0_ = T_world_base.translation();
    R0_t_bc_ = T_world_base.linear() * T_base_cam.translation();
    R_cw0_ = (T_world_base.linear() * T_base_cam.linear()).transpose();
  }

  template <typename T>
  bool operator()(const T* const e, T* residual) const
  {
    const T minus_theta[3] = {-e[3], -e[4], -e[5]};
    const T theta[3] = {e[3], e[4], e[5]};
    const T r0tbc[3] = {T(R0_t_bc_.x()), T(R0_t_bc_.y()), T(R0_t_bc_.z())};
    T p_wc[3];
    ceres::AngleAxisRotatePoint(theta, r0tbc, p_wc);
    for (int a = 0; a < 3; ++a)
    {
      p_wc[a] += T(p0_[a]) + e[a];
    }
    for (int k = 0; k < 4; ++k)
    {
      const T q[3] = {T(c_.p_world[k].x()) - p_wc[0], T(c_.p_world[k].y()) - p_wc[1], T(c_.p_world[k].z()) - p_wc[2]};
      T q2[3];
      ceres::AngleAxisRotatePoint(minus_theta, q, q2);  // Exp(-dtheta) q
      T p[3];
      for (int a = 0; a < 3; ++a)
      {
        p[a] = T(R_cw0_(a, 0)) * q2[0] + T(R_cw0_(a, 1)) * q2[1] + T(R_cw0_(a, 2)) * q2[2];
      }
      if (!whitenedCornerResidual(p, c_, k, fx_, fy_, cx_, cy_, residual + 2 * k))
      {
        return false;
      }
    }
    return true;
  }

  TagCorners c_;
  double fx_, fy_, cx_, cy_;
  Eigen::Vector3d p0_, R0_t_bc_;
  Eigen::Matrix3d R_cw0_;
};

void toParams(const Eigen::Isometry3d& T_cam_world, double* x)
{
  const Eigen::AngleAxisd aa(T_cam_world.linear());
  const Eigen::Vector3d rv = aa.angle() * aa.axis();
  for (int a = 0; a < 3; ++a)
  {
    x[a] = rv[a];
    x[3 + a] = T_cam_world.translation()[a];
  }
}

Eigen::Isometry3d fromParams(const double* x)
{
  const Eigen::Vector3d rv(x[0], x[1], x[2]);
  const double angle = rv.norm();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (angle > 0.0)
  {
    T.linear() = Eigen::AngleAxisd(angle, rv / angle).toRotationMatrix();
  }
  T.translation() = Eigen::Vector3d(x[3], x[4], x[5]);
  return T;
}

/// Least squares on the whitened corner residuals of `tags`, starting from and writing to T_cam_world.
/// robust_scale > 0: Cauchy loss on each tag's chi-square with that scale (in sigmas); 0: plain least squares.
bool solvePose(const std::vector<TagCorners>& tags, const CameraModel& camera, int max_iterations, double robust_scale,
               Eigen::Isometry3d* T_cam_world)
{
  if (tags.empty())
  {
    return false;
  }
  double x[6];
  toParams(*T_cam_world, x);
  ceres::Problem problem;
  for (const TagCorners& c : tags)
  {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<TagResidual, 8, 6>(new TagResidual(c, camera)),
                             robust_scale > 0.0 ? new ceres::CauchyLoss(robust_scale) : nullptr, x);
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = max_iterations;
  options.logging_type = ceres::SILENT;
  options.minimizer_progress_to_stdout = false;
  options.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (!summary.IsSolutionUsable())
  {
    return false;
  }
  const Eigen::Isometry3d T = fromParams(x);
  if (!T.matrix().allFinite())
  {
    return false;
  }
  *T_cam_world = T;
  return true;
}

double tagRms(const Eigen::Isometry3d& T_world_cam, const MapTag& tag, const Detection& detection,
              const CameraModel& camera)
{
  return reprojectionError(invert(T_world_cam) * tag.T_world_tag, tag.size, camera, detection.corners);
}

/// Smallest distance of a corner to the image border (pixel centres at 0 .. width-1), pixels.
double borderDistance(const Detection& d, const CameraModel& camera)
{
  double m = std::numeric_limits<double>::infinity();
  for (const Eigen::Vector2d& c : d.corners)
  {
    m = std::min({m, c.x(), c.y(), camera.width() - 1.0 - c.x(), camera.height() - 1.0 - c.y()});
  }
  return m;
}

std::string fmt(double v, int precision = 2)
{
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

}  // namespace

const char* estimatorName(Estimator estimator)
{
  return estimator == Estimator::kFused ? "fused" : "best_tag";
}

bool parseEstimator(const std::string& name, Estimator* estimator)
{
  if (name == "fused")
  {
    *estimator = Estimator::kFused;
    return true;
  }
  if (name == "best_tag")
  {
    *estimator = Estimator::kBestTag;
    return true;
  }
  return false;
}

const char* tagStatusName(TagStatus status)
{
  switch (status)
  {
    case TagStatus::kUsed:
      return "used";
    case TagStatus::kNotInMap:
      return "not in map";
    case TagStatus::kGated:
      return "gated";
    case TagStatus::kOutlier:
      return "outlier";
    case TagStatus::kNotChosen:
      return "not chosen";
  }
  return "?";
}

std::optional<Matrix6d> poseCovariance(const Eigen::Isometry3d& T_world_base, const Eigen::Isometry3d& T_base_cam,
                                       const CameraModel& camera, const std::vector<MapTag>& tags,
                                       const std::vector<Detection>& detections, double corner_sigma_px)
{
  if (tags.empty() || tags.size() != detections.size() || !(corner_sigma_px > 0.0))
  {
    return std::nullopt;
  }
  Matrix6d JtJ = Matrix6d::Zero();
  for (std::size_t i = 0; i < tags.size(); ++i)
  {
    TagCorners c;
    if (!prepareCorners(tags[i], detections[i], camera, corner_sigma_px, &c))
    {
      return std::nullopt;
    }
    ceres::AutoDiffCostFunction<PerturbedTagResidual, 8, 6> cost(
        new PerturbedTagResidual(c, camera, T_world_base, T_base_cam));
    double e[6] = {0, 0, 0, 0, 0, 0};
    const double* params[1] = {e};
    double residuals[8];
    Eigen::Matrix<double, 8, 6, Eigen::RowMajor> J;
    double* jacobians[1] = {J.data()};
    if (!cost.Evaluate(params, residuals, jacobians))
    {
      return std::nullopt;
    }
    JtJ += J.transpose() * J;
  }
  Eigen::SelfAdjointEigenSolver<Matrix6d> eig(JtJ);
  const double lmax = eig.eigenvalues().maxCoeff();
  if (!(eig.eigenvalues().minCoeff() > 1e-12 * lmax) || !(lmax > 0.0))
  {
    return std::nullopt;
  }
  Matrix6d cov = eig.eigenvectors() * eig.eigenvalues().cwiseInverse().asDiagonal() * eig.eigenvectors().transpose();
  cov = 0.5 * (cov + cov.transpose());
  return cov;
}

Vector6d poseError(const Eigen::Isometry3d& T_world_base_true, const Eigen::Isometry3d& T_world_base_est)
{
  Vector6d e;
  e.head<3>() = T_world_base_true.translation() - T_world_base_est.translation();
  const Eigen::AngleAxisd aa(T_world_base_true.linear() * T_world_base_est.linear().transpose());
  e.tail<3>() = aa.angle() * aa.axis();
  return e;
}

double nees(const Vector6d& error, const Matrix6d& covariance)
{
  Eigen::LLT<Matrix6d> llt(covariance);
  if (llt.info() != Eigen::Success)
  {
    return std::numeric_limits<double>::infinity();
  }
  return error.dot(llt.solve(error));
}

Localiser::Localiser(const LocaliserParams& params) : params_(params) {}

void Localiser::reset()
{
  has_prior_ = false;
}

PoseEstimate Localiser::estimate(const std::vector<TagObservation>& observations, const TagMap& map,
                                 const CameraModel& camera, const Eigen::Isometry3d& T_base_cam, double stamp)
{
  PoseEstimate result;
  result.tags.resize(observations.size());
  std::vector<int> usable;
  for (std::size_t i = 0; i < observations.size(); ++i)
  {
    const TagObservation& o = observations[i];
    TagReport& r = result.tags[i];
    r.id = o.detection.id;
    const auto it = map.tags.find(r.id);
    if (it == map.tags.end())
    {
      r.status = TagStatus::kNotInMap;
      continue;
    }
    r.status = TagStatus::kGated;
    if (std::abs(o.size - it->second.size) > 1e-9)
    {
      r.reason = "pose estimated with size " + fmt(o.size, 4) + " m, the map says " + fmt(it->second.size, 4) + " m";
    }
    else if (params_.min_decision_margin > 0.0 && o.detection.decision_margin < params_.min_decision_margin)
    {
      r.reason = "decision margin " + fmt(o.detection.decision_margin) + " < " + fmt(params_.min_decision_margin);
    }
    else if (params_.max_tag_reprojection_px > 0.0 && !(o.reprojection_error <= params_.max_tag_reprojection_px))
    {
      r.reason = "own reprojection error " + fmt(o.reprojection_error) + " px > " +
                 fmt(params_.max_tag_reprojection_px) + " px";
    }
    else if (params_.min_border_distance_px > 0.0 &&
             borderDistance(o.detection, camera) < params_.min_border_distance_px)
    {
      r.reason = "a corner " + fmt(borderDistance(o.detection, camera)) + " px from the image border (< " +
                 fmt(params_.min_border_distance_px) + " px): the tag may be cut by it";
    }
    else if (params_.max_distance > 0.0 && o.distance > params_.max_distance)
    {
      r.reason = "distance " + fmt(o.distance) + " m > " + fmt(params_.max_distance) + " m";
    }
    else if (params_.max_viewing_angle > 0.0 && o.viewing_angle > params_.max_viewing_angle)
    {
      r.reason = "viewing angle " + fmt(o.viewing_angle) + " rad > " + fmt(params_.max_viewing_angle) + " rad";
    }
    else
    {
      r.status = TagStatus::kNotChosen;  // until an estimator uses it
      usable.push_back(static_cast<int>(i));
    }
  }
  if (has_prior_ && stamp < prior_stamp_)
  {
    has_prior_ = false;  // time went backwards (bag restarted)
  }
  if (usable.empty())
  {
    result.message = observations.empty() ? "no tag detected" : "no usable map tag in view";
    return result;
  }
  if (params_.estimator == Estimator::kBestTag)
  {
    result = estimateBestTag(observations, usable, map, camera, T_base_cam, std::move(result));
  }
  else
  {
    result = estimateFused(observations, usable, map, camera, T_base_cam, stamp, std::move(result));
  }
  if (result.valid)
  {
    has_prior_ = true;
    prior_stamp_ = stamp;
    prior_T_world_cam_ = result.T_world_cam;
  }
  return result;
}

PoseEstimate Localiser::estimateBestTag(const std::vector<TagObservation>& observations, const std::vector<int>& usable,
                                        const TagMap& map, const CameraModel& camera,
                                        const Eigen::Isometry3d& T_base_cam, PoseEstimate result) const
{
  std::vector<TagObservation> candidates;
  for (int i : usable)
  {
    candidates.push_back(observations[i]);
  }
  const int best = usable[mostReliableTag(candidates, params_.weights)];
  const TagObservation& o = observations[best];
  const MapTag& tag = map.tags.at(o.detection.id);
  result.T_world_base = vehiclePoseFromTag(tag.T_world_tag, o.T_cam_tag, T_base_cam);
  result.T_world_cam = result.T_world_base * T_base_cam;
  const auto cov =
      poseCovariance(result.T_world_base, T_base_cam, camera, {tag}, {o.detection}, params_.corner_sigma_px);
  if (!cov)
  {
    result.message = "tag " + std::to_string(tag.id) + ": singular covariance";
    return result;
  }
  result.covariance = *cov;
  result.valid = true;
  result.num_used = 1;
  result.initial_tag = tag.id;
  result.rms_px = o.reprojection_error;
  for (int i : usable)
  {
    result.tags[i].rms_px =
        tagRms(result.T_world_cam, map.tags.at(observations[i].detection.id), observations[i].detection, camera);
  }
  result.tags[best].status = TagStatus::kUsed;
  return result;
}

PoseEstimate Localiser::estimateFused(const std::vector<TagObservation>& observations, const std::vector<int>& usable,
                                      const TagMap& map, const CameraModel& camera, const Eigen::Isometry3d& T_base_cam,
                                      double stamp, PoseEstimate result) const
{
  const double sigma = params_.corner_sigma_px;
  const bool use_prior = has_prior_ && params_.prior_max_age > 0.0 && stamp - prior_stamp_ <= params_.prior_max_age;

  const auto priorChi2 = [&](const Eigen::Isometry3d& T_world_cam)
  {
    if (!use_prior)
    {
      return 0.0;
    }
    const double dt = (T_world_cam.translation() - prior_T_world_cam_.translation()).norm();
    const double dr = rotationDistance(T_world_cam, prior_T_world_cam_);
    return dt * dt / (params_.prior_translation_sigma * params_.prior_translation_sigma) +
           dr * dr / (params_.prior_rotation_sigma * params_.prior_rotation_sigma);
  };
  const auto rmsOf = [&](const Eigen::Isometry3d& T_world_cam, int j)
  { return tagRms(T_world_cam, map.tags.at(observations[j].detection.id), observations[j].detection, camera); };
  // Capped chi-square of all usable tags' corners under a pose (MSAC): a tag farther than `cap_px` costs the same
  // however far it is.
  const auto cappedCost = [&](const Eigen::Isometry3d& T_world_cam, double cap_px, std::vector<int>* within)
  {
    const double cap = 4.0 * cap_px * cap_px / (sigma * sigma);
    double cost = 0.0;
    for (int j : usable)
    {
      const double rms = rmsOf(T_world_cam, j);
      cost += std::isfinite(rms) ? std::min(4.0 * rms * rms / (sigma * sigma), cap) : cap;
      if (within && rms <= cap_px)
      {
        within->push_back(j);
      }
    }
    return cost;
  };
  const auto cornersOf = [&](const std::vector<int>& ids)
  {
    std::vector<TagCorners> corners;
    for (int j : ids)
    {
      TagCorners c;
      c.obs_index = j;
      if (prepareCorners(map.tags.at(observations[j].detection.id), observations[j].detection, camera, sigma, &c))
      {
        corners.push_back(c);
      }
    }
    return corners;
  };

  // 1. Hypotheses: both planar solutions of every usable tag, scored by the capped chi-square of all usable tags'
  //    corners under them (cap at hypothesis_gate_px) plus the prior; ties go to Eq. 6's order, then to the better
  //    planar solution.
  struct Hypothesis
  {
    int obs = -1;
    bool alt = false;
    Eigen::Isometry3d T_world_cam;
    double cost = 0.0;
    double eq6 = 0.0;
    std::vector<int> consistent;
  };
  std::vector<Hypothesis> hypotheses;
  for (int i : usable)
  {
    const TagObservation& o = observations[i];
    const MapTag& tag_i = map.tags.at(o.detection.id);
    for (const bool alt : {false, true})
    {
      if (alt && !std::isfinite(o.reprojection_error_alt))
      {
        continue;  // the other planar solution is behind the camera
      }
      Hypothesis h;
      h.obs = i;
      h.alt = alt;
      h.T_world_cam = tag_i.T_world_tag * invert(alt ? o.T_cam_tag_alt : o.T_cam_tag);
      h.eq6 = reliabilityScore(o, params_.weights);
      h.cost = cappedCost(h.T_world_cam, params_.hypothesis_gate_px, &h.consistent) + priorChi2(h.T_world_cam);
      if (std::find(h.consistent.begin(), h.consistent.end(), i) == h.consistent.end())
      {
        h.consistent.push_back(i);
      }
      hypotheses.push_back(h);
    }
  }
  if (use_prior)
  {
    // The previous pose as a start of its own: when noise merges a tag's two planar solutions into the mirrored
    // pose, the minimum near the previous pose may still exist.
    Hypothesis h;
    h.T_world_cam = prior_T_world_cam_;
    h.cost = cappedCost(h.T_world_cam, params_.hypothesis_gate_px, &h.consistent);
    if (!h.consistent.empty())
    {
      hypotheses.push_back(h);
    }
  }
  std::stable_sort(hypotheses.begin(), hypotheses.end(),
                   [](const Hypothesis& a, const Hypothesis& b)
                   {
                     if (a.obs < 0 || b.obs < 0)
                     {
                       return a.obs < 0 && b.obs >= 0;  // the prior first: always refined
                     }
                     if (a.cost != b.cost)
                     {
                       return a.cost < b.cost;
                     }
                     if (a.eq6 != b.eq6)
                     {
                       return a.eq6 < b.eq6;
                     }
                     return !a.alt && b.alt;
                   });

  // 2. Refine the best few distinct hypotheses: a robust solve (Cauchy loss on each tag's chi-square, scale = the
  //    outlier threshold) on the tags consistent with the hypothesis; every usable tag within outlier_threshold_px
  //    of that pose is an inlier; plain least squares on the inliers (the covariance's model), dropping the worst tag
  //    while it disagrees and re-admitting tags that agree. The refined pose with the lowest capped cost (cap at
  //    outlier_threshold_px) plus prior wins.
  struct Refined
  {
    bool ok = false;
    const Hypothesis* from = nullptr;
    Eigen::Isometry3d T_world_cam;
    std::vector<int> inliers;
    double score = 0.0;
  };
  const auto refine = [&](const Hypothesis& h)
  {
    Refined r;
    r.from = &h;
    Eigen::Isometry3d T_cam_world = invert(h.T_world_cam);
    if (h.consistent.size() > 1)
    {
      Eigen::Isometry3d T = T_cam_world;
      if (solvePose(cornersOf(h.consistent), camera, params_.max_iterations, 2.0 * params_.outlier_threshold_px / sigma,
                    &T))
      {
        T_cam_world = T;
      }
    }
    cappedCost(invert(T_cam_world), params_.outlier_threshold_px, &r.inliers);
    if (r.inliers.empty())
    {
      if (h.obs < 0)
      {
        return r;
      }
      r.inliers = {h.obs};
    }
    Eigen::Isometry3d T_world_cam = invert(T_cam_world);
    for (std::size_t round = 0; round <= usable.size(); ++round)  // bounded: each round re-admits a tag or ends
    {
      while (true)
      {
        Eigen::Isometry3d T = T_cam_world;
        if (solvePose(cornersOf(r.inliers), camera, params_.max_iterations, 0.0, &T))
        {
          T_cam_world = T;
        }
        T_world_cam = invert(T_cam_world);
        double worst_rms = -1.0;
        std::size_t worst = 0;
        for (std::size_t k = 0; k < r.inliers.size(); ++k)
        {
          const double rms = rmsOf(T_world_cam, r.inliers[k]);
          if (!(rms <= worst_rms))
          {
            worst_rms = rms;
            worst = k;
          }
        }
        if (r.inliers.size() > 1 && !(worst_rms <= params_.outlier_threshold_px))
        {
          r.inliers.erase(r.inliers.begin() + static_cast<long>(worst));
          continue;
        }
        if (!(worst_rms <= params_.outlier_threshold_px))
        {
          return r;  // the only tag left disagrees with its own pose
        }
        break;
      }
      bool readmitted = false;
      for (int j : usable)
      {
        if (std::find(r.inliers.begin(), r.inliers.end(), j) == r.inliers.end() &&
            rmsOf(T_world_cam, j) <= params_.outlier_threshold_px)
        {
          r.inliers.push_back(j);
          readmitted = true;
        }
      }
      if (!readmitted)
      {
        break;
      }
    }
    std::sort(r.inliers.begin(), r.inliers.end());
    r.T_world_cam = T_world_cam;
    r.score = cappedCost(T_world_cam, params_.outlier_threshold_px, nullptr) + priorChi2(T_world_cam);
    r.ok = true;
    return r;
  };
  Refined chosen;
  std::vector<Eigen::Isometry3d> tried;
  for (const Hypothesis& h : hypotheses)
  {
    if (static_cast<int>(tried.size()) >= std::max(1, params_.max_hypotheses) + (use_prior ? 1 : 0))
    {
      break;
    }
    bool duplicate = false;
    for (const Eigen::Isometry3d& T : tried)
    {
      duplicate = duplicate || ((T.translation() - h.T_world_cam.translation()).norm() < 1e-6 &&
                                rotationDistance(T, h.T_world_cam) < 1e-6);
    }
    if (duplicate)
    {
      continue;
    }
    tried.push_back(h.T_world_cam);
    const Refined r = refine(h);
    if (r.ok && (!chosen.ok || r.score < chosen.score))
    {
      chosen = r;
    }
  }
  if (!chosen.ok)
  {
    result.message = "no tag agrees with its own pose within " + fmt(params_.outlier_threshold_px) + " px";
    return result;
  }
  result.initial_tag = chosen.from->obs >= 0 ? observations[chosen.from->obs].detection.id : -1;
  result.initial_alt = chosen.from->alt;
  const std::vector<int>& inliers = chosen.inliers;
  const Eigen::Isometry3d T_world_cam = chosen.T_world_cam;

  // 3. Outputs.
  std::vector<MapTag> used_tags;
  std::vector<Detection> used_detections;
  double sum_sq = 0.0;
  for (int j : usable)
  {
    const MapTag& tag = map.tags.at(observations[j].detection.id);
    TagReport& r = result.tags[j];
    r.rms_px = tagRms(T_world_cam, tag, observations[j].detection, camera);
    if (std::find(inliers.begin(), inliers.end(), j) != inliers.end())
    {
      r.status = TagStatus::kUsed;
      used_tags.push_back(tag);
      used_detections.push_back(observations[j].detection);
      sum_sq += r.rms_px * r.rms_px;
    }
    else
    {
      r.status = TagStatus::kOutlier;
      r.reason = "corners " + fmt(r.rms_px) + " px RMS from the fused pose of " + std::to_string(inliers.size()) +
                 " other tag(s) (threshold " + fmt(params_.outlier_threshold_px) + " px): moved or damaged?";
    }
  }
  result.T_world_cam = T_world_cam;
  result.T_world_base = T_world_cam * invert(T_base_cam);
  result.num_used = static_cast<int>(used_tags.size());
  result.rms_px = std::sqrt(sum_sq / result.num_used);
  const auto cov = poseCovariance(result.T_world_base, T_base_cam, camera, used_tags, used_detections, sigma);
  if (!cov)
  {
    result.message = "singular covariance";
    return result;
  }
  result.covariance = *cov;
  if (use_prior && inliers.size() == 1 && params_.prior_gate > 0.0)
  {
    // A single tag whose pose jumps from a fresh previous pose, by more than its own covariance and the prior's
    // sigmas allow, is an ambiguous view (the corners fit the mirrored pose): no pose rather than a flip.
    const Eigen::Isometry3d prior_T_world_base = prior_T_world_cam_ * invert(T_base_cam);
    Matrix6d S = result.covariance;
    S.diagonal().head<3>().array() += params_.prior_translation_sigma * params_.prior_translation_sigma;
    S.diagonal().tail<3>().array() += params_.prior_rotation_sigma * params_.prior_rotation_sigma;
    const double chi2 = nees(poseError(prior_T_world_base, result.T_world_base), S);
    if (chi2 > params_.prior_gate)
    {
      const double dt = (result.T_world_base.translation() - prior_T_world_base.translation()).norm();
      const double dr = rotationDistance(result.T_world_base, prior_T_world_base);
      result.message = "single tag " + std::to_string(observations[inliers[0]].detection.id) + ": pose jumps " +
                       fmt(dt, 3) + " m, " + fmt(dr * 180.0 / 3.14159265358979323846, 1) +
                       " deg from the previous pose (ambiguous view, chi2 " + fmt(chi2, 1) + ")";
      result.ambiguous = true;
      return result;
    }
  }
  result.valid = true;
  return result;
}

}  // namespace tagloc
