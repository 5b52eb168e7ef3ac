/**
 * @file tag_graph.h
 * @brief The paper's registration algebra: Eq. 3 (tag-to-tag transform from one image) and Eq. 4 generalised
 * (tag poses in the world frame from any set of registered pairs).
 */
#pragma once

#include <Eigen/Geometry>
#include <map>
#include <set>
#include <vector>

#include "tagloc_localisation/tag_map.h"

namespace tagloc
{
/**
 * @brief Eq. 3 with the inverse the paper's printed equation drops: T_parent_child = inv(T_cam_parent) * T_cam_child
 * (H_{i+1}^i = (H_i^c)^-1 H_{i+1}^c), from the two tags' poses in one camera frame.
 */
Eigen::Isometry3d relativeTagPose(const Eigen::Isometry3d& T_cam_parent, const Eigen::Isometry3d& T_cam_child);

struct ChainResult
{
  std::map<int, Eigen::Isometry3d> T_world_tag;  ///< every tag reachable from the reference; reference = identity
  std::set<int> unreachable;                     ///< ids in some edge but not connected to the reference
  /// For each reached tag but the reference, the edge index (into the input) through which it was first reached.
  std::map<int, std::size_t> tree_edge;
};

/**
 * @brief Eq. 4 generalised: poses of every tag reachable from `reference` through the edges, breadth-first
 * (the first edge found reaching a tag wins: lowest hop count, then input order). Edges may point either way;
 * an edge (i, j) is used as T_i_j or inverted as T_j_i. For a plain chain 0-1-...-n this is the paper's product.
 */
ChainResult chainTagPoses(int reference, const std::vector<MapEdge>& edges);

/// Error of one edge against tag poses: E = inv(T_world_parent * T_parent_child) * T_world_child.
Eigen::Isometry3d edgeResidual(const MapEdge& edge, const std::map<int, Eigen::Isometry3d>& T_world_tag);

}  // namespace tagloc
