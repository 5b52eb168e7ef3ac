/**
 * @file pose_graph.h
 * @brief Least-squares tag poses over all registered pairs (a pose graph, Ceres) and the propagation of edge
 * covariances to the tag poses. ROS-free.
 *
 * Parameters are one 6-vector per tag, [t, rotvec] of T_world_tag (the layout of tagloc::toVector), so the code
 * runs unchanged on Ceres 1.14 and 2.x (no LocalParameterization / Manifold). The reference tag is held fixed.
 */
#pragma once

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <map>
#include <string>
#include <vector>

#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_map.h"

namespace tagloc
{
/// One edge with its measurement covariance (right perturbation of T_parent_child, [t, rotvec]).
struct GraphEdge
{
  MapEdge edge;
  Matrix6d covariance = Matrix6d::Identity();
};

struct PoseGraphResult
{
  bool ok = false;
  std::string error;
  std::map<int, Eigen::Isometry3d> T_world_tag;  ///< optimised poses of the tags connected to the reference
  double initial_cost = 0.0;
  double final_cost = 0.0;
  int iterations = 0;
};

/**
 * @brief Minimises sum_e |L_e r_e|^2 with r_e = local(inv(T_world_parent * T_parent_child) * T_world_child) and
 * L_e^T L_e = inverse covariance of edge e, over the poses of every tag but the reference.
 * @param initial starting poses (e.g. chainTagPoses); only tags present here are optimised, edges touching others
 * are ignored.
 */
PoseGraphResult optimisePoseGraph(int reference, const std::vector<GraphEdge>& edges,
                                  const std::map<int, Eigen::Isometry3d>& initial);

/**
 * @brief Covariance of every tag pose (right perturbation of T_world_tag, in the tag's frame) given edge covariances,
 * linearised at poses, reference fixed: (J^T W J)^-1. Tags not constrained get no entry.
 */
std::map<int, Matrix6d> tagPoseCovariances(int reference, const std::vector<GraphEdge>& edges,
                                           const std::map<int, Eigen::Isometry3d>& T_world_tag);

/// Edge residual as a 6-vector local(inv(T_world_parent * T_parent_child) * T_world_child) = [t, rotvec].
Vector6d edgeError(const MapEdge& edge, const std::map<int, Eigen::Isometry3d>& T_world_tag);

}  // namespace tagloc
