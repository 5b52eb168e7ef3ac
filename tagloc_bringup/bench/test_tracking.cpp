// The tracking detector (tagloc::TagTracker) against the plain full-frame detector on rendered 1280x720 lab frames:
// where both see the same tags, the corners, the tag poses and the fused vehicle pose are the same (float rounding)
// with refine_corners, the default; libapriltag's corners alone differ by a fraction of a pixel (also checked).
// Also: loss of track, track() with search seeds, full-resolution windows for small tags, the search thread.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "bench_scenes.h"
#include "tagloc_bringup/renderer.h"
#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_localisation/tag_tracker.h"

using namespace tagloc;

namespace
{
std::vector<TagObservation> observe(const std::vector<Detection>& detections, const TagMap& map,
                                    const CameraModel& camera)
{
  std::vector<TagObservation> out;
  for (const Detection& d : detections)
  {
    if (map.hasTag(d.id))
    {
      if (auto o = estimateTagPose(d, map.tags.at(d.id).size, camera))
      {
        out.push_back(*o);
      }
    }
  }
  return out;
}

class TrackingTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    std::string error;
    ASSERT_TRUE(sim::loadScene(sim::resolveScenePath("lab"), &lab_, &error)) << error;
    lab_.effects.motion_blur = false;
  }
  static sim::Scene lab_;
};
sim::Scene TrackingTest::lab_;
}  // namespace

// libapriltag's quad fit sorts the segmentation's boundary points by an angle computed in float from absolute
// coordinates, so its corners depend on the crop: a window and the full frame give the same tags with corners up to
// 0.15 px apart (measured). With refine_corners (the default) the corners are the fixed point of tagloc's edge fit on
// the whole image, which does not depend on where libapriltag started: the two paths then agree to float rounding.
double cornerTolerancePx(double decimate, bool refine)
{
  if (refine)
  {
    return 1e-6;  // measured <= 5.3e-8 px
  }
  return decimate == 1.0 ? 0.1 : 0.25;  // libapriltag alone: measured max 0.06 px at 1, 0.15 px at 2
}
constexpr double kCornerNoisePx = 0.08;  // corner noise of the synthetic lab camera with libapriltag alone
// libapriltag alone: the Mahalanobis distance of the fused-pose difference under the full-frame pose's covariance (6
// dof) is at most half a standard deviation at quad_decimate 1 (measured 0.51), about two at 2 (measured 1.85 on a
// 3-tag row, a poorly conditioned view): a different draw of the detector's own noise.
double maxMahalanobis(double decimate)
{
  return decimate == 1.0 ? 1.0 : 2.5;
}

struct Config
{
  int n;
  double decimate;
  bool refine;
};

TEST_F(TrackingTest, WindowsGiveTheFullFramePoses)
{
  double max_corner = 0.0, max_tag_t = 0.0, max_tag_r = 0.0, max_t = 0.0, max_r = 0.0, max_chi = 0.0;
  for (const Config& cfg : std::vector<Config>{{3, 1.0, false},
                                               {6, 1.0, false},
                                               {3, 2.0, false},
                                               {6, 2.0, false},
                                               {3, 1.0, true},
                                               {6, 1.0, true},
                                               {3, 2.0, true},
                                               {6, 2.0, true}})
  {
    const int n = cfg.n;
    const double decimate = cfg.decimate;
    double cfg_corner = 0.0, err_track = 0.0, err_full = 0.0;
    int err_count = 0;
    const sim::Scene scene = bench::benchScene(lab_, n);
    sim::Renderer renderer(scene);
    const CameraModel camera = scene.camera();
    const TagMap map = scene.truthMap();
    const Eigen::Isometry3d T_map_scene = invert(scene.T_scene_map());
    // Same detector parameters in both paths (full resolution), so only the windows differ.
    DetectorParams dp;
    dp.quad_decimate = decimate;
    dp.refine_corners = cfg.refine;
    std::string error;
    auto full = Detector::create(dp, &error);
    ASSERT_TRUE(full) << error;
    TagTrackerParams tp;
    tp.full_frame_every = 0;
    tp.window_quad_decimate = decimate;
    auto tracker = TagTracker::create(dp, tp, &error);
    ASSERT_TRUE(tracker) << error;
    tracker->setMap(map);
    const int frames = 40;
    int compared = 0;
    for (int k : {0, 7})
    {
      // Two previous poses (truth) give the prediction; frame k is then searched in windows only.
      const double stamp = 10.0 + k / 60.0;
      tracker->reset();
      tracker->update(T_map_scene * bench::cameraPose(k - 2, frames), stamp - 2.0 / 60.0);
      tracker->update(T_map_scene * bench::cameraPose(k - 1, frames), stamp - 1.0 / 60.0);
      const cv::Mat image = renderer.render(bench::cameraPose(k, frames), 77u + k);
      const TrackedFrame tracked = tracker->detect(image, camera, stamp);
      EXPECT_FALSE(tracked.full_frame) << n << " tags, frame " << k << ", decimate " << decimate;
      EXPECT_EQ(tracked.predicted, n);
      const std::vector<Detection> reference = full->detect(image);
      ASSERT_EQ(reference.size(), static_cast<std::size_t>(n)) << "the full frame must see every tag";
      ASSERT_EQ(tracked.detections.size(), reference.size()) << n << " tags, frame " << k;
      for (std::size_t i = 0; i < reference.size(); ++i)
      {
        ASSERT_EQ(tracked.detections[i].id, reference[i].id);
        for (int c = 0; c < 4; ++c)
        {
          const double d = (tracked.detections[i].corners[c] - reference[i].corners[c]).norm();
          max_corner = cfg.refine ? std::max(max_corner, d) : max_corner;
          cfg_corner = std::max(cfg_corner, d);
          const sim::SceneTag& tag = scene.tags[static_cast<std::size_t>(reference[i].id)];
          const Eigen::Vector2d truth = camera.project(invert(bench::cameraPose(k, frames)) * tag.T_scene_tag *
                                                       tagCornersInTagFrame(tag.size)[static_cast<std::size_t>(c)]);
          err_track += (tracked.detections[i].corners[c] - truth).squaredNorm();
          err_full += (reference[i].corners[c] - truth).squaredNorm();
          ++err_count;
          EXPECT_LT(d, cornerTolerancePx(decimate, cfg.refine)) << "tag " << reference[i].id << " corner " << c;
        }
      }
      // Tag poses and the fused vehicle pose.
      const auto obs_track = observe(tracked.detections, map, camera);
      const auto obs_full = observe(reference, map, camera);
      ASSERT_EQ(obs_track.size(), obs_full.size());
      for (std::size_t i = 0; i < obs_full.size(); ++i)
      {
        if (cfg.refine)
        {
          max_tag_t =
              std::max(max_tag_t, (obs_track[i].T_cam_tag.translation() - obs_full[i].T_cam_tag.translation()).norm());
          max_tag_r = std::max(max_tag_r, rotationDistance(obs_track[i].T_cam_tag, obs_full[i].T_cam_tag));
        }
      }
      // one corner sigma for every corner: the noise of these frames (the covariance the comparison is scaled by)
      LocaliserParams lp;
      lp.corner_sigma_px = kCornerNoisePx;
      Localiser a(lp), b(lp);
      const PoseEstimate ea = a.estimate(obs_track, map, camera, scene.T_base_cam, stamp);
      const PoseEstimate eb = b.estimate(obs_full, map, camera, scene.T_base_cam, stamp);
      ASSERT_TRUE(ea.valid && eb.valid);
      EXPECT_EQ(ea.num_used, n);
      const double dt = (ea.T_world_base.translation() - eb.T_world_base.translation()).norm();
      const double dr = rotationDistance(ea.T_world_base, eb.T_world_base);
      std::printf(
          "%d tags, decimate %.0f, frame %d: fused pose difference %.2e m, %.2e rad; error vs truth: windows "
          "%.2f mm, full frame %.2f mm\n",
          n, decimate, k, dt, dr,
          1e3 * (ea.T_world_base.translation() -
                 (T_map_scene * bench::cameraPose(k, frames) * invert(scene.T_base_cam)).translation())
                    .norm(),
          1e3 * (eb.T_world_base.translation() -
                 (T_map_scene * bench::cameraPose(k, frames) * invert(scene.T_base_cam)).translation())
                    .norm());
      max_t = cfg.refine ? std::max(max_t, dt) : max_t;
      max_r = cfg.refine ? std::max(max_r, dr) : max_r;
      // The difference against the full-frame pose's own uncertainty (its covariance at the measured corner noise of
      // these frames, 0.08 px): the two measurements differ by much less than either's error.
      const Matrix6d& cov = eb.covariance;
      const double chi = std::sqrt(nees(poseError(eb.T_world_base, ea.T_world_base), cov));
      std::printf("  Mahalanobis distance of the difference: %.3f\n", chi);
      max_chi = std::max(max_chi, chi);
      if (cfg.refine)
      {
        // the same poses: tag poses and the fused vehicle pose to a micrometre and a microradian
        for (std::size_t i = 0; i < obs_full.size(); ++i)
        {
          EXPECT_LT((obs_track[i].T_cam_tag.translation() - obs_full[i].T_cam_tag.translation()).norm(), 1e-6);
          EXPECT_LT(rotationDistance(obs_track[i].T_cam_tag, obs_full[i].T_cam_tag), 1e-6);
        }
        EXPECT_LT(dt, 1e-6) << n << " tags, decimate " << decimate << ", frame " << k;
        EXPECT_LT(dr, 1e-6) << n << " tags, decimate " << decimate << ", frame " << k;
      }
      else
      {
        EXPECT_LT(chi, maxMahalanobis(decimate)) << n << " tags, decimate " << decimate << ", frame " << k;
      }
      ++compared;
    }
    EXPECT_EQ(compared, 2);
    std::printf(
        "%d tags, decimate %.0f, refine_corners %d: max corner difference %.2e px; corner RMS error vs truth: "
        "windows %.4f px, full frame %.4f px\n",
        n, decimate, cfg.refine ? 1 : 0, cfg_corner, std::sqrt(err_track / err_count), std::sqrt(err_full / err_count));
  }
  std::printf(
      "tracking vs full frame with refine_corners (decimate 1 and 2): max corner difference %.2e px, tag pose %.2e m / "
      "%.2e rad, "
      "fused pose %.2e m / %.2e rad\n",
      max_corner, max_tag_t, max_tag_r, max_t, max_r);
}

TEST_F(TrackingTest, LossFallsBackToTheFullFrame)
{
  const sim::Scene scene = bench::benchScene(lab_, 3);
  sim::Renderer renderer(scene);
  const CameraModel camera = scene.camera();
  const TagMap map = scene.truthMap();
  std::string error;
  auto tracker = TagTracker::create(DetectorParams(), TagTrackerParams(), &error);
  ASSERT_TRUE(tracker) << error;
  tracker->setMap(map);
  const cv::Mat image = renderer.render(bench::cameraPose(0, 40), 5u);
  // No pose yet: full frame.
  const TrackedFrame first = tracker->detect(image, camera, 1.0);
  EXPECT_TRUE(first.full_frame);
  EXPECT_FALSE(first.lost);
  EXPECT_EQ(first.detections.size(), 3u);
  const Eigen::Isometry3d T_map_scene = invert(scene.T_scene_map());
  const Eigen::Isometry3d T_map_cam = T_map_scene * bench::cameraPose(0, 40);
  // A wrong last pose turned away by 90 degrees: no map tag is predicted in view, the track is lost and the full
  // frame runs in the same call.
  tracker->update(T_map_cam * Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()), 1.0);
  const TrackedFrame turned = tracker->detect(image, camera, 1.02);
  EXPECT_TRUE(turned.lost);
  EXPECT_EQ(turned.predicted, 0);
  EXPECT_TRUE(turned.full_frame);
  EXPECT_EQ(turned.detections.size(), 3u);
  // A wrong last pose 0.5 m too high: windows are predicted (and searched) above the tags, find none: lost, full
  // frame.
  tracker->reset();
  tracker->update(T_map_cam * Eigen::Translation3d(0.0, -0.5, 0.0), 2.0);
  const TrackedFrame shifted = tracker->detect(image, camera, 2.02);
  EXPECT_EQ(shifted.predicted, 3);
  EXPECT_FALSE(shifted.windows.empty());
  EXPECT_TRUE(shifted.lost);
  EXPECT_TRUE(shifted.full_frame);
  EXPECT_EQ(shifted.detections.size(), 3u);
  // The right pose: tracked in windows, not lost.
  tracker->reset();
  tracker->update(T_map_cam, 3.0);
  const TrackedFrame right = tracker->detect(image, camera, 3.02);
  EXPECT_FALSE(right.lost);
  EXPECT_FALSE(right.full_frame);
  EXPECT_EQ(right.detections.size(), 3u);
  // A stale pose (older than max_prediction_age): full frame without trying windows.
  tracker->update(T_map_cam, 4.0);
  const TrackedFrame third = tracker->detect(image, camera, 4.0 + 2 * tracker->params().max_prediction_age);
  EXPECT_TRUE(third.full_frame);
  EXPECT_FALSE(third.lost);
  EXPECT_TRUE(third.windows.empty());
}

// track(): the windows only. On loss it returns no detection and asks for a search; the search's tags seed windows
// for the tags the prediction does not cover (here: all of them, no pose), once.
TEST_F(TrackingTest, TrackNeverRunsTheFullFrame)
{
  const sim::Scene scene = bench::benchScene(lab_, 3);
  sim::Renderer renderer(scene);
  const CameraModel camera = scene.camera();
  std::string error;
  auto tracker = TagTracker::create(DetectorParams(), TagTrackerParams(), &error);
  ASSERT_TRUE(tracker) << error;
  tracker->setMap(scene.truthMap());
  const cv::Mat image = renderer.render(bench::cameraPose(0, 40), 5u);
  const TrackedFrame none = tracker->track(image, camera, 1.0);
  EXPECT_TRUE(none.needs_search);
  EXPECT_FALSE(none.full_frame);
  EXPECT_TRUE(none.detections.empty());
  EXPECT_TRUE(none.windows.empty());
  EXPECT_TRUE(tracker->searchDue(1.0));
  tracker->searchStarted(1.0);
  EXPECT_FALSE(tracker->searchDue(1.0 + 0.5 * tracker->params().search_period));
  EXPECT_TRUE(tracker->searchDue(1.0 + tracker->params().search_period));

  auto full = Detector::create(DetectorParams(), &error);
  const std::vector<Detection> found = full->detect(image, cv::Rect(), &camera);
  ASSERT_EQ(found.size(), 3u);
  tracker->addSeeds(found, 1.0);
  const TrackedFrame seeded = tracker->track(image, camera, 1.02);
  EXPECT_FALSE(seeded.needs_search);
  EXPECT_EQ(seeded.seeded, 3);
  ASSERT_EQ(seeded.detections.size(), 3u);
  for (std::size_t i = 0; i < found.size(); ++i)
  {
    EXPECT_EQ(seeded.detections[i].id, found[i].id);
    for (int c = 0; c < 4; ++c)
    {
      EXPECT_LT((seeded.detections[i].corners[c] - found[i].corners[c]).norm(), 1e-6);
    }
  }
  // Seeds are used once.
  EXPECT_TRUE(tracker->track(image, camera, 1.04).needs_search);
}

// Windows of tags predicted below small_tag_px are searched at full resolution; the others at
// window_quad_decimate.
TEST_F(TrackingTest, SmallTagsGetFullResolutionWindows)
{
  const sim::Scene scene = bench::farScene(lab_, 12, lab_.camera().fx());
  sim::Renderer renderer(scene);
  const CameraModel camera = scene.camera();
  const Eigen::Isometry3d T_map_cam = invert(scene.T_scene_map()) * bench::cameraPose(0, 40);
  const cv::Mat image = renderer.render(bench::cameraPose(0, 40), 9u);
  std::string error;
  for (double small : {0.0, 30.0, 1000.0})
  {
    TagTrackerParams tp;
    tp.small_tag_px = small;
    tp.margin_fraction = 0.25;  // one window per tag (no two merge)
    tp.min_margin_px = 8.0;
    auto tracker = TagTracker::create(DetectorParams(), tp, &error);
    ASSERT_TRUE(tracker) << error;
    tracker->setMap(scene.truthMap());
    tracker->update(T_map_cam, 1.0);
    const TrackedFrame t = tracker->track(image, camera, 1.0);
    ASSERT_EQ(t.windows.size(), 12u) << "small_tag_px " << small;
    ASSERT_EQ(t.window_full_res.size(), 12u);
    const int full_res = static_cast<int>(std::count(t.window_full_res.begin(), t.window_full_res.end(), true));
    if (small == 0.0)
    {
      EXPECT_EQ(full_res, 0);
    }
    else if (small == 1000.0)
    {
      EXPECT_EQ(full_res, 12);
      EXPECT_EQ(t.detections.size(), 12u) << "every tag of 20-40 px is found at full resolution";
    }
    else
    {
      EXPECT_GT(full_res, 0);
      EXPECT_LT(full_res, 12);
    }
  }
}

// The search thread: one image at a time, the result on the worker thread, a busy worker refuses.
TEST_F(TrackingTest, FullFrameSearchRunsOneImageAtATime)
{
  const sim::Scene scene = bench::benchScene(lab_, 3);
  sim::Renderer renderer(scene);
  auto camera = std::make_shared<const CameraModel>(scene.camera());
  auto image = std::make_shared<cv::Mat>(renderer.render(bench::cameraPose(0, 40), 5u));
  std::mutex mutex;
  std::condition_variable cv;
  std::vector<FullFrameSearch::Result> results;
  std::string error;
  auto search = FullFrameSearch::create(
      DetectorParams(),
      [&](FullFrameSearch::Result&& r)
      {
        std::lock_guard<std::mutex> lock(mutex);
        results.push_back(std::move(r));
        cv.notify_all();
      },
      &error);
  ASSERT_TRUE(search) << error;
  EXPECT_FALSE(search->busy());
  FullFrameSearch::Job job;
  job.gray = *image;
  job.owner = image;
  job.camera = camera;
  job.stamp = 7.0;
  job.purpose = FullFrameSearch::Purpose::kAcquire;
  job.generation = 3;
  ASSERT_TRUE(search->submit(job));
  job.stamp = 8.0;
  const bool second = search->submit(job);  // refused unless the first one already finished
  {
    std::unique_lock<std::mutex> lock(mutex);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(30), [&] { return results.size() >= (second ? 2u : 1u); }));
  }
  std::unique_lock<std::mutex> lock(mutex);
  EXPECT_EQ(results[0].job.stamp, 7.0);
  EXPECT_EQ(results[0].job.generation, 3u);
  EXPECT_EQ(results[0].job.purpose, FullFrameSearch::Purpose::kAcquire);
  EXPECT_TRUE(results[0].error.empty());
  EXPECT_EQ(results[0].detections.size(), 3u);
  lock.unlock();
  search.reset();  // joins
  EXPECT_LE(results.size(), 2u);
}

TEST_F(TrackingTest, PredictionIgnoresTagsOutOfView)
{
  const sim::Scene scene = bench::benchScene(lab_, 6);
  TagMap map = scene.truthMap();
  // Tags behind the camera, facing away, and far too small: none gets a window.
  const Eigen::Isometry3d T_map_scene = invert(scene.T_scene_map());
  const Eigen::Isometry3d T_map_cam = T_map_scene * bench::cameraPose(0, 40);
  for (int id = 6; id < 300; ++id)
  {
    MapTag t;
    t.id = id;
    t.size = 0.224;
    const double side = (id % 3) - 1.0;
    const Eigen::Vector3d p_cam = id % 2 ? Eigen::Vector3d(side, 0.2, -3.0)    // behind
                                         : Eigen::Vector3d(side, 0.0, 300.0);  // in front, 1 px wide
    t.T_world_tag = Eigen::Translation3d(T_map_cam * p_cam) * Eigen::Quaterniond(T_map_cam.linear()) *
                    Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX());
    map.tags[id] = t;
  }
  std::string error;
  auto tracker = TagTracker::create(DetectorParams(), TagTrackerParams(), &error);
  ASSERT_TRUE(tracker) << error;
  tracker->setMap(map);
  int predicted = 0, candidates = 0;
  const auto windows = tracker->predictWindows(scene.camera(), T_map_cam, &predicted, &candidates);
  EXPECT_EQ(predicted, 6);
  EXPECT_EQ(candidates, 6);
  EXPECT_GE(windows.size(), 1u);
}

// With tracking_acquisition_decimate 3 the acquisition looks at quad_decimate 3 first: on the lab frames it finds every
// tag the d2 full frame finds, with the same corners (refine_corners converges to the same fixed point from either
// start); with a map none of whose tags is in view it falls back to the d2 full frame on the same image.
TEST_F(TrackingTest, AcquisitionCoarseFirstGivesTheFullFrameCorners)
{
  const sim::Scene scene = bench::benchScene(lab_, 3);
  sim::Renderer renderer(scene);
  const CameraModel camera = scene.camera();
  std::string error;
  TagTrackerParams params;
  EXPECT_EQ(params.acquisition_quad_decimate, 0.0);  // the default: the full frame's quad_decimate only
  params.acquisition_quad_decimate = 3.0;
  auto tracker = TagTracker::create(DetectorParams(), params, &error);
  ASSERT_TRUE(tracker) << error;
  tracker->setMap(scene.truthMap());
  for (int k = 0; k < 6; ++k)
  {
    const cv::Mat image = renderer.render(bench::cameraPose(7 * k, 40), 300u + static_cast<unsigned>(k));
    bool fell_back = true;
    const std::vector<Detection> coarse = tracker->acquire(image, camera, &fell_back);
    EXPECT_FALSE(fell_back) << "view " << k;
    const std::vector<Detection> full = tracker->fullFrameDetector().detect(image, cv::Rect(), &camera);
    ASSERT_EQ(coarse.size(), full.size()) << "view " << k;
    ASSERT_EQ(full.size(), 3u) << "view " << k;
    for (std::size_t i = 0; i < full.size(); ++i)
    {
      ASSERT_EQ(coarse[i].id, full[i].id);
      for (int c = 0; c < 4; ++c)
      {
        EXPECT_LT((coarse[i].corners[c] - full[i].corners[c]).norm(), cornerTolerancePx(2.0, true))
            << "view " << k << " tag " << full[i].id << " corner " << c;
      }
    }
  }
  // A map without the tags in view: the coarse pass finds only tags that are not in it, so d2 runs too.
  TagMap other = scene.truthMap();
  std::map<int, MapTag> moved;
  for (auto& [id, tag] : other.tags)
  {
    tag.id = id + 100;
    moved[id + 100] = tag;
  }
  other.tags = moved;
  tracker->setMap(other);
  bool fell_back = false;
  const std::vector<Detection> d =
      tracker->acquire(renderer.render(bench::cameraPose(0, 40), 400u), camera, &fell_back);
  EXPECT_TRUE(fell_back);
  EXPECT_EQ(d.size(), 3u);
  // 0: the full frame's quad_decimate only.
  params.acquisition_quad_decimate = 0.0;
  tracker = TagTracker::create(DetectorParams(), params, &error);
  ASSERT_TRUE(tracker) << error;
  tracker->setMap(scene.truthMap());
  tracker->acquire(renderer.render(bench::cameraPose(0, 40), 400u), camera, &fell_back);
  EXPECT_FALSE(fell_back);
  params.acquisition_quad_decimate = 0.5;
  EXPECT_FALSE(TagTracker::create(DetectorParams(), params, &error));
}

int main(int argc, char** argv)
{
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
