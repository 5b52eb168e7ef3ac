#include <gtest/gtest.h>

#include <random>

#include "synthetic.h"
#include "tagloc_localisation/tag_graph.h"
#include "tagloc_registration/pose_graph.h"

namespace tagloc
{
namespace
{
std::vector<GraphEdge> ringEdges(const std::vector<Eigen::Isometry3d>& tags, bool loop)
{
  std::vector<GraphEdge> edges;
  const int n = static_cast<int>(tags.size());
  for (int i = 0; i < (loop ? n : n - 1); ++i)
  {
    const int j = (i + 1) % n;
    GraphEdge ge;
    ge.edge.parent = i;
    ge.edge.child = j;
    ge.edge.T_parent_child = invert(tags[i]) * tags[j];
    ge.covariance = Matrix6d::Identity() * 1e-6;
    edges.push_back(ge);
  }
  return edges;
}

std::map<int, Eigen::Isometry3d> relativeTo0(const std::vector<Eigen::Isometry3d>& tags)
{
  std::map<int, Eigen::Isometry3d> out;
  for (std::size_t i = 0; i < tags.size(); ++i)
  {
    out[static_cast<int>(i)] = invert(tags[0]) * tags[i];
  }
  return out;
}

TEST(PoseGraph, ConsistentLoopKeepsExactPoses)
{
  const auto tags = test::ringOfTags();
  const auto truth = relativeTo0(tags);
  const auto edges = ringEdges(tags, true);
  std::vector<MapEdge> map_edges;
  for (const auto& e : edges)
  {
    map_edges.push_back(e.edge);
  }
  const PoseGraphResult r = optimisePoseGraph(0, edges, chainTagPoses(0, map_edges).T_world_tag);
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_LT(r.final_cost, 1e-16);
  for (const auto& [id, T] : truth)
  {
    EXPECT_LT((r.T_world_tag.at(id).translation() - T.translation()).norm(), 1e-9) << id;
    EXPECT_LT(rotationDistance(r.T_world_tag.at(id), T), 1e-9) << id;
  }
}

TEST(PoseGraph, SpreadsALoopErrorAndRecoversFromAPerturbedStart)
{
  // Every edge measured with seeded noise; the least squares over the loop beats the open chain on the far tags,
  // and starting from a perturbed guess gives the same answer.
  const auto tags = test::ringOfTags();
  const auto truth = relativeTo0(tags);
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0.0, 1.0);
  auto edges = ringEdges(tags, true);
  for (auto& e : edges)
  {
    Vector6d d;
    for (int k = 0; k < 6; ++k)
    {
      d(k) = 0.002 * n(rng);
    }
    e.edge.T_parent_child = e.edge.T_parent_child * fromVector(d);
    e.covariance = Matrix6d::Identity() * 4e-6;
  }
  std::vector<MapEdge> chain_edges;
  for (std::size_t i = 0; i + 1 < edges.size(); ++i)
  {
    chain_edges.push_back(edges[i].edge);
  }
  const auto chain = chainTagPoses(0, chain_edges).T_world_tag;
  const PoseGraphResult r = optimisePoseGraph(0, edges, chain);
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_LT(r.final_cost, r.initial_cost);
  double chain_err = 0.0, graph_err = 0.0;
  for (int id : {4, 5, 6, 7, 8, 9})
  {
    chain_err += (chain.at(id).translation() - truth.at(id).translation()).squaredNorm();
    graph_err += (r.T_world_tag.at(id).translation() - truth.at(id).translation()).squaredNorm();
  }
  EXPECT_LT(graph_err, chain_err);

  std::map<int, Eigen::Isometry3d> perturbed = chain;
  for (auto& [id, T] : perturbed)
  {
    if (id != 0)
    {
      T = T * fromVector((Vector6d() << 0.05, -0.03, 0.02, 0.05, 0.04, -0.06).finished());
    }
  }
  const PoseGraphResult r2 = optimisePoseGraph(0, edges, perturbed);
  ASSERT_TRUE(r2.ok);
  for (const auto& [id, T] : r.T_world_tag)
  {
    EXPECT_LT((r2.T_world_tag.at(id).translation() - T.translation()).norm(), 1e-7) << id;
  }
  EXPECT_TRUE(r2.T_world_tag.at(0).isApprox(Eigen::Isometry3d::Identity()));
}

TEST(PoseGraph, TagCovarianceOfAChainAddsUp)
{
  // A straight chain of identity edges with covariance C each: tag k has covariance k * C.
  std::vector<GraphEdge> edges;
  std::map<int, Eigen::Isometry3d> poses{{0, Eigen::Isometry3d::Identity()}};
  for (int i = 0; i < 4; ++i)
  {
    GraphEdge ge;
    ge.edge.parent = i;
    ge.edge.child = i + 1;
    ge.covariance = Matrix6d::Identity() * 1e-4;
    edges.push_back(ge);
    poses[i + 1] = Eigen::Isometry3d::Identity();
  }
  const auto cov = tagPoseCovariances(0, edges, poses);
  ASSERT_EQ(cov.size(), 4u);
  for (int k = 1; k <= 4; ++k)
  {
    EXPECT_TRUE(cov.at(k).isApprox(Matrix6d::Identity() * 1e-4 * k, 1e-5)) << k << "\n" << cov.at(k);
  }
  // Closing the loop 4 -> 0 makes the middle tags better known.
  GraphEdge loop;
  loop.edge.parent = 4;
  loop.edge.child = 0;
  loop.covariance = Matrix6d::Identity() * 1e-4;
  edges.push_back(loop);
  const auto cov_loop = tagPoseCovariances(0, edges, poses);
  EXPECT_LT(cov_loop.at(4)(0, 0), cov.at(4)(0, 0));
  EXPECT_NEAR(cov_loop.at(4)(0, 0), 1e-4 * 4.0 / 5.0, 1e-8);  // 4 in series, parallel with 1: 4*1/(4+1)
}

}  // namespace
}  // namespace tagloc
