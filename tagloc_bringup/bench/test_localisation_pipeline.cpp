// The localisation nodelet's per-image core (tagloc::LocalisationPipeline) on rendered 1280x720 lab frames, without
// ROS: map loading and its refusals, acquisition then tracking, the plain (tracking off) path giving the same poses,
// the per-tag size choice, a missing camera mount, the background search without a map, and the ~path policy.
#include <gtest/gtest.h>

#include <unistd.h>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "bench_scenes.h"
#include "tagloc_bringup/renderer.h"
#include "tagloc_localisation/localisation_pipeline.h"
#include "tagloc_localisation/se3.h"

using namespace tagloc;

namespace
{
class PipelineTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    std::string error;
    ASSERT_TRUE(sim::loadScene(sim::resolveScenePath("lab"), &lab_, &error)) << error;
    lab_.effects.motion_blur = false;
  }

  void SetUp() override
  {
    scene_ = bench::benchScene(lab_, 3);
    renderer_ = std::make_unique<sim::Renderer>(scene_);
    camera_ = std::make_shared<const CameraModel>(scene_.camera());
    map_path_ = ::testing::TempDir() + "tagloc_pipeline_map_" + std::to_string(::getpid()) + ".yaml";
    std::string error;
    ASSERT_TRUE(saveTagMap(map_path_, scene_.truthMap(), &error)) << error;
  }
  void TearDown() override
  {
    std::remove(map_path_.c_str());
  }

  /// A pipeline whose sink collects the results; the mount is the scene's unless mount_ok_ is false.
  std::unique_ptr<LocalisationPipeline> make(const LocalisationParams& params)
  {
    std::string error;
    auto p = LocalisationPipeline::create(
        params,
        [this](const PipelineFrame&, Eigen::Isometry3d* T, std::string* e)
        {
          *T = scene_.T_base_cam;
          *e = mount_ok_ ? "" : "no mount in this test";
          return mount_ok_;
        },
        [this](const PipelineResult& r)
        {
          std::lock_guard<std::mutex> lock(results_mutex_);
          results_.push_back(r);
        },
        &error);
    EXPECT_TRUE(p) << error;
    return p;
  }

  /// make() with map_path_ loaded (nullptr, with the failure reported, when it does not load).
  std::unique_ptr<LocalisationPipeline> makeWithMap(const LocalisationParams& params)
  {
    auto p = make(params);
    std::string message, warning;
    if (p && !p->loadMap(map_path_, &message, &warning))
    {
      ADD_FAILURE() << message;
      return nullptr;
    }
    return p;
  }

  std::shared_ptr<const PipelineFrame> frame(int k, int frames, double stamp)
  {
    auto f = std::make_shared<PipelineFrame>();
    f->gray = renderer_->render(bench::cameraPose(k, frames), 100u + static_cast<unsigned>(k));
    f->camera = camera_;
    f->stamp = stamp;
    f->frame_id = "camera_optical_frame";
    return f;
  }

  Eigen::Isometry3d truthBase(int k, int frames) const
  {
    return invert(scene_.T_scene_map()) * bench::cameraPose(k, frames) * invert(scene_.T_base_cam);
  }

  std::vector<PipelineResult> take()
  {
    std::lock_guard<std::mutex> lock(results_mutex_);
    std::vector<PipelineResult> r;
    r.swap(results_);
    return r;
  }

  static sim::Scene lab_;
  sim::Scene scene_;
  std::unique_ptr<sim::Renderer> renderer_;
  std::shared_ptr<const CameraModel> camera_;
  std::string map_path_;
  bool mount_ok_ = true;
  std::mutex results_mutex_;
  std::vector<PipelineResult> results_;
};
sim::Scene PipelineTest::lab_;
}  // namespace

TEST_F(PipelineTest, MapLoadsAndBadFilesKeepTheOldOne)
{
  LocalisationParams params;
  auto p = make(params);
  ASSERT_TRUE(p);
  std::string message, warning;
  EXPECT_FALSE(p->map());
  EXPECT_EQ(p->mapTagCount(), 0u);
  EXPECT_FALSE(p->loadMap(map_path_ + ".missing", &message, &warning));
  EXPECT_NE(message.find("map not loaded"), std::string::npos) << message;
  EXPECT_NE(p->mapError().find("map not loaded"), std::string::npos);
  ASSERT_TRUE(p->loadMap(map_path_, &message, &warning)) << message;
  EXPECT_EQ(message, "map " + map_path_ + " loaded: 3 tags");
  EXPECT_EQ(p->mapTagCount(), 3u);
  EXPECT_EQ(p->mapFile(), map_path_);
  EXPECT_TRUE(p->mapError().empty());
  EXPECT_TRUE(warning.empty()) << warning;

  // Another family, a map without tags, another world frame.
  const std::string other = map_path_ + ".other.yaml";
  TagMap map = scene_.truthMap();
  map.family = "tag25h9";
  std::string error;
  ASSERT_TRUE(saveTagMap(other, map, &error)) << error;
  EXPECT_FALSE(p->loadMap(other, &message, &warning));
  EXPECT_NE(message.find("family: the map's tags are tag25h9 but ~tag_family is tag36h11"), std::string::npos)
      << message;
  map = scene_.truthMap();
  map.tags.clear();
  ASSERT_TRUE(saveTagMap(other, map, &error)) << error;
  EXPECT_FALSE(p->loadMap(other, &message, &warning));
  EXPECT_NE(message.find(": tags: "), std::string::npos) << message;  // the loader refuses a map without tags
  EXPECT_EQ(p->mapTagCount(), 3u);                                    // the old map stays
  EXPECT_EQ(p->mapFile(), map_path_);

  map = scene_.truthMap();
  map.world_frame = "odom_world";
  ASSERT_TRUE(saveTagMap(other, map, &error)) << error;
  ASSERT_TRUE(p->loadMap(other, &message, &warning)) << message;
  EXPECT_NE(warning.find("names its world frame 'odom_world' but ~world_frame is 'map'"), std::string::npos) << warning;
  warning.clear();
  ASSERT_TRUE(p->loadMap(other, &message, &warning));
  EXPECT_TRUE(warning.empty()) << "said once: " << warning;
  std::remove(other.c_str());
}

// Tracking: the first frame is an acquisition (its full frame in the caller's thread), the next ones are tracked in
// windows; every frame gets a pose near the truth, in stamp order, with all three tags used. The plain path (tracking
// off: the full frame every time) gives the same poses (refine_corners makes windows and full frame agree).
TEST_F(PipelineTest, TrackingGivesThePosesOfTheFullFrame)
{
  constexpr int kFrames = 12;
  LocalisationParams tracked_params, plain_params;
  plain_params.tracker.enabled = false;
  std::vector<PipelineResult> runs[2];
  for (int run = 0; run < 2; ++run)
  {
    auto p = makeWithMap(run == 0 ? tracked_params : plain_params);
    ASSERT_TRUE(p);
    for (int k = 0; k < kFrames; ++k)
    {
      p->process(frame(k, 120, 10.0 + k / 60.0));
    }
    p.reset();  // joins the search thread: every result is in
    runs[run] = take();
  }
  for (int run = 0; run < 2; ++run)
  {
    ASSERT_EQ(runs[run].size(), static_cast<std::size_t>(kFrames)) << "run " << run;
    for (int k = 0; k < kFrames; ++k)
    {
      const PipelineResult& r = runs[run][k];
      ASSERT_TRUE(r.estimate.valid) << "run " << run << " frame " << k << ": " << r.problem;
      EXPECT_FALSE(r.late);
      EXPECT_DOUBLE_EQ(r.frame->stamp, 10.0 + k / 60.0);
      EXPECT_EQ(r.estimate.num_used, 3);
      ASSERT_EQ(r.tags.size(), 3u);
      for (const PipelineTag& t : r.tags)
      {
        EXPECT_TRUE(t.in_map);
        EXPECT_TRUE(t.used);
        EXPECT_DOUBLE_EQ(t.size, scene_.tag_size);
        EXPECT_TRUE(t.pose);
      }
      const Eigen::Isometry3d truth = truthBase(k, 120);
      EXPECT_LT((r.estimate.T_world_base.translation() - truth.translation()).norm(), 0.02) << "frame " << k;
      EXPECT_LT(rotationDistance(r.estimate.T_world_base, truth), 0.01) << "frame " << k;
    }
  }
  for (int k = 0; k < kFrames; ++k)
  {
    const Eigen::Isometry3d& a = runs[0][k].estimate.T_world_base;
    const Eigen::Isometry3d& b = runs[1][k].estimate.T_world_base;
    EXPECT_LT((a.translation() - b.translation()).norm(), 1e-5) << "frame " << k;
    EXPECT_LT(rotationDistance(a, b), 1e-5) << "frame " << k;
  }
}

TEST_F(PipelineTest, CountersSayWhatRan)
{
  auto p = makeWithMap(LocalisationParams());
  ASSERT_TRUE(p);
  for (int k = 0; k < 5; ++k)
  {
    p->process(frame(k, 120, 20.0 + k / 60.0));
  }
  const PipelineCounters c = p->takeCounters();
  EXPECT_EQ(c.frames_in, 5u);
  EXPECT_EQ(c.frames_with_pose, 5u);
  EXPECT_EQ(c.acquisitions, 1u);  // the first frame: nothing tracked yet
  EXPECT_GE(c.windows, 4u);       // the others: windows
  EXPECT_EQ(c.last_tags_seen, 3);
  EXPECT_EQ(c.last_tags_used, 3);
  EXPECT_EQ(c.time_count, 5u);
  EXPECT_GT(c.time_sum_ms, 0.0);
  // takeCounters() resets the timings, not the counts.
  const PipelineCounters again = p->takeCounters();
  EXPECT_EQ(again.frames_in, 5u);
  EXPECT_EQ(again.time_count, 0u);
  EXPECT_EQ(again.time_sum_ms, 0.0);
  p->rejected("bad image");
  p->dropped("an exception");
  const PipelineCounters after = p->takeCounters();
  EXPECT_EQ(after.frames_in, 6u);
  EXPECT_EQ(after.frames_dropped, 1u);
  EXPECT_EQ(p->lastProblem(), "an exception");
}

// A tag not in the map: reported with ~tag_size, never used; the pose comes from the map's tags.
TEST_F(PipelineTest, TagsNotInTheMapGetTagSizeAndAreNotUsed)
{
  TagMap map = scene_.truthMap();
  map.tags.erase(2);
  std::string error;
  ASSERT_TRUE(saveTagMap(map_path_, map, &error)) << error;
  LocalisationParams params;
  params.tag_size = 0.3;
  auto p = makeWithMap(params);
  ASSERT_TRUE(p);
  p->process(frame(0, 120, 1.0));
  const std::vector<PipelineResult> results = take();
  ASSERT_EQ(results.size(), 1u);
  ASSERT_TRUE(results[0].estimate.valid) << results[0].problem;
  EXPECT_EQ(results[0].estimate.num_used, 2);
  ASSERT_EQ(results[0].tags.size(), 3u);
  for (const PipelineTag& t : results[0].tags)
  {
    const bool in_map = t.detection.id != 2;
    EXPECT_EQ(t.in_map, in_map) << t.detection.id;
    EXPECT_EQ(t.used, in_map) << t.detection.id;
    EXPECT_DOUBLE_EQ(t.size, in_map ? scene_.tag_size : 0.3) << t.detection.id;
    EXPECT_EQ(t.status, in_map ? TagStatus::kUsed : TagStatus::kNotInMap) << t.detection.id;
  }
}

TEST_F(PipelineTest, NoCameraMountNoPose)
{
  mount_ok_ = false;
  auto p = makeWithMap(LocalisationParams());
  ASSERT_TRUE(p);
  p->process(frame(0, 120, 1.0));
  const std::vector<PipelineResult> results = take();
  ASSERT_EQ(results.size(), 1u);
  EXPECT_FALSE(results[0].estimate.valid);
  EXPECT_EQ(results[0].problem, "no mount in this test");
  EXPECT_EQ(results[0].tags.size(), 3u);  // still reported
  const PipelineCounters c = p->takeCounters();
  EXPECT_EQ(c.frames_with_map_tag_no_pose, 1u);
  EXPECT_EQ(c.frames_with_pose, 0u);
  EXPECT_EQ(p->lastProblem(), "no mount in this test");
}

// Without a map nothing is localised, but the tags are reported from a background search now and then (not from
// every frame, and never in the caller's thread).
TEST_F(PipelineTest, WithoutAMapTheSearchReportsTheTags)
{
  LocalisationParams params;
  params.tracker.search_period = 1.0;
  params.tracker.full_frame_every = 0;
  auto p = make(params);
  ASSERT_TRUE(p);
  for (int k = 0; k < 4; ++k)
  {
    p->process(frame(k, 120, 30.0 + 0.1 * k));  // 0.3 s in all: one search
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  p.reset();
  const std::vector<PipelineResult> results = take();
  ASSERT_EQ(results.size(), 1u);
  EXPECT_TRUE(results[0].late);
  EXPECT_FALSE(results[0].estimate.valid);
  EXPECT_DOUBLE_EQ(results[0].frame->stamp, 30.0);
  ASSERT_EQ(results[0].tags.size(), 3u);
  for (const PipelineTag& t : results[0].tags)
  {
    EXPECT_FALSE(t.in_map);
    EXPECT_FALSE(t.used);
    EXPECT_DOUBLE_EQ(t.size, params.tag_size);
  }
}

// One pose per instant: an image with the stamp of the last pose is refused (no second pose, no second tf of that
// stamp); a stamp going back is a restart and gets its pose.
TEST_F(PipelineTest, ARepeatedStampIsRefusedAndAStampGoingBackIsARestart)
{
  auto p = makeWithMap(LocalisationParams());
  ASSERT_TRUE(p);
  p->process(frame(0, 120, 5.0));
  p->process(frame(0, 120, 5.0));
  p->process(frame(1, 120, 1.0));
  const std::vector<PipelineResult> results = take();
  ASSERT_EQ(results.size(), 3u);
  EXPECT_TRUE(results[0].estimate.valid);
  EXPECT_FALSE(results[1].estimate.valid);
  EXPECT_TRUE(results[1].tags.empty());
  EXPECT_NE(results[1].refused.find("is that of the last pose"), std::string::npos) << results[1].refused;
  EXPECT_TRUE(results[2].estimate.valid) << results[2].problem;
  EXPECT_TRUE(results[2].refused.empty());
  const PipelineCounters c = p->takeCounters();
  EXPECT_EQ(c.repeated_stamps, 1u);
  EXPECT_EQ(c.frames_in, 3u);
  EXPECT_EQ(c.frames_with_pose, 2u);
}

// While tracking, the periodic full-frame search runs on its own thread: its results seed windows and never make a
// pose of their own (no late result), and the frames keep their poses.
TEST_F(PipelineTest, TheBackgroundSearchOnlySeedsWindows)
{
  LocalisationParams params;
  params.tracker.full_frame_every = 2;  // a search every other frame
  params.tracker.search_period = 0.0;
  auto p = makeWithMap(params);
  ASSERT_TRUE(p);
  PipelineCounters c;
  unsigned long finished = 0;  // searches finished: search_count summed over every takeCounters()
  for (int k = 0; k < 10; ++k)
  {
    p->process(frame(k, 120, 40.0 + k / 60.0));
    for (int i = 0; i < 200; ++i)  // up to 10 s: the search started finishes before the next frame, whatever the load
    {
      c = p->takeCounters();
      finished += c.search_count;
      if (c.full_frames == c.acquisitions + c.searches)
      {
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  p.reset();
  const std::vector<PipelineResult> results = take();
  ASSERT_EQ(results.size(), 10u);
  for (const PipelineResult& r : results)
  {
    EXPECT_FALSE(r.late);
    EXPECT_TRUE(r.estimate.valid) << r.problem;
  }
  EXPECT_EQ(c.acquisitions, 1u);
  EXPECT_GE(c.searches, 3u);
  EXPECT_EQ(c.full_frames, c.acquisitions + finished);  // every search that finished is counted as a full frame
  EXPECT_GE(finished, 3u);
  EXPECT_EQ(c.late_poses, 0u);
}

TEST(PoseHistory, KeepsTheNewestAndSaysWhenItChanged)
{
  PoseHistory<int> history(3);
  std::vector<int> out;
  EXPECT_FALSE(history.takeIfChanged(&out));
  for (int i = 0; i < 5; ++i)
  {
    history.add(i);
  }
  ASSERT_TRUE(history.takeIfChanged(&out));
  EXPECT_EQ(out, (std::vector<int>{2, 3, 4}));
  EXPECT_FALSE(history.takeIfChanged(&out));
  history.add(5);
  ASSERT_TRUE(history.takeIfChanged(&out));
  EXPECT_EQ(out, (std::vector<int>{3, 4, 5}));
  PoseHistory<int> unbounded(0);
  for (int i = 0; i < 20000; ++i)
  {
    unbounded.add(i);
  }
  EXPECT_EQ(unbounded.size(), 20000u);
}

TEST(WorldToOdom, ComposesWithTheOdometry)
{
  const Eigen::Isometry3d T_world_base = fromVector((Vector6d() << 1, 2, 3, 0.1, -0.2, 0.3).finished());
  const Eigen::Isometry3d T_odom_base = fromVector((Vector6d() << -0.5, 0.2, 0.0, 0.0, 0.0, 0.7).finished());
  const Eigen::Isometry3d T_world_odom = worldToOdom(T_world_base, invert(T_odom_base));
  // world -> odom -> base is the pose.
  EXPECT_LT(((T_world_odom * T_odom_base).matrix() - T_world_base.matrix()).norm(), 1e-12);
}

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
