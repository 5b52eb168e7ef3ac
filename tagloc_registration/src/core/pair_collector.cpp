#include "tagloc_registration/pair_collector.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "tagloc_localisation/text.h"

namespace tagloc
{
std::string checkRequest(int parent, int child, unsigned min_frames, double timeout, const CollectorParams& params,
                         PairRequest* request)
{
  if (parent == child)
  {
    return "parent_id and child_id are both " + std::to_string(parent) + ": register two different tags";
  }
  const int max_id = familyMaxId(params.family);
  for (int id : {parent, child})
  {
    if (id < 0 || id > max_id)
    {
      return "tag " + std::to_string(id) + " is not a " + params.family + " id (0.." + std::to_string(max_id) +
             "); check the ids printed on the tags and ~tag_family";
    }
  }
  if (min_frames != 0 && (min_frames < kMinFramesFloor || min_frames > kMaxFramesPerCall))
  {
    return "min_frames " + std::to_string(min_frames) + " is outside " + std::to_string(kMinFramesFloor) + ".." +
           std::to_string(kMaxFramesPerCall) + " (0 = ~min_frames, " + std::to_string(params.min_frames) +
           "); ask for at least " + std::to_string(kMinFramesFloor) +
           " frames (their spread is checked) and repeat the call to add more";
  }
  if (!std::isfinite(timeout) || timeout < 0.0)
  {
    return "timeout must be a finite number of seconds >= 0 (0 = ~timeout, " + text::fixed(params.timeout, 1) + " s)";
  }
  if (timeout > kMaxTimeout)
  {
    return "timeout " + text::fixed(timeout, 1) + " s is above the limit of " + text::fixed(kMaxTimeout, 0) +
           " s; use a shorter timeout and repeat the call (a repeat adds frames to the pair)";
  }
  request->parent = parent;
  request->child = child;
  request->min_frames = min_frames > 0 ? min_frames : params.min_frames;
  request->timeout = timeout > 0.0 ? timeout : params.timeout;
  return "";
}

std::vector<TagView> viewTags(const std::vector<Detection>& detections, double tag_size, const CameraModel& camera,
                              const QualityGates& gates)
{
  std::vector<TagView> views(detections.size());
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    views[i].id = detections[i].id;
    views[i].obs = estimateTagPose(detections[i], tag_size, camera);
    views[i].gate = views[i].obs ? checkGates(*views[i].obs, camera, gates) : GateResult::kReprojectionError;
  }
  return views;
}

PairCollector::PairCollector(const CollectorParams& params) : params_(params) {}

unsigned long PairCollector::start(const PairRequest& request, double wall_now)
{
  const unsigned long serial = ++calls_;
  *this = PairCollector(params_);
  calls_ = serial;
  request_ = request;
  state_ = CollectState::kWaitingForClock;
  wall_start_ = wall_now;
  frames_.reserve(request.min_frames);
  return serial;
}

CollectState PairCollector::tick(double ros_now, double wall_now)
{
  if (state_ == CollectState::kWaitingForClock)
  {
    if (ros_now == 0.0)
    {
      if (wall_now - wall_start_ > params_.clock_stall_timeout)
      {
        abort("ROS time is zero for " + text::fixed(params_.clock_stall_timeout, 1) +
              " s: /use_sim_time is set but nothing publishes /clock (play the bag with --clock)");
      }
      return state_;
    }
    state_ = CollectState::kCollecting;
    start_ = ros_now;
    last_now_ = ros_now;
    last_change_ = wall_now;
  }
  if (state_ != CollectState::kCollecting)
  {
    return state_;
  }
  if (ros_now < start_)
  {
    start_ = ros_now;  // time jumped back (a bag restarted): count from here
  }
  if (ros_now - start_ >= request_.timeout)
  {
    state_ = CollectState::kTimedOut;
    return state_;
  }
  if (ros_now != last_now_)
  {
    last_now_ = ros_now;
    last_change_ = wall_now;
  }
  else if (wall_now - last_change_ > params_.clock_stall_timeout)
  {
    abort("ROS time stood still for " + text::fixed(params_.clock_stall_timeout, 1) +
          " s (a paused bag or a stopped /clock)");
  }
  return state_;
}

void PairCollector::abort(const std::string& why)
{
  if (running())
  {
    state_ = CollectState::kAborted;
    abort_message_ = abortMessage(why);
  }
}

std::string PairCollector::abortMessage(const std::string& why) const
{
  return "register_pair " + std::to_string(request_.parent) + " -> " + std::to_string(request_.child) +
         " aborted: " + why + "; " + std::to_string(frames_.size()) + " of " + std::to_string(request_.min_frames) +
         " frames collected; nothing changed";
}

unsigned long PairCollector::admit(double stamp, const std::string& camera_problem)
{
  if (state_ != CollectState::kCollecting)
  {
    return 0;
  }
  if (stamp < start_)
  {
    ++old_images_;
    return 0;
  }
  ++images_;
  if (!camera_problem.empty())
  {
    ++bad_images_;
    image_problem_ = camera_problem;
  }
  return calls_;
}

void PairCollector::countBadImage(unsigned long serial, const std::string& problem)
{
  if (state_ == CollectState::kCollecting && serial == calls_)
  {
    ++bad_images_;
    image_problem_ = problem;
  }
}

std::vector<bool> PairCollector::addFrame(unsigned long serial, double stamp, const std::vector<TagView>& tags,
                                          const CameraModel& camera, const FrameAiding& aiding)
{
  std::vector<bool> used(tags.size(), false);
  if (state_ != CollectState::kCollecting)
  {
    return used;
  }
  if (serial == 0)
  {
    // A preview frame stamped after a call that started while it was processed joins that call.
    if (stamp < start_)
    {
      return used;
    }
    serial = calls_;
    ++images_;
  }
  if (serial != calls_)
  {
    return used;  // its call ended meanwhile
  }
  // The first detection of each id of the pair (an id seen twice in one image: the first).
  int index[2] = {-1, -1};
  const int ids[2] = {request_.parent, request_.child};
  for (std::size_t i = 0; i < tags.size(); ++i)
  {
    for (int k = 0; k < 2; ++k)
    {
      if (tags[i].id == ids[k] && index[k] < 0)
      {
        index[k] = static_cast<int>(i);
      }
    }
  }
  TagStats* stats[2] = {&parent_stats_, &child_stats_};
  for (int k = 0; k < 2; ++k)
  {
    if (index[k] >= 0)
    {
      ++stats[k]->seen;
      const GateResult g = tags[index[k]].gate;
      if (g == GateResult::kPass)
      {
        ++stats[k]->passed;
      }
      else
      {
        ++stats[k]->failed[static_cast<int>(g)];
      }
    }
  }
  if (index[0] < 0 || index[1] < 0)
  {
    return used;
  }
  ++both_seen_;
  const TagView& parent = tags[index[0]];
  const TagView& child = tags[index[1]];
  if (parent.gate != GateResult::kPass || child.gate != GateResult::kPass || !parent.obs || !child.obs)
  {
    return used;
  }
  PairFrame f;
  f.stamp = stamp;
  f.parent = *parent.obs;
  f.child = *child.obs;
  f.camera = camera;
  f.aiding = aiding;
  frames_.push_back(f);
  used[index[0]] = true;
  used[index[1]] = true;
  if (frames_.size() >= request_.min_frames)
  {
    state_ = CollectState::kCollected;
  }
  return used;
}

CollectOutcome PairCollector::finish()
{
  CollectOutcome out;
  out.state = state_;
  out.request = request_;
  if (state_ == CollectState::kTimedOut)
  {
    out.message = explainFailure();
  }
  else if (state_ == CollectState::kAborted)
  {
    out.message = abort_message_;
  }
  else if (running())
  {
    out.state = CollectState::kAborted;
    out.message = abortMessage("the call was ended before it finished");
  }
  if (state_ != CollectState::kIdle)
  {
    out.frames = std::move(frames_);
  }
  const unsigned long serial = calls_;
  *this = PairCollector(params_);
  calls_ = serial;
  return out;
}

std::string PairCollector::explainFailure() const
{
  std::ostringstream m;
  const PairRequest& r = request_;
  const std::string in = " in " + text::fixed(r.timeout, 1) + " s";
  const std::string have = std::to_string(frames_.size()) + " of " + std::to_string(r.min_frames) +
                           " frames had both tags passing the quality gates";
  if (images_ == 0)
  {
    m << "no images on " << params_.image_topic << in << (old_images_ ? " (only images stamped before the call)" : "")
      << "; " << have << "; check that the camera publishes (rostopic hz " << params_.image_topic
      << ") and the topic remapping";
    return m.str();
  }
  if (bad_images_ == images_)
  {
    m << image_problem_ << "; " << have;
    return m.str();
  }
  const auto notSeen = [&](int id, int other, const TagStats& o)
  {
    m << "tag " << id << " not seen" << in << " (" << images_ << " images; tag " << other << " seen in " << o.seen
      << "); " << have << "; point the camera so that tags " << r.parent << " and " << r.child
      << " are both fully in view, or step back";
  };
  if (parent_stats_.seen == 0 && child_stats_.seen == 0)
  {
    m << "tags " << r.parent << " and " << r.child << " not seen" << in << " (" << images_ << " images); " << have
      << "; point the camera at both tags (right ids? family " << params_.family << ", " << params_.tag_size << " m)";
    return m.str();
  }
  if (parent_stats_.seen == 0)
  {
    notSeen(r.parent, r.child, child_stats_);
    return m.str();
  }
  if (child_stats_.seen == 0)
  {
    notSeen(r.child, r.parent, parent_stats_);
    return m.str();
  }
  m << "only " << have << in << " (" << images_ << " images, both tags detected in " << both_seen_ << ")";
  bool any = false;
  for (int k = 0; k < 2; ++k)
  {
    const TagStats& s = k == 0 ? parent_stats_ : child_stats_;
    std::ostringstream reasons;
    for (int g = 1; g < kNumGateResults; ++g)
    {
      if (s.failed[g])
      {
        reasons << (reasons.tellp() > 0 ? ", " : "") << s.failed[g] << "x "
                << describeGate(static_cast<GateResult>(g), params_.gates);
      }
    }
    if (reasons.tellp() > 0)
    {
      m << (any ? "; " : "; rejected: ") << "tag " << (k == 0 ? r.parent : r.child) << ": " << reasons.str();
      any = true;
    }
  }
  m << "; keep both tags fully in view, closer and less oblique, hold still, or call with a longer timeout";
  return m.str();
}

bool RateLimiter::due(double wall_now)
{
  if (!(rate_ > 0.0) || wall_now < next_)
  {
    return false;
  }
  // Steady cadence (a frame a little late does not push the next one back); after a pause at least half a period.
  const double period = 1.0 / rate_;
  next_ = std::max(next_ + period, wall_now + period / 2);
  return true;
}

}  // namespace tagloc
