#include "tagloc_localisation/localisation_ros.h"

#include <cv_bridge/cv_bridge.h>
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <nav_msgs/Odometry.h>
#include <nodelet/nodelet.h>  // NODELET_* logging macros (named after getName())
#include <tagloc_msgs/TagDetectionArray.h>
#include <tf2_eigen/tf2_eigen.h>

#include <algorithm>
#include <boost/make_shared.hpp>
#include <chrono>
#include <cstdio>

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
  odometry_ = OdometryFilter(params_.odometry_filter);
  std::string error;
  pipeline_ = LocalisationPipeline::create(
      params_, [this](const PipelineFrame& f, Eigen::Isometry3d* T, std::string* e) { return mountOf(f, T, e); },
      [this](const PipelineResult& r) { publish(r); }, &error);
  if (!pipeline_)
  {
    NODELET_FATAL("tagloc localisation: detector parameters rejected: %s; nothing is subscribed", error.c_str());
    return;
  }
  startTf();
  advertise();
  loadFirstMap();
  startDiagnostics();
  if (!params_.imu_topic.empty())
  {
    imu_buffer_ = AttitudeBuffer(2.0, params_.imu_max_gap);
    imu_sub_ = nh_.subscribe(params_.imu_topic, 200, &LocalisationRos::imuCallback, this);
    NODELET_INFO("tagloc localisation: IMU attitude on %s (a prior with a map that has gravity)%s",
                 imu_sub_.getTopic().c_str(), params_.odometry ? "; its rates drive ~odometry" : "");
    if (params_.odometry)
    {
      odometry_pub_ = pnh_.advertise<nav_msgs::Odometry>("odometry", 200);
      if (!params_.pressure_topic.empty())
      {
        pressure_sub_ = nh_.subscribe(params_.pressure_topic, 50, &LocalisationRos::pressureCallback, this);
        NODELET_INFO("tagloc localisation: depth from %s in ~odometry", pressure_sub_.getTopic().c_str());
      }
    }
  }
  else if (!params_.pressure_topic.empty())
  {
    NODELET_WARN("tagloc localisation: ~pressure_topic %s is used only with ~imu_topic (for ~odometry): ignored",
                 params_.pressure_topic.c_str());
  }
  it_ = std::make_unique<image_transport::ImageTransport>(nh_);
  const image_transport::TransportHints hints("raw", ros::TransportHints(), pnh_);
  camera_sub_ = it_->subscribeCamera("image", static_cast<uint32_t>(params_.queue_size),
                                     &LocalisationRos::imageCallback, this, hints);
  ok_ = true;
  // The service last: the manager's threads serve it while this constructor still runs, so a client that finds
  // ~reload_map must find the nodelet whole (a reload racing the first map's load could write the static tf
  // broadcaster from two threads).
  reload_srv_ = pnh_.advertiseService("reload_map", &LocalisationRos::reloadMap, this);
  NODELET_INFO("tagloc localisation: estimator %s, images on %s, %s -> %s", params_.estimator.c_str(),
               camera_sub_.getTopic().c_str(), params_.world_frame.c_str(),
               (params_.odom_frame.empty() ? params_.base_frame : params_.odom_frame).c_str());
}

LocalisationRos::~LocalisationRos()
{
  pipeline_.reset();  // joins the search thread before anything its result would touch goes away
}

bool LocalisationRos::readParameters()
{
  // A parameter not set keeps its default; one of the wrong type (e.g. a string for a double) is FATAL, naming it
  // and its value, like one out of range.
  ParameterReader reader(pnh_, name_, "");
  params_.map_path = defaultMapPath();
  visitParameters(params_, [&](const char* name, auto& value) { reader.get(name, &value); });
  for (const ParameterError& e : checkParameters(params_))
  {
    reader.fail(e.name, e.value, e.why);
  }
  finalise(&params_);
  min_rate_ = params_.diagnostics_min_rate;
  path_ = PoseHistory<geometry_msgs::PoseStamped>(params_.path_max_length);
  return reader.ok();
}

void LocalisationRos::startTf()
{
  // tf on its own queue and thread (see tf_queue_); tf2's own listener thread would poll at 100 Hz.
  ros::NodeHandle tf_nh(nh_);
  tf_nh.setCallbackQueue(&tf_queue_);
  tf_listener_ = std::make_unique<tf2_ros::TransformListener>(tf_buffer_, tf_nh, false);
  tf_thread_ = std::make_unique<QueueThread>(&tf_queue_);
}

void LocalisationRos::advertise()
{
  // Queues of 100: the frames behind a slow one (an acquisition) come out in a burst; none may be dropped.
  pose_pub_ = pnh_.advertise<geometry_msgs::PoseWithCovarianceStamped>("pose", 100);
  path_pub_ = pnh_.advertise<nav_msgs::Path>("path", 1, true);
  detections_pub_ = pnh_.advertise<tagloc_msgs::TagDetectionArray>("detections", 100);
  // the last poses of a run: started when a pose could not be published at once, stopped once they are (an idle
  // nodelet has no timer running)
  path_tail_timer_ = nh_.createSteadyTimer(
      ros::WallDuration(1.0 / params_.path_publish_rate),
      [this](const ros::SteadyTimerEvent&)
      {
        {
          std::lock_guard<std::mutex> lock(path_mutex_);  // start() may come from the search thread's late result
          path_tail_timer_.stop();
        }
        publishPathIfDue();
      },
      false, false);
}

void LocalisationRos::loadFirstMap()
{
  std::string message;
  if (loadMap(params_.map_path, &message))
  {
    NODELET_INFO("%s", message.c_str());
    return;
  }
  NODELET_ERROR(
      "%s; no pose until a map loads (write or fix the file, or set ~map_path, then call ~reload_map); "
      "reported once, then in diagnostics",
      message.c_str());
}

void LocalisationRos::startDiagnostics()
{
  updater_.setHardwareID("tagloc_localisation");
  input_rate_ = std::make_unique<diagnostic_updater::FrequencyStatus>(
      diagnostic_updater::FrequencyStatusParam(&min_rate_, &max_rate_, 0.1, 10), "input images");
  output_rate_ = std::make_unique<diagnostic_updater::FrequencyStatus>(
      diagnostic_updater::FrequencyStatusParam(&min_rate_, &max_rate_, 0.1, 10), "output poses");
  updater_.add(*input_rate_);
  updater_.add(*output_rate_);
  updater_.add("localisation", this, &LocalisationRos::diagnose);
  diag_timer_ = nh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { updater_.update(); });
}

bool LocalisationRos::loadMap(const std::string& path, std::string* message)
{
  std::string warning;
  const bool loaded = pipeline_->loadMap(path, message, &warning);
  if (!warning.empty())
  {
    NODELET_WARN("%s", warning.c_str());
  }
  if (loaded)
  {
    const std::optional<TagMap> map = pipeline_->map();
    static_broadcaster_.sendTransform(tagTransforms(*map, params_.world_frame, ros::Time::now()));
    // a new map is a new world frame: the odometry starts again from its first pose
    std::lock_guard<std::mutex> lock(odometry_mutex_);
    odometry_map_ = map;
    odometry_.setGravity(map->gravity ? std::optional<Eigen::Vector3d>(map->gravity->down) : std::nullopt);
    odometry_.setReferenceDepth(
        map->reference_depth ? std::optional<double>(map->reference_depth->depth) : std::nullopt,
        map->reference_depth ? map->reference_depth->sigma : 0.0);
  }
  return loaded;
}

bool LocalisationRos::reloadMap(std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res)
{
  std::string path;
  pnh_.param<std::string>("map_path", path, params_.map_path);
  const std::string old_file = pipeline_->mapFile();
  std::string message;
  res.success = loadMap(path, &message);  // leaves the map as it was on failure
  if (res.success)
  {
    params_.map_path = path;
    res.message = message;
    NODELET_INFO("%s", message.c_str());
  }
  else
  {
    res.message = message + (old_file.empty() ? "; no map in use" : "; still using " + old_file);
    NODELET_ERROR("%s", res.message.c_str());
  }
  return true;
}

void LocalisationRos::imageCallback(const sensor_msgs::ImageConstPtr& image,
                                    const sensor_msgs::CameraInfoConstPtr& info)
{
  // Nothing may escape into the manager's thread: OpenCV, Ceres, yaml-cpp, tf2, allocation failures. The frame is
  // dropped and reported with the input that caused it.
  input_rate_->tick();
  std::string what;
  try
  {
    if (const auto frame = makeFrame(image, info))
    {
      pipeline_->process(frame);
    }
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
  pipeline_->dropped("frame dropped: " + what + " (" + input + ")");
}

std::shared_ptr<const PipelineFrame> LocalisationRos::makeFrame(const sensor_msgs::ImageConstPtr& image,
                                                                const sensor_msgs::CameraInfoConstPtr& info)
{
  auto frame = std::make_shared<PipelineFrame>();
  if (image->header.frame_id != params_.camera_frame && !warned_frame_)
  {
    NODELET_WARN(
        "images are in frame '%s' but ~camera_frame is '%s': using the image's frame for tf (fix the "
        "camera_frame / camera_mount args or the driver's frame_id); reported once",
        image->header.frame_id.c_str(), params_.camera_frame.c_str());
    warned_frame_ = true;
  }
  std::string error;
  bool changed = false;
  const CameraModel* camera = camera_cache_.get(*info, &error, &changed);
  if (changed)
  {
    // A new object (not assigned in place): a search in progress keeps the camera of its image.
    camera_ = camera ? std::make_shared<const CameraModel>(*camera) : nullptr;
    if (!camera_)
    {
      NODELET_ERROR_THROTTLE(5.0, "%s; no pose", error.c_str());  // once per camera_info (diagnostics keep saying it)
    }
  }
  if (!camera_)
  {
    pipeline_->rejected(error);
    return nullptr;
  }
  if (static_cast<int>(image->width) != camera_->width() || static_cast<int>(image->height) != camera_->height())
  {
    pipeline_->rejected("image size differs from camera_info's");
    NODELET_ERROR_THROTTLE(5.0, "image %ux%u but camera_info says %dx%d; no pose", image->width, image->height,
                           camera_->width(), camera_->height());
    return nullptr;
  }
  auto messages = std::make_shared<Messages>();
  messages->gray = toMono8(image, &error);  // checks the image first (encoding, size, step, data)
  if (!messages->gray)
  {
    pipeline_->rejected(error);
    NODELET_ERROR_THROTTLE(5.0, "%s; no pose (image %s)", error.c_str(), describeImage(*image).c_str());
    return nullptr;
  }
  messages->image = image;
  messages->info = info;
  frame->gray = messages->gray->image;
  frame->user = messages;
  frame->camera = camera_;
  frame->stamp = image->header.stamp.toSec();
  frame->frame_id = image->header.frame_id;
  if (imu_sub_)
  {
    frame->imu = imuAttitudeAt(image->header);
  }
  return frame;
}

void LocalisationRos::imuCallback(const sensor_msgs::ImuConstPtr& msg)
{
  AttitudeSample sample;
  std::string why;
  bool ok = attitudeSampleOf(*msg, &sample, &why);
  {
    std::lock_guard<std::mutex> lock(imu_mutex_);
    ++imu_messages_;
    if (ok && !imu_buffer_.add(sample))
    {
      ok = false;
      why = "stamp not newer than the previous one";
    }
    if (ok)
    {
      imu_frame_ = msg->header.frame_id;
    }
    else
    {
      ++imu_refused_;
      NODELET_WARN_THROTTLE(10.0, "IMU attitude on %s at %.3f ignored: %s", imu_sub_.getTopic().c_str(),
                            msg->header.stamp.toSec(), why.c_str());
    }
  }
  if (odometry_pub_)
  {
    // the rates drive the odometry whether or not the message has an attitude
    odometryStep(*msg, ok ? std::optional<Eigen::Vector3d>(downInImu(sample.q_G_imu)) : std::nullopt);
  }
}

void LocalisationRos::odometryStep(const sensor_msgs::Imu& msg, const std::optional<Eigen::Vector3d>& down_imu)
{
  if (msg.angular_velocity_covariance[0] == -1.0 || msg.linear_acceleration_covariance[0] == -1.0)
  {
    std::lock_guard<std::mutex> lock(odometry_mutex_);
    ++imu_without_rates_;
    NODELET_WARN_THROTTLE(10.0,
                          "IMU message on %s has no angular velocity or linear acceleration (covariance[0] = "
                          "-1): no ~odometry",
                          imu_sub_.getTopic().c_str());
    return;
  }
  Eigen::Isometry3d T_base_imu;
  if (!sensorMount(msg.header.frame_id, &T_base_imu))
  {
    return;
  }
  InertialReading r;
  r.stamp = msg.header.stamp.toSec();
  r.angular_velocity = Eigen::Vector3d(msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z);
  r.linear_acceleration =
      Eigen::Vector3d(msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z);
  r.down_imu = down_imu;
  std::optional<OdometryEstimate> estimate;
  {
    std::lock_guard<std::mutex> lock(odometry_mutex_);
    odometry_.setImuMount(T_base_imu);
    if (!odometry_.addReading(r))
    {
      NODELET_WARN_THROTTLE(10.0, "IMU message on %s at %.3f not used by ~odometry (not finite, or not newer)",
                            imu_sub_.getTopic().c_str(), r.stamp);
      return;
    }
    estimate = odometry_.estimate();
    odometry_running_ = estimate.has_value();
    // one message per stamp, in order: a pose stamped after the newest IMU message (the IMU late) moves the estimate
    // past the readings that follow it
    if (estimate && !(estimate->stamp > odometry_stamp_))
    {
      estimate.reset();
    }
    if (estimate)
    {
      odometry_stamp_ = estimate->stamp;
    }
  }
  if (estimate)
  {
    publishOdometry(*estimate);
  }
}

bool LocalisationRos::sensorMount(const std::string& frame, Eigen::Isometry3d* T_base_frame)
{
  {
    std::lock_guard<std::mutex> lock(odometry_mutex_);
    const auto it = sensor_mounts_.find(frame);
    if (it != sensor_mounts_.end())
    {
      *T_base_frame = it->second;
      return true;
    }
  }
  try
  {
    *T_base_frame = tf2::transformToEigen(tf_buffer_.lookupTransform(params_.base_frame, frame, ros::Time(0)));
  }
  catch (const tf2::TransformException& ex)
  {
    NODELET_WARN_THROTTLE(5.0, "no sensor mount %s <- %s: %s; not used by ~odometry", params_.base_frame.c_str(),
                          frame.c_str(), ex.what());
    return false;
  }
  std::lock_guard<std::mutex> lock(odometry_mutex_);
  sensor_mounts_[frame] = *T_base_frame;
  return true;
}

void LocalisationRos::pressureCallback(const sensor_msgs::FluidPressureConstPtr& msg)
{
  Eigen::Isometry3d T_base_sensor;
  const bool mounted = sensorMount(msg->header.frame_id, &T_base_sensor);
  std::lock_guard<std::mutex> lock(odometry_mutex_);
  ++pressure_messages_;
  if (!mounted || !std::isfinite(msg->fluid_pressure))
  {
    ++pressure_refused_;
    return;
  }
  odometry_.setPressureSensor(T_base_sensor.translation());
  const OdometryUpdate u =
      odometry_.addDepth(msg->header.stamp.toSec(),
                         depthFromPressure(msg->fluid_pressure, params_.surface_pressure, params_.water_density),
                         waterColumn(params_.pressure_sigma, params_.water_density));
  if (u == OdometryUpdate::kTooLate || u == OdometryUpdate::kIgnored)
  {
    ++pressure_refused_;
  }
}

void LocalisationRos::publishOdometry(const OdometryEstimate& e)
{
  const nav_msgs::OdometryPtr odom = boost::make_shared<nav_msgs::Odometry>();
  odom->header.stamp = ros::Time(e.stamp);
  odom->header.frame_id = params_.world_frame;
  odom->child_frame_id = params_.base_frame;
  odom->pose.pose = toPoseMsg(e.T_world_base);
  odom->twist.twist.linear.x = e.linear_velocity.x();
  odom->twist.twist.linear.y = e.linear_velocity.y();
  odom->twist.twist.linear.z = e.linear_velocity.z();
  odom->twist.twist.angular.x = e.angular_velocity.x();
  odom->twist.twist.angular.y = e.angular_velocity.y();
  odom->twist.twist.angular.z = e.angular_velocity.z();
  for (int r = 0; r < 6; ++r)
  {
    for (int c = 0; c < 6; ++c)
    {
      odom->pose.covariance[6 * r + c] = e.pose_covariance(r, c);
      odom->twist.covariance[6 * r + c] = e.twist_covariance(r, c);
    }
  }
  odometry_pub_.publish(odom);
  if (params_.publish_tf && params_.odometry_tf)
  {
    publishTf(e.T_world_base, odom->header.stamp);
  }
}

std::optional<ImuAttitude> LocalisationRos::imuAttitudeAt(const std_msgs::Header& image)
{
  std::optional<Eigen::Quaterniond> q;
  std::string imu_frame;
  {
    std::lock_guard<std::mutex> lock(imu_mutex_);
    q = imu_buffer_.attitudeAt(image.stamp.toSec());
    imu_frame = imu_frame_;
  }
  if (!q)
  {
    return std::nullopt;
  }
  auto it = imu_mounts_.find(image.frame_id + " " + imu_frame);
  if (it == imu_mounts_.end())
  {
    try
    {
      const Eigen::Isometry3d T_cam_imu =
          tf2::transformToEigen(tf_buffer_.lookupTransform(image.frame_id, imu_frame, ros::Time(0)));
      it = imu_mounts_.emplace(image.frame_id + " " + imu_frame, T_cam_imu.linear()).first;
    }
    catch (const tf2::TransformException& ex)
    {
      NODELET_WARN_THROTTLE(5.0, "no IMU mount %s <- %s: %s; no attitude prior", image.frame_id.c_str(),
                            imu_frame.c_str(), ex.what());
      return std::nullopt;
    }
  }
  ImuAttitude a;
  a.q_G_imu = *q;
  a.R_cam_imu = it->second;
  return a;
}

bool LocalisationRos::mountOf(const PipelineFrame& frame, Eigen::Isometry3d* T_base_cam, std::string* error)
{
  const std_msgs::Header& h = std::static_pointer_cast<const Messages>(frame.user)->image->header;
  const std::string& camera_frame = h.frame_id;
  try
  {
    *T_base_cam = tf2::transformToEigen(tf_buffer_.lookupTransform(params_.base_frame, camera_frame, h.stamp));
    return true;
  }
  catch (const tf2::TransformException& ex)
  {
    *error = std::string("tf ") + params_.base_frame + " <- " + camera_frame + ": " + ex.what();
    NODELET_WARN_THROTTLE(5.0, "no camera mount %s <- %s: %s; no pose", params_.base_frame.c_str(),
                          camera_frame.c_str(), ex.what());
    return false;
  }
}

void LocalisationRos::publish(const PipelineResult& result)
{
  const auto& messages = *std::static_pointer_cast<const Messages>(result.frame->user);
  try
  {
    if (!result.error.empty())
    {
      NODELET_ERROR_THROTTLE(5.0, "full-frame search failed: %s (image %s)", result.error.c_str(),
                             describeImage(*messages.image).c_str());
      return;
    }
    if (!result.refused.empty())
    {
      NODELET_ERROR_THROTTLE(5.0, "%s (image %s)", result.refused.c_str(), describeImage(*messages.image).c_str());
      return;
    }
    publishDetections(messages.image->header, result);
    if (result.estimate.valid)
    {
      PoseEstimate published = result.estimate;
      if (odometry_pub_)
      {
        std::lock_guard<std::mutex> lock(odometry_mutex_);
        // the image's own pose: the odometry takes each image as independent of the others
        std::optional<OdometryEstimate> at_image;
        const OdometryUpdate u = odometry_.addPose(
            messages.image->header.stamp.toSec(), result.estimate.image_T_world_base, result.estimate.image_covariance,
            params_.pose_from_odometry ? &at_image : nullptr, result.estimate.num_used);
        if (const std::optional<OdometryEstimate> as_pose =
                poseFromOdometry(u, at_image, result.estimate.image_covariance))
        {
          published.T_world_base = as_pose->T_world_base;
          published.covariance = as_pose->pose_covariance;
        }
      }
      publishPose(messages.image->header, published);
    }
    else
    {
      if (!result.estimate.message.empty())
      {
        NODELET_WARN_THROTTLE(5.0, "no pose: %s", result.estimate.message.c_str());
      }
      // (not for a background search's late result: a newer image may have had its pose)
      const std::optional<PoseEstimate> predicted = result.late ? std::nullopt : predictedPose(*result.frame);
      if (predicted)
      {
        publishPose(messages.image->header, *predicted);
      }
    }
  }
  catch (const std::exception& e)
  {
    NODELET_ERROR_THROTTLE(5.0, "result not published: %s (image %s)", e.what(),
                           describeImage(*messages.image).c_str());
  }
}

std::optional<PoseEstimate> LocalisationRos::predictedPose(const PipelineFrame& frame)
{
  if (!odometry_pub_ || !params_.pose_from_odometry || !(params_.predicted_pose_max_sigma > 0.0) || !frame.camera)
  {
    return std::nullopt;
  }
  Eigen::Isometry3d T_base_cam;
  std::string error;
  if (!mountOf(frame, &T_base_cam, &error))
  {
    return std::nullopt;
  }
  std::lock_guard<std::mutex> lock(odometry_mutex_);
  const std::optional<OdometryEstimate> prediction = odometry_.estimateAt(frame.stamp);
  if (!prediction || !odometry_map_)
  {
    return std::nullopt;
  }
  const int in_view =
      mapTagsInView(*odometry_map_, *frame.camera, prediction->T_world_base * T_base_cam, params_.tracker.min_tag_px);
  const std::optional<OdometryEstimate> as_pose =
      poseWithoutImagePose(prediction, in_view, params_.predicted_pose_max_sigma);
  if (!as_pose)
  {
    return std::nullopt;
  }
  PoseEstimate e;
  e.valid = true;
  e.T_world_base = as_pose->T_world_base;
  e.covariance = as_pose->pose_covariance;
  ++predicted_poses_;
  return e;
}

void LocalisationRos::publishDetections(const std_msgs::Header& header, const PipelineResult& result)
{
  // ~detections: every tag seen, in the map or not.
  const tagloc_msgs::TagDetectionArrayPtr array = boost::make_shared<tagloc_msgs::TagDetectionArray>();
  array->header = header;
  array->detections.reserve(result.tags.size());
  for (const PipelineTag& tag : result.tags)
  {
    tagloc_msgs::TagDetection d = toDetectionMsg(tag.detection, tag.pose ? &*tag.pose : nullptr, tag.size);
    d.in_map = tag.in_map;
    d.used = tag.used;
    if (tag.status == TagStatus::kOutlier)
    {
      NODELET_WARN_THROTTLE(5.0, "tag %d dropped: %s", tag.detection.id, tag.reason.c_str());
    }
    array->detections.push_back(d);
  }
  detections_pub_.publish(array);
}

void LocalisationRos::publishPose(const std_msgs::Header& header, const PoseEstimate& estimate)
{
  const geometry_msgs::PoseWithCovarianceStampedPtr pose =
      boost::make_shared<geometry_msgs::PoseWithCovarianceStamped>();
  pose->header.stamp = header.stamp;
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
  bool odometry_tf = false;
  if (params_.odometry_tf && odometry_pub_)
  {
    std::lock_guard<std::mutex> lock(odometry_mutex_);
    odometry_tf = odometry_running_;  // the tf comes from ~odometry while it runs
  }
  if (params_.publish_tf && !odometry_tf)
  {
    publishTf(estimate.T_world_base, header.stamp);
  }
  // ~path: appended here, published at most path_publish_rate times a second: here when due, else by the tail timer
  // (no timer runs while no pose comes: an idle nodelet pays for every thread that wakes).
  geometry_msgs::PoseStamped ps;
  ps.header = pose->header;
  ps.pose = pose->pose.pose;
  {
    std::lock_guard<std::mutex> lock(path_mutex_);
    path_.add(ps);
  }
  publishPathIfDue();
}

void LocalisationRos::publishTf(const Eigen::Isometry3d& T_world_base, const ros::Time& stamp)
{
  if (params_.odom_frame.empty())
  {
    tf_broadcaster_.sendTransform(toTransformMsg(T_world_base, params_.world_frame, params_.base_frame, stamp));
    return;
  }
  try
  {
    const Eigen::Isometry3d T_base_odom =
        tf2::transformToEigen(tf_buffer_.lookupTransform(params_.base_frame, params_.odom_frame, stamp));
    tf_broadcaster_.sendTransform(
        toTransformMsg(worldToOdom(T_world_base, T_base_odom), params_.world_frame, params_.odom_frame, stamp));
  }
  catch (const tf2::TransformException& ex)
  {
    NODELET_WARN_THROTTLE(5.0, "no %s <- %s at the image time: %s; %s -> %s not published", params_.base_frame.c_str(),
                          params_.odom_frame.c_str(), ex.what(), params_.world_frame.c_str(),
                          params_.odom_frame.c_str());
  }
}

void LocalisationRos::publishPathIfDue()
{
  const nav_msgs::PathPtr path = boost::make_shared<nav_msgs::Path>();
  {
    std::lock_guard<std::mutex> lock(path_mutex_);
    const auto now = std::chrono::steady_clock::now();
    if (now - path_published_ < std::chrono::duration<double>(1.0 / params_.path_publish_rate))
    {
      path_tail_timer_.start();  // no-op when started
      return;
    }
    if (!path_.takeIfChanged(&path->poses))
    {
      return;
    }
    path_published_ = now;
  }
  path->header.frame_id = params_.world_frame;
  path->header.stamp = path->poses.back().header.stamp;
  path_pub_.publish(path);  // serialised outside the lock (latched: serialised even with no subscriber)
}

void LocalisationRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  const PipelineCounters c = pipeline_->takeCounters();
  const std::size_t map_tags = pipeline_->mapTagCount();
  const auto mean = [](double sum, unsigned long n) { return n ? sum / static_cast<double>(n) : 0.0; };
  if (map_tags == 0)
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::ERROR, "no map: " + pipeline_->mapError());
  }
  else if (c.frames_in == 0)
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no image received");
  }
  else if (c.frames_with_map_tag_no_pose > 0 && c.frames_with_pose == 0)
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::WARN, "map tags seen but no pose: " + pipeline_->lastProblem());
  }
  else
  {
    stat.summary(diagnostic_msgs::DiagnosticStatus::OK, "localising");
  }
  stat.add("estimator", params_.estimator);
  stat.add("map", map_tags ? pipeline_->mapFile() : std::string("none"));
  stat.add("map tags", map_tags);
  stat.add("frames in", c.frames_in);
  stat.add("frames with pose", c.frames_with_pose);
  stat.add("frames without pose", c.frames_in - std::min(c.frames_in, c.frames_with_pose));
  stat.add("frames dropped (exception)", c.frames_dropped);
  stat.add("frames with a map tag but no pose", c.frames_with_map_tag_no_pose);
  stat.add("ambiguous frames (pose published with the mixture covariance)", c.ambiguous);
  stat.add("tags dropped as outliers", c.outliers);
  stat.add("tags seen (last frame)", c.last_tags_seen);
  stat.add("tags used (last frame)", c.last_tags_used);
  stat.add("per-frame time mean (ms)", mean(c.time_sum_ms, c.time_count));
  stat.add("per-frame time max (ms)", c.time_max_ms);
  stat.add("detection time mean (ms)", mean(c.detect_sum_ms, c.time_count));
  stat.add("tag poses + estimator time mean (ms)", mean(c.estimate_sum_ms, c.time_count));
  stat.add("tracking", params_.tracker.enabled);
  stat.add("full-frame detections", c.full_frames);
  stat.add("full-frame searches started (search thread)", c.searches);
  stat.add("acquisitions (search for a frame with nothing tracked)", c.acquisitions);
  stat.add("acquisitions at quad_decimate after the coarse one found no map tag", c.acquisition_fallbacks);
  stat.add("images refused: the stamp of the last pose again", c.repeated_stamps);
  stat.add("poses refused as ambiguous (max_alternative_probability)", c.refused_ambiguous);
  stat.add("used tags noisier than their corner model, scaled (tag_noise_test)", c.noise_scaled);
  stat.add("poses from an acquisition (late)", c.late_poses);
  stat.add("search results dropped (older than a pose, or of a previous map)", c.stale_results);
  stat.add("full-frame search time mean (ms)", mean(c.search_sum_ms, c.search_count));
  stat.add("full-frame search time max (ms)", c.search_max_ms);
  stat.add("windows searched", c.windows);
  stat.add("windows at full resolution (small tags)", c.full_res_windows);
  stat.add("windows from search seeds", c.seeded_windows);
  stat.add("tracking losses (windows found no map tag)", c.lost_frames);
  diagnoseAiding(stat, c);
  stat.add("last problem", pipeline_->lastProblem());
}

void LocalisationRos::diagnoseAiding(diagnostic_updater::DiagnosticStatusWrapper& stat, const PipelineCounters& c)
{
  if (imu_sub_)
  {
    std::lock_guard<std::mutex> lock(imu_mutex_);
    stat.add("IMU", imu_sub_.getTopic() + ": " + std::to_string(imu_messages_) + " messages, " +
                        std::to_string(imu_refused_) + " ignored");
  }
  stat.add("estimates with the IMU attitude prior", c.attitude_used);
  stat.add("... with its heading (IMU yaw tied to the world)", c.heading_used);
  stat.add("attitude priors left out (no candidate pose agreed)", c.attitude_rejected);
  stat.add("poses refused: corners and IMU disagree (refuse_attitude_conflict)", c.refused_attitude);
  stat.add("frames without an IMU attitude (map with gravity)", c.attitude_missing);
  if (odometry_pub_)
  {
    std::lock_guard<std::mutex> lock(odometry_mutex_);
    const OdometryCounters& o = odometry_.counters();
    stat.add("odometry", odometry_running_ ? "running" : "stopped (until the next pose)");
    stat.add("odometry: poses accepted / refused by the gate",
             std::to_string(o.poses_accepted) + " / " + std::to_string(o.poses_rejected));
    stat.add("odometry: depths accepted / refused",
             std::to_string(o.depths_accepted) + " / " + std::to_string(o.depths_rejected));
    if (const std::optional<OdometryEstimate> e = odometry_.estimate(); e && e->depth_offset_sigma >= 0.0)
    {
      char text[64];
      std::snprintf(text, sizeof(text), "%.3f m (sigma %.3f m)", e->depth_offset, e->depth_offset_sigma);
      stat.add("odometry: depth offset (the pressure sensor's depth at the world's origin)", text);
    }
    stat.add("odometry: measurements too late (odometry_max_delay)", o.too_late);
    stat.add("odometry: starts / restarts after refused poses",
             std::to_string(o.starts) + " / " + std::to_string(o.restarts_rejected));
    stat.add(
        "odometry: stops (IMU gap / IMU reading out of range / no pose for odometry_max_dead_reckoning / "
        "position too uncertain)",
        std::to_string(o.stops_imu_gap) + " / " + std::to_string(o.stops_imu_range) + " / " +
            std::to_string(o.stops_dead_reckoning) + " / " + std::to_string(o.stops_uncertain));
    stat.add("~pose from the odometry's prediction (images without a pose of their own)", predicted_poses_);
    stat.add("IMU messages without rates", imu_without_rates_);
    if (pressure_sub_)
    {
      stat.add("pressure", pressure_sub_.getTopic() + ": " + std::to_string(pressure_messages_) + " messages, " +
                               std::to_string(pressure_refused_) + " not used");
    }
  }
}

}  // namespace tagloc
