#include "tagloc_registration/pair_estimator.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "tagloc_localisation/numeric.h"
#include "tagloc_localisation/tag_graph.h"
#include "tagloc_localisation/text.h"

namespace tagloc
{
namespace
{
using text::kRadToDeg;

double median(std::vector<double> v)
{
  if (v.empty())
  {
    return 0.0;
  }
  const std::size_t n = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + n, v.end());
  double m = v[n];
  if (v.size() % 2 == 0)
  {
    m = 0.5 * (m + *std::max_element(v.begin(), v.begin() + n));
  }
  return m;
}

/// Local difference of two poses: [translation distance, rotation angle].
struct PoseDistance
{
  double translation;
  double rotation;
};
PoseDistance distanceOf(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b)
{
  return {(a.translation() - b.translation()).norm(), rotationDistance(a, b)};
}

/// Inverse with no information (or no covariance) along directions singular to 1e-12: a pseudo-inverse.
Matrix6d safeInverse(const Matrix6d& M)
{
  return *symmetricInverse(M, SmallEigenvalues::kDrop);
}

const Eigen::Isometry3d& solutionOf(const TagObservation& obs, bool alt)
{
  return alt ? obs.T_cam_tag_alt : obs.T_cam_tag;
}
}  // namespace

PairFrame swapped(const PairFrame& frame)
{
  PairFrame s = frame;
  std::swap(s.parent, s.child);
  return s;
}

Matrix6d tagPoseInformation(const Eigen::Isometry3d& T_cam_tag, double size, const CameraModel& camera,
                            double corner_sigma)
{
  std::array<Eigen::Matrix2d, 4> covariances;
  covariances.fill(corner_sigma * corner_sigma * Eigen::Matrix2d::Identity());
  return tagPoseInformation(T_cam_tag, size, camera, covariances).value_or(Matrix6d::Zero());
}

Matrix6d relativePoseCovariance(const Eigen::Isometry3d& T_cam_parent, const Matrix6d& cov_parent,
                                const Eigen::Isometry3d& T_cam_child, const Matrix6d& cov_child)
{
  // T_parent_child(dp, dc) = inv(T_cam_parent * fromVector(dp)) * T_cam_child * fromVector(dc)
  //                        = T_parent_child * fromVector(-adjoint(T_child_parent) * dp + dc) to first order (se3.h).
  const Matrix6d Gp = -adjoint(invert(relativeTagPose(T_cam_parent, T_cam_child)));
  return Gp * cov_parent * Gp.transpose() + cov_child;
}

PairEstimate estimatePair(const std::vector<PairFrame>& frames, const PairEstimatorParams& params)
{
  PairEstimate est;
  est.frames_total = static_cast<unsigned>(frames.size());
  est.inlier.assign(frames.size(), false);
  est.solution.assign(frames.size(), 0);
  if (frames.empty())
  {
    est.error = "no frames with both tags passing the quality gates";
    return est;
  }

  // Candidates per frame: the four combinations of the planar solutions (an alternative only when it is a
  // plausible fit: finite and not worse than 3x the best or 2 px).
  struct Candidate
  {
    Eigen::Isometry3d T;
    int combo;
    double cost;  // squared reprojection errors, px^2
  };
  std::vector<std::vector<Candidate>> candidates(frames.size());
  for (std::size_t i = 0; i < frames.size(); ++i)
  {
    const PairFrame& f = frames[i];
    const auto plausible = [](const TagObservation& o)
    {
      return std::isfinite(o.reprojection_error_alt) &&
             o.reprojection_error_alt <= std::max(2.0, 3.0 * o.reprojection_error) &&
             !(o.T_cam_tag_alt.isApprox(o.T_cam_tag, 1e-12));
    };
    const bool alt_p = plausible(f.parent), alt_c = plausible(f.child);
    for (int combo = 0; combo < 4; ++combo)
    {
      const bool ap = combo & 1, ac = combo & 2;
      if ((ap && !alt_p) || (ac && !alt_c))
      {
        continue;
      }
      const double ep = ap ? f.parent.reprojection_error_alt : f.parent.reprojection_error;
      const double ec = ac ? f.child.reprojection_error_alt : f.child.reprojection_error;
      candidates[i].push_back(
          {relativeTagPose(solutionOf(f.parent, ap), solutionOf(f.child, ac)), combo, ep * ep + ec * ec});
    }
  }

  // Consensus: the candidate that agrees with the most frames (ties: lower total reprojection cost).
  const auto agrees = [&](const Eigen::Isometry3d& a, const Eigen::Isometry3d& b)
  {
    const PoseDistance d = distanceOf(a, b);
    return d.translation <= params.consensus_translation && d.rotation <= params.consensus_rotation;
  };
  int best_support = -1;
  double best_cost = std::numeric_limits<double>::infinity();
  Eigen::Isometry3d consensus = Eigen::Isometry3d::Identity();
  for (std::size_t i = 0; i < frames.size(); ++i)
  {
    for (const Candidate& c : candidates[i])
    {
      int support = 0;
      double cost = 0.0;
      for (std::size_t j = 0; j < frames.size(); ++j)
      {
        double frame_cost = std::numeric_limits<double>::infinity();
        for (const Candidate& o : candidates[j])
        {
          if (agrees(c.T, o.T))
          {
            frame_cost = std::min(frame_cost, o.cost);
          }
        }
        if (std::isfinite(frame_cost))
        {
          ++support;
          cost += frame_cost;
        }
      }
      if (support > best_support || (support == best_support && cost < best_cost))
      {
        best_support = support;
        best_cost = cost;
        consensus = c.T;
      }
    }
  }

  // Each frame takes its candidate nearest to the consensus.
  std::vector<Eigen::Isometry3d> chosen(frames.size());
  for (std::size_t i = 0; i < frames.size(); ++i)
  {
    double best = std::numeric_limits<double>::infinity();
    for (const Candidate& c : candidates[i])
    {
      const PoseDistance d = distanceOf(c.T, consensus);
      const double score = d.translation / params.consensus_translation + d.rotation / params.consensus_rotation;
      if (score < best)
      {
        best = score;
        chosen[i] = c.T;
        est.solution[i] = c.combo;
      }
    }
  }

  // Median-based outlier rejection about a robust centre (component-wise median translation, average rotation of
  // the frames that agree with the consensus).
  Eigen::Vector3d t_med;
  for (int k = 0; k < 3; ++k)
  {
    std::vector<double> v;
    for (const auto& T : chosen)
    {
      v.push_back(T.translation()(k));
    }
    t_med(k) = median(v);
  }
  std::vector<Eigen::Isometry3d> agreeing;
  for (const auto& T : chosen)
  {
    if (agrees(T, consensus))
    {
      agreeing.push_back(T);
    }
  }
  Eigen::Isometry3d centre = averagePoses(agreeing.empty() ? chosen : agreeing);
  centre.translation() = t_med;
  std::vector<double> dt, dr;
  for (const auto& T : chosen)
  {
    const PoseDistance d = distanceOf(T, centre);
    dt.push_back(d.translation);
    dr.push_back(d.rotation);
  }
  const double tol_t = std::max(params.outlier_min_translation, params.outlier_mad_k * 1.4826 * median(dt));
  const double tol_r = std::max(params.outlier_min_rotation, params.outlier_mad_k * 1.4826 * median(dr));
  std::vector<Eigen::Isometry3d> inliers;
  std::vector<std::size_t> inlier_index;
  for (std::size_t i = 0; i < frames.size(); ++i)
  {
    if (dt[i] <= tol_t && dr[i] <= tol_r)
    {
      est.inlier[i] = true;
      inliers.push_back(chosen[i]);
      inlier_index.push_back(i);
      if (est.solution[i] != 0)
      {
        ++est.alternative_solutions_used;
      }
    }
  }
  est.frames_used = static_cast<unsigned>(inliers.size());
  // A caller asking for fewer frames than min_inliers gets what it asked for (all of them must agree then).
  const unsigned needed =
      std::max<unsigned>(std::min<unsigned>(params.min_inliers, static_cast<unsigned>(frames.size())),
                         static_cast<unsigned>(std::ceil(params.min_inlier_fraction * frames.size())));
  if (inliers.size() < needed)
  {
    est.error = "only " + std::to_string(inliers.size()) + " of " + std::to_string(frames.size()) +
                " frames agree (need " + std::to_string(needed) +
                "): the views are inconsistent (motion blur, a flipped pose, a tag moving); hold the camera still "
                "on both tags, closer or less oblique, and call again";
    return est;
  }
  est.T_parent_child = averagePoses(inliers);
  est.spread = poseSpread(inliers, est.T_parent_child);

  // Cramer-Rao bound: corner noise through each tag's pose Jacobian, to the pair, over the inlier frames.
  double sigma = params.corner_sigma;
  if (!(sigma > 0.0))
  {
    // 8 corner coordinates, 6 pose parameters: 2 degrees of freedom per tag; residual sum = 4 * rms^2.
    double sum = 0.0;
    for (std::size_t i : inlier_index)
    {
      const auto& f = frames[i];
      const bool ap = est.solution[i] & 1, ac = est.solution[i] & 2;
      const double ep = ap ? f.parent.reprojection_error_alt : f.parent.reprojection_error;
      const double ec = ac ? f.child.reprojection_error_alt : f.child.reprojection_error;
      sum += 4.0 * (ep * ep + ec * ec);
    }
    sigma = std::sqrt(sum / (4.0 * inlier_index.size()));
    sigma = std::max(sigma, 1e-3);
  }
  est.corner_sigma = sigma;
  Matrix6d information = Matrix6d::Zero();
  double ft = 0.0, fr = 0.0;
  for (std::size_t i : inlier_index)
  {
    const auto& f = frames[i];
    const bool ap = est.solution[i] & 1, ac = est.solution[i] & 2;
    const Eigen::Isometry3d& Tp = solutionOf(f.parent, ap);
    const Eigen::Isometry3d& Tc = solutionOf(f.child, ac);
    const Matrix6d cov_p = safeInverse(tagPoseInformation(Tp, f.parent.size, f.camera, sigma));
    const Matrix6d cov_c = safeInverse(tagPoseInformation(Tc, f.child.size, f.camera, sigma));
    const Matrix6d cov = relativePoseCovariance(Tp, cov_p, Tc, cov_c);
    ft += cov.topLeftCorner<3, 3>().trace();
    fr += cov.bottomRightCorner<3, 3>().trace();
    information += safeInverse(cov);
  }
  est.covariance_bound = safeInverse(information);
  est.bound_translation = std::sqrt(est.covariance_bound.topLeftCorner<3, 3>().trace());
  est.bound_rotation = std::sqrt(est.covariance_bound.bottomRightCorner<3, 3>().trace());
  est.frame_bound_translation = std::sqrt(ft / inlier_index.size());
  est.frame_bound_rotation = std::sqrt(fr / inlier_index.size());

  if (est.spread.translation_std > params.max_translation_std || est.spread.rotation_std > params.max_rotation_std)
  {
    est.error = "the " + std::to_string(inliers.size()) + " frames disagree: spread " +
                text::fixed(est.spread.translation_std * 100.0, 2) + " cm, " +
                text::fixed(est.spread.rotation_std * kRadToDeg, 2) + " deg (limits " +
                text::fixed(params.max_translation_std * 100.0, 2) + " cm, " +
                text::fixed(params.max_rotation_std * kRadToDeg, 2) +
                " deg); hold the camera steadier, closer to the tags, and call again";
    return est;
  }
  est.ok = true;
  return est;
}

}  // namespace tagloc
