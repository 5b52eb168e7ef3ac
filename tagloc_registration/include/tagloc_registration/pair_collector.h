/**
 * @file pair_collector.h
 * @brief One register_pair call (ROS-free): the request's checks and defaults, the frames of the pair collected
 * from the images that arrive after the call, the per-tag gate statistics, the end of the call (enough frames,
 * timeout in ROS time, ROS time standing still, a simulated clock that never starts, an abort) and the message that
 * explains a failure.
 *
 * The caller feeds it clock ticks (ROS time and a steady wall time, both in seconds) and images; it is not
 * thread-safe (the ROS wrapper holds one mutex around it). Calls are told apart by a serial number, so that a frame
 * processed for a call that ended meanwhile is not counted for the next one.
 */
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "tagloc_localisation/camera_model.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_registration/pair_estimator.h"

namespace tagloc
{
/// Floor of frames per register_pair call (a request or ~min_frames below it is refused).
constexpr unsigned kMinFramesFloor = 3;
/// Most frames one register_pair call may ask for (a request or ~min_frames above it is refused).
constexpr unsigned kMaxFramesPerCall = 1000;
/// Longest timeout of one register_pair call, seconds of ROS time (a request or ~timeout above it is refused).
constexpr double kMaxTimeout = 600.0;

/// What the collector needs to know of the parameters.
struct CollectorParams
{
  unsigned min_frames = 15;           ///< frames per call when a request says 0
  double timeout = 5.0;               ///< seconds of ROS time per call when a request says 0
  double clock_stall_timeout = 10.0;  ///< seconds of wall time with ROS time standing still (or zero) before giving up
  std::string family = "tag36h11";    ///< for the id checks and the messages
  double tag_size = 0.224;            ///< metres (messages only)
  std::string image_topic = "camera/image_raw";  ///< named in the messages
  QualityGates gates;                            ///< named in the messages
};

/// A checked register_pair request, defaults filled in.
struct PairRequest
{
  int parent = -1;
  int child = -1;
  unsigned min_frames = 0;  ///< kMinFramesFloor..kMaxFramesPerCall
  double timeout = 0.0;     ///< seconds of ROS time, (0, kMaxTimeout]
};

/**
 * @brief Checks a request and fills its defaults (min_frames 0 = params.min_frames, timeout 0 = params.timeout).
 * @return "" and *request set, or a message saying what is wrong and what to do (same id twice, an id outside the
 * family, min_frames below kMinFramesFloor or above kMaxFramesPerCall, timeout negative, NaN, infinite or above
 * kMaxTimeout).
 */
std::string checkRequest(int parent, int child, unsigned min_frames, double timeout, const CollectorParams& params,
                         PairRequest* request);

/// One detected tag of an image as the registration sees it.
struct TagView
{
  int id = -1;
  std::optional<TagObservation> obs;    ///< best planar pose and its figures; nothing when no pose could be computed
  GateResult gate = GateResult::kPass;  ///< first failed gate (kReprojectionError when there is no pose)
};

/// Pose and gates of every detection (same order), tags of tag_size metres.
std::vector<TagView> viewTags(const std::vector<Detection>& detections, double tag_size, const CameraModel& camera,
                              const QualityGates& gates);

enum class CollectState
{
  kIdle,             ///< no call
  kWaitingForClock,  ///< a call waits for a simulated clock to start (ROS time zero); frames are not taken yet
  kCollecting,       ///< a call takes frames
  kCollected,        ///< ended: min_frames frames collected
  kTimedOut,         ///< ended: timeout seconds of ROS time passed
  kAborted,          ///< ended: ROS time stood still or stayed zero, or abort()
};

/// How a call ended: the frames to register, or why not.
struct CollectOutcome
{
  CollectState state = CollectState::kIdle;
  PairRequest request;
  std::vector<PairFrame> frames;  ///< oriented parent -> child, at most request.min_frames
  /// kCollected: empty. kTimedOut: what was seen and what to do. kAborted: "register_pair P -> C aborted: ...".
  std::string message;
};

class PairCollector
{
public:
  explicit PairCollector(const CollectorParams& params);

  /// Starts a call (any running one is forgotten), first waiting for ROS time to be non-zero. @return its serial.
  unsigned long start(const PairRequest& request, double wall_now);

  /**
   * @brief Clock tick of the running call. ros_now: ROS time in seconds (0 = a simulated clock not started yet);
   * wall_now: a steady clock in seconds. Starts collecting once ROS time is non-zero (frames stamped at or after that
   * time count); restarts the timeout when ROS time jumps back (a bag played again); times out after
   * request.timeout seconds of ROS time; aborts when ROS time stands still (or stays zero) for clock_stall_timeout
   * seconds of wall time. @return the state after the tick.
   */
  CollectState tick(double ros_now, double wall_now);

  /// Ends the running call (if any) as kAborted because of why (e.g. "shutting down").
  void abort(const std::string& why);

  /// The state of the current call (kIdle when there is none).
  CollectState state() const
  {
    return state_;
  }

  /// True while a call waits for its clock or collects.
  bool running() const
  {
    return state_ == CollectState::kWaitingForClock || state_ == CollectState::kCollecting;
  }

  /**
   * @brief An image arrives (before any processing). camera_problem: why its camera_info is unusable, "" when fine.
   * @return the serial of the call that takes it (counted as one of its images; with a camera problem also as a bad
   * image), or 0 when no call takes it (no call collects, or it is stamped before the call: counted as old).
   */
  unsigned long admit(double stamp, const std::string& camera_problem);

  /// An image of call serial could not be used (encoding, size); the last problem is named in the explanation.
  void countBadImage(unsigned long serial, const std::string& problem);

  /**
   * @brief The tags of a processed image. serial: from admit(), or 0 for an image processed for the preview only,
   * which joins the running call when stamped at or after its start. A frame whose call ended (or was replaced)
   * meanwhile is ignored. The first detection of each id of the pair counts for its statistics; with both passing
   * the gates the frame is collected, and the call ends (kCollected) with request.min_frames of them.
   * @param aiding the vehicle's sensors at the image (FrameAiding, gravity_estimator.h), kept with the frame
   * @return per tag: used by the call (both tags of a collected frame).
   */
  std::vector<bool> addFrame(unsigned long serial, double stamp, const std::vector<TagView>& tags,
                             const CameraModel& camera, const FrameAiding& aiding = FrameAiding());

  /// Ends the call and returns its outcome (state kIdle and no frames when none ran); the collector is then idle.
  CollectOutcome finish();

private:
  /// Per-tag counts of one call.
  struct TagStats
  {
    unsigned seen = 0;    ///< images in which the tag was detected
    unsigned passed = 0;  ///< ... and passed the gates
    std::array<unsigned, kNumGateResults> failed{};
  };

  /// Message explaining why the call collected too few frames.
  std::string explainFailure() const;
  std::string abortMessage(const std::string& why) const;

  CollectorParams params_;
  CollectState state_ = CollectState::kIdle;
  unsigned long calls_ = 0;  ///< calls started (the serial of the current one)
  PairRequest request_;
  std::string abort_message_;
  double wall_start_ = 0.0;    ///< wall time the call started (clock start-up wait)
  double start_ = 0.0;         ///< ROS time frames count from
  double last_now_ = 0.0;      ///< last ROS time seen
  double last_change_ = 0.0;   ///< wall time ROS time last changed
  unsigned images_ = 0;        ///< images taken
  unsigned both_seen_ = 0;     ///< ... with both tags detected
  unsigned old_images_ = 0;    ///< stamped before the call: ignored
  unsigned bad_images_ = 0;    ///< encoding, size or camera_info problems
  std::string image_problem_;  ///< the last of those
  TagStats parent_stats_, child_stats_;
  std::vector<PairFrame> frames_;
};

/// Steady cadence of preview frames: at most rate per second of wall time, a late frame not pushing the next one back.
class RateLimiter
{
public:
  /// rate: Hz, 0 = never due.
  explicit RateLimiter(double rate) : rate_(rate) {}
  /// True (and the next slot booked) when a frame at wall_now seconds is due.
  bool due(double wall_now);

private:
  double rate_;
  double next_ = -1e300;
};

}  // namespace tagloc
