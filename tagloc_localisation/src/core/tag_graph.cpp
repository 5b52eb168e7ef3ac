#include "tagloc_localisation/tag_graph.h"

#include <deque>

#include "tagloc_localisation/se3.h"

namespace tagloc
{
Eigen::Isometry3d relativeTagPose(const Eigen::Isometry3d& T_cam_parent, const Eigen::Isometry3d& T_cam_child)
{
  return invert(T_cam_parent) * T_cam_child;
}

ChainResult chainTagPoses(int reference, const std::vector<MapEdge>& edges)
{
  ChainResult result;
  // Adjacency: for each tag, (edge index, neighbour, T_tag_neighbour).
  struct Link
  {
    std::size_t edge;
    int other;
    Eigen::Isometry3d T_self_other;
  };
  std::map<int, std::vector<Link>> adjacency;
  std::set<int> ids;
  for (std::size_t i = 0; i < edges.size(); ++i)
  {
    const MapEdge& e = edges[i];
    adjacency[e.parent].push_back({i, e.child, e.T_parent_child});
    adjacency[e.child].push_back({i, e.parent, invert(e.T_parent_child)});
    ids.insert(e.parent);
    ids.insert(e.child);
  }
  result.T_world_tag[reference] = Eigen::Isometry3d::Identity();
  std::deque<int> queue{reference};
  while (!queue.empty())
  {
    const int tag = queue.front();
    queue.pop_front();
    const Eigen::Isometry3d T_world_self = result.T_world_tag.at(tag);
    auto it = adjacency.find(tag);
    if (it == adjacency.end())
    {
      continue;
    }
    // Links in input-edge order (they were appended in that order).
    for (const Link& link : it->second)
    {
      if (result.T_world_tag.count(link.other))
      {
        continue;
      }
      result.T_world_tag[link.other] = T_world_self * link.T_self_other;
      result.tree_edge[link.other] = link.edge;
      queue.push_back(link.other);
    }
  }
  for (int id : ids)
  {
    if (!result.T_world_tag.count(id))
    {
      result.unreachable.insert(id);
    }
  }
  return result;
}

Eigen::Isometry3d edgeResidual(const MapEdge& edge, const std::map<int, Eigen::Isometry3d>& T_world_tag)
{
  return invert(T_world_tag.at(edge.parent) * edge.T_parent_child) * T_world_tag.at(edge.child);
}

}  // namespace tagloc
