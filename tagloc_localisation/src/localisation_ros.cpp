#include "tagloc_localisation/localisation_ros.h"

#include <cv_bridge/cv_bridge.h>
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <nodelet/nodelet.h>  // NODELET_* logging macros (named after getName())
#include <tagloc_msgs/TagDetectionArray.h>
#include <tf2_eigen/tf2_eigen.h>

#include <algorithm>
#include <boost/make_shared.hpp>
#include <chrono>

#include "tagloc_localisation/ros_common.h"

namespace tagloc
{
LocalisationRos::LocalisationRos(ros::NodeHandle nh, ros::NodeHandle pnh, const std::string& name)
    : nh_(nh), pnh_(pnh), name_(name), updater_(nh, pnh)
{
  if (!readParameters())
  {
    NODELET_FATAL("tagloc localisation: not started (bad parameter, see above); nothing is subscribed");
    return;
  }
  std::string error;
  tracker_ = TagTracker::create(params_.detector, params_.tracker, &error);
  if (!tracker_)
  {
    NODELET_FATAL("tagloc localisation: detector parameters rejected: %s; nothing is subscribed", error.c_str());
    return;
  }
  localiser_.setParams(params_.localiser);
  if (params_.tracker.enabled)
  {
    search_ = FullFrameSearch::create(
        params_.detector, [this](FullFrameSearch::Result&& r) { searchDone(std::move(r)); }, &error);
    if (!search_)
    {
      NODELET_FATAL("tagloc localisation: detector parameters rejected: %s; nothing is subscribed", error.c_str());
      return;
    }
  }
  // tf on its own queue and thread (see tf_queue_); tf2's own listener thread would poll at 100 Hz.
  ros::NodeHandle tf_nh(nh_);
  tf_nh.setCallbackQueue(&tf_queue_);
  tf_listener_ = std::make_unique<tf2_ros::TransformListener>(tf_buffer_, tf_nh, false);
  tf_spinner_ = std::make_unique<ros::AsyncSpinner>(1, &tf_queue_);
  tf_spinner_->start();

  // Queues of 100: the frames behind a slow one (an acquisition) come out in a burst; none may be dropped.
  pose_pub_ = pnh_.advertise<geometry_msgs::PoseWithCovarianceStamped>("pose", 100);
  path_pub_ = pnh_.advertise<nav_msgs::Path>("path", 1, true);
  detections_pub_ = pnh_.advertise<tagloc_msgs::TagDetectionArray>("detections", 100);
  reload_srv_ = pnh_.advertiseService("reload_map", &LocalisationRos::reloadMap, this);
  path_timer_ =
      nh_.createSteadyTimer(ros::WallDuration(1.0 / params_.path_publish_rate), &LocalisationRos::publishPath, this);

  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::string message;
    if (loadMap(params_.map_path, &message))
    {
      NODELET_INFO("%s", message.c_str());
    }
    else
    {
      NODELET_ERROR(
          "%s; no pose until a map loads (write or fix the file, or set ~map_path, then call ~reload_map); "
          "reported once, then in diagnostics",
          message.c_str());
    }
  }

  updater_.setHardwareID("tagloc_localisation");
  input_rate_ = std::make_unique<diagnostic_updater::FrequencyStatus>(
      diagnostic_updater::FrequencyStatusParam(&min_rate_, &max_rate_, 0.1, 10), "input images");
  output_rate_ = std::make_unique<diagnostic_updater::FrequencyStatus>(
      diagnostic_updater::FrequencyStatusParam(&min_rate_, &max_rate_, 0.1, 10), "output poses");
  updater_.add(*input_rate_);
  updater_.add(*output_rate_);
  updater_.add("localisation", this, &LocalisationRos::diagnose);
  diag_timer_ = nh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { updater_.update(); });

  it_ = std::make_unique<image_transport::ImageTransport>(nh_);
  const image_transport::TransportHints hints("raw", ros::TransportHints(), pnh_);
  camera_sub_ = it_->subscribeCamera("image", static_cast<uint32_t>(params_.queue_size),
                                     &LocalisationRos::imageCallback, this, hints);
  ok_ = true;
  NODELET_INFO("tagloc localisation: estimator %s, images on %s, %s -> %s", estimatorName(params_.localiser.estimator),
               camera_sub_.getTopic().c_str(), params_.world_frame.c_str(),
               (params_.odom_frame.empty() ? params_.base_frame : params_.odom_frame).c_str());
}

LocalisationRos::~LocalisationRos()
{
  search_.reset();  // joins the search thread before anything its result would touch goes away
}

bool LocalisationRos::readParameters()
{
  // A parameter not set keeps its default; one of the wrong type (e.g. a string for a double) is FATAL, naming it
  // and its value, like one out of range.
  ParameterReader reader(pnh_, name_, "");
  LocalisationRosParams& p = params_;
  p.map_path = defaultMapPath();
  reader.get("map_path", &p.map_path);
  reader.get("world_frame", &p.world_frame);
  reader.get("base_frame", &p.base_frame);
  reader.get("camera_frame", &p.camera_frame);
  reader.get("odom_frame", &p.odom_frame);
  reader.get("publish_tf", &p.publish_tf);
  reader.get("tag_size", &p.tag_size);
  reader.get("queue_size", &p.queue_size);
  reader.get("path_max_length", &p.path_max_length);
  reader.get("path_publish_rate", &p.path_publish_rate);
  for (const auto& [name, value] : {std::pair<const char*, const std::string*>{"world_frame", &p.world_frame},
                                    {"base_frame", &p.base_frame},
                                    {"camera_frame", &p.camera_frame}})
  {
    if (value->empty())
    {
      reader.fail(name, "''", "must name a frame");
    }
  }
  if (!p.odom_frame.empty() && (p.odom_frame == p.world_frame || p.odom_frame == p.base_frame))
  {
    reader.fail("odom_frame", p.odom_frame, "must differ from world_frame and base_frame (empty = no odom frame)");
  }
  if (!(p.tag_size > 0.0))
  {
    reader.fail("tag_size", std::to_string(p.tag_size), "must be > 0 (metres)");
  }
  if (p.queue_size < 1)
  {
    reader.fail("queue_size", std::to_string(p.queue_size), "must be >= 1");
  }
  if (p.path_max_length < 0)
  {
    reader.fail("path_max_length", std::to_string(p.path_max_length), "must be >= 0 (0 = unbounded)");
  }
  if (!(p.path_publish_rate > 0.0))
  {
    reader.fail("path_publish_rate", std::to_string(p.path_publish_rate), "must be > 0 (Hz)");
  }

  // Detector.
  DetectorParams& d = p.detector;
  reader.get("tag_family", &d.family);
  reader.get("quad_decimate", &d.quad_decimate);
  reader.get("quad_sigma", &d.quad_sigma);
  reader.get("refine_edges", &d.refine_edges);
  reader.get("refine_corners", &d.refine_corners);
  reader.get("decode_sharpening", &d.decode_sharpening);
  reader.get("nthreads", &d.nthreads);
  reader.get("max_hamming", &d.max_hamming);
  if (familyMaxId(d.family) < 0)
  {
    std::string known;
    for (const auto& f : knownFamilies())
    {
      known += (known.empty() ? "" : ", ") + f;
    }
    reader.fail("tag_family", d.family, "unknown family (known: " + known + ")");
  }
  if (!(d.quad_decimate >= 1.0))
  {
    reader.fail("quad_decimate", std::to_string(d.quad_decimate), "must be >= 1");
  }
  if (!(d.quad_sigma >= 0.0))
  {
    reader.fail("quad_sigma", std::to_string(d.quad_sigma), "must be >= 0 (pixels)");
  }
  if (d.nthreads < 1)
  {
    reader.fail("nthreads", std::to_string(d.nthreads), "must be >= 1");
  }
  if (d.max_hamming < 0 || d.max_hamming > 3)
  {
    reader.fail("max_hamming", std::to_string(d.max_hamming), "must be 0..3");
  }

  // Tracking detector (tag_tracker.h).
  TagTrackerParams& tr = p.tracker;
  reader.get("tracking", &tr.enabled);
  reader.get("tracking_full_frame_every", &tr.full_frame_every);
  reader.get("tracking_search_period", &tr.search_period);
  reader.get("tracking_quad_decimate", &tr.window_quad_decimate);
  reader.get("tracking_small_tag", &tr.small_tag_px);
  reader.get("tracking_margin", &tr.margin_fraction);
  reader.get("tracking_min_margin", &tr.min_margin_px);
  reader.get("tracking_max_age", &tr.max_prediction_age);
  if (tr.full_frame_every < 0)
  {
    reader.fail("tracking_full_frame_every", std::to_string(tr.full_frame_every), "must be >= 0 (0 = by time only)");
  }
  if (!(tr.search_period >= 0.0))
  {
    reader.fail("tracking_search_period", std::to_string(tr.search_period), "must be >= 0 (s, 0 = frames only)");
  }
  if (!(tr.small_tag_px >= 0.0))
  {
    reader.fail("tracking_small_tag", std::to_string(tr.small_tag_px),
                "must be >= 0 (pixels, 0 = never full resolution)");
  }
  if (!(tr.window_quad_decimate >= 1.0))
  {
    reader.fail("tracking_quad_decimate", std::to_string(tr.window_quad_decimate), "must be >= 1");
  }
  if (!(tr.margin_fraction >= 0.0))
  {
    reader.fail("tracking_margin", std::to_string(tr.margin_fraction), "must be >= 0");
  }
  if (!(tr.min_margin_px >= 0.0))
  {
    reader.fail("tracking_min_margin", std::to_string(tr.min_margin_px), "must be >= 0 (pixels)");
  }
  if (!(tr.max_prediction_age > 0.0))
  {
    reader.fail("tracking_max_age", std::to_string(tr.max_prediction_age), "must be > 0 (s)");
  }

  // Estimator, corner noise, gates.
  LocaliserParams& l = p.localiser;
  std::string estimator = estimatorName(l.estimator);
  reader.get("estimator", &estimator);
  if (!parseEstimator(estimator, &l.estimator))
  {
    reader.fail("estimator", estimator, "must be 'fused' or 'best_tag'");
  }
  const auto positive = [&](const char* name, double* value)
  {
    reader.get(name, value);
    if (!(*value > 0.0))
    {
      reader.fail(name, std::to_string(*value), "must be > 0");
    }
  };
  const auto nonNegative = [&](const char* name, double* value)
  {
    reader.get(name, value);
    if (!(*value >= 0.0))
    {
      reader.fail(name, std::to_string(*value), "must be >= 0 (0 disables)");
    }
  };
  nonNegative("corner_sigma", &l.corner_sigma_px);
  nonNegative("min_decision_margin", &l.min_decision_margin);
  nonNegative("max_tag_reprojection_error", &l.max_tag_reprojection_px);
  nonNegative("max_distance", &l.max_distance);
  nonNegative("max_viewing_angle", &l.max_viewing_angle);
  nonNegative("min_border_distance", &l.min_border_distance_px);
  positive("outlier_threshold", &l.outlier_threshold_px);
  positive("hypothesis_gate", &l.hypothesis_gate_px);
  positive("hypothesis_chi2", &l.hypothesis_chi2);
  nonNegative("prior_max_age", &l.prior_max_age);
  positive("prior_translation_sigma", &l.prior_translation_sigma);
  positive("prior_rotation_sigma", &l.prior_rotation_sigma);
  positive("decisive_chi2", &l.decisive_chi2);
  positive("evidence_time", &l.evidence_time);
  positive("eq6_distance_scale", &l.weights.distance_scale);
  positive("eq6_angle_scale", &l.weights.angle_scale);
  reader.get("max_iterations", &l.max_iterations);
  if (l.max_iterations < 1)
  {
    reader.fail("max_iterations", std::to_string(l.max_iterations), "must be >= 1");
  }
  reader.get("max_hypotheses", &l.max_hypotheses);
  if (l.max_hypotheses < 1)
  {
    reader.fail("max_hypotheses", std::to_string(l.max_hypotheses), "must be >= 1");
  }
  reader.get("diagnostics_min_rate", &p.diagnostics_min_rate);
  min_rate_ = p.diagnostics_min_rate;
  if (!(min_rate_ >= 0.0))
  {
    reader.fail("diagnostics_min_rate", std::to_string(min_rate_), "must be >= 0 (Hz)");
  }
  return reader.ok();
}

bool LocalisationRos::loadMap(const std::string& path, std::string* message)
{
  TagMap map;
  std::string error;
  if (!loadTagMap(path, &map, &error))
  {
    *message = "map not loaded: " + error;
    map_error_ = *message;
    return false;
  }
  if (map.family != params_.detector.family)
  {
    *message = "map not loaded: " + path + ": family: the map's tags are " + map.family + " but ~tag_family is " +
               params_.detector.family;
    map_error_ = *message;
    return false;
  }
  if (map.tags.empty())
  {
    *message = "map not loaded: " + path + ": tags: the map has no tag";
    map_error_ = *message;
    return false;
  }
  if (map.world_frame != params_.world_frame && !warned_world_)
  {
    NODELET_WARN("%s names its world frame '%s' but ~world_frame is '%s': publishing in '%s'", path.c_str(),
                 map.world_frame.c_str(), params_.world_frame.c_str(), params_.world_frame.c_str());
    warned_world_ = true;
  }
  map_ = std::move(map);
  ++map_generation_;
  map_file_ = path;
  map_error_.clear();
  localiser_.reset();
  tracker_->setMap(*map_);
  broadcastMap();
  *message = "map " + path + " loaded: " + std::to_string(map_->tags.size()) + " tags";
  return true;
}

void LocalisationRos::broadcastMap()
{
  static_broadcaster_.sendTransform(tagTransforms(*map_, params_.world_frame, ros::Time::now()));  // one message
}

bool LocalisationRos::reloadMap(std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res)
{
  std::string path;
  pnh_.param<std::string>("map_path", path, params_.map_path);
  std::lock_guard<std::mutex> lock(mutex_);
  const bool had_map = map_.has_value();
  std::string message;
  res.success = loadMap(path, &message);  // leaves map_ as it was on failure
  if (res.success)
  {
    params_.map_path = path;
    res.message = message;
    NODELET_INFO("%s", message.c_str());
  }
  else
  {
    res.message = message + (had_map ? "; still using " + map_file_ : "; no map in use");
    NODELET_ERROR("%s", res.message.c_str());
  }
  return true;
}

std::shared_ptr<const CameraModel> LocalisationRos::cameraFor(const sensor_msgs::CameraInfo& info, std::string* error,
                                                              bool* changed)
{
  const CameraModel* camera = camera_cache_.get(info, error, changed);
  if (*changed)
  {
    // A new object (not assigned in place): a search in progress keeps the camera of its image.
    camera_ = camera ? std::make_shared<const CameraModel>(*camera) : nullptr;
  }
  return camera_;
}

void LocalisationRos::imageCallback(const sensor_msgs::ImageConstPtr& image,
                                    const sensor_msgs::CameraInfoConstPtr& info)
{
  // Nothing may escape into the manager's thread: OpenCV, Ceres, yaml-cpp, tf2, allocation failures. The frame is
  // dropped and reported with the input that caused it.
  std::string what;
  try
  {
    processImage(image, info);
    return;
  }
  catch (const std::bad_alloc& e)
  {
    what = std::string("out of memory (std::bad_alloc: ") + e.what() + ")";
  }
  catch (const std::exception& e)
  {
    what = e.what();
  }
  catch (...)
  {
    what = "unknown exception";
  }
  const std::string input = "image " + describeImage(*image) + "; camera_info " + std::to_string(info->width) + "x" +
                            std::to_string(info->height) + " " + info->distortion_model;
  NODELET_ERROR_THROTTLE(5.0, "frame dropped: %s (%s)", what.c_str(), input.c_str());
  std::lock_guard<std::mutex> lock(mutex_);
  ++frames_dropped_;
  last_problem_ = "frame dropped: " + what + " (" + input + ")";
}

bool LocalisationRos::prepareFrame(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info,
                                   Frame* frame)
{
  if (image->header.frame_id != params_.camera_frame && !warned_frame_)
  {
    NODELET_WARN(
        "images are in frame '%s' but ~camera_frame is '%s': using the image's frame for tf (fix the "
        "camera_frame / camera_mount args or the driver's frame_id); reported once",
        image->header.frame_id.c_str(), params_.camera_frame.c_str());
    warned_frame_ = true;
  }
  std::string error;
  bool camera_changed = false;
  frame->camera = cameraFor(*info, &error, &camera_changed);
  if (!frame->camera)
  {
    last_problem_ = error;
    if (camera_changed)
    {
      NODELET_ERROR_THROTTLE(5.0, "%s; no pose", error.c_str());  // once per camera_info (diagnostics keep saying it)
    }
    return false;
  }
  const CameraModel& camera = *frame->camera;
  if (static_cast<int>(image->width) != camera.width() || static_cast<int>(image->height) != camera.height())
  {
    last_problem_ = "image size differs from camera_info's";
    NODELET_ERROR_THROTTLE(5.0, "image %ux%u but camera_info says %dx%d; no pose", image->width, image->height,
                           camera.width(), camera.height());
    return false;
  }
  frame->gray = toMono8(image, &error);  // checks the image first (encoding, size, step, data)
  if (!frame->gray)
  {
    last_problem_ = error;
    NODELET_ERROR_THROTTLE(5.0, "%s; no pose (image %s)", error.c_str(), describeImage(*image).c_str());
    return false;
  }
  frame->image = image;
  frame->info = info;
  return true;
}

void LocalisationRos::processImage(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info)
{
  const auto t0 = std::chrono::steady_clock::now();
  std::lock_guard<std::mutex> lock(mutex_);
  ++frames_in_;
  input_rate_->tick();
  const auto finish = [&]()
  {
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    time_sum_ms_ += ms;
    time_max_ms_ = std::max(time_max_ms_, ms);
    ++time_count_;
  };
  auto frame = std::make_shared<Frame>();
  if (!prepareFrame(image, info, frame.get()))
  {
    finish();
    return;
  }
  const double stamp = image->header.stamp.toSec();
  if (!search_)
  {
    // The plain path (~tracking false): the full frame, here.
    const auto t_detect = std::chrono::steady_clock::now();
    const TrackedFrame tracked = tracker_->detect(frame->gray->image, *frame->camera, stamp);
    detect_sum_ms_ += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_detect).count();
    full_frames_ += tracked.full_frame;
    localise(*frame, tracked.detections);
    finish();
    return;
  }
  if (!map_)
  {
    // No map: nothing to track or localise; the tags are still reported (~detections) from a search now and then.
    last_problem_ = map_error_;
    if (tracker_->searchDue(stamp) && startSearch(frame, FullFrameSearch::Purpose::kAcquire))
    {
      tracker_->searchStarted(stamp);
    }
    finish();
    return;
  }
  const auto t_detect = std::chrono::steady_clock::now();
  const TrackedFrame tracked = tracker_->track(frame->gray->image, *frame->camera, stamp);
  detect_sum_ms_ += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_detect).count();
  windows_ += tracked.windows.size();
  full_res_windows_ +=
      static_cast<unsigned long>(std::count(tracked.window_full_res.begin(), tracked.window_full_res.end(), true));
  seeded_windows_ += static_cast<unsigned long>(tracked.seeded);
  if (tracked.needs_search)
  {
    acquire(*frame, tracked.lost);
    finish();
    return;
  }
  localise(*frame, tracked.detections);
  finish();
  // The periodic full-frame search for tags the tracking does not cover, in the background.
  if (tracker_->searchDue(stamp) && startSearch(frame, FullFrameSearch::Purpose::kSeed))
  {
    tracker_->searchStarted(stamp);
  }
}

void LocalisationRos::acquire(const Frame& frame, bool lost)
{
  // Nothing tracked (start, loss, stale pose): this frame's full frame, here, so that it and every frame after it gets
  // its pose whatever the load (the first pose after a loss comes late by one full frame, and the frames queued
  // behind it by less). The background search below never runs here.
  lost_frames_ += lost;
  ++acquisitions_;
  ++full_frames_;
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<Detection> detections =
      tracker_->fullFrameDetector().detect(frame.gray->image, cv::Rect(), frame.camera.get());
  detect_sum_ms_ += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  tracker_->searchStarted(frame.image->header.stamp.toSec());  // a full frame just ran: no background one due
  localise(frame, detections);
}

bool LocalisationRos::startSearch(const std::shared_ptr<const Frame>& frame, FullFrameSearch::Purpose purpose)
{
  FullFrameSearch::Job job;
  job.gray = frame->gray->image;
  job.owner = frame;  // keeps the message (the pixels of a mono8 image) alive
  job.frame = frame;
  job.camera = frame->camera;
  job.stamp = frame->image->header.stamp.toSec();
  job.purpose = purpose;
  job.generation = map_generation_;
  if (!search_->submit(std::move(job)))
  {
    return false;
  }
  ++searches_;
  return true;
}

void LocalisationRos::searchDone(FullFrameSearch::Result&& result)
{
  const auto frame = std::static_pointer_cast<const Frame>(result.job.frame);
  try
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++full_frames_;
    search_sum_ms_ += result.detect_ms;
    search_max_ms_ = std::max(search_max_ms_, result.detect_ms);
    ++search_count_;
    if (!result.error.empty())
    {
      last_problem_ = "full-frame search failed: " + result.error + " (image " + describeImage(*frame->image) + ")";
      NODELET_ERROR_THROTTLE(5.0, "%s", last_problem_.c_str());
      return;
    }
    if (result.job.generation != map_generation_)
    {
      ++stale_results_;  // searched under the previous map
      return;
    }
    if (result.job.purpose == FullFrameSearch::Purpose::kSeed)
    {
      tracker_->addSeeds(result.detections, result.job.stamp);
      return;
    }
    if (map_ && result.job.stamp <= last_pose_stamp_)
    {
      ++stale_results_;  // a newer image got a pose meanwhile: an older one now would go back in time
      return;
    }
    late_poses_ += localise(*frame, result.detections);
  }
  catch (const std::exception& e)
  {
    NODELET_ERROR_THROTTLE(5.0, "full-frame search result dropped: %s (image %s)", e.what(),
                           describeImage(*frame->image).c_str());
  }
}

bool LocalisationRos::mountOf(const Frame& frame, Eigen::Isometry3d* T_base_cam)
{
  const std_msgs::Header& h = frame.image->header;
  try
  {
    *T_base_cam = tf2::transformToEigen(tf_buffer_.lookupTransform(params_.base_frame, h.frame_id, h.stamp));
    return true;
  }
  catch (const tf2::TransformException& ex)
  {
    last_problem_ = std::string("tf ") + params_.base_frame + " <- " + h.frame_id + ": " + ex.what();
    NODELET_WARN_THROTTLE(5.0, "no camera mount %s <- %s: %s; no pose", params_.base_frame.c_str(), h.frame_id.c_str(),
                          ex.what());
    return false;
  }
}

bool LocalisationRos::localise(const Frame& frame, const std::vector<Detection>& detections)
{
  const auto t0 = std::chrono::steady_clock::now();
  const CameraModel& camera = *frame.camera;
  const double stamp = frame.image->header.stamp.toSec();
  std::vector<TagObservation> observations;
  std::vector<int> observation_of(detections.size(), -1);
  std::vector<std::optional<TagObservation>> poses(detections.size());
  bool map_tag_seen = false;
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    const MapTag* tag = nullptr;
    if (map_)
    {
      const auto it = map_->tags.find(detections[i].id);
      tag = it != map_->tags.end() ? &it->second : nullptr;
    }
    map_tag_seen = map_tag_seen || tag;
    poses[i] = estimateTagPose(detections[i], tag ? tag->size : params_.tag_size, camera);
    if (poses[i])
    {
      observation_of[i] = static_cast<int>(observations.size());
      observations.push_back(*poses[i]);
    }
  }
  last_tags_seen_ = static_cast<int>(detections.size());
  last_tags_used_ = 0;

  PoseEstimate estimate;
  Eigen::Isometry3d T_base_cam;
  if (map_ && map_tag_seen && mountOf(frame, &T_base_cam))
  {
    estimate = localiser_.estimate(observations, *map_, camera, T_base_cam, stamp);
    if (estimate.valid)
    {
      tracker_->update(estimate.T_world_cam, stamp);
      ambiguous_ += estimate.ambiguous;
    }
    else
    {
      last_problem_ = estimate.message;
      NODELET_WARN_THROTTLE(5.0, "no pose: %s", estimate.message.c_str());
    }
  }
  estimate_sum_ms_ += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  publishDetections(frame, detections, poses, observation_of, estimate);
  if (estimate.valid)
  {
    publishPose(frame, estimate);
    return true;
  }
  frames_with_map_tag_no_pose_ += map_tag_seen;
  return false;
}

void LocalisationRos::publishDetections(const Frame& frame, const std::vector<Detection>& detections,
                                        const std::vector<std::optional<TagObservation>>& poses,
                                        const std::vector<int>& observation_of, const PoseEstimate& estimate)
{
  // ~detections: every tag seen, in the map or not.
  const tagloc_msgs::TagDetectionArrayPtr array = boost::make_shared<tagloc_msgs::TagDetectionArray>();
  array->header = frame.image->header;
  array->detections.reserve(detections.size());
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    const MapTag* tag = nullptr;
    if (map_)
    {
      const auto it = map_->tags.find(detections[i].id);
      tag = it != map_->tags.end() ? &it->second : nullptr;
    }
    tagloc_msgs::TagDetection d =
        toDetectionMsg(detections[i], poses[i] ? &*poses[i] : nullptr, tag ? tag->size : params_.tag_size);
    d.in_map = tag != nullptr;
    const int o = observation_of[i];
    if (estimate.valid && o >= 0 && o < static_cast<int>(estimate.tags.size()))
    {
      const TagReport& r = estimate.tags[o];
      d.used = r.status == TagStatus::kUsed;
      if (r.status == TagStatus::kOutlier)
      {
        ++outliers_;
        NODELET_WARN_THROTTLE(5.0, "tag %d dropped: %s", r.id, r.reason.c_str());
      }
    }
    array->detections.push_back(d);
  }
  detections_pub_.publish(array);
}

void LocalisationRos::publishPose(const Frame& frame, const PoseEstimate& estimate)
{
  last_tags_used_ = estimate.num_used;
  const geometry_msgs::PoseWithCovarianceStampedPtr pose =
      boost::make_shared<geometry_msgs::PoseWithCovarianceStamped>();
  pose->header.stamp = frame.image->header.stamp;
  pose->header.frame_id = params_.world_frame;
  pose->pose.pose = toPoseMsg(estimate.T_world_base);
  for (int r = 0; r < 6; ++r)
  {
    for (int c = 0; c < 6; ++c)
    {
      pose->pose.covariance[6 * r + c] = estimate.covariance(r, c);
    }
  }
  pose_pub_.publish(pose);
  output_rate_->tick();
  ++frames_with_pose_;
  last_pose_stamp_ = frame.image->header.stamp.toSec();
  if (params_.publish_tf)
  {
    publishTf(estimate.T_world_base, frame.image->header.stamp);
  }
  // ~path: appended here, published by publishPath() at most path_publish_rate times a second.
  geometry_msgs::PoseStamped ps;
  ps.header = pose->header;
  ps.pose = pose->pose.pose;
  path_.push_back(ps);
  while (params_.path_max_length > 0 && static_cast<int>(path_.size()) > params_.path_max_length)
  {
    path_.pop_front();
  }
  path_changed_ = true;
}

void LocalisationRos::publishTf(const Eigen::Isometry3d& T_world_base, const ros::Time& stamp)
{
  if (params_.odom_frame.empty())
  {
    tf_broadcaster_.sendTransform(toTransformMsg(T_world_base, params_.world_frame, params_.base_frame, stamp));
    return;
  }
  // REP-105: world -> odom = (world -> base) * (base -> odom).
  try
  {
    const Eigen::Isometry3d T_base_odom =
        tf2::transformToEigen(tf_buffer_.lookupTransform(params_.base_frame, params_.odom_frame, stamp));
    tf_broadcaster_.sendTransform(
        toTransformMsg(T_world_base * T_base_odom, params_.world_frame, params_.odom_frame, stamp));
  }
  catch (const tf2::TransformException& ex)
  {
    NODELET_WARN_THROTTLE(5.0, "no %s <- %s at the image time: %s; %s -> %s not published", params_.base_frame.c_str(),
                          params_.odom_frame.c_str(), ex.what(), params_.world_frame.c_str(),
                          params_.odom_frame.c_str());
  }
}

void LocalisationRos::publishPath(const ros::SteadyTimerEvent&)
{
  const nav_msgs::PathPtr path = boost::make_shared<nav_msgs::Path>();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!path_changed_)
    {
      return;
    }
    path_changed_ = false;
    path->header.frame_id = params_.world_frame;
    path->header.stamp = path_.back().header.stamp;
    path->poses.assign(path_.begin(), path_.end());
  }
  path_pub_.publish(path);  // serialised outside the lock (latched: serialised even with no subscriber)
}

void LocalisationRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  std::lock_guard<std::mutex> lock(mutex_);
  if (!map_)
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::ERROR, "no map: " + map_error_);
  }
  else if (frames_in_ == 0)
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no image received");
  }
  else if (frames_with_map_tag_no_pose_ > 0 && frames_with_pose_ == 0)
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::WARN, "map tags seen but no pose: " + last_problem_);
  }
  else
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::OK, "localising");
  }
  stat.add("estimator", estimatorName(params_.localiser.estimator));
  stat.add("map", map_ ? map_file_ : std::string("none"));
  stat.add("map tags", map_ ? map_->tags.size() : 0u);
  stat.add("frames in", frames_in_);
  stat.add("frames with pose", frames_with_pose_);
  stat.add("frames without pose", frames_in_ - std::min(frames_in_, frames_with_pose_));
  stat.add("frames dropped (exception)", frames_dropped_);
  stat.add("frames with a map tag but no pose", frames_with_map_tag_no_pose_);
  stat.add("ambiguous frames (pose published with the mixture covariance)", ambiguous_);
  stat.add("tags dropped as outliers", outliers_);
  stat.add("tags seen (last frame)", last_tags_seen_);
  stat.add("tags used (last frame)", last_tags_used_);
  stat.add("per-frame time mean (ms)", time_count_ ? time_sum_ms_ / static_cast<double>(time_count_) : 0.0);
  stat.add("per-frame time max (ms)", time_max_ms_);
  stat.add("detection time mean (ms)", time_count_ ? detect_sum_ms_ / static_cast<double>(time_count_) : 0.0);
  stat.add("tag poses + estimator time mean (ms)",
           time_count_ ? estimate_sum_ms_ / static_cast<double>(time_count_) : 0.0);
  stat.add("tracking", params_.tracker.enabled);
  stat.add("full-frame detections", full_frames_);
  stat.add("full-frame searches started (search thread)", searches_);
  stat.add("acquisitions (search for a frame with nothing tracked)", acquisitions_);
  stat.add("poses from an acquisition (late)", late_poses_);
  stat.add("search results dropped (older than a pose, or of a previous map)", stale_results_);
  stat.add("full-frame search time mean (ms)",
           search_count_ ? search_sum_ms_ / static_cast<double>(search_count_) : 0.0);
  stat.add("full-frame search time max (ms)", search_max_ms_);
  stat.add("windows searched", windows_);
  stat.add("windows at full resolution (small tags)", full_res_windows_);
  stat.add("windows from search seeds", seeded_windows_);
  stat.add("tracking losses (windows found no map tag)", lost_frames_);
  stat.add("last problem", last_problem_);
  time_sum_ms_ = 0.0;
  time_max_ms_ = 0.0;
  detect_sum_ms_ = 0.0;
  estimate_sum_ms_ = 0.0;
  time_count_ = 0;
  search_sum_ms_ = 0.0;
  search_max_ms_ = 0.0;
  search_count_ = 0;
}

}  // namespace tagloc
