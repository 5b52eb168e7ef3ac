// gtests of one register_pair call (PairCollector): request checks, which frames count, how a call ends (frames,
// timeout, clock start-up, stalls, time jumps, aborts) and the failure messages.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "synthetic.h"
#include "tagloc_registration/pair_collector.h"

namespace tagloc
{
namespace
{
constexpr double kSize = 0.224;
constexpr int kParent = 1;
constexpr int kChild = 2;

bool contains(const std::string& text, const std::string& part)
{
  return text.find(part) != std::string::npos;
}

CollectorParams params()
{
  CollectorParams p;
  p.min_frames = 15;
  p.timeout = 5.0;
  p.clock_stall_timeout = 10.0;
  p.image_topic = "/cam/image_raw";
  p.gates.max_ambiguity_ratio = 1.0;
  return p;
}

PairRequest request(unsigned min_frames = 5, double timeout = 2.0)
{
  PairRequest r;
  EXPECT_EQ(checkRequest(kParent, kChild, min_frames, timeout, params(), &r), "");
  return r;
}

/// Tags seen by the lab camera: parent left and child right of the optical axis, facing the camera, at depth z.
struct View
{
  CameraModel camera = test::labCamera();
  std::mt19937 rng{7};

  std::vector<TagView> tags(const std::vector<int>& ids, double z = 1.5)
  {
    std::vector<Detection> detections;
    for (std::size_t i = 0; i < ids.size(); ++i)
    {
      const double x = ids[i] == kParent ? -0.3 : ids[i] == kChild ? 0.3 : 0.0;
      const Eigen::Isometry3d T_cam_tag = test::tagFacing(Eigen::Vector3d(x, 0.05 * i, z), -Eigen::Vector3d::UnitZ());
      detections.push_back(test::project(ids[i], T_cam_tag, kSize, camera, 0.1, rng));
    }
    return viewTags(detections, kSize, camera, params().gates);
  }
};

/// A collector with a call started at wall time 0 whose clock runs from ros_start.
struct Running
{
  PairCollector collector{params()};
  unsigned long serial = 0;
  View view;

  explicit Running(const PairRequest& r = request(), double ros_start = 100.0)
  {
    serial = collector.start(r, 0.0);
    EXPECT_EQ(collector.tick(ros_start, 0.01), CollectState::kCollecting);
  }
  /// An image at stamp with the given tags, processed for the call as the wrapper does.
  std::vector<bool> image(double stamp, const std::vector<int>& ids, double z = 1.5)
  {
    const unsigned long call = collector.admit(stamp, "");
    return collector.addFrame(call, stamp, view.tags(ids, z), view.camera);
  }
};

TEST(PairCollector, RequestDefaultsAndLimits)
{
  PairRequest r;
  EXPECT_EQ(checkRequest(3, 4, 0, 0.0, params(), &r), "");
  EXPECT_EQ(r.parent, 3);
  EXPECT_EQ(r.child, 4);
  EXPECT_EQ(r.min_frames, 15u);
  EXPECT_DOUBLE_EQ(r.timeout, 5.0);
  EXPECT_EQ(checkRequest(3, 4, kMinFramesFloor, kMaxTimeout, params(), &r), "");
  EXPECT_EQ(r.min_frames, 3u);
  EXPECT_DOUBLE_EQ(r.timeout, 600.0);
  EXPECT_EQ(checkRequest(3, 4, kMaxFramesPerCall, 0.5, params(), &r), "");
  EXPECT_EQ(r.min_frames, 1000u);

  EXPECT_TRUE(contains(checkRequest(4, 4, 0, 0.0, params(), &r), "both 4"));
  EXPECT_TRUE(contains(checkRequest(0, 587, 0, 0.0, params(), &r), "587 is not a tag36h11 id (0..586)"));
  EXPECT_TRUE(contains(checkRequest(-1, 3, 0, 0.0, params(), &r), "-1 is not a tag36h11 id"));
  for (unsigned n : {1u, 2u, 1001u, 1000000u})
  {
    const std::string m = checkRequest(3, 4, n, 0.0, params(), &r);
    EXPECT_TRUE(contains(m, "min_frames " + std::to_string(n) + " is outside 3..1000")) << m;
  }
  for (double t : {-1.0, std::nan(""), std::numeric_limits<double>::infinity()})
  {
    const std::string m = checkRequest(3, 4, 0, t, params(), &r);
    EXPECT_TRUE(contains(m, "timeout must be a finite number of seconds >= 0")) << t << ": " << m;
  }
  for (double t : {600.5, 1e9})
  {
    const std::string m = checkRequest(3, 4, 0, t, params(), &r);
    EXPECT_TRUE(contains(m, "above the limit of 600 s")) << m;
  }
  r = PairRequest();
  EXPECT_NE(checkRequest(3, 4, 2, 0.0, params(), &r), "");
  EXPECT_EQ(r.parent, -1);  // a refused request leaves it untouched
}

TEST(PairCollector, CollectsMinFramesOfBothTagsThenEnds)
{
  Running run(request(5));
  for (int k = 0; k < 4; ++k)
  {
    const std::vector<bool> used = run.image(100.1 + 0.1 * k, {kChild, 9, kParent});
    EXPECT_EQ(used, (std::vector<bool>{true, false, true}));
    EXPECT_EQ(run.collector.state(), CollectState::kCollecting);
  }
  run.image(100.5, {kParent, kChild});
  EXPECT_EQ(run.collector.state(), CollectState::kCollected);
  EXPECT_EQ(run.collector.tick(100.6, 1.0), CollectState::kCollected);
  EXPECT_EQ(run.collector.admit(100.7, ""), 0u);  // a finished call takes no more frames
  const CollectOutcome out = run.collector.finish();
  EXPECT_EQ(out.state, CollectState::kCollected);
  EXPECT_EQ(out.message, "");
  ASSERT_EQ(out.frames.size(), 5u);
  for (const PairFrame& f : out.frames)
  {
    EXPECT_EQ(f.parent.detection.id, kParent);  // oriented as requested, whatever the detection order
    EXPECT_EQ(f.child.detection.id, kChild);
  }
  EXPECT_DOUBLE_EQ(out.frames[4].stamp, 100.5);
  EXPECT_EQ(run.collector.state(), CollectState::kIdle);
  EXPECT_EQ(run.collector.finish().state, CollectState::kIdle);
}

TEST(PairCollector, AnIdSeenTwiceCountsItsFirstDetection)
{
  Running run(request(3));
  const std::vector<bool> used = run.image(100.2, {kParent, kParent, kChild});
  EXPECT_EQ(used, (std::vector<bool>{true, false, true}));
}

TEST(PairCollector, FramesStampedBeforeTheCallAreIgnored)
{
  Running run(request(3, 1.0));
  EXPECT_EQ(run.collector.admit(99.9, ""), 0u);
  EXPECT_EQ(run.collector.addFrame(0, 99.95, run.view.tags({kParent, kChild}), run.view.camera),
            (std::vector<bool>{false, false}));  // a stale preview frame does not join either
  EXPECT_EQ(run.collector.tick(101.0, 1.0), CollectState::kTimedOut);
  const CollectOutcome out = run.collector.finish();
  EXPECT_EQ(out.state, CollectState::kTimedOut);
  EXPECT_TRUE(out.frames.empty());
  EXPECT_EQ(out.message,
            "no images on /cam/image_raw in 1.0 s (only images stamped before the call); 0 of 3 frames had both "
            "tags passing the quality gates; check that the camera publishes (rostopic hz /cam/image_raw) and the "
            "topic remapping");
}

TEST(PairCollector, TimesOutAfterTimeoutSecondsOfRosTime)
{
  Running run(request(5, 2.0));
  EXPECT_EQ(run.collector.tick(101.999, 5.0), CollectState::kCollecting);
  EXPECT_EQ(run.collector.tick(102.0, 6.0), CollectState::kTimedOut);
  EXPECT_EQ(run.collector.admit(102.1, ""), 0u);
  EXPECT_TRUE(contains(run.collector.finish().message, "no images on /cam/image_raw in 2.0 s; 0 of 5 frames"));
}

TEST(PairCollector, WaitsForASimulatedClockToStart)
{
  PairCollector c(params());
  View view;
  c.start(request(3), 50.0);
  EXPECT_EQ(c.state(), CollectState::kWaitingForClock);
  EXPECT_TRUE(c.running());
  EXPECT_EQ(c.tick(0.0, 55.0), CollectState::kWaitingForClock);
  EXPECT_EQ(c.admit(0.0, ""), 0u);                               // no frame counts before the clock runs
  EXPECT_EQ(c.tick(0.0, 60.0), CollectState::kWaitingForClock);  // exactly the stall timeout: still waiting
  EXPECT_EQ(c.tick(20.0, 60.5), CollectState::kCollecting);      // the clock starts at 20 s
  EXPECT_EQ(c.admit(19.9, ""), 0u);
  const unsigned long call = c.admit(20.0, "");
  EXPECT_NE(call, 0u);
  EXPECT_EQ(c.addFrame(call, 20.0, view.tags({kParent, kChild}), view.camera), (std::vector<bool>{true, true}));
  EXPECT_EQ(c.tick(21.9, 61.0), CollectState::kCollecting);  // the timeout counts from the clock's start
  EXPECT_EQ(c.tick(22.0, 61.1), CollectState::kTimedOut);
}

TEST(PairCollector, FramesKeepTheSensorsOfTheirImage)
{
  PairCollector c(params());
  View view;
  c.start(request(3), 50.0);
  ASSERT_EQ(c.tick(10.0, 50.1), CollectState::kCollecting);
  for (int k = 0; k < 3; ++k)
  {
    const double stamp = 10.0 + 0.1 * k;
    FrameAiding aiding;
    if (k != 1)  // the IMU missed the second image
    {
      aiding.gravity = GravityMeasurement{Eigen::Vector3d(0.0, std::sin(0.1 * k), std::cos(0.1 * k)), 0.003};
      aiding.depth = 2.0 + k;
      aiding.depth_sigma = 0.01;
    }
    const unsigned long call = c.admit(stamp, "");
    ASSERT_NE(call, 0u);
    c.addFrame(call, stamp, view.tags({kParent, kChild}), view.camera, aiding);
  }
  const CollectOutcome out = c.finish();
  ASSERT_EQ(out.state, CollectState::kCollected);
  ASSERT_EQ(out.frames.size(), 3u);
  ASSERT_TRUE(out.frames[0].aiding.gravity && out.frames[2].aiding.gravity);
  EXPECT_FALSE(out.frames[1].aiding.gravity);
  EXPECT_FALSE(out.frames[1].aiding.depth);
  EXPECT_NEAR(out.frames[2].aiding.gravity->down.y(), std::sin(0.2), 1e-15);
  EXPECT_DOUBLE_EQ(*out.frames[2].aiding.depth, 4.0);
  // The inverted frame of a repeat keeps them.
  EXPECT_DOUBLE_EQ(*swapped(out.frames[2]).aiding.depth, 4.0);
}

TEST(PairCollector, AClockThatNeverStartsAborts)
{
  PairCollector c(params());
  c.start(request(4), 50.0);
  EXPECT_EQ(c.tick(0.0, 60.01), CollectState::kAborted);
  const CollectOutcome out = c.finish();
  EXPECT_EQ(out.state, CollectState::kAborted);
  EXPECT_EQ(out.message,
            "register_pair 1 -> 2 aborted: ROS time is zero for 10.0 s: /use_sim_time is set but nothing publishes "
            "/clock (play the bag with --clock); 0 of 4 frames collected; nothing changed");
}

TEST(PairCollector, RosTimeStandingStillAborts)
{
  Running run(request(5, 2.0));  // clock at 100 s from wall 0.01 s
  run.image(100.0, {kParent, kChild});
  // ROS time moves: no stall however long the wall time.
  for (int k = 1; k <= 30; ++k)
  {
    EXPECT_EQ(run.collector.tick(100.0 + 0.01 * k, 9.0 * k), CollectState::kCollecting);
  }
  // Then stands still (a paused bag): still fine 10 s of wall time after the last change, not after.
  const double still = 100.0 + 0.01 * 30;
  EXPECT_EQ(run.collector.tick(still, 280.0), CollectState::kCollecting);
  EXPECT_EQ(run.collector.tick(still, 280.01), CollectState::kAborted);
  EXPECT_EQ(run.collector.admit(still, ""), 0u);
  const CollectOutcome out = run.collector.finish();
  EXPECT_EQ(out.message,
            "register_pair 1 -> 2 aborted: ROS time stood still for 10.0 s (a paused bag or a stopped /clock); 1 of "
            "5 frames collected; nothing changed");
}

TEST(PairCollector, TimeJumpingBackRestartsTheTimeout)
{
  Running run(request(3, 2.0));  // starts at 100 s
  EXPECT_EQ(run.collector.tick(101.5, 1.0), CollectState::kCollecting);
  EXPECT_EQ(run.collector.tick(50.0, 2.0), CollectState::kCollecting);  // the bag was played again
  EXPECT_NE(run.collector.admit(50.5, ""), 0u);                         // frames count from the new start
  EXPECT_EQ(run.collector.tick(51.9, 3.0), CollectState::kCollecting);
  EXPECT_EQ(run.collector.tick(52.0, 4.0), CollectState::kTimedOut);
}

TEST(PairCollector, TimeJumpingForwardTimesOut)
{
  Running run(request(3, 2.0));
  EXPECT_EQ(run.collector.tick(1000.0, 1.0), CollectState::kTimedOut);
}

TEST(PairCollector, APreviewFrameStampedAfterTheStartJoinsTheCall)
{
  Running run(request(3));
  const std::vector<TagView> tags = run.view.tags({kParent, kChild});
  EXPECT_EQ(run.collector.addFrame(0, 100.2, tags, run.view.camera), (std::vector<bool>{true, true}));
  EXPECT_EQ(run.collector.addFrame(0, 99.0, tags, run.view.camera), (std::vector<bool>{false, false}));
  run.image(100.3, {kParent, kChild});
  run.image(100.4, {kParent, kChild});
  const CollectOutcome out = run.collector.finish();
  EXPECT_EQ(out.state, CollectState::kCollected);
  EXPECT_EQ(out.frames.size(), 3u);
}

TEST(PairCollector, AFrameOfAnEndedCallIsNotCountedForTheNext)
{
  PairCollector c(params());
  View view;
  const unsigned long first = c.start(request(3), 0.0);
  c.tick(10.0, 0.1);
  const unsigned long call = c.admit(10.1, "");
  EXPECT_EQ(call, first);
  c.abort("test");
  c.finish();
  const unsigned long second = c.start(request(3), 1.0);
  EXPECT_NE(second, first);
  c.tick(10.2, 1.1);
  // The frame admitted for the first call arrives after its processing: ignored, also by the statistics.
  EXPECT_EQ(c.addFrame(first, 10.3, view.tags({kParent, kChild}), view.camera), (std::vector<bool>{false, false}));
  c.countBadImage(first, "stale problem");
  EXPECT_EQ(c.tick(20.0, 2.0), CollectState::kTimedOut);
  EXPECT_TRUE(contains(c.finish().message, "no images on /cam/image_raw in 2.0 s; 0 of 3 frames"));
}

TEST(PairCollector, ExplainsATagNotSeen)
{
  Running run(request(5, 1.0));
  run.image(100.1, {kParent});
  run.image(100.2, {kParent, 7});
  run.collector.tick(101.0, 1.0);
  EXPECT_EQ(run.collector.finish().message,
            "tag 2 not seen in 1.0 s (2 images; tag 1 seen in 2); 0 of 5 frames had both tags passing the quality "
            "gates; point the camera so that tags 1 and 2 are both fully in view, or step back");

  Running other(request(5, 1.0));
  other.image(100.1, {kChild});
  other.collector.tick(101.0, 1.0);
  EXPECT_TRUE(contains(other.collector.finish().message, "tag 1 not seen in 1.0 s (1 images; tag 2 seen in 1)"));
}

TEST(PairCollector, ExplainsBothTagsNotSeen)
{
  Running run(request(5, 1.0));
  run.image(100.1, {});
  run.image(100.2, {9});
  run.collector.tick(101.0, 1.0);
  EXPECT_EQ(run.collector.finish().message,
            "tags 1 and 2 not seen in 1.0 s (2 images); 0 of 5 frames had both tags passing the quality gates; "
            "point the camera at both tags (right ids? family tag36h11, 0.224 m)");
}

TEST(PairCollector, ExplainsTheGatesThatRejectedEachTag)
{
  Running run(request(5, 1.0));
  run.image(100.1, {kParent, kChild}, 7.0);  // beyond max_distance 6 m
  run.image(100.2, {kParent, kChild}, 7.0);
  run.image(100.3, {kParent, kChild});  // one good frame
  run.image(100.4, {kChild});
  run.collector.tick(101.0, 1.0);
  const std::string m = run.collector.finish().message;
  EXPECT_EQ(m.find("only 1 of 5 frames had both tags passing the quality gates in 1.0 s (4 images, both tags "
                   "detected in 3); rejected: tag 1: 2x distance"),
            0u)
      << m;
  EXPECT_TRUE(contains(m, "; tag 2: 2x distance")) << m;
  EXPECT_TRUE(contains(m, "; keep both tags fully in view, closer and less oblique")) << m;
}

TEST(PairCollector, ExplainsImagesThatCouldNotBeUsed)
{
  Running run(request(5, 1.0));
  EXPECT_NE(run.collector.admit(100.1, "camera_info K is all zero"), 0u);
  const unsigned long call = run.collector.admit(100.2, "");
  run.collector.countBadImage(call, "the image is 64x48 but camera_info says 640x480");
  run.collector.tick(101.0, 1.0);
  EXPECT_EQ(run.collector.finish().message,
            "the image is 64x48 but camera_info says 640x480; 0 of 5 frames had both tags passing the quality gates");

  // Some usable images: the tags are explained instead.
  Running some(request(5, 1.0));
  some.collector.admit(100.1, "camera_info K is all zero");
  some.image(100.2, {});
  some.collector.tick(101.0, 1.0);
  EXPECT_TRUE(contains(some.collector.finish().message, "tags 1 and 2 not seen in 1.0 s (2 images)"));
}

TEST(PairCollector, AbortEndsARunningCallOnly)
{
  PairCollector c(params());
  c.abort("nothing runs");
  EXPECT_EQ(c.state(), CollectState::kIdle);
  Running run(request(5));
  run.image(100.1, {kParent, kChild});
  run.collector.abort("~reset was called during the call");
  EXPECT_FALSE(run.collector.running());
  run.collector.abort("again");  // the first reason stays
  const CollectOutcome out = run.collector.finish();
  EXPECT_EQ(out.state, CollectState::kAborted);
  EXPECT_EQ(out.message,
            "register_pair 1 -> 2 aborted: ~reset was called during the call; 1 of 5 frames collected; nothing "
            "changed");
}

TEST(PairCollector, FinishingARunningCallIsAnAbort)
{
  Running run(request(5));
  const CollectOutcome out = run.collector.finish();
  EXPECT_EQ(out.state, CollectState::kAborted);
  EXPECT_TRUE(contains(out.message, "ended before it finished"));
}

TEST(PairCollector, NoFrameIsTakenWithoutACall)
{
  PairCollector c(params());
  View view;
  EXPECT_EQ(c.admit(5.0, ""), 0u);
  EXPECT_EQ(c.addFrame(0, 5.0, view.tags({kParent, kChild}), view.camera), (std::vector<bool>{false, false}));
}

TEST(PairCollector, ViewTagsGivesNoPoseForDegenerateCorners)
{
  View view;
  Detection d;
  d.id = 3;
  for (auto& c : d.corners)
  {
    c = Eigen::Vector2d(100.0, 100.0);
  }
  const std::vector<TagView> tags = viewTags({d}, kSize, view.camera, params().gates);
  ASSERT_EQ(tags.size(), 1u);
  EXPECT_EQ(tags[0].id, 3);
  EXPECT_FALSE(tags[0].obs);
  EXPECT_EQ(tags[0].gate, GateResult::kReprojectionError);
  const std::vector<TagView> good = view.tags({kParent});
  ASSERT_TRUE(good[0].obs);
  EXPECT_EQ(good[0].gate, GateResult::kPass);
}

TEST(RateLimiter, SteadyCadenceAndHalfAPeriodAfterAPause)
{
  RateLimiter off(0.0);
  EXPECT_FALSE(off.due(1.0));
  RateLimiter r(4.0);  // every 0.25 s (binary fractions: exact sums)
  EXPECT_TRUE(r.due(10.0));
  EXPECT_FALSE(r.due(10.1));  // next due at 10.125 (half a period after a first frame)
  EXPECT_TRUE(r.due(10.125));
  EXPECT_FALSE(r.due(10.3));  // next slot 10.375
  EXPECT_TRUE(r.due(10.4));   // late: the slot after stays 10.625
  EXPECT_FALSE(r.due(10.6));
  EXPECT_TRUE(r.due(10.625));
  EXPECT_TRUE(r.due(20.0));   // after a pause
  EXPECT_FALSE(r.due(20.1));  // at least half a period
  EXPECT_TRUE(r.due(20.125));
}

}  // namespace
}  // namespace tagloc
