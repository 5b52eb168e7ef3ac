#include "tagloc_registration/pose_graph.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <memory>

#include "tagloc_localisation/numeric.h"
#include "tagloc_localisation/tag_graph.h"

namespace tagloc
{
namespace
{
Eigen::Matrix<double, 6, 6> sqrtInformation(const Matrix6d& covariance)
{
  // L with L^T L = covariance^-1 (symmetric square root of the inverse, eigenvalues floored at 1e-12 of the largest).
  return *symmetricInverse(covariance, SmallEigenvalues::kClamp, 1e-12, 1e-42, true);
}

/// Residual of one edge; parameter blocks [t, rotvec] of T_world_parent and T_world_child.
struct EdgeCost
{
  EdgeCost(const Eigen::Isometry3d& T_parent_child, const Eigen::Matrix<double, 6, 6>& sqrt_information)
      : q_pc_(T_parent_child.linear()), t_pc_(T_parent_child.translation()), L_(sqrt_information)
  {
    q_pc_.normalize();
  }

  template <typename T>
  bool operator()(const T* const xp, const T* const xc, T* residual) const
  {
    T qp[4], qc[4];
    ceres::AngleAxisToQuaternion(xp + 3, qp);
    ceres::AngleAxisToQuaternion(xc + 3, qc);
    const Eigen::Quaternion<T> Qp(qp[0], qp[1], qp[2], qp[3]);
    const Eigen::Quaternion<T> Qc(qc[0], qc[1], qc[2], qc[3]);
    const Eigen::Matrix<T, 3, 1> tp(xp[0], xp[1], xp[2]);
    const Eigen::Matrix<T, 3, 1> tc(xc[0], xc[1], xc[2]);
    // Estimated T_parent_child = inv(T_world_parent) * T_world_child.
    const Eigen::Quaternion<T> Qpc = Qp.conjugate() * Qc;
    const Eigen::Matrix<T, 3, 1> tpc = Qp.conjugate() * (tc - tp);
    // E = inv(measured) * estimated.
    const Eigen::Quaternion<T> Zq = q_pc_.cast<T>();
    const Eigen::Quaternion<T> Qe = Zq.conjugate() * Qpc;
    const Eigen::Matrix<T, 3, 1> te = Zq.conjugate() * (tpc - t_pc_.cast<T>());
    const T qe[4] = {Qe.w(), Qe.x(), Qe.y(), Qe.z()};
    T aa[3];
    ceres::QuaternionToAngleAxis(qe, aa);
    Eigen::Matrix<T, 6, 1> e;
    e << te(0), te(1), te(2), aa[0], aa[1], aa[2];
    const Eigen::Matrix<T, 6, 1> r = L_.cast<T>() * e;
    for (int i = 0; i < 6; ++i)
    {
      residual[i] = r(i);
    }
    return true;
  }

  Eigen::Quaterniond q_pc_;
  Eigen::Vector3d t_pc_;
  Eigen::Matrix<double, 6, 6> L_;
};
}  // namespace

Vector6d edgeError(const MapEdge& edge, const std::map<int, Eigen::Isometry3d>& T_world_tag)
{
  return toVector(edgeResidual(edge, T_world_tag));
}

PoseGraphResult optimisePoseGraph(int reference, const std::vector<GraphEdge>& edges,
                                  const std::map<int, Eigen::Isometry3d>& initial)
{
  PoseGraphResult result;
  if (!initial.count(reference))
  {
    result.error = "the reference tag " + std::to_string(reference) + " has no initial pose";
    return result;
  }
  std::map<int, Vector6d> x;
  for (const auto& [id, T] : initial)
  {
    x[id] = toVector(T);
  }
  x[reference] = Vector6d::Zero();
  ceres::Problem problem;
  int used = 0;
  for (const GraphEdge& ge : edges)
  {
    if (!x.count(ge.edge.parent) || !x.count(ge.edge.child) || ge.edge.parent == ge.edge.child)
    {
      continue;
    }
    auto* cost = new ceres::AutoDiffCostFunction<EdgeCost, 6, 6, 6>(
        new EdgeCost(ge.edge.T_parent_child, sqrtInformation(ge.covariance)));
    problem.AddResidualBlock(cost, nullptr, x[ge.edge.parent].data(), x[ge.edge.child].data());
    ++used;
  }
  if (used == 0)
  {
    result.ok = true;
    result.T_world_tag = initial;
    result.T_world_tag[reference] = Eigen::Isometry3d::Identity();
    return result;
  }
  if (problem.HasParameterBlock(x[reference].data()))
  {
    problem.SetParameterBlockConstant(x[reference].data());
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = 100;
  options.function_tolerance = 1e-12;
  options.gradient_tolerance = 1e-14;
  options.parameter_tolerance = 1e-12;
  options.num_threads = 1;
  options.logging_type = ceres::SILENT;
  options.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  result.initial_cost = summary.initial_cost;
  result.final_cost = summary.final_cost;
  result.iterations = static_cast<int>(summary.iterations.size());
  if (!summary.IsSolutionUsable())
  {
    result.error = "pose graph: " + summary.message;
    return result;
  }
  for (const auto& [id, v] : x)
  {
    result.T_world_tag[id] = fromVector(v);
  }
  result.T_world_tag[reference] = Eigen::Isometry3d::Identity();
  result.ok = true;
  return result;
}

std::map<int, Matrix6d> tagPoseCovariances(int reference, const std::vector<GraphEdge>& edges,
                                           const std::map<int, Eigen::Isometry3d>& T_world_tag)
{
  std::map<int, int> index;  // tag id -> block index (reference excluded)
  for (const auto& [id, T] : T_world_tag)
  {
    (void)T;
    if (id != reference)
    {
      const int n = static_cast<int>(index.size());
      index[id] = n;
    }
  }
  const int n = static_cast<int>(index.size());
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(6 * n, 6 * n);
  std::vector<bool> constrained(n, false);
  for (const GraphEdge& ge : edges)
  {
    const MapEdge& e = ge.edge;
    if (!T_world_tag.count(e.parent) || !T_world_tag.count(e.child) || e.parent == e.child)
    {
      continue;
    }
    const Matrix6d W = *symmetricInverse(ge.covariance, SmallEigenvalues::kClamp, 0.0, 1e-30);
    // Jacobians of the edge error wrt right perturbations of both tags (numerical: the error is the rotation vector
    // of a residual that need not be the identity).
    const int ids[2] = {e.parent, e.child};
    Matrix6d J[2];
    for (int side = 0; side < 2; ++side)
    {
      const auto error = [&](const Vector6d& d)
      {
        std::map<int, Eigen::Isometry3d> poses = T_world_tag;
        poses[ids[side]] = T_world_tag.at(ids[side]) * fromVector(d);
        return edgeError(e, poses);
      };
      J[side] = centralDifference<6, 6>(error, Vector6d::Zero(), 1e-6);
    }
    for (int a = 0; a < 2; ++a)
    {
      if (ids[a] == reference)
      {
        continue;
      }
      const int ia = index.at(ids[a]);
      constrained[ia] = true;
      for (int b = 0; b < 2; ++b)
      {
        if (ids[b] == reference)
        {
          continue;
        }
        const int ib = index.at(ids[b]);
        H.block<6, 6>(6 * ia, 6 * ib) += J[a].transpose() * W * J[b];
      }
    }
  }
  std::map<int, Matrix6d> result;
  if (n == 0)
  {
    return result;
  }
  // Only the blocks of constrained tags are meaningful; unconstrained ones get an identity to keep H invertible.
  for (int i = 0; i < n; ++i)
  {
    if (!constrained[i])
    {
      H.block<6, 6>(6 * i, 6 * i) = Matrix6d::Identity();
    }
  }
  const Eigen::MatrixXd cov = H.ldlt().solve(Eigen::MatrixXd::Identity(6 * n, 6 * n));
  for (const auto& [id, i] : index)
  {
    if (constrained[i])
    {
      result[id] = cov.block<6, 6>(6 * i, 6 * i);
    }
  }
  return result;
}

}  // namespace tagloc
