#include <gtest/gtest.h>

#include <random>

#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_graph.h"

namespace
{
Eigen::Isometry3d randomPose(std::mt19937& rng)
{
  std::uniform_real_distribution<double> u(-4, 4), a(-M_PI, M_PI);
  return tagloc::fromXyzYawPitchRoll(u(rng), u(rng), u(rng), a(rng), 0.5 * a(rng), a(rng));
}

tagloc::MapEdge edge(int p, int c, const std::map<int, Eigen::Isometry3d>& truth)
{
  tagloc::MapEdge e;
  e.parent = p;
  e.child = c;
  e.frames = 20;
  e.T_parent_child = tagloc::invert(truth.at(p)) * truth.at(c);
  return e;
}
}  // namespace

TEST(TagGraph, Eq3IsTheInverseProduct)
{
  std::mt19937 rng(51);
  for (int i = 0; i < 50; ++i)
  {
    const Eigen::Isometry3d T_cam_i = randomPose(rng), T_cam_j = randomPose(rng);
    const Eigen::Isometry3d T_i_j = tagloc::relativeTagPose(T_cam_i, T_cam_j);
    // Composing back gives the camera's view of j.
    EXPECT_LT(((T_cam_i * T_i_j).matrix() - T_cam_j.matrix()).norm(), 1e-9);
    // The paper's component formulas: R_j^i = R_c^i R_j^c, r_j^i = R_c^i (r_j^c - r_i^c).
    const Eigen::Matrix3d R_c_i = T_cam_i.linear().transpose();
    EXPECT_LT((T_i_j.linear() - R_c_i * T_cam_j.linear()).norm(), 1e-9);
    EXPECT_LT((T_i_j.translation() - R_c_i * (T_cam_j.translation() - T_cam_i.translation())).norm(), 1e-9);
  }
}

TEST(TagGraph, HandCheckedPair)
{
  // Two frontal tags side by side 1 m apart, 2 m in front of the camera: tag 1 is at +1 m along tag 0's x.
  Eigen::Isometry3d T_cam_0 = Eigen::Isometry3d::Identity(), T_cam_1 = Eigen::Isometry3d::Identity();
  T_cam_0.linear() = T_cam_1.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();
  T_cam_0.translation() = Eigen::Vector3d(-0.5, 0, 2);
  T_cam_1.translation() = Eigen::Vector3d(0.5, 0, 2);
  const Eigen::Isometry3d T_0_1 = tagloc::relativeTagPose(T_cam_0, T_cam_1);
  EXPECT_LT((T_0_1.translation() - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
  EXPECT_LT(tagloc::rotationAngle(T_0_1.linear()), 1e-12);
}

TEST(TagGraph, TenTagChainReproducesTheTruth)
{
  std::mt19937 rng(52);
  std::map<int, Eigen::Isometry3d> truth;
  truth[0] = Eigen::Isometry3d::Identity();
  for (int i = 1; i < 10; ++i)
  {
    truth[i] = randomPose(rng);
  }
  std::vector<tagloc::MapEdge> edges;
  for (int i = 0; i + 1 < 10; ++i)
  {
    edges.push_back(edge(i, i + 1, truth));
  }
  const tagloc::ChainResult r = tagloc::chainTagPoses(0, edges);
  ASSERT_EQ(r.T_world_tag.size(), 10u);
  EXPECT_TRUE(r.unreachable.empty());
  for (int i = 0; i < 10; ++i)
  {
    EXPECT_LT((r.T_world_tag.at(i).translation() - truth[i].translation()).norm(), 1e-9) << i;
    EXPECT_LT(tagloc::rotationDistance(r.T_world_tag.at(i), truth[i]), 1e-9) << i;
  }
  // Eq. 4 literally: H_i^0 = prod_k H_k^{k-1}.
  Eigen::Isometry3d product = Eigen::Isometry3d::Identity();
  for (int k = 1; k < 10; ++k)
  {
    product = product * edges[k - 1].T_parent_child;
  }
  EXPECT_LT((product.matrix() - r.T_world_tag.at(9).matrix()).norm(), 1e-9);
  for (const auto& e : edges)
  {
    EXPECT_LT(tagloc::toVector(tagloc::edgeResidual(e, r.T_world_tag)).norm(), 1e-9);
  }
}

TEST(TagGraph, EdgesMayPointEitherWayAndAnyTagMayBeTheReference)
{
  std::mt19937 rng(53);
  std::map<int, Eigen::Isometry3d> truth;
  for (int i : {3, 5, 8, 11, 20})
  {
    truth[i] = randomPose(rng);
  }
  // Shuffled, mixed directions: 5<-3, 8->5 ... a tree 3-5, 5-8, 8-11, 3-20.
  std::vector<tagloc::MapEdge> edges{edge(5, 3, truth), edge(11, 8, truth), edge(5, 8, truth), edge(3, 20, truth)};
  const tagloc::ChainResult r = tagloc::chainTagPoses(8, edges);
  ASSERT_EQ(r.T_world_tag.size(), 5u);
  for (const auto& kv : truth)
  {
    const Eigen::Isometry3d expected = tagloc::invert(truth[8]) * kv.second;  // world = tag 8's frame
    EXPECT_LT((r.T_world_tag.at(kv.first).matrix() - expected.matrix()).norm(), 1e-9) << kv.first;
  }
  EXPECT_TRUE(r.T_world_tag.at(8).isApprox(Eigen::Isometry3d::Identity()));
  EXPECT_EQ(r.tree_edge.count(8), 0u);
  EXPECT_EQ(r.tree_edge.at(5), 2u);
  EXPECT_EQ(r.tree_edge.at(11), 1u);
}

TEST(TagGraph, UnreachableTagsAreReported)
{
  std::mt19937 rng(54);
  std::map<int, Eigen::Isometry3d> truth;
  for (int i = 0; i < 6; ++i)
  {
    truth[i] = randomPose(rng);
  }
  const tagloc::ChainResult r = tagloc::chainTagPoses(0, {edge(0, 1, truth), edge(2, 3, truth), edge(3, 4, truth)});
  EXPECT_EQ(r.T_world_tag.size(), 2u);
  EXPECT_EQ(r.unreachable, (std::set<int>{2, 3, 4}));
  // No edges at all: only the reference.
  const tagloc::ChainResult empty = tagloc::chainTagPoses(7, {});
  EXPECT_EQ(empty.T_world_tag.size(), 1u);
  EXPECT_TRUE(empty.unreachable.empty());
}

TEST(TagGraph, BreadthFirstUsesTheShortestPathAndLoopResidualShowsTheError)
{
  std::mt19937 rng(55);
  std::map<int, Eigen::Isometry3d> truth;
  for (int i = 0; i < 4; ++i)
  {
    truth[i] = randomPose(rng);
  }
  // Chain 0-1-2-3 plus a closing edge 3-0 that carries a 1 cm error: tag 3 is reached through the closing edge
  // (one hop), and the chain edge 2-3 then shows the 1 cm as its residual.
  std::vector<tagloc::MapEdge> edges{edge(0, 1, truth), edge(1, 2, truth), edge(2, 3, truth), edge(3, 0, truth)};
  Eigen::Isometry3d bump = Eigen::Isometry3d::Identity();
  bump.translation() = Eigen::Vector3d(0.01, 0, 0);
  edges[3].T_parent_child = edges[3].T_parent_child * bump;
  const tagloc::ChainResult r = tagloc::chainTagPoses(0, edges);
  EXPECT_EQ(r.tree_edge.at(3), 3u);
  EXPECT_NEAR(tagloc::edgeResidual(edges[2], r.T_world_tag).translation().norm(), 0.01, 1e-9);
  EXPECT_LT(tagloc::edgeResidual(edges[3], r.T_world_tag).translation().norm(), 1e-9);
}
