#include "tagloc_localisation/fused_pose.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <boost/math/distributions/normal.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/numeric.h"
#include "tagloc_localisation/text.h"

namespace tagloc
{
namespace
{
/// One tag's corners, prepared for the residuals: world points, measured ideal (undistorted) pixels and the 2x2
/// whitening matrix W_k = L_k^-1 D_k, D_k = d(distorted pixel) / d(ideal pixel) at the measured corner and
/// L_k L_k^T the corner's covariance (distorted pixels^2), so that W_k * (ideal residual) is, to first order, the
/// distorted-pixel residual whitened by its covariance; L_inv = L_k^-1 whitens a distorted-pixel Jacobian. `cap` is the
/// tag's outlier level in chi-square: the chi-square of its 8 residuals at an RMS of outlier_threshold_px.
struct TagCorners
{
  int obs_index = -1;
  std::array<Eigen::Vector3d, 4> p_world;
  std::array<Eigen::Vector2d, 4> ideal;
  std::array<Eigen::Matrix2d, 4> W;
  std::array<Eigen::Matrix2d, 4> L_inv;
  double cap = 0.0;
};

bool prepareCorners(const MapTag& tag, const Detection& detection, const CameraModel& camera,
                    const CornerCovariances& covariances, TagCorners* out)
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
    // d(distorted pixel)/d(normalised), chained with d(normalised)/d(ideal pixel).
    const Eigen::Matrix2d D = camera.distortionJacobian(n) * Eigen::Vector2d(1.0 / fx, 1.0 / fy).asDiagonal();
    const Eigen::LLT<Eigen::Matrix2d> llt(covariances[k]);
    if (!D.allFinite() || !covariances[k].allFinite() || llt.info() != Eigen::Success)
    {
      return false;
    }
    out->W[k] = llt.matrixL().solve(D);
    out->L_inv[k] = llt.matrixL().solve(Eigen::Matrix2d::Identity());
  }
  return true;
}

/// The 8 whitened residuals W_k (pinhole(p_k) - ideal_k) of the tag's corners for the camera pose T_cam_world; false
/// when a corner is not in front of the camera.
bool whitenedResiduals(const TagCorners& c, const CameraModel& camera, const Eigen::Isometry3d& T_cam_world,
                       Eigen::Matrix<double, 8, 1>* r)
{
  for (int k = 0; k < 4; ++k)
  {
    const Eigen::Vector3d p = T_cam_world * c.p_world[k];
    if (!(p.z() > 1e-9))
    {
      return false;
    }
    const Eigen::Vector2d d(camera.fx() * p.x() / p.z() + camera.cx() - c.ideal[k].x(),
                            camera.fy() * p.y() / p.z() + camera.cy() - c.ideal[k].y());
    r->segment<2>(2 * k) = c.W[k] * d;
  }
  return true;
}

/// d(right perturbation of T_cam_tag) / de for the base perturbation e = [dp, dtheta] of T_world_base (fused_pose.h):
/// e moves T_world_base by the left perturbation fromVector(M e), M = [[I, skew(p_world_base)], [0, I]], which the
/// tag's corners see as T_cam_tag * fromVector(-adjoint(T_tag_world) M e) (se3.h).
Matrix6d tagPerturbationOfBase(const Eigen::Isometry3d& T_world_base, const Eigen::Isometry3d& T_world_tag)
{
  Matrix6d M = Matrix6d::Identity();
  M.topRightCorner<3, 3>() = skew(T_world_base.translation());
  return -adjoint(invert(T_world_tag)) * M;
}

/// The tag's 8 whitened corner residuals' Jacobian (each corner's rows by its L_inv) with respect to the perturbation
/// of T_world_cam (tagPerturbationOfBase()); nullopt when a corner is not in front of the camera.
std::optional<Eigen::Matrix<double, 8, 6>> whitenedTagJacobian(const TagCorners& c, const MapTag& tag,
                                                               const Detection& detection, const CameraModel& camera,
                                                               const Eigen::Isometry3d& T_world_cam)
{
  const auto Jc = tagCornerJacobian(invert(T_world_cam) * tag.T_world_tag, tag.size, camera, &detection.corners);
  if (!Jc)
  {
    return std::nullopt;
  }
  Eigen::Matrix<double, 8, 6> J = *Jc * tagPerturbationOfBase(T_world_cam, tag.T_world_tag);
  for (int k = 0; k < 4; ++k)
  {
    J.block<2, 6>(2 * k, 0) = c.L_inv[k] * J.block<2, 6>(2 * k, 0);
  }
  return J;
}

/// c with its corner covariances scaled by `scale` (its whitening by 1 / sqrt(scale)).
TagCorners scaledCorners(TagCorners c, double scale)
{
  const double w = 1.0 / std::sqrt(scale);
  for (int k = 0; k < 4; ++k)
  {
    c.W[k] *= w;
    c.L_inv[k] *= w;
  }
  return c;
}

/// Chi-square of the tag's corners for the camera pose T_cam_world (infinity when a corner is behind the camera).
double tagChi2(const TagCorners& c, const CameraModel& camera, const Eigen::Isometry3d& T_cam_world)
{
  Eigen::Matrix<double, 8, 1> r;
  if (!whitenedResiduals(c, camera, T_cam_world, &r))
  {
    return std::numeric_limits<double>::infinity();
  }
  double chi2 = 0.0;
  for (int k = 0; k < 4; ++k)
  {
    chi2 += r.segment<2>(2 * k).squaredNorm();
  }
  return chi2;
}

/**
 * The covariance of a pose that rests on one tag, in the published convention (the file comment's e = [dp, dtheta]
 * of the vehicle in the world) carried through the exact map instead of its linearisation. A lone tag's pose is
 * weakest along the tag turning about an axis in its face (the camera orbiting the tag); several degrees of that at a
 * few metres move the vehicle on a circle about the tag, a curve that a covariance linearised at the pose cannot
 * hold (the position leaves the tangent by centimetres where the depth sigma is millimetres). The tag-frame Gaussian
 * of the corners (tagPoseInformation, right perturbation) is mapped by its 12 sigma points at +-sqrt(6) sigma along
 * its eigenvectors (weights 1/12 each) to the vehicle pose's error about the estimate, and their second moment is the
 * covariance (never narrower than `linearised` along any direction: the larger of the two is kept per direction by
 * adding the positive part of the difference). `corner_covariances` are the tag's (pixels^2, scaled as used);
 * T_world_base is the vehicle pose of T_world_cam.
 */
Matrix6d loneTagCovariance(const Matrix6d& linearised, const MapTag& tag, const Detection& detection,
                           const CornerCovariances& corner_covariances, const CameraModel& camera,
                           const Eigen::Isometry3d& T_world_cam, const Eigen::Isometry3d& T_world_base,
                           const Eigen::Isometry3d& T_base_cam)
{
  const Eigen::Isometry3d T_cam_tag = invert(T_world_cam) * tag.T_world_tag;
  const auto information = tagPoseInformation(T_cam_tag, tag.size, camera, corner_covariances, &detection.corners);
  const auto tag_cov = information ? symmetricInverse(*information, SmallEigenvalues::kFail) : std::nullopt;
  if (!tag_cov)
  {
    return linearised;
  }
  const Eigen::SelfAdjointEigenSolver<Matrix6d> eig(*tag_cov);
  if (eig.info() != Eigen::Success || !(eig.eigenvalues().minCoeff() > 0.0))
  {
    return linearised;
  }
  Matrix6d moment = Matrix6d::Zero();
  for (int k = 0; k < 6; ++k)
  {
    const Vector6d axis = std::sqrt(6.0 * eig.eigenvalues()(k)) * eig.eigenvectors().col(k);
    for (const double sign : {-1.0, 1.0})
    {
      const Eigen::Isometry3d T_world_cam_k = tag.T_world_tag * invert(T_cam_tag * fromVector(sign * axis));
      const Vector6d e = poseError(vehiclePoseFromCamera(T_world_cam_k, T_base_cam), T_world_base);
      moment += (1.0 / 12.0) * e * e.transpose();
    }
  }
  const Eigen::SelfAdjointEigenSolver<Matrix6d> extra(0.5 * (moment - linearised + (moment - linearised).transpose()));
  if (extra.info() != Eigen::Success)
  {
    return linearised;
  }
  const Matrix6d widened = linearised + extra.eigenvectors() * extra.eigenvalues().cwiseMax(0.0).asDiagonal() *
                                            extra.eigenvectors().transpose();
  return 0.5 * (widened + widened.transpose());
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

/// Whitened residuals of one tag's 4 corners for the pose parameters x = toVector(T_cam_world) = [t(3), angle-axis(3)]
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
      ceres::AngleAxisRotatePoint(x + 3, pw, p);
      p[0] += x[0];
      p[1] += x[1];
      p[2] += x[2];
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

/// An AttitudePrior prepared for the residuals: rows r_k = b_k . (R_cam_world v_k) / s_k (v_k world, b_k camera
/// frame), each linear in the rotation. Gravity gives two (v = down_world, b normal to the measured down_cam, s = the
/// tilt sigma: to first order the tilt errors in sigmas); the heading one (v horizontal, normal to where the measured
/// orientation puts a camera axis a normal to down; b = a; s = the heading sigma times that axis' horizontal length:
/// to first order the rotation error about down in sigmas).
struct AttitudeTerms
{
  std::vector<Eigen::Vector3d> v_world, b_cam;
  std::vector<double> s;
  bool heading = false;
};

std::optional<AttitudeTerms> attitudeTerms(const AttitudePrior& prior)
{
  const double nw = prior.down_world.norm(), nc = prior.down_cam.norm();
  if (!prior.down_world.allFinite() || !prior.down_cam.allFinite() || !(nw > 0.5) || !(nc > 0.5) ||
      !(prior.tilt_sigma > 0.0) || !std::isfinite(prior.tilt_sigma))
  {
    return std::nullopt;
  }
  AttitudeTerms t;
  const Eigen::Vector3d g = prior.down_world / nw;
  const Eigen::Vector3d d = prior.down_cam / nc;
  const Eigen::Vector3d b0 = d.unitOrthogonal(), b1 = d.cross(b0);
  for (const Eigen::Vector3d& b : {b0, b1})
  {
    t.v_world.push_back(g);
    t.b_cam.push_back(b);
    t.s.push_back(prior.tilt_sigma);
  }
  if (prior.has_heading && prior.heading_sigma > 0.0 && std::isfinite(prior.heading_sigma) &&
      prior.R_world_cam.allFinite())
  {
    const Eigen::Vector3d u = prior.R_world_cam * b0;
    const Eigen::Vector3d u_h = u - g * g.dot(u);
    if (u_h.norm() > 0.5)
    {
      t.v_world.push_back(g.cross(u_h.normalized()));
      t.b_cam.push_back(b0);
      t.s.push_back(prior.heading_sigma * u_h.norm());
      t.heading = true;
    }
  }
  return t;
}

/// The whitened attitude residuals for a camera pose.
Eigen::VectorXd attitudeResidual(const AttitudeTerms& t, const Eigen::Isometry3d& T_world_cam)
{
  Eigen::VectorXd r(t.s.size());
  for (std::size_t k = 0; k < t.s.size(); ++k)
  {
    r[k] = t.b_cam[k].dot(T_world_cam.linear().transpose() * t.v_world[k]) / t.s[k];
  }
  return r;
}

/// d attitudeResidual / de for the base perturbation e = [dp, dtheta] (fused_pose.h): the camera turns with the base,
/// R_world_cam -> Exp(dtheta) R_world_cam, so R_cam_world v moves by R_cam_world skew(v) dtheta.
Eigen::MatrixXd attitudeJacobian(const AttitudeTerms& t, const Eigen::Isometry3d& T_world_cam)
{
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(t.s.size()), 6);
  for (std::size_t k = 0; k < t.s.size(); ++k)
  {
    J.block<1, 3>(static_cast<Eigen::Index>(k), 3) =
        t.b_cam[k].transpose() * T_world_cam.linear().transpose() * skew(t.v_world[k]) / t.s[k];
  }
  return J;
}

/// One attitude row for the pose parameters x = toVector(T_cam_world) (TagResidual's block).
struct AttitudeResidual
{
  AttitudeResidual(const Eigen::Vector3d& v_world, const Eigen::Vector3d& b_cam, double s)
      : v_(v_world), b_(b_cam), s_(s)
  {
  }

  template <typename T>
  bool operator()(const T* const x, T* residual) const
  {
    const T v[3] = {T(v_.x()), T(v_.y()), T(v_.z())};
    T c[3];
    ceres::AngleAxisRotatePoint(x + 3, v, c);
    residual[0] = (T(b_.x()) * c[0] + T(b_.y()) * c[1] + T(b_.z()) * c[2]) / T(s_);
    return true;
  }

  Eigen::Vector3d v_, b_;
  double s_;
};

/// Least squares on the whitened corner residuals of `tags` (and the attitude prior's, when given), starting from and
/// writing to T_cam_world. robust: Cauchy loss on each tag's chi-square with the tag's outlier level as its scale;
/// else plain least squares.
bool solvePose(const std::vector<TagCorners>& tags, const CameraModel& camera, int max_iterations, bool robust,
               Eigen::Isometry3d* T_cam_world, const AttitudeTerms* attitude = nullptr)
{
  if (tags.empty())
  {
    return false;
  }
  Vector6d x = toVector(*T_cam_world);  // the parameter block
  ceres::Problem problem;
  for (const TagCorners& c : tags)
  {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<TagResidual, 8, 6>(new TagResidual(c, camera)),
                             robust ? new ceres::CauchyLoss(std::sqrt(c.cap)) : nullptr, x.data());
  }
  for (std::size_t k = 0; attitude && k < attitude->s.size(); ++k)
  {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<AttitudeResidual, 1, 6>(
                                 new AttitudeResidual(attitude->v_world[k], attitude->b_cam[k], attitude->s[k])),
                             nullptr, x.data());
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
  const Eigen::Isometry3d T = fromVector(x);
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

/// The localiser's quality gates (LocaliserParams: 0 disables a gate; no hamming, ambiguity or minimum-distance gate).
QualityGates gatesOf(const LocaliserParams& p)
{
  constexpr double kInf = std::numeric_limits<double>::infinity();
  QualityGates g;
  g.max_hamming = std::numeric_limits<int>::max();
  g.min_decision_margin = p.min_decision_margin > 0.0 ? p.min_decision_margin : -kInf;
  g.max_reprojection_error = p.max_tag_reprojection_px > 0.0 ? p.max_tag_reprojection_px : kInf;
  g.max_ambiguity_ratio = kInf;
  g.max_viewing_angle = p.max_viewing_angle > 0.0 ? p.max_viewing_angle : kInf;
  g.min_distance = -kInf;
  g.max_distance = p.max_distance > 0.0 ? p.max_distance : kInf;
  g.image_border = p.min_border_distance_px > 0.0 ? p.min_border_distance_px : -kInf;
  return g;
}

/// Why the localiser did not use a tag that failed `gate`, with the measured value and the threshold.
std::string gateReason(GateResult gate, const TagObservation& o, const CameraModel& camera, const LocaliserParams& p)
{
  switch (gate)
  {
    case GateResult::kDecisionMargin:
      return "decision margin " + text::fixed(o.detection.decision_margin, 2) + " < " +
             text::fixed(p.min_decision_margin, 2);
    case GateResult::kReprojectionError:
      return "own reprojection error " + text::fixed(o.reprojection_error, 2) + " px > " +
             text::fixed(p.max_tag_reprojection_px, 2) + " px";
    case GateResult::kOutsideImage:
      return "a corner " + text::fixed(borderDistance(o.detection.corners, camera), 2) +
             " px from the image border (< " + text::fixed(p.min_border_distance_px, 2) +
             " px): the tag may be cut by it";
    case GateResult::kDistance:
      return "distance " + text::fixed(o.distance, 2) + " m > " + text::fixed(p.max_distance, 2) + " m";
    case GateResult::kViewingAngle:
      return "viewing angle " + text::fixed(o.viewing_angle, 2) + " rad > " + text::fixed(p.max_viewing_angle, 2) +
             " rad";
    default:
      return describeGate(gate, gatesOf(p));
  }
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
  if (!(corner_sigma_px > 0.0))
  {
    return std::nullopt;
  }
  CornerCovariances iso;
  iso.fill(corner_sigma_px * corner_sigma_px * Eigen::Matrix2d::Identity());
  return poseCovariance(T_world_base, T_base_cam, camera, tags, detections,
                        std::vector<CornerCovariances>(tags.size(), iso));
}

std::optional<Matrix6d> poseCovariance(const Eigen::Isometry3d& T_world_base, const Eigen::Isometry3d& T_base_cam,
                                       const CameraModel& camera, const std::vector<MapTag>& tags,
                                       const std::vector<Detection>& detections,
                                       const std::vector<CornerCovariances>& corner_covariances)
{
  if (tags.empty() || tags.size() != detections.size() || tags.size() != corner_covariances.size())
  {
    return std::nullopt;
  }
  // Each tag's corner information about its own pose, taken to e by the chain rule; the distortion linearised at the
  // measured corners (the residual model of the solver).
  const Eigen::Isometry3d T_cam_world = invert(T_world_base * T_base_cam);
  Matrix6d information = Matrix6d::Zero();
  for (std::size_t i = 0; i < tags.size(); ++i)
  {
    const auto I = tagPoseInformation(T_cam_world * tags[i].T_world_tag, tags[i].size, camera, corner_covariances[i],
                                      &detections[i].corners);
    if (!I)
    {
      return std::nullopt;
    }
    const Matrix6d G = tagPerturbationOfBase(T_world_base, tags[i].T_world_tag);
    information += G.transpose() * *I * G;
  }
  return symmetricInverse(information, SmallEigenvalues::kFail);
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

Localiser::Localiser(const LocaliserParams& params)
    : params_(params), noise_(noiseParams(params)), motion_(params.motion)
{
  if (params_.tag_noise_test > 0.0 && params_.tag_noise_test < 1.0)
  {
    tag_noise_z_ = boost::math::quantile(boost::math::normal_distribution<double>(), params_.tag_noise_test);
  }
}

CornerNoiseParams Localiser::noiseParams(const LocaliserParams& params)
{
  CornerNoiseParams n = params.noise;
  n.fixed_sigma_px = params.corner_sigma_px;
  return n;
}

void Localiser::reset()
{
  has_prior_ = false;
  tracks_.clear();
  motion_.reset();
}

PoseEstimate Localiser::estimate(const std::vector<TagObservation>& observations, const TagMap& map,
                                 const CameraModel& camera, const Eigen::Isometry3d& T_base_cam, double stamp,
                                 const AttitudePrior* attitude)
{
  PoseEstimate result;
  result.tags.resize(observations.size());
  std::vector<int> usable;
  const QualityGates gates = gatesOf(params_);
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
      r.reason = "pose estimated with size " + text::fixed(o.size, 4) + " m, the map says " +
                 text::fixed(it->second.size, 4) + " m";
    }
    else if (const GateResult gate = checkGates(o, camera, gates); gate != GateResult::kPass)
    {
      r.reason = gateReason(gate, o, camera, params_);
    }
    else
    {
      r.status = TagStatus::kNotChosen;  // until an estimator uses it
      usable.push_back(static_cast<int>(i));
    }
  }
  if (has_prior_ && stamp < prior_stamp_)
  {
    reset();  // time went backwards (bag restarted)
  }
  if (usable.empty())
  {
    result.message = observations.empty() ? "no tag detected" : "no usable map tag in view";
    return result;
  }
  std::vector<CornerCovariances> covariances(observations.size());
  for (int i : usable)
  {
    covariances[i] = noise_.cornerCovariances(observations[i].detection, &observations[i]);
  }
  if (params_.estimator == Estimator::kBestTag)
  {
    result = estimateBestTag(observations, usable, covariances, map, camera, T_base_cam, std::move(result));
  }
  else
  {
    result =
        estimateFused(observations, usable, covariances, map, camera, T_base_cam, stamp, attitude, std::move(result));
  }
  if (result.valid)
  {
    has_prior_ = true;
    prior_stamp_ = stamp;
    prior_T_world_cam_ = result.T_world_cam;
  }
  if (result.valid && result.attitude_rejected && params_.refuse_attitude_conflict)
  {
    // The attitude sensor and the corners disagree beyond attitude_gate_chi2: no pose this time.
    result.valid = false;
    result.refused_attitude = true;
    result.message = "the corners disagree with the IMU's attitude (attitude_gate): no pose";
  }
  else if (result.valid && result.alternative_probability > params_.max_alternative_probability)
  {
    // The image and the tracks' history cannot tell the candidates apart well enough: no pose this time (the
    // tracks keep following every branch, so a later image that separates them decides).
    result.valid = false;
    result.refused_ambiguous = true;
    result.message = "ambiguous: " + std::to_string(result.candidates) +
                     " candidate poses fit the corners, the others' probability " +
                     text::fixed(result.alternative_probability, 3) + " > max_alternative_probability " +
                     text::fixed(params_.max_alternative_probability, 3);
  }
  result.image_T_world_cam = result.T_world_cam;
  result.image_T_world_base = result.T_world_base;
  result.image_covariance = result.covariance;
  if (result.valid && params_.estimator == Estimator::kFused && params_.motion_filter)
  {
    result.motion = motion_.update(stamp, result.T_world_base, result.covariance);
    result.T_world_base = motion_.pose();
    result.T_world_cam = compose(result.T_world_base, T_base_cam);
    result.covariance = motion_.covariance();
  }
  return result;
}

PoseEstimate Localiser::estimateBestTag(const std::vector<TagObservation>& observations, const std::vector<int>& usable,
                                        const std::vector<CornerCovariances>& covariances, const TagMap& map,
                                        const CameraModel& camera, const Eigen::Isometry3d& T_base_cam,
                                        PoseEstimate result) const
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
  const auto cov = poseCovariance(result.T_world_base, T_base_cam, camera, {tag}, {o.detection}, {covariances[best]});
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
                                      const std::vector<CornerCovariances>& covariances, const TagMap& map,
                                      const CameraModel& camera, const Eigen::Isometry3d& T_base_cam, double stamp,
                                      const AttitudePrior* attitude, PoseEstimate result)
{
  const double thr = params_.outlier_threshold_px;
  const double gate = params_.hypothesis_gate_px;
  // Tracks not updated for prior_max_age (or from the future: time went back) are over.
  const bool use_tracks = params_.prior_max_age > 0.0;
  tracks_.erase(std::remove_if(tracks_.begin(), tracks_.end(),
                               [&](const Track& t)
                               { return !use_tracks || stamp - t.stamp > params_.prior_max_age || stamp < t.stamp; }),
                tracks_.end());

  // Every usable tag's corners, whitened by their covariances, and its outlier level in chi-square.
  std::vector<TagCorners> corners(observations.size());
  std::vector<double> mean_var(observations.size(), 0.0);
  std::vector<int> ready;
  for (int j : usable)
  {
    TagCorners& c = corners[j];
    c.obs_index = j;
    if (!prepareCorners(map.tags.at(observations[j].detection.id), observations[j].detection, camera, covariances[j],
                        &c))
    {
      result.tags[j].status = TagStatus::kGated;
      result.tags[j].reason = "its corners cannot be undistorted or their covariance is not positive";
      continue;
    }
    for (const Eigen::Matrix2d& C : covariances[j])
    {
      mean_var[j] += 0.125 * C.trace();
    }
    c.cap = 8.0 * thr * thr / mean_var[j];
    ready.push_back(j);
  }
  if (ready.empty())
  {
    result.message = "no usable map tag in view";
    return result;
  }
  const auto rmsOf = [&](const Eigen::Isometry3d& T_world_cam, int j)
  { return tagRms(T_world_cam, map.tags.at(observations[j].detection.id), observations[j].detection, camera); };
  // Capped chi-square of all usable tags under a pose (MSAC): a tag beyond `cap_px` RMS costs its chi-square at
  // cap_px, however far it is; `within` gets the tags inside.
  const auto cappedCost = [&](const Eigen::Isometry3d& T_world_cam, double cap_px, std::vector<int>* within)
  {
    const Eigen::Isometry3d T_cam_world = invert(T_world_cam);
    double cost = 0.0;
    for (int j : ready)
    {
      const double cap = 8.0 * cap_px * cap_px / mean_var[j];
      const double rms = rmsOf(T_world_cam, j);
      const bool in = rms <= cap_px;
      cost += in ? std::min(tagChi2(corners[j], camera, T_cam_world), cap) : cap;
      if (in && within)
      {
        within->push_back(j);
      }
    }
    return cost;
  };
  // The corners of the tags `ids`, each with its covariance scaled by scale[j] when given (tag_noise_test).
  const auto cornersOf = [&](const std::vector<int>& ids, const std::vector<double>* scale = nullptr)
  {
    std::vector<TagCorners> out;
    for (int j : ids)
    {
      out.push_back(scale && (*scale)[j] != 1.0 ? scaledCorners(corners[j], (*scale)[j]) : corners[j]);
    }
    return out;
  };

  // 1. Starts: both planar solutions of every usable tag, scored by the capped chi-square of all tags under them
  //    (cap at hypothesis_gate_px); the best max_hypotheses distinct ones are refined, and so is the last pose of
  //    every live track.
  struct Start
  {
    int obs = -1;  ///< -1: a track's last pose
    bool alt = false;
    Eigen::Isometry3d T_world_cam;
    double cost = 0.0;
    double eq6 = 0.0;
    std::vector<int> consistent;
  };
  std::vector<Start> starts;
  for (int i : ready)
  {
    const TagObservation& o = observations[i];
    for (const bool alt : {false, true})
    {
      if (alt && !std::isfinite(o.reprojection_error_alt))
      {
        continue;  // the other planar solution is behind the camera
      }
      Start h;
      h.obs = i;
      h.alt = alt;
      h.T_world_cam = cameraPoseFromTag(map.tags.at(o.detection.id).T_world_tag, alt ? o.T_cam_tag_alt : o.T_cam_tag);
      h.eq6 = reliabilityScore(o, params_.weights);
      h.cost = cappedCost(h.T_world_cam, gate, &h.consistent);
      // A tag farther than the pixel gate is still consistent when its corners are where this single-tag pose,
      // with its own uncertainty, predicts them (a far tag's pose extrapolates badly to another tag).
      const auto cov_i = poseCovariance(h.T_world_cam, Eigen::Isometry3d::Identity(), camera,
                                        {map.tags.at(o.detection.id)}, {o.detection}, {covariances[i]});
      for (int j : ready)
      {
        if (j == i || !cov_i || std::find(h.consistent.begin(), h.consistent.end(), j) != h.consistent.end())
        {
          continue;
        }
        // Tag j's whitened residuals under this pose and their Jacobian with respect to the pose's perturbation.
        Eigen::Matrix<double, 8, 1> r;
        const auto J = whitenedTagJacobian(corners[j], map.tags.at(observations[j].detection.id),
                                           observations[j].detection, camera, h.T_world_cam);
        if (J && whitenedResiduals(corners[j], camera, invert(h.T_world_cam), &r))
        {
          const Eigen::Matrix<double, 8, 8> S = Eigen::Matrix<double, 8, 8>::Identity() + *J * *cov_i * J->transpose();
          if (r.dot(S.ldlt().solve(r)) <= params_.hypothesis_chi2)
          {
            h.consistent.push_back(j);
          }
        }
      }
      if (std::find(h.consistent.begin(), h.consistent.end(), i) == h.consistent.end())
      {
        h.consistent.push_back(i);
      }
      starts.push_back(h);
    }
  }
  std::stable_sort(starts.begin(), starts.end(),
                   [](const Start& a, const Start& b)
                   {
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
  std::vector<Start> chosen_starts;
  const auto distinct = [](const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double eps)
  { return (a.translation() - b.translation()).norm() >= eps || rotationDistance(a, b) >= eps; };
  for (const Start& h : starts)
  {
    if (static_cast<int>(chosen_starts.size()) >= std::max(1, params_.max_hypotheses))
    {
      break;
    }
    if (std::all_of(chosen_starts.begin(), chosen_starts.end(),
                    [&](const Start& c) { return distinct(c.T_world_cam, h.T_world_cam, 1e-6); }))
    {
      chosen_starts.push_back(h);
    }
  }
  for (const Track& t : tracks_)
  {
    Start h;
    h.T_world_cam = t.T_world_cam;
    h.cost = cappedCost(h.T_world_cam, gate, &h.consistent);
    if (!h.consistent.empty())
    {
      chosen_starts.push_back(h);
    }
  }

  // 2. Refine each start into a candidate: a robust solve (Cauchy loss on each tag's chi-square, scaled by its outlier
  //    level) on the tags consistent with the start; every usable tag within outlier_threshold_px of that pose is an
  //    inlier; plain least squares on the inliers (the covariance's model), dropping the worst tag while it disagrees
  //    and re-admitting tags that agree. A candidate's cost is the capped chi-square of all usable tags under it.
  struct Candidate
  {
    const Start* from = nullptr;
    Eigen::Isometry3d T_world_cam;
    std::vector<int> inliers;
    double cost = 0.0;
    double score = 0.0;           ///< cost excess over the best candidate plus its track's history
    double attitude_chi2 = -1.0;  ///< the attitude prior's chi-square against this pose (-1: none)
    std::vector<double> scale;    ///< per observation: its corner covariances' scale (tag_noise_test), 1 = the model
  };
  // tag_noise_test: among the inliers of a pose (two or more), the tag whose corners' chi-square exceeds the test's
  // quantile of its redundancy (8 less the tag's leverage, the trace of its share of the pose's information) by the
  // widest margin gets its covariances scaled by chi-square / redundancy (never below what it had), and the pose is
  // solved again, until every tag passes or kMaxNoiseRounds (Foerstner's variance components, one a tag, upwards
  // only).
  constexpr int kMaxNoiseRounds = 6;
  // The test's quantile of chi-square with r degrees of freedom by Wilson and Hilferty's cube-root normal
  // approximation (within 0.2 % of the exact one for r of 2-8 at p = 0.99, a tenth of the time of an exact inverse).
  const auto chi2Quantile = [&](double r)
  {
    const double a = 2.0 / (9.0 * r);
    const double c = std::max(0.0, 1.0 - a + tag_noise_z_ * std::sqrt(a));
    return r * c * c * c;
  };
  const auto scaleInconsistentTags =
      [&](Eigen::Isometry3d* T_world_cam, const std::vector<int>& inliers, std::vector<double>* scale)
  {
    scale->assign(observations.size(), 1.0);
    if (!(params_.tag_noise_test > 0.0) || inliers.size() < 2)
    {
      return;
    }
    for (int round = 0; round < kMaxNoiseRounds; ++round)
    {
      const Eigen::Isometry3d T_cam_world = invert(*T_world_cam);
      std::vector<Matrix6d> H_of;
      std::vector<double> chi2_of;
      Matrix6d H = Matrix6d::Zero();
      for (int j : inliers)
      {
        const auto J = whitenedTagJacobian(corners[j], map.tags.at(observations[j].detection.id),
                                           observations[j].detection, camera, *T_world_cam);
        const double chi2 = tagChi2(corners[j], camera, T_cam_world);
        if (!J || !std::isfinite(chi2))
        {
          return;
        }
        H_of.push_back(J->transpose() * *J);
        chi2_of.push_back(chi2);
        H += H_of.back() / (*scale)[j];
      }
      const auto C = symmetricInverse(H, SmallEigenvalues::kFail);
      if (!C)
      {
        return;
      }
      // the tag that fails the test by the widest margin (a noisy tag raises the others' residuals too: one a round)
      double worst_excess = 1.0, worst_scale = 1.0;
      int worst = -1;
      for (std::size_t k = 0; k < inliers.size(); ++k)
      {
        const double s = (*scale)[inliers[k]];
        const double redundancy = std::clamp(8.0 - (*C * H_of[k]).trace() / s, 0.5, 8.0);
        const double q = chi2Quantile(redundancy);
        if (chi2_of[k] / s / q > worst_excess)
        {
          worst_excess = chi2_of[k] / s / q;
          worst_scale = chi2_of[k] / redundancy;
          worst = inliers[k];
        }
      }
      if (worst < 0)
      {
        return;
      }
      (*scale)[worst] = std::max((*scale)[worst], worst_scale);
      Eigen::Isometry3d T = T_cam_world;
      if (!solvePose(cornersOf(inliers, scale), camera, params_.max_iterations, false, &T))
      {
        return;
      }
      *T_world_cam = invert(T);
    }
  };
  const auto refine = [&](const Start& h, Candidate* r)
  {
    r->from = &h;
    Eigen::Isometry3d T_cam_world = invert(h.T_world_cam);
    if (h.consistent.size() > 1)
    {
      Eigen::Isometry3d T = T_cam_world;
      if (solvePose(cornersOf(h.consistent), camera, params_.max_iterations, true, &T))
      {
        T_cam_world = T;
      }
    }
    cappedCost(invert(T_cam_world), thr, &r->inliers);
    if (r->inliers.empty())
    {
      if (h.obs < 0)
      {
        return false;
      }
      r->inliers = {h.obs};
    }
    Eigen::Isometry3d T_world_cam = invert(T_cam_world);
    for (std::size_t round = 0; round <= ready.size(); ++round)  // bounded: each round re-admits a tag or ends
    {
      while (true)
      {
        Eigen::Isometry3d T = T_cam_world;
        if (solvePose(cornersOf(r->inliers), camera, params_.max_iterations, false, &T))
        {
          T_cam_world = T;
        }
        T_world_cam = invert(T_cam_world);
        double worst_rms = -1.0;
        std::size_t worst = 0;
        for (std::size_t k = 0; k < r->inliers.size(); ++k)
        {
          const double rms = rmsOf(T_world_cam, r->inliers[k]);
          if (!(rms <= worst_rms))
          {
            worst_rms = rms;
            worst = k;
          }
        }
        if (r->inliers.size() > 1 && !(worst_rms <= thr))
        {
          r->inliers.erase(r->inliers.begin() + static_cast<long>(worst));
          continue;
        }
        if (!(worst_rms <= thr))
        {
          return false;  // the only tag left disagrees with its own pose
        }
        break;
      }
      bool readmitted = false;
      for (int j : ready)
      {
        if (std::find(r->inliers.begin(), r->inliers.end(), j) == r->inliers.end() && rmsOf(T_world_cam, j) <= thr)
        {
          r->inliers.push_back(j);
          readmitted = true;
        }
      }
      if (!readmitted)
      {
        break;
      }
    }
    std::sort(r->inliers.begin(), r->inliers.end());
    scaleInconsistentTags(&T_world_cam, r->inliers, &r->scale);
    r->T_world_cam = T_world_cam;
    r->cost = cappedCost(T_world_cam, thr, nullptr);
    return true;
  };
  std::vector<Candidate> candidates;
  for (const Start& h : chosen_starts)
  {
    Candidate c;
    if (!refine(h, &c))
    {
      continue;
    }
    // Starts that converge to the same minimum (to the solver's tolerance on a flat cost: 2 mm, 0.1 deg) are one
    // candidate, the cheaper start's; the two planar branches of a tag lie degrees apart.
    auto same = std::find_if(candidates.begin(), candidates.end(),
                             [&](const Candidate& o)
                             {
                               return (o.T_world_cam.translation() - c.T_world_cam.translation()).norm() < 2e-3 &&
                                      rotationDistance(o.T_world_cam, c.T_world_cam) < 1.75e-3;
                             });
    if (same == candidates.end())
    {
      candidates.push_back(c);
    }
    else if (c.cost < same->cost)
    {
      *same = c;
    }
  }
  if (candidates.empty())
  {
    result.message = "no tag agrees with its own pose within " + text::fixed(thr, 2) + " px";
    return result;
  }

  // The covariance of a candidate's pose from its inliers' corners (and the attitude prior's, once it is in use).
  std::optional<AttitudeTerms> g = attitude ? attitudeTerms(*attitude) : std::nullopt;
  // Tag j's corner covariances scaled by scale[j] (tag_noise_test).
  const auto scaledCovariances = [&](int j, const std::vector<double>& scale)
  {
    CornerCovariances covs = covariances[j];
    for (Eigen::Matrix2d& C : covs)
    {
      C *= scale[j];
    }
    return covs;
  };
  const auto covarianceOf = [&](const Eigen::Isometry3d& T_world_cam, const std::vector<int>& inliers,
                                const std::vector<double>& scale, bool with_attitude) -> std::optional<Matrix6d>
  {
    std::vector<MapTag> tags;
    std::vector<Detection> dets;
    std::vector<CornerCovariances> covs;
    for (int j : inliers)
    {
      tags.push_back(map.tags.at(observations[j].detection.id));
      dets.push_back(observations[j].detection);
      covs.push_back(scaledCovariances(j, scale));
    }
    const Eigen::Isometry3d T_world_base = vehiclePoseFromCamera(T_world_cam, T_base_cam);
    const auto cov = poseCovariance(T_world_base, T_base_cam, camera, tags, dets, covs);
    if (!cov || !with_attitude || !g)
    {
      return cov;
    }
    const auto information = symmetricInverse(*cov, SmallEigenvalues::kFail);
    if (!information)
    {
      return std::nullopt;
    }
    const Eigen::MatrixXd J = attitudeJacobian(*g, T_world_cam);
    return symmetricInverse(*information + Matrix6d(J.transpose() * J), SmallEigenvalues::kFail);
  };

  // 2b. Attitude: each candidate is solved again with the prior (its inliers' corners and the prior together), and
  //     its cost becomes the joint one: the corners' capped chi-square plus the prior's at the joint minimum. What the
  //     prior adds to a candidate's cost is its chi-square against that candidate (to first order, against the
  //     sensor's and the candidate's own uncertainty together). The prior is an outlier, and this image goes without
  //     it, when the best joint cost exceeds the image's best alone by more than attitude_gate_chi2 (no candidate
  //     agrees with both). Candidates that the prior pulls to the same minimum, or to minima closer than their
  //     uncertainty, are one.
  if (g)
  {
    double image_best = std::numeric_limits<double>::infinity();
    for (const Candidate& c : candidates)
    {
      image_best = std::min(image_best, c.cost);
    }
    // Each candidate also starts a solve from its pose turned to the prior's orientation (about its first inlier's
    // centre, which stays where the camera sees it): a minimum that the corners' noise hid is found from there.
    std::vector<std::pair<const Candidate*, Eigen::Isometry3d>> from;
    for (const Candidate& c : candidates)
    {
      from.emplace_back(&c, c.T_world_cam);
      Eigen::Matrix3d R = c.T_world_cam.linear();
      if (attitude->has_heading && g->heading)
      {
        R = attitude->R_world_cam;
      }
      else
      {
        R = Eigen::Quaterniond::FromTwoVectors(R * attitude->down_cam.normalized(), attitude->down_world.normalized())
                .toRotationMatrix() *
            R;
      }
      const Eigen::Vector3d centre =
          map.tags.at(observations[c.inliers.front()].detection.id).T_world_tag.translation();
      const Eigen::Vector3d seen = invert(c.T_world_cam) * centre;
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = R;
      T.translation() = centre - R * seen;
      from.emplace_back(&c, T);
    }
    std::vector<Candidate> joint;
    double lowest = std::numeric_limits<double>::infinity();
    for (const auto& [cp, start] : from)
    {
      const Candidate& c = *cp;
      Candidate j = c;
      Eigen::Isometry3d T = invert(start);
      if (solvePose(cornersOf(c.inliers, &c.scale), camera, params_.max_iterations, false, &T, &*g))
      {
        j.T_world_cam = invert(T);
      }
      j.cost = cappedCost(j.T_world_cam, thr, nullptr) + attitudeResidual(*g, j.T_world_cam).squaredNorm();
      j.attitude_chi2 = std::max(0.0, j.cost - c.cost);
      lowest = std::min(lowest, j.cost - image_best);
      // With the prior the branches that survive are often a degree or less apart (a tag seen nearly face-on):
      // minima closer than their own uncertainty (chi-square 6 over the 6 dof) are one candidate.
      const auto cov_j = covarianceOf(j.T_world_cam, j.inliers, j.scale, true);
      const Eigen::Isometry3d T_world_base_j = vehiclePoseFromCamera(j.T_world_cam, T_base_cam);
      auto same = std::find_if(joint.begin(), joint.end(),
                               [&](const Candidate& o)
                               {
                                 if ((o.T_world_cam.translation() - j.T_world_cam.translation()).norm() < 2e-3 &&
                                     rotationDistance(o.T_world_cam, j.T_world_cam) < 1.75e-3)
                                 {
                                   return true;
                                 }
                                 const Vector6d d =
                                     poseError(vehiclePoseFromCamera(o.T_world_cam, T_base_cam), T_world_base_j);
                                 return cov_j && nees(d, *cov_j) < 6.0;
                               });
      if (same == joint.end())
      {
        joint.push_back(j);
      }
      else if (j.cost < same->cost)
      {
        *same = j;
      }
    }
    if (!(lowest <= params_.attitude_gate_chi2))
    {
      result.attitude_rejected = true;
      g.reset();
    }
    else
    {
      candidates = joint;
      result.attitude_used = true;
      result.heading_used = g->heading;
    }
  }

  // 3. The image decides: only candidates within decisive_chi2 of the best are possible. Their ties are broken by
  //    the tracks: each live track continues through the nearest candidate within its motion gate (one each), its
  //    score decaying with evidence_time and growing by the candidate's excess over the cheapest; a possible
  //    candidate no track reaches starts a new track, level with the best continued one plus one. A branch the
  //    image rejects cannot be the pose in this frame, and its track, far behind, ends.
  double best_cost = std::numeric_limits<double>::infinity();
  for (const Candidate& c : candidates)
  {
    best_cost = std::min(best_cost, c.cost);
  }
  // Every candidate's score: its excess over the cheapest, plus (decayed) the score of the track it continues.
  for (Candidate& c : candidates)
  {
    c.score = c.cost - best_cost;
  }
  if (use_tracks)
  {
    struct Pair
    {
      double d;
      int track, candidate;
    };
    std::vector<Pair> pairs;
    const double st = params_.prior_translation_sigma, sr = params_.prior_rotation_sigma;
    for (std::size_t t = 0; t < tracks_.size(); ++t)
    {
      for (std::size_t c = 0; c < candidates.size(); ++c)
      {
        const double dt = (tracks_[t].T_world_cam.translation() - candidates[c].T_world_cam.translation()).norm() / st;
        const double dr = rotationDistance(tracks_[t].T_world_cam, candidates[c].T_world_cam) / sr;
        const double d = dt * dt + dr * dr;
        if (d <= 25.0)
        {
          pairs.push_back({d, static_cast<int>(t), static_cast<int>(c)});
        }
      }
    }
    std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) { return a.d < b.d; });
    std::vector<int> track_of(candidates.size(), -1);
    std::vector<bool> track_used(tracks_.size(), false);
    for (const Pair& p : pairs)
    {
      if (!track_used[p.track] && track_of[p.candidate] < 0)
      {
        track_used[p.track] = true;
        track_of[p.candidate] = p.track;
      }
    }
    const auto decay = [&](const Track& t)
    { return std::exp(-(stamp - t.stamp) / std::max(1e-3, params_.evidence_time)); };
    double level = std::numeric_limits<double>::infinity();
    for (std::size_t c = 0; c < candidates.size(); ++c)
    {
      if (track_of[c] >= 0)
      {
        candidates[c].score += decay(tracks_[track_of[c]]) * tracks_[track_of[c]].score;
        if (candidates[c].cost - best_cost <= params_.decisive_chi2)
        {
          level = std::min(level, candidates[c].score);
        }
      }
    }
    // A possible candidate that no track reaches starts a branch of its own, level with the best continued one
    // (plus one: continuity wins a perfect tie). Candidates the image rejects start nothing.
    std::vector<Track> next;
    for (std::size_t c = 0; c < candidates.size(); ++c)
    {
      if (track_of[c] < 0 && candidates[c].cost - best_cost <= params_.decisive_chi2)
      {
        candidates[c].score += std::isfinite(level) ? level + 1.0 : 0.0;
      }
      if (track_of[c] >= 0 || candidates[c].cost - best_cost <= params_.decisive_chi2)
      {
        next.push_back(Track{candidates[c].T_world_cam, stamp, candidates[c].score});
      }
    }
    // A track this image gave no candidate (its branch has no minimum here) keeps its evidence until prior_max_age.
    for (std::size_t t = 0; t < tracks_.size(); ++t)
    {
      if (!track_used[t])
      {
        next.push_back(tracks_[t]);
      }
    }
    double low = std::numeric_limits<double>::infinity();
    for (const Candidate& c : candidates)
    {
      if (c.cost - best_cost <= params_.decisive_chi2)
      {
        low = std::min(low, c.score);
      }
    }
    for (Candidate& c : candidates)
    {
      c.score -= low;
    }
    tracks_.clear();
    for (Track& t : next)
    {
      // Scores relative to the best possible candidate; a branch far behind (4 x decisive_chi2) ends.
      t.score = t.stamp == stamp ? t.score - low : t.score - low / decay(t);
      if (t.score <= 4.0 * params_.decisive_chi2)
      {
        tracks_.push_back(t);
      }
    }
    // At most kMaxTracks branches, the best ones (each costs a refinement per image).
    constexpr std::size_t kMaxTracks = 6;
    if (tracks_.size() > kMaxTracks)
    {
      std::sort(tracks_.begin(), tracks_.end(), [](const Track& a, const Track& b) { return a.score < b.score; });
      tracks_.resize(kMaxTracks);
    }
  }
  // The image decides: only candidates within decisive_chi2 of the cheapest are possible; the scores break ties.
  std::vector<Candidate> possible;
  for (const Candidate& c : candidates)
  {
    if (c.cost - best_cost <= params_.decisive_chi2)
    {
      possible.push_back(c);
    }
  }
  std::size_t chosen = 0;
  for (std::size_t c = 1; c < possible.size(); ++c)
  {
    if (possible[c].score < possible[chosen].score ||
        (possible[c].score == possible[chosen].score && possible[c].cost < possible[chosen].cost))
    {
      chosen = c;
    }
  }
  const Candidate& pick = possible[chosen];
  result.initial_tag = pick.from->obs >= 0 ? observations[pick.from->obs].detection.id : -1;
  result.initial_alt = pick.from->alt;
  result.candidates = static_cast<int>(possible.size());

  // 4. Outputs; the covariance of a pose whose alternatives keep some probability is the mixture's about it.
  const std::vector<int>& inliers = pick.inliers;
  const Eigen::Isometry3d T_world_cam = pick.T_world_cam;
  if (g)
  {
    result.attitude_chi2 = pick.attitude_chi2;
  }
  double sum_sq = 0.0;
  for (int j : ready)
  {
    TagReport& r = result.tags[j];
    r.rms_px = rmsOf(T_world_cam, j);
    if (std::find(inliers.begin(), inliers.end(), j) != inliers.end())
    {
      r.status = TagStatus::kUsed;
      r.noise_scale = pick.scale[j];
      if (r.noise_scale != 1.0)
      {
        r.reason = "corner noise scaled by " + text::fixed(r.noise_scale, 2) + " (tag_noise_test): its corners are " +
                   text::fixed(r.rms_px, 2) + " px RMS from the pose of the tags in view";
      }
      sum_sq += r.rms_px * r.rms_px;
    }
    else
    {
      r.status = TagStatus::kOutlier;
      r.reason = "corners " + text::fixed(r.rms_px, 2) + " px RMS from the fused pose of " +
                 std::to_string(inliers.size()) + " other tag(s) (threshold " + text::fixed(thr, 2) +
                 " px): moved or damaged?";
    }
  }
  result.T_world_cam = T_world_cam;
  result.T_world_base = vehiclePoseFromCamera(T_world_cam, T_base_cam);
  result.num_used = static_cast<int>(inliers.size());
  result.rms_px = std::sqrt(sum_sq / result.num_used);
  const auto cov = covarianceOf(T_world_cam, inliers, pick.scale, true);
  if (!cov)
  {
    result.message = "singular covariance";
    return result;
  }
  result.covariance = *cov;
  if (params_.lone_tag_sigma_points && inliers.size() == 1 && !result.attitude_used)
  {
    const int j = inliers.front();
    result.covariance =
        loneTagCovariance(result.covariance, map.tags.at(observations[j].detection.id), observations[j].detection,
                          scaledCovariances(j, pick.scale), camera, T_world_cam, result.T_world_base, T_base_cam);
  }
  double total = 0.0;
  for (const Candidate& c : possible)
  {
    total += std::exp(-0.5 * (c.score - pick.score));
  }
  result.alternative_probability = 1.0 - 1.0 / total;
  if (possible.size() > 1 && result.alternative_probability > 1e-4)
  {
    Matrix6d mixture = (1.0 / total) * result.covariance;
    for (std::size_t c = 0; c < possible.size(); ++c)
    {
      if (c == chosen)
      {
        continue;
      }
      const double w = std::exp(-0.5 * (possible[c].score - pick.score)) / total;
      const Eigen::Isometry3d T_world_base_c = vehiclePoseFromCamera(possible[c].T_world_cam, T_base_cam);
      const auto cov_c = covarianceOf(possible[c].T_world_cam, possible[c].inliers, possible[c].scale, true);
      const Vector6d d = poseError(T_world_base_c, result.T_world_base);
      mixture += w * ((cov_c ? *cov_c : result.covariance) + d * d.transpose());
    }
    result.covariance = 0.5 * (mixture + mixture.transpose());
  }
  result.ambiguous = result.alternative_probability > 0.01;
  result.valid = true;
  return result;
}

}  // namespace tagloc
