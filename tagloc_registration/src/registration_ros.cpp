#include "tagloc_registration/registration_ros.h"

#include "text.h"

#include <nodelet/nodelet.h>
#include <std_msgs/String.h>
#include <tagloc_msgs/TagDetectionArray.h>
#include <tf2_eigen/tf2_eigen.h>
#include <visualization_msgs/MarkerArray.h>

#include <chrono>
#include <cmath>
#include <sstream>

namespace tagloc
{
namespace
{
/// Seconds of a steady clock (the collector's wall time).
double wallNow()
{
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

geometry_msgs::Point pointOf(const Eigen::Vector3d& p)
{
  geometry_msgs::Point q;
  q.x = p.x();
  q.y = p.y();
  q.z = p.z();
  return q;
}

/// ~markers: per tag a box and an id label, per pair a line from green (tight) to red (at the spread limits).
visualization_msgs::MarkerArray markersOf(const TagMap& map, const std::string& world_frame, const ros::Time& stamp,
                                          const PairEstimatorParams& limits)
{
  visualization_msgs::MarkerArray markers;
  visualization_msgs::Marker m;
  m.header.frame_id = world_frame;
  m.header.stamp = stamp;
  m.action = visualization_msgs::Marker::DELETEALL;
  markers.markers.push_back(m);
  m.action = visualization_msgs::Marker::ADD;
  int marker_id = 0;
  for (const auto& [id, tag] : map.tags)
  {
    visualization_msgs::Marker box = m;
    box.ns = "tags";
    box.id = marker_id++;
    box.type = visualization_msgs::Marker::CUBE;
    box.pose = toPoseMsg(tag.T_world_tag);
    box.scale.x = box.scale.y = tag.size;
    box.scale.z = 0.01;
    box.color.r = box.color.g = box.color.b = id == map.reference_tag ? 1.0f : 0.85f;
    box.color.a = 0.9f;
    markers.markers.push_back(box);
    visualization_msgs::Marker label = box;
    label.ns = "labels";
    label.id = marker_id++;
    label.type = visualization_msgs::Marker::TEXT_VIEW_FACING;
    label.pose = toPoseMsg(tag.T_world_tag * Eigen::Translation3d(0.0, 0.75 * tag.size, 0.05));
    label.scale.x = label.scale.y = 0.0;
    label.scale.z = 0.12;
    label.color.r = label.color.g = label.color.b = label.color.a = 1.0f;
    label.text = (id == map.reference_tag ? "ref " : "") + std::to_string(id);
    markers.markers.push_back(label);
  }
  for (const MapEdge& e : map.edges)
  {
    if (!map.hasTag(e.parent) || !map.hasTag(e.child))
    {
      continue;
    }
    visualization_msgs::Marker line = m;
    line.ns = "pairs";
    line.id = marker_id++;
    line.type = visualization_msgs::Marker::LINE_LIST;
    line.pose.orientation.w = 1.0;
    line.scale.x = 0.02;
    line.points = {pointOf(map.tags.at(e.parent).T_world_tag.translation()),
                   pointOf(map.tags.at(e.child).T_world_tag.translation())};
    const double q = std::min(
        1.0, std::max(e.translation_std / limits.max_translation_std, e.rotation_std / limits.max_rotation_std));
    line.color.r = static_cast<float>(q);
    line.color.g = static_cast<float>(1.0 - q);
    line.color.b = 0.0f;
    line.color.a = 1.0f;
    markers.markers.push_back(line);
  }
  return markers;
}

/// ~report: the figures behind the map (YAML), for operators and tests.
std::string reportOf(const TagMap& map, const std::vector<PairEstimate>& estimates,
                     const std::map<int, TagBound>& bounds, const AddPairResult& loop)
{
  std::ostringstream y;
  y.precision(9);
  y << "# tagloc registration report. Lengths m, angles rad; bounds are Cramer-Rao style (1 sigma) for the views "
       "used.\n";
  y << "reference_tag: " << map.reference_tag << "\nworld_frame: " << map.world_frame << "\ntags:\n";
  for (const auto& [id, tag] : map.tags)
  {
    const Eigen::Vector3d t = tag.T_world_tag.translation();
    y << "  - {id: " << id << ", position: [" << t.x() << ", " << t.y() << ", " << t.z() << "]";
    if (bounds.count(id))
    {
      y << ", bound_translation: " << bounds.at(id).translation << ", bound_rotation: " << bounds.at(id).rotation;
    }
    y << "}\n";
  }
  y << "edges:\n";
  for (std::size_t i = 0; i < map.edges.size() && i < estimates.size(); ++i)
  {
    const MapEdge& e = map.edges[i];
    const PairEstimate& p = estimates[i];
    y << "  - {parent: " << e.parent << ", child: " << e.child << ", frames: " << p.frames_used
      << ", frames_given: " << p.frames_total << ", distance: " << e.T_parent_child.translation().norm()
      << ", translation_std: " << p.spread.translation_std << ", rotation_std: " << p.spread.rotation_std
      << ", bound_translation: " << p.bound_translation << ", bound_rotation: " << p.bound_rotation
      << ", frame_bound_translation: " << p.frame_bound_translation
      << ", frame_bound_rotation: " << p.frame_bound_rotation << ", corner_sigma: " << p.corner_sigma
      << ", alternative_solutions: " << p.alternative_solutions_used << "}\n";
  }
  if (map.gravity)
  {
    const Eigen::Vector3d& d = map.gravity->down;
    y << "gravity: {x: " << d.x() << ", y: " << d.y() << ", z: " << d.z() << ", sigma: " << map.gravity->sigma
      << ", frames: " << map.gravity->frames << "}\n";
    if (map.reference_depth)
    {
      y << "reference_depth: {depth: " << map.reference_depth->depth << ", sigma: " << map.reference_depth->sigma
        << "}\n";
    }
  }
  if (loop.closes_loop)
  {
    y << "loop_closure: {parent: " << loop.edge.parent << ", child: " << loop.edge.child
      << ", translation_error: " << loop.loop_translation_error << ", rotation_error: " << loop.loop_rotation_error
      << ", translation_bound: " << loop.loop_translation_bound << ", rotation_bound: " << loop.loop_rotation_bound
      << "}\n";
  }
  return y.str();
}
}  // namespace

RegistrationRos::RegistrationRos(const ros::NodeHandle& nh, const ros::NodeHandle& pnh, const std::string& name)
    : nh_(nh), pnh_(pnh), name_(name), diagnostics_(nh, pnh, name)
{
}

RegistrationRos::~RegistrationRos()
{
  {
    std::lock_guard<std::mutex> lock(mutex_);
    shutting_down_ = true;
    if (collector_)
    {
      collector_->abort("shutting down");
    }
  }
  frames_cv_.notify_all();
  camera_sub_.shutdown();
  imu_sub_.shutdown();
  pressure_sub_.shutdown();
  register_srv_.shutdown();
  save_srv_.shutdown();
  reset_srv_.shutdown();
  register_thread_.reset();  // after the call in progress (aborted above)
  map_thread_.reset();
}

bool RegistrationRos::readParameters()
{
  ParameterReader reader(pnh_, name_, "fix config/registration.yaml or the launch file. Not subscribing.");
  params_.map_path = defaultMapPath();
  visitParameters(params_, [&](const char* name, auto& value) { reader.get(name, &value); });
  reader.get("map_path", &params_.map_path);
  if (!reader.ok())
  {
    return false;  // a wrong type: the range checks would only repeat it
  }
  for (const ParameterError& e : checkParameters(params_))
  {
    reader.fail(e.name, e.value, e.why);
  }
  finalise(&params_);
  if (reader.ok())
  {
    std::string error;
    detector_ = Detector::create(params_.detector, &error);
    if (!detector_)
    {
      reader.fail("detector settings", params_.tag_family, error);
    }
  }
  return reader.ok();
}

bool RegistrationRos::start()
{
  if (!readParameters())
  {
    return false;
  }
  registrar_ = std::make_unique<Registrar>(params_.registrar);
  image_topic_ = nh_.resolveName("camera/image_raw");  // before any callback can read it
  CollectorParams& cp = collector_params_;
  cp.min_frames = static_cast<unsigned>(params_.min_frames);
  cp.timeout = params_.timeout;
  cp.clock_stall_timeout = params_.clock_stall_timeout;
  cp.family = params_.tag_family;
  cp.tag_size = params_.tag_size;
  cp.image_topic = image_topic_;
  cp.gates = params_.gates;
  collector_ = std::make_unique<PairCollector>(cp);
  preview_ = std::make_unique<RateLimiter>(params_.preview_rate);

  markers_pub_ = pnh_.advertise<visualization_msgs::MarkerArray>("markers", 1, true);
  report_pub_ = pnh_.advertise<std_msgs::String>("report", 1, true);
  detections_pub_ = pnh_.advertise<tagloc_msgs::TagDetectionArray>("detections", 10);
  attitudes_ = AttitudeBuffer(2.0, params_.imu_max_gap);
  depths_ = ScalarBuffer(5.0, params_.pressure_max_gap);
  if (!params_.imu_topic.empty())
  {
    tf_buffer_ = std::make_unique<tf2_ros::Buffer>();
    tf_listener_ = std::make_unique<tf2_ros::TransformListener>(*tf_buffer_, nh_, false);
    imu_sub_ = nh_.subscribe(params_.imu_topic, 200, &RegistrationRos::imuCallback, this);
    if (!params_.pressure_topic.empty())
    {
      pressure_sub_ = nh_.subscribe(params_.pressure_topic, 50, &RegistrationRos::pressureCallback, this);
    }
    NODELET_INFO_STREAM(
        "gravity for the map from the IMU on "
        << imu_sub_.getTopic()
        << (pressure_sub_ ? ", depth from the pressure on " + pressure_sub_.getTopic() : std::string()));
  }
  else if (!params_.pressure_topic.empty())
  {
    NODELET_WARN_STREAM("~pressure_topic " << params_.pressure_topic
                                           << " is not used without ~imu_topic (the depth is measured along gravity)");
  }

  publishMap();  // also the connected tags for ~detections, before the first image
  it_ = std::make_unique<image_transport::ImageTransport>(nh_);
  const image_transport::TransportHints hints("raw", ros::TransportHints(), pnh_);
  camera_sub_ = it_->subscribeCamera("camera/image_raw", static_cast<uint32_t>(params_.queue_size),
                                     &RegistrationRos::imageCallback, this, hints);
  diagnostics_.setHardwareID("camera " + image_topic_);
  diagnostics_.add("registration", this, &RegistrationRos::diagnose);
  diagnostics_timer_ = pnh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { diagnostics_.update(); });
  startServices();  // last: a client that finds them finds the nodelet whole
  NODELET_INFO_STREAM("registering " << params_.tag_family << " tags of " << params_.tag_size << " m from "
                                     << image_topic_ << " (reference tag " << params_.reference_tag << ", world frame "
                                     << params_.world_frame << "); call " << pnh_.resolveName("register_pair"));
  return true;
}

void RegistrationRos::startServices()
{
  // register_pair on a thread of its own (a long call blocks nothing else), save_map and reset on another
  ros::NodeHandle register_nh(pnh_), map_nh(pnh_);
  register_nh.setCallbackQueue(&register_queue_);
  map_nh.setCallbackQueue(&map_queue_);
  register_srv_ = register_nh.advertiseService("register_pair", &RegistrationRos::registerPairCallback, this);
  save_srv_ = map_nh.advertiseService("save_map", &RegistrationRos::saveMapCallback, this);
  reset_srv_ = map_nh.advertiseService("reset", &RegistrationRos::resetCallback, this);
  register_thread_ = std::make_unique<QueueThread>(&register_queue_);
  map_thread_ = std::make_unique<QueueThread>(&map_queue_);
}

void RegistrationRos::checkCameraFrame(const std::string& frame_id)
{
  if (last_frame_id_ && *last_frame_id_ == frame_id)
  {
    return;
  }
  last_frame_id_ = frame_id;
  std::string report;  // the diagnostics follow the frame; the log says it once
  const std::string& expected = params_.camera_frame;
  if (!expected.empty() && frame_id != expected)
  {
    report = "images on " + image_topic_ + " are in frame '" + frame_id +
             "' but ~camera_frame (the launch's camera_frame arg, the child of the camera-mount tf) is '" + expected +
             "': ~detections carry the image's frame '" + frame_id +
             "', which that tf does not reach; fix the camera_frame arg or the camera driver's frame_id (the "
             "registration itself does not depend on it)";
    if (!camera_frame_reported_)
    {
      camera_frame_reported_ = true;
      NODELET_WARN_STREAM(report << ". Reported once");
    }
  }
  std::lock_guard<std::mutex> lock(mutex_);
  frame_mismatch_ = report;
}

bool RegistrationRos::previewDue()
{
  return detections_pub_.getNumSubscribers() > 0 && preview_->due(wallNow());
}

void RegistrationRos::badImage(unsigned long serial, const std::string& problem)
{
  {
    std::lock_guard<std::mutex> lock(mutex_);
    collector_->countBadImage(serial, problem);
  }
  NODELET_ERROR_STREAM_THROTTLE(5.0, problem);
}

void RegistrationRos::imageCallback(const sensor_msgs::ImageConstPtr& image,
                                    const sensor_msgs::CameraInfoConstPtr& info)
{
  // Nothing below may reach the manager's thread (OpenCV, Ceres, allocation failures...): report and drop the frame.
  try
  {
    processImage(image, info);
  }
  catch (const std::exception& ex)
  {
    NODELET_ERROR_STREAM_THROTTLE(5.0, "image dropped: " << ex.what() << " (image " << describeImage(*image) << ")");
  }
  catch (...)
  {
    NODELET_ERROR_STREAM_THROTTLE(5.0, "image dropped: unknown exception (image " << describeImage(*image) << ")");
  }
}

void RegistrationRos::processImage(const sensor_msgs::ImageConstPtr& image, const sensor_msgs::CameraInfoConstPtr& info)
{
  checkCameraFrame(image->header.frame_id);
  std::string camera_error;
  bool camera_changed = false;
  const CameraModel* camera = camera_cache_.get(*info, &camera_error, &camera_changed);
  if (!camera && camera_changed)
  {
    NODELET_ERROR_STREAM_THROTTLE(5.0, camera_error);  // once per camera_info (the diagnostics keep saying it)
  }
  // A frame of the running call is always processed; any other only for the preview, when one is due.
  unsigned long call = 0;  // serial of the call this frame belongs to, 0 = none
  {
    std::lock_guard<std::mutex> lock(mutex_);
    camera_problem_ = camera_error;
    call = collector_->admit(image->header.stamp.toSec(), camera ? "" : camera_error);
  }
  if (!camera || (call == 0 && !previewDue()))
  {
    return;
  }
  if (camera->width() != static_cast<int>(image->width) || camera->height() != static_cast<int>(image->height))
  {
    badImage(call, "the image is " + std::to_string(image->width) + "x" + std::to_string(image->height) +
                       " but camera_info says " + std::to_string(camera->width()) + "x" +
                       std::to_string(camera->height()));
    return;
  }
  std::string problem;
  const cv_bridge::CvImageConstPtr gray = toMono8(image, &problem);
  if (!gray)
  {
    badImage(call, problem);
    return;
  }
  detectAndPublish(image->header, gray->image, *camera, call);
}

void RegistrationRos::detectAndPublish(const std_msgs::Header& header, const cv::Mat& gray, const CameraModel& camera,
                                       unsigned long call)
{
  const std::vector<Detection> detections = detector_->detect(gray, cv::Rect(), &camera);
  const std::vector<TagView> views = viewTags(detections, params_.tag_size, camera, params_.gates);
  const FrameAiding aiding = imu_sub_ ? aidingAt(header) : FrameAiding();
  tagloc_msgs::TagDetectionArray array;
  array.header = header;
  for (std::size_t i = 0; i < views.size(); ++i)
  {
    array.detections.push_back(
        toDetectionMsg(detections[i], views[i].obs ? &*views[i].obs : nullptr, params_.tag_size));
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const std::vector<bool> used = collector_->addFrame(call, header.stamp.toSec(), views, camera, aiding);
    for (std::size_t i = 0; i < views.size(); ++i)
    {
      array.detections[i].in_map = connected_.count(views[i].id) > 0;
      array.detections[i].used = used[i];
    }
    if (collector_->state() == CollectState::kCollected)
    {
      frames_cv_.notify_all();
    }
  }
  detections_pub_.publish(array);
}

bool RegistrationRos::registerPairCallback(tagloc_msgs::RegisterPair::Request& req,
                                           tagloc_msgs::RegisterPair::Response& res)
{
  res.success = false;
  res.frames_used = 0;
  res.child_in_parent = toPoseMsg(Eigen::Isometry3d::Identity());
  try
  {
    registerPair(req, res);
  }
  catch (const std::exception& ex)  // the map is unchanged: Registrar::addPair commits only at its end
  {
    res.success = false;
    res.message = std::string("internal error while registering the pair (map unchanged): ") + ex.what();
    NODELET_ERROR_STREAM(res.message);
  }
  return true;
}

void RegistrationRos::registerPair(const tagloc_msgs::RegisterPair::Request& req,
                                   tagloc_msgs::RegisterPair::Response& res)
{
  PairRequest request;
  res.message = checkRequest(req.parent_id, req.child_id, req.min_frames, req.timeout, collector_params_, &request);
  if (!res.message.empty())
  {
    NODELET_WARN_STREAM("register_pair " << req.parent_id << " -> " << req.child_id << " refused: " << res.message);
    return;
  }
  const CollectOutcome outcome = collect(request);
  if (outcome.state == CollectState::kAborted)
  {
    res.message = outcome.message;
    NODELET_WARN_STREAM(res.message);
    return;
  }
  if (outcome.state != CollectState::kCollected)
  {
    res.message = outcome.message;
    setLastCall(res.message, false);
    NODELET_WARN_STREAM("register_pair " << req.parent_id << " -> " << req.child_id << " failed: " << res.message);
    return;
  }
  registerFrames(outcome, res);
}

CollectOutcome RegistrationRos::collect(const PairRequest& request)
{
  std::unique_lock<std::mutex> lock(mutex_);
  collector_->start(request, wallNow());
  while (collector_->running())
  {
    if (shutting_down_ || !ros::ok())
    {
      collector_->abort("shutting down");
      break;
    }
    collector_->tick(ros::Time::now().toSec(), wallNow());
    if (collector_->running())
    {
      frames_cv_.wait_for(lock, std::chrono::milliseconds(10));
    }
  }
  return collector_->finish();
}

void RegistrationRos::registerFrames(const CollectOutcome& outcome, tagloc_msgs::RegisterPair::Response& res)
{
  const PairRequest& r = outcome.request;
  AddPairResult result;
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    result = registrar_->addPair(r.parent, r.child, outcome.frames);
    if (result.ok && result.closes_loop)
    {
      last_loop_ = result;
    }
  }
  res.success = result.ok;
  res.message = result.message;
  setLastCall(result.message, result.ok);
  if (!result.ok)
  {
    res.translation_std = result.estimate.spread.translation_std;
    res.rotation_std = result.estimate.spread.rotation_std;
    NODELET_WARN_STREAM("register_pair " << r.parent << " -> " << r.child << " failed: " << res.message);
    return;
  }
  res.frames_used = result.frames_used;
  res.child_in_parent = toPoseMsg(result.edge.T_parent_child);
  res.translation_std = result.edge.translation_std;
  res.rotation_std = result.edge.rotation_std;
  NODELET_INFO_STREAM(res.message);
  publishMap();
}

void RegistrationRos::setLastCall(const std::string& message, bool ok)
{
  std::lock_guard<std::mutex> lock(map_mutex_);
  last_call_ = message;
  last_call_ok_ = ok;
}

void RegistrationRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  std::size_t tags = 0, edges = 0, unconnected = 0;
  std::string last;
  bool last_ok = true;
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    tags = registrar_->map().tags.size();
    edges = registrar_->map().edges.size();
    unconnected = registrar_->unreachable().size();
    last = last_call_;
    last_ok = last_call_ok_;
  }
  std::string camera_error, frame_mismatch;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    camera_error = camera_problem_;
    frame_mismatch = frame_mismatch_;
  }
  if (!camera_error.empty())
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::ERROR, camera_error);
  }
  else if (!last_ok)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "last register_pair failed: " + last);
  }
  else if (!frame_mismatch.empty())
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, frame_mismatch);
  }
  else
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::OK, std::to_string(tags) + " tags connected to the reference");
  }
  status.add("tags connected", tags);
  status.add("edges", edges);
  status.add("registered but not connected", unconnected);
  status.add("last register_pair", last.empty() ? "none" : last);
  status.add("reference tag", params_.reference_tag);
  status.add("world frame", params_.world_frame);
  status.add("camera frame", frame_mismatch.empty() ? params_.camera_frame : frame_mismatch);
  if (imu_sub_)
  {
    diagnoseSensors(status);
  }
}

void RegistrationRos::diagnoseSensors(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  GravityEstimate gravity;
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    gravity = registrar_->gravity();
  }
  std::lock_guard<std::mutex> lock(sensor_mutex_);
  status.add("imu", imu_sub_.getTopic() + ": " + std::to_string(imu_messages_) + " messages (" +
                        std::to_string(imu_without_orientation_) + " without orientation, ignored)");
  if (pressure_sub_)
  {
    status.add("pressure", pressure_sub_.getTopic() + ": " + std::to_string(pressure_messages_) + " messages");
  }
  status.add("images with gravity", aided_images_);
  status.add("images without gravity", unaided_images_);
  status.add("last problem of the sensors", aiding_problem_.empty() ? "none" : aiding_problem_);
  if (gravity.ok)
  {
    status.add("gravity samples used", gravity.records);
    status.add("gravity", "from " + std::to_string(gravity.frames) + " images (" + std::to_string(gravity.rejected) +
                              " gated out), sigma " + text::fixed(gravity.sigma * 180.0 / M_PI, 3) + " deg");
    status.add("reference depth", gravity.has_depth ? text::fixed(gravity.depth, 3) + " m, sigma " +
                                                          text::fixed(gravity.depth_sigma, 3) + " m"
                                                    : std::string("none (no pressure at the images)"));
  }
  else
  {
    status.add("gravity samples used", 0);
    status.add("gravity", "none: " + gravity.error);
  }
}

void RegistrationRos::imuCallback(const sensor_msgs::ImuConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(sensor_mutex_);
  ++imu_messages_;
  AttitudeSample sample;
  std::string why;
  if (!attitudeSampleOf(*msg, &sample, &why))
  {
    if (msg->orientation_covariance[0] == -1.0)
    {
      // sensor_msgs/Imu: no orientation estimate. Only the attitude is used here.
      if (imu_without_orientation_++ == 0)
      {
        NODELET_WARN_STREAM("IMU messages on " << imu_sub_.getTopic()
                                               << " have no orientation (orientation_covariance[0] == -1): ignored, "
                                                  "the map gets no gravity from them. Reported once");
      }
      return;
    }
    NODELET_WARN_STREAM_THROTTLE(
        10.0, "IMU message on " << imu_sub_.getTopic() << " at " << msg->header.stamp << " ignored: " << why);
    return;
  }
  if (!attitudes_.add(sample))
  {
    NODELET_WARN_STREAM_THROTTLE(10.0, "IMU message on " << imu_sub_.getTopic() << " at " << msg->header.stamp
                                                         << " ignored: stamp not newer than the previous one");
    return;
  }
  imu_frame_ = msg->header.frame_id;
}

void RegistrationRos::pressureCallback(const sensor_msgs::FluidPressureConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(sensor_mutex_);
  ++pressure_messages_;
  const double depth = depthFromPressure(msg->fluid_pressure, params_.surface_pressure, params_.water_density);
  if (!depths_.add(msg->header.stamp.toSec(), depth))
  {
    NODELET_WARN_STREAM_THROTTLE(10.0, "pressure message on " << pressure_sub_.getTopic() << " at " << msg->header.stamp
                                                              << " ignored: not finite, or stamp not newer than the "
                                                                 "previous one");
  }
}

std::optional<Eigen::Isometry3d> RegistrationRos::mount(const std::string& target, const std::string& source,
                                                        std::string* why)
{
  const auto key = std::make_pair(target, source);
  const auto it = mounts_.find(key);
  if (it != mounts_.end())
  {
    return it->second;
  }
  try
  {
    const Eigen::Isometry3d T = tf2::transformToEigen(tf_buffer_->lookupTransform(target, source, ros::Time(0)));
    mounts_[key] = T;
    return T;
  }
  catch (const tf2::TransformException& ex)
  {
    *why = "no tf " + target + " <- " + source + " (" + ex.what() + ")";
    return std::nullopt;
  }
}

std::optional<GravityMeasurement> RegistrationRos::gravityAt(const std_msgs::Header& image, std::string* problem)
{
  const double stamp = image.stamp.toSec();
  std::optional<Eigen::Vector3d> down_imu;
  std::string imu_frame;
  {
    std::lock_guard<std::mutex> lock(sensor_mutex_);
    down_imu = attitudes_.downAt(stamp);
    imu_frame = imu_frame_;
    if (!down_imu)
    {
      const auto newest = attitudes_.newestStamp();
      *problem = "no IMU attitude on " + imu_sub_.getTopic() + " within ~imu_max_gap of the image at " +
                 text::fixed(stamp, 3) + " s (" +
                 (newest ? "newest at " + text::fixed(*newest, 3) + " s" : std::string("none received yet")) + ")";
      return std::nullopt;
    }
  }
  const auto T_cam_imu = mount(image.frame_id, imu_frame, problem);
  if (!T_cam_imu)
  {
    return std::nullopt;
  }
  GravityMeasurement g{(T_cam_imu->linear() * *down_imu).normalized(), params_.imu_attitude_sigma};
  const std::string bad = checkGravityMeasurement(g);
  if (!bad.empty())
  {
    *problem = "IMU gravity at the image unusable: " + bad;
    return std::nullopt;
  }
  return g;
}

FrameAiding RegistrationRos::aidingAt(const std_msgs::Header& image)
{
  FrameAiding aiding;
  const double stamp = image.stamp.toSec();
  std::string problem;
  aiding.gravity = gravityAt(image, &problem);
  if (aiding.gravity && pressure_sub_)
  {
    std::optional<double> base_depth;
    {
      std::lock_guard<std::mutex> lock(sensor_mutex_);
      base_depth = depths_.valueAt(stamp);
    }
    if (!base_depth)
    {
      problem = "no pressure on " + pressure_sub_.getTopic() + " within ~pressure_max_gap of the image at " +
                text::fixed(stamp, 3) + " s: the image gives gravity but no depth";
    }
    else if (const auto T_cam_base = mount(image.frame_id, params_.base_frame, &problem))
    {
      aiding.depth = cameraDepth(*base_depth, aiding.gravity->down, *T_cam_base);
      aiding.depth_sigma = waterColumn(params_.pressure_sigma, params_.water_density);
    }
  }
  {
    std::lock_guard<std::mutex> lock(sensor_mutex_);
    ++(aiding.gravity ? aided_images_ : unaided_images_);
    aiding_problem_ = problem;
  }
  if (!problem.empty())
  {
    NODELET_WARN_STREAM_THROTTLE(10.0, problem << "; registration goes on without it (throttled)");
  }
  return aiding;
}

bool RegistrationRos::saveMapCallback(tagloc_msgs::SaveMap::Request& req, tagloc_msgs::SaveMap::Response& res)
{
  res.success = false;
  res.num_tags = 0;
  try
  {
    saveMap(req, res);
  }
  catch (const std::exception& ex)
  {
    res.success = false;
    res.message = "map not saved to " + res.path + ": " + ex.what() + "; any previous file there is unchanged";
    NODELET_ERROR_STREAM(res.message);
  }
  return true;
}

void RegistrationRos::saveMap(const tagloc_msgs::SaveMap::Request& req, tagloc_msgs::SaveMap::Response& res)
{
  std::string path = req.path;
  if (path.empty())
  {
    pnh_.getParam("map_path", path);  // picks up a rosparam set since start
    path = path.empty() ? params_.map_path : path;
  }
  res.path = path;
  TagMap map;
  std::set<int> unreachable;
  std::string gravity_error;
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    map = registrar_->map();
    unreachable = registrar_->unreachable();
    gravity_error = registrar_->gravity().error;
  }
  std::string error;
  if (!saveTagMap(path, map, &error))
  {
    res.message = "map not saved to " + path + ": " + error + "; any previous file there is unchanged";
    NODELET_ERROR_STREAM(res.message);
    return;
  }
  res.success = true;
  res.num_tags = static_cast<uint32_t>(map.tags.size());
  std::ostringstream m;
  m << "saved " << map.tags.size() << " tags and " << map.edges.size() << " edges to " << path;
  if (map.gravity)
  {
    m << " with gravity from " << map.gravity->frames << " images (sigma "
      << text::fixed(map.gravity->sigma * 180.0 / M_PI, 3) << " deg)";
    if (map.reference_depth)
    {
      m << " and the reference tag's depth " << text::fixed(map.reference_depth->depth, 3) << " m";
    }
  }
  else if (imu_sub_)
  {
    m << " without gravity (" << gravity_error << ")";
  }
  if (!unreachable.empty())
  {
    m << "; not saved (registered but not connected to reference tag " << params_.reference_tag << "):";
    for (int id : unreachable)
    {
      m << " " << id;
    }
  }
  res.message = m.str();
  NODELET_INFO_STREAM(res.message);
}

bool RegistrationRos::resetCallback(std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res)
{
  {
    std::lock_guard<std::mutex> lock(mutex_);
    collector_->abort("~reset was called during the call");  // a running call ends, registering nothing
  }
  frames_cv_.notify_all();
  try
  {
    {
      std::lock_guard<std::mutex> lock(map_mutex_);
      registrar_->reset();
      last_loop_ = AddPairResult();
    }
    publishMap();
  }
  catch (const std::exception& ex)
  {
    res.success = false;
    res.message = std::string("reset: ") + ex.what();
    NODELET_ERROR_STREAM(res.message);
    return true;
  }
  res.success = true;
  res.message =
      "all registrations forgotten; the map holds the reference tag " + std::to_string(params_.reference_tag) + " only";
  NODELET_INFO_STREAM(res.message);
  return true;
}

void RegistrationRos::publishMap()
{
  TagMap map;
  std::vector<PairEstimate> estimates;
  std::map<int, TagBound> bounds;
  AddPairResult loop;
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    map = registrar_->map();
    estimates = registrar_->estimates();
    bounds = registrar_->bounds();
    loop = last_loop_;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    connected_.clear();
    for (const auto& entry : map.tags)
    {
      connected_.insert(entry.first);
    }
  }
  const ros::Time stamp = ros::Time::now();
  tf_broadcaster_.sendTransform(tagTransforms(map, params_.world_frame, stamp));
  markers_pub_.publish(markersOf(map, params_.world_frame, stamp, params_.registrar.estimator));
  std_msgs::String report;
  report.data = reportOf(map, estimates, bounds, loop);
  report_pub_.publish(report);
}

}  // namespace tagloc
