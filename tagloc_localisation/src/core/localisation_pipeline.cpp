#include "tagloc_localisation/localisation_pipeline.h"

#include <algorithm>
#include <chrono>

#include "tagloc_localisation/text.h"

namespace tagloc
{
namespace
{
double msSince(std::chrono::steady_clock::time_point t0)
{
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

LocalisationPipeline::LocalisationPipeline(const LocalisationParams& params, MountLookup mount, Sink sink)
    : params_(params), mount_(std::move(mount)), sink_(std::move(sink))
{
}

std::unique_ptr<LocalisationPipeline> LocalisationPipeline::create(const LocalisationParams& params, MountLookup mount,
                                                                   Sink sink, std::string* error)
{
  std::unique_ptr<LocalisationPipeline> p(new LocalisationPipeline(params, std::move(mount), std::move(sink)));
  p->tracker_ = TagTracker::create(params.detector, params.tracker, error);
  if (!p->tracker_)
  {
    return nullptr;
  }
  p->localiser_.setParams(params.localiser);
  p->aiding_ = AttitudeAiding(params.aiding);
  if (params.tracker.enabled)
  {
    LocalisationPipeline* self = p.get();
    p->search_ = FullFrameSearch::create(
        params.detector, [self](FullFrameSearch::Result&& r) { self->searchDone(std::move(r)); }, error);
    if (!p->search_)
    {
      return nullptr;
    }
  }
  return p;
}

LocalisationPipeline::~LocalisationPipeline()
{
  search_.reset();  // joins the search thread before anything its result would touch goes away
}

bool LocalisationPipeline::loadMap(const std::string& path, std::string* message, std::string* warning)
{
  TagMap map;
  std::string error;
  if (!loadTagMap(path, &map, &error))
  {
    *message = "map not loaded: " + error;
  }
  else if (map.family != params_.detector.family)
  {
    *message = "map not loaded: " + path + ": family: the map's tags are " + map.family + " but ~tag_family is " +
               params_.detector.family;
  }
  else if (map.tags.empty())
  {
    *message = "map not loaded: " + path + ": tags: the map has no tag";
  }
  else
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (map.world_frame != params_.world_frame && !warned_world_)
    {
      *warning = path + " names its world frame '" + map.world_frame + "' but ~world_frame is '" + params_.world_frame +
                 "': publishing in '" + params_.world_frame + "'";
      warned_world_ = true;
    }
    map_ = std::move(map);
    ++map_generation_;
    map_file_ = path;
    map_error_.clear();
    localiser_.reset();
    aiding_.reset();
    tracker_->setMap(*map_);
    *message = "map " + path + " loaded: " + std::to_string(map_->tags.size()) + " tags";
    return true;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  map_error_ = *message;
  return false;
}

std::optional<TagMap> LocalisationPipeline::map() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return map_;
}

std::size_t LocalisationPipeline::mapTagCount() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return map_ ? map_->tags.size() : 0;
}

std::string LocalisationPipeline::mapFile() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return map_file_;
}

std::string LocalisationPipeline::mapError() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return map_error_;
}

void LocalisationPipeline::rejected(const std::string& problem)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.frames_in;
  last_problem_ = problem;
}

void LocalisationPipeline::dropped(const std::string& problem)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.frames_dropped;
  last_problem_ = problem;
}

PipelineCounters LocalisationPipeline::takeCounters()
{
  std::lock_guard<std::mutex> lock(mutex_);
  const PipelineCounters c = counters_;
  counters_.time_sum_ms = counters_.time_max_ms = counters_.detect_sum_ms = counters_.estimate_sum_ms = 0.0;
  counters_.search_sum_ms = counters_.search_max_ms = 0.0;
  counters_.time_count = counters_.search_count = 0;
  return c;
}

std::string LocalisationPipeline::lastProblem() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return last_problem_;
}

void LocalisationPipeline::process(std::shared_ptr<const PipelineFrame> frame)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.frames_in;
  const double stamp = frame->stamp;
  if (map_ && stamp == last_pose_stamp_)
  {
    ++counters_.repeated_stamps;
    PipelineResult r;
    r.frame = frame;
    r.refused =
        "image stamp " + std::to_string(stamp) + " s is that of the last pose (a repeated image): not processed";
    last_problem_ = r.refused;
    sink_(r);
    return;
  }
  const auto t_detect = std::chrono::steady_clock::now();
  FullFrameSearch::Purpose search = FullFrameSearch::Purpose::kSeed;
  if (!search_)
  {
    // The plain path (tracking off): the full frame, here.
    const TrackedFrame tracked = tracker_->detect(frame->gray, *frame->camera, stamp);
    counters_.detect_sum_ms += msSince(t_detect);
    counters_.full_frames += tracked.full_frame;
    localise(frame, tracked.detections, false);
  }
  else if (!map_)
  {
    // No map: nothing to track or localise; the tags are still reported from a search now and then.
    last_problem_ = map_error_;
    search = FullFrameSearch::Purpose::kAcquire;
  }
  else
  {
    const TrackedFrame tracked = tracker_->track(frame->gray, *frame->camera, stamp);
    counters_.detect_sum_ms += msSince(t_detect);
    counters_.windows += tracked.windows.size();
    counters_.full_res_windows +=
        static_cast<unsigned long>(std::count(tracked.window_full_res.begin(), tracked.window_full_res.end(), true));
    counters_.seeded_windows += static_cast<unsigned long>(tracked.seeded);
    if (tracked.needs_search)
    {
      acquire(frame, tracked.lost);  // a full frame just ran: no background one due
    }
    else
    {
      localise(frame, tracked.detections, false);
    }
  }
  const double ms = msSince(frame->received);
  counters_.time_sum_ms += ms;
  counters_.time_max_ms = std::max(counters_.time_max_ms, ms);
  ++counters_.time_count;
  // The periodic full-frame search (tags the tracking does not cover, or the tags seen without a map), in the
  // background, after the frame's own time is taken.
  if (search_ && tracker_->searchDue(stamp) && startSearch(frame, search))
  {
    tracker_->searchStarted(stamp);
  }
}

void LocalisationPipeline::acquire(const std::shared_ptr<const PipelineFrame>& frame, bool lost)
{
  // Nothing tracked (start, loss, stale pose): this frame's full frame, here, so that it and every frame after it gets
  // its pose whatever the load (the first pose after a loss comes late by one full frame, and the frames queued
  // behind it by less). The background search never runs here.
  counters_.lost_frames += lost;
  ++counters_.acquisitions;
  ++counters_.full_frames;
  const auto t0 = std::chrono::steady_clock::now();
  bool fell_back = false;
  const std::vector<Detection> detections = tracker_->acquire(frame->gray, *frame->camera, &fell_back);
  counters_.acquisition_fallbacks += fell_back;
  counters_.detect_sum_ms += msSince(t0);
  tracker_->searchStarted(frame->stamp);  // a full frame just ran: no background one due
  localise(frame, detections, false);
}

bool LocalisationPipeline::startSearch(const std::shared_ptr<const PipelineFrame>& frame,
                                       FullFrameSearch::Purpose purpose)
{
  FullFrameSearch::Job job;
  job.gray = frame->gray;
  job.owner = frame;  // keeps the frame, and through its user the pixels, alive
  job.frame = frame;
  job.camera = frame->camera;
  job.stamp = frame->stamp;
  job.purpose = purpose;
  job.generation = map_generation_;
  if (!search_->submit(std::move(job)))
  {
    return false;
  }
  ++counters_.searches;
  return true;
}

void LocalisationPipeline::searchDone(FullFrameSearch::Result&& result)
{
  try
  {
    searchResult(result);
  }
  catch (const std::exception& e)
  {
    // Nothing may escape into the search thread: the result is dropped and reported.
    result.error = std::string("its result dropped: ") + e.what();
    result.detections.clear();
    searchResult(result);
  }
}

void LocalisationPipeline::searchResult(const FullFrameSearch::Result& result)
{
  const auto frame = std::static_pointer_cast<const PipelineFrame>(result.job.frame);
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.full_frames;
  counters_.search_sum_ms += result.detect_ms;
  counters_.search_max_ms = std::max(counters_.search_max_ms, result.detect_ms);
  ++counters_.search_count;
  if (!result.error.empty())
  {
    last_problem_ = "full-frame search failed: " + result.error;
    PipelineResult r;
    r.frame = frame;
    r.late = true;
    r.error = result.error;
    sink_(r);
    return;
  }
  if (result.job.generation != map_generation_)
  {
    ++counters_.stale_results;  // searched under the previous map
    return;
  }
  if (result.job.purpose == FullFrameSearch::Purpose::kSeed)
  {
    tracker_->addSeeds(result.detections, result.job.stamp);
    return;
  }
  // kAcquire: searched while no map was loaded, and none has loaded since (the generation is the same): the tags
  // are reported, there is no pose (late_poses stays 0 until an acquisition runs here with a map).
  counters_.late_poses += localise(frame, result.detections, true);
}

bool LocalisationPipeline::localise(const std::shared_ptr<const PipelineFrame>& frame,
                                    const std::vector<Detection>& detections, bool late)
{
  const auto t0 = std::chrono::steady_clock::now();
  const CameraModel& camera = *frame->camera;
  PipelineResult result;
  result.frame = frame;
  result.late = late;
  result.tags.resize(detections.size());
  std::vector<TagObservation> observations;
  std::vector<int> observation_of(detections.size(), -1);
  bool map_tag_seen = false;
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    PipelineTag& t = result.tags[i];
    t.detection = detections[i];
    const MapTag* tag = nullptr;
    if (map_)
    {
      const auto it = map_->tags.find(detections[i].id);
      tag = it != map_->tags.end() ? &it->second : nullptr;
    }
    t.in_map = tag != nullptr;
    map_tag_seen = map_tag_seen || t.in_map;
    t.size = tag ? tag->size : params_.tag_size;
    t.pose = estimateTagPose(detections[i], t.size, camera);
    if (t.pose)
    {
      observation_of[i] = static_cast<int>(observations.size());
      observations.push_back(*t.pose);
    }
  }
  counters_.last_tags_seen = static_cast<int>(detections.size());
  counters_.last_tags_used = 0;

  Eigen::Isometry3d T_base_cam;
  std::string error;
  if (map_ && map_tag_seen && !mount_(*frame, &T_base_cam, &error))
  {
    result.problem = error;
  }
  else if (map_ && map_tag_seen)
  {
    std::optional<AttitudePrior> prior;
    if (map_->gravity && frame->imu)
    {
      prior = aiding_.prior(frame->stamp, *frame->imu, map_->gravity->down, map_->gravity->sigma);
    }
    counters_.attitude_missing += map_->gravity && !params_.imu_topic.empty() && !frame->imu;
    result.estimate =
        localiser_.estimate(observations, *map_, camera, T_base_cam, frame->stamp, prior ? &*prior : nullptr);
    counters_.attitude_used += result.estimate.attitude_used;
    counters_.heading_used += result.estimate.heading_used;
    counters_.attitude_rejected += result.estimate.attitude_rejected;
    if (prior && result.estimate.valid)
    {
      // the image's own attitude: the motion filter's repeats the previous images, which the tie has already seen
      aiding_.update(frame->stamp, *frame->imu, map_->gravity->down, result.estimate.image_T_world_cam.linear(),
                     result.estimate.image_covariance.bottomRightCorner<3, 3>(), result.estimate.heading_used);
    }
    if (result.estimate.valid || result.estimate.refused_ambiguous || result.estimate.refused_attitude)
    {
      tracker_->update(result.estimate.T_world_cam, frame->stamp);  // a refused pose still places the windows
    }
    if (result.estimate.valid)
    {
      counters_.ambiguous += result.estimate.ambiguous;
    }
    else
    {
      counters_.refused_ambiguous += result.estimate.refused_ambiguous;
      counters_.refused_attitude += result.estimate.refused_attitude;
      result.problem = result.estimate.message;
    }
  }
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    const int o = observation_of[i];
    if (result.estimate.valid && o >= 0 && o < static_cast<int>(result.estimate.tags.size()))
    {
      const TagReport& r = result.estimate.tags[o];
      result.tags[i].status = r.status;
      result.tags[i].reason = r.reason;
      result.tags[i].used = r.status == TagStatus::kUsed;
      counters_.outliers += r.status == TagStatus::kOutlier;
      counters_.noise_scaled += r.status == TagStatus::kUsed && r.noise_scale > 1.0;
    }
  }
  counters_.estimate_sum_ms += msSince(t0);
  if (result.estimate.valid)
  {
    counters_.last_tags_used = result.estimate.num_used;
    ++counters_.frames_with_pose;
    last_pose_stamp_ = frame->stamp;
  }
  else
  {
    counters_.frames_with_map_tag_no_pose += map_tag_seen;
    if (!result.problem.empty())
    {
      last_problem_ = result.problem;
    }
  }
  sink_(result);
  return result.estimate.valid;
}

}  // namespace tagloc
