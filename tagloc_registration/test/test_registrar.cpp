#include <gtest/gtest.h>

#include <random>

#include "synthetic.h"
#include "tagloc_localisation/tag_graph.h"
#include "tagloc_registration/registrar.h"

namespace tagloc
{
namespace
{
constexpr double kSize = 0.224;
constexpr double kSigma = 0.3;

struct Scene
{
  std::vector<Eigen::Isometry3d> tags = test::ringOfTags();
  CameraModel camera = test::labCamera();
  std::mt19937 rng{2026};

  std::vector<PairFrame> dwell(int parent, int child, int frames = 15)
  {
    return test::dwell(parent, tags[parent], child, tags[child], frames, kSize, camera, kSigma, rng);
  }
  Eigen::Isometry3d truthInRef(int id) const
  {
    return invert(tags[0]) * tags[id];
  }
};

RegistrarParams params()
{
  RegistrarParams p;
  p.tag_size = kSize;
  return p;
}

TEST(Registrar, StartsWithTheReferenceOnly)
{
  Registrar r(params());
  ASSERT_EQ(r.map().tags.size(), 1u);
  EXPECT_TRUE(r.map().tags.at(0).T_world_tag.isApprox(Eigen::Isometry3d::Identity()));
  EXPECT_TRUE(r.map().edges.empty());
}

TEST(Registrar, TenTagChainThenLoop)
{
  Scene s;
  Registrar r(params());
  for (int i = 0; i < 9; ++i)
  {
    const AddPairResult res = r.addPair(i, i + 1, s.dwell(i, i + 1));
    ASSERT_TRUE(res.ok) << res.message;
    EXPECT_FALSE(res.closes_loop);
    EXPECT_EQ(r.map().tags.size(), static_cast<std::size_t>(i + 2));
    EXPECT_NE(res.message.find("registered " + std::to_string(i) + " -> " + std::to_string(i + 1)), std::string::npos);
  }
  ASSERT_EQ(r.map().edges.size(), 9u);
  // Consecutive distances (Table 3) within 5 mm, every tag within its bound's 4 sigma + 1 mm.
  for (int i = 0; i < 9; ++i)
  {
    const double est =
        (invert(r.map().tags.at(i).T_world_tag) * r.map().tags.at(i + 1).T_world_tag).translation().norm();
    const double truth = (invert(s.tags[i]) * s.tags[i + 1]).translation().norm();
    EXPECT_NEAR(est, truth, 0.005) << i;
  }
  for (int id = 1; id < 10; ++id)
  {
    const double err = (r.map().tags.at(id).T_world_tag.translation() - s.truthInRef(id).translation()).norm();
    ASSERT_TRUE(r.bounds().count(id));
    EXPECT_LT(err, 4.0 * r.bounds().at(id).translation + 0.001) << id;
  }
  // The bound grows along the chain.
  EXPECT_GT(r.bounds().at(9).translation, r.bounds().at(1).translation);

  // The loop 9 -> 0.
  const double far_bound_before = r.bounds().at(5).translation;
  const AddPairResult loop = r.addPair(9, 0, s.dwell(9, 0));
  ASSERT_TRUE(loop.ok) << loop.message;
  EXPECT_TRUE(loop.closes_loop);
  EXPECT_GT(loop.loop_translation_error, 0.0);
  EXPECT_LT(loop.loop_translation_error, 4.0 * loop.loop_translation_bound + 0.001);
  EXPECT_NE(loop.message.find("loop closed"), std::string::npos) << loop.message;
  EXPECT_EQ(r.map().edges.size(), 10u);
  EXPECT_TRUE(r.lastPoseGraph().ok);
  EXPECT_LT(r.bounds().at(5).translation, far_bound_before);
  // After the pose graph the loop edge's residual is below the closure error.
  const Eigen::Isometry3d E = edgeResidual(r.map().edges.back(),
                                           [&]
                                           {
                                             std::map<int, Eigen::Isometry3d> poses;
                                             for (const auto& [id, t] : r.map().tags)
                                             {
                                               poses[id] = t.T_world_tag;
                                             }
                                             return poses;
                                           }());
  EXPECT_LT(E.translation().norm(), loop.loop_translation_error);
  for (int id = 1; id < 10; ++id)
  {
    const double err = (r.map().tags.at(id).T_world_tag.translation() - s.truthInRef(id).translation()).norm();
    EXPECT_LT(err, 4.0 * r.bounds().at(id).translation + 0.001) << id;
  }
}

TEST(Registrar, RepeatRefinesTheEdge)
{
  Scene s;
  Registrar r(params());
  ASSERT_TRUE(r.addPair(0, 1, s.dwell(0, 1)).ok);
  const double bound1 = r.estimates()[0].bound_translation;
  const AddPairResult again = r.addPair(0, 1, s.dwell(0, 1));
  ASSERT_TRUE(again.ok) << again.message;
  EXPECT_TRUE(again.repeat);
  EXPECT_FALSE(again.inverted_repeat);
  EXPECT_FALSE(again.closes_loop);
  ASSERT_EQ(r.map().edges.size(), 1u);
  EXPECT_EQ(r.map().edges[0].frames, 30u);
  EXPECT_EQ(again.edge_frames, 30u);
  EXPECT_LT(r.estimates()[0].bound_translation, bound1);
  EXPECT_NE(again.message.find("now averages 30 frames"), std::string::npos) << again.message;
}

TEST(Registrar, AnEdgeKeepsAtMostMaxEdgeFrames)
{
  Scene s;
  RegistrarParams p = params();
  p.max_edge_frames = 40;
  Registrar r(p);
  ASSERT_TRUE(r.addPair(0, 1, s.dwell(0, 1)).ok);
  ASSERT_TRUE(r.addPair(1, 0, s.dwell(1, 0)).ok);  // 30 frames
  const std::vector<Eigen::Isometry3d> before = {r.map().tags.at(1).T_world_tag};
  const AddPairResult third = r.addPair(0, 1, s.dwell(0, 1));  // 45 > 40
  EXPECT_FALSE(third.ok);
  EXPECT_NE(third.message.find("would hold 45 frames, more than the 40 an edge keeps"), std::string::npos)
      << third.message;
  EXPECT_EQ(r.estimates()[0].frames_total, 30u);  // unchanged
  EXPECT_TRUE(r.map().tags.at(1).T_world_tag.isApprox(before[0], 0.0));
  EXPECT_TRUE(r.addPair(0, 1, s.dwell(0, 1, 10)).ok);  // exactly 40
  EXPECT_EQ(r.estimates()[0].frames_total, 40u);
  EXPECT_TRUE(r.addPair(1, 2, s.dwell(1, 2)).ok);  // other edges are not limited by it
}

TEST(Registrar, InvertedRepeatIsTheSamePair)
{
  Scene s;
  Registrar r(params());
  ASSERT_TRUE(r.addPair(2, 3, s.dwell(2, 3)).ok);  // not connected to the reference 0
  EXPECT_EQ(r.map().tags.size(), 1u);
  EXPECT_EQ(r.unreachable().size(), 2u);
  const AddPairResult inv = r.addPair(3, 2, s.dwell(3, 2));
  ASSERT_TRUE(inv.ok) << inv.message;
  EXPECT_TRUE(inv.repeat);
  EXPECT_TRUE(inv.inverted_repeat);
  ASSERT_EQ(r.map().edges.size(), 1u);
  EXPECT_EQ(r.map().edges[0].parent, 2);  // stored the first way round
  EXPECT_EQ(r.map().edges[0].frames, 30u);
  // The response is in the requested orientation.
  const Eigen::Isometry3d truth32 = invert(s.tags[3]) * s.tags[2];
  EXPECT_LT((inv.edge.T_parent_child.translation() - truth32.translation()).norm(),
            4.0 * inv.estimate.bound_translation);
  EXPECT_LT(rotationDistance(inv.edge.T_parent_child, truth32), 4.0 * inv.estimate.bound_rotation);
  EXPECT_TRUE(r.map().edges[0].T_parent_child.isApprox(invert(inv.edge.T_parent_child), 1e-9));
  // Connecting 0 -> 2 brings both in.
  ASSERT_TRUE(r.addPair(0, 2, s.dwell(0, 2)).ok);
  EXPECT_EQ(r.map().tags.size(), 3u);
  EXPECT_TRUE(r.unreachable().empty());
}

TEST(Registrar, FailureChangesNothing)
{
  Scene s;
  Registrar r(params());
  ASSERT_TRUE(r.addPair(0, 1, s.dwell(0, 1)).ok);
  const std::string before = tagMapToYaml(r.map());

  EXPECT_FALSE(r.addPair(4, 4, s.dwell(4, 5)).ok);
  EXPECT_FALSE(r.addPair(1, 2, {}).ok);
  // Frames of a pair where half see the child elsewhere.
  auto bad = s.dwell(1, 2, 16);
  for (std::size_t k = 0; k < bad.size(); k += 2)
  {
    bad[k].child.T_cam_tag.translation() += Eigen::Vector3d(0.0, 0.4, 0.0);
    bad[k].child.T_cam_tag_alt = bad[k].child.T_cam_tag;
  }
  const AddPairResult res = r.addPair(1, 2, bad);
  EXPECT_FALSE(res.ok);
  EXPECT_FALSE(res.message.empty());
  // A repeat that disagrees with the stored edge (the tag moved 10 cm) fails and keeps the old edge.
  Scene moved;
  moved.tags[1].translation() += Eigen::Vector3d(0.0, 0.0, 0.10);
  const AddPairResult rep = r.addPair(0, 1, moved.dwell(0, 1));
  EXPECT_FALSE(rep.ok);
  EXPECT_NE(rep.message.find("disagree with its earlier registration"), std::string::npos) << rep.message;
  EXPECT_EQ(tagMapToYaml(r.map()), before);
}

TEST(Registrar, ResetForgetsEverything)
{
  Scene s;
  Registrar r(params());
  ASSERT_TRUE(r.addPair(0, 1, s.dwell(0, 1)).ok);
  r.reset();
  EXPECT_EQ(r.map().tags.size(), 1u);
  EXPECT_TRUE(r.map().edges.empty());
  EXPECT_TRUE(r.bounds().empty());
}

TEST(Registrar, ChainOnlyWithoutPoseGraph)
{
  Scene s;
  RegistrarParams p = params();
  p.use_pose_graph = false;
  Registrar r(p);
  for (int i = 0; i < 9; ++i)
  {
    ASSERT_TRUE(r.addPair(i, i + 1, s.dwell(i, i + 1)).ok);
  }
  const AddPairResult loop = r.addPair(9, 0, s.dwell(9, 0));
  ASSERT_TRUE(loop.ok) << loop.message;
  EXPECT_TRUE(loop.closes_loop);
  // Eq. 4 chain: tag poses are the products along the first edges found (BFS), the loop edge only checks.
  std::vector<MapEdge> edges = r.map().edges;
  const auto chain = chainTagPoses(0, edges);
  for (const auto& [id, T] : chain.T_world_tag)
  {
    EXPECT_TRUE(r.map().tags.at(id).T_world_tag.isApprox(T, 1e-12)) << id;
  }
}

}  // namespace
}  // namespace tagloc
