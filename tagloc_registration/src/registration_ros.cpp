#include "tagloc_registration/registration_ros.h"

#include "text.h"

#include <cv_bridge/cv_bridge.h>
#include <geometry_msgs/TransformStamped.h>
#include <nodelet/nodelet.h>
#include <sensor_msgs/image_encodings.h>
#include <std_msgs/String.h>
#include <tagloc_msgs/TagDetectionArray.h>
#include <tf2_eigen/tf2_eigen.h>
#include <visualization_msgs/MarkerArray.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace tagloc
{
namespace
{
using text::kRadToDeg;

std::string fmt(double v, int precision = 1)
{
  return text::fixed(v, precision);
}

std::string defaultMapPath()
{
  const char* home = std::getenv("HOME");
  return std::string(home ? home : ".") + "/.ros/tagloc_map.yaml";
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
  }
  frames_cv_.notify_all();
  camera_sub_.shutdown();
  register_srv_.shutdown();
  save_srv_.shutdown();
  reset_srv_.shutdown();
  if (service_spinner_)
  {
    service_spinner_->stop();
  }
}

bool RegistrationRos::readParameters()
{
  bool ok = true;
  const auto fail = [&](const std::string& param, const std::string& value, const std::string& why)
  {
    NODELET_FATAL_STREAM("parameter ~" << param << " = " << value << ": " << why
                                       << "; fix config/registration.yaml or the launch file. Not subscribing.");
    ok = false;
  };
  // Reads name into value when set; a value of the wrong type is an error (param() would silently use the default).
  const auto get = [&](const std::string& param, auto* value)
  {
    if (pnh_.hasParam(param) && !pnh_.getParam(param, *value))
    {
      XmlRpc::XmlRpcValue raw;
      pnh_.getParam(param, raw);
      fail(param, raw.toXml(), "wrong type");
      return false;
    }
    return true;
  };

  map_path_ = defaultMapPath();
  get("tag_family", &tag_family_);
  get("tag_size", &tag_size_);
  get("reference_tag", &reference_tag_);
  get("world_frame", &world_frame_);
  get("map_path", &map_path_);
  get("min_frames", &min_frames_);
  get("timeout", &timeout_);
  get("clock_stall_timeout", &clock_stall_timeout_);
  get("queue_size", &queue_size_);
  get("preview_rate", &preview_rate_);
  get("camera_frame", &camera_frame_);

  const int max_id = familyMaxId(tag_family_);
  if (max_id < 0)
  {
    std::string families;
    for (const auto& f : knownFamilies())
    {
      families += (families.empty() ? "" : ", ") + f;
    }
    fail("tag_family", tag_family_, "unknown family (known: " + families + ")");
  }
  if (!(tag_size_ > 0.0 && std::isfinite(tag_size_)))
  {
    fail("tag_size", std::to_string(tag_size_), "must be > 0 (metres, the black border's edge)");
  }
  if (max_id >= 0 && (reference_tag_ < 0 || reference_tag_ > max_id))
  {
    fail("reference_tag", std::to_string(reference_tag_),
         "not an id of " + tag_family_ + " (0.." + std::to_string(max_id) + ")");
  }
  if (world_frame_.empty())
  {
    fail("world_frame", "''", "must not be empty");
  }
  if (map_path_.empty())
  {
    fail("map_path", "''", "must not be empty");
  }
  if (min_frames_ < 3)
  {
    fail("min_frames", std::to_string(min_frames_), "must be >= 3");
  }
  if (!(timeout_ > 0.0 && std::isfinite(timeout_)))
  {
    fail("timeout", std::to_string(timeout_), "must be > 0 (seconds)");
  }
  if (!(clock_stall_timeout_ > 0.0))
  {
    fail("clock_stall_timeout", std::to_string(clock_stall_timeout_), "must be > 0 (seconds)");
  }
  if (queue_size_ < 1)
  {
    fail("queue_size", std::to_string(queue_size_), "must be >= 1");
  }
  if (!(preview_rate_ >= 0.0 && std::isfinite(preview_rate_)))
  {
    fail("preview_rate", std::to_string(preview_rate_), "must be >= 0 (Hz; 0 = no ~detections between calls)");
  }

  // Quality gates.
  get("max_hamming", &gates_.max_hamming);
  get("min_decision_margin", &gates_.min_decision_margin);
  get("max_reprojection_error", &gates_.max_reprojection_error);
  get("max_ambiguity_ratio", &gates_.max_ambiguity_ratio);
  get("max_viewing_angle", &gates_.max_viewing_angle);
  get("min_distance", &gates_.min_distance);
  get("max_distance", &gates_.max_distance);
  get("image_border", &gates_.image_border);
  if (gates_.max_hamming < 0 || gates_.max_hamming > 3)
  {
    fail("max_hamming", std::to_string(gates_.max_hamming), "must be 0..3");
  }
  if (!(gates_.min_decision_margin >= 0.0))
  {
    fail("min_decision_margin", std::to_string(gates_.min_decision_margin), "must be >= 0");
  }
  if (!(gates_.max_reprojection_error > 0.0))
  {
    fail("max_reprojection_error", std::to_string(gates_.max_reprojection_error), "must be > 0 (pixels)");
  }
  if (!(gates_.max_ambiguity_ratio > 0.0 && gates_.max_ambiguity_ratio <= 1.0))
  {
    fail("max_ambiguity_ratio", std::to_string(gates_.max_ambiguity_ratio), "must be in (0, 1]");
  }
  if (!(gates_.max_viewing_angle > 0.0 && gates_.max_viewing_angle <= M_PI / 2))
  {
    fail("max_viewing_angle", std::to_string(gates_.max_viewing_angle), "must be in (0, pi/2] (radians)");
  }
  if (!(gates_.min_distance >= 0.0 && gates_.max_distance > gates_.min_distance))
  {
    fail("max_distance", std::to_string(gates_.max_distance),
         "must be > ~min_distance (" + std::to_string(gates_.min_distance) + ", metres, both >= 0)");
  }
  if (!(gates_.image_border >= 0.0))
  {
    fail("image_border", std::to_string(gates_.image_border), "must be >= 0 (pixels)");
  }

  // Pair estimate and map.
  PairEstimatorParams& e = registrar_params_.estimator;
  get("max_translation_std", &e.max_translation_std);
  get("max_rotation_std", &e.max_rotation_std);
  get("outlier_mad_k", &e.outlier_mad_k);
  get("min_inlier_fraction", &e.min_inlier_fraction);
  get("corner_sigma", &e.corner_sigma);
  get("repeat_max_mahalanobis", &registrar_params_.repeat_max_mahalanobis);
  get("pose_graph", &registrar_params_.use_pose_graph);
  if (!(e.max_translation_std > 0.0))
  {
    fail("max_translation_std", std::to_string(e.max_translation_std), "must be > 0 (metres)");
  }
  if (!(e.max_rotation_std > 0.0))
  {
    fail("max_rotation_std", std::to_string(e.max_rotation_std), "must be > 0 (radians)");
  }
  if (!(e.outlier_mad_k > 0.0))
  {
    fail("outlier_mad_k", std::to_string(e.outlier_mad_k), "must be > 0");
  }
  if (!(e.min_inlier_fraction > 0.0 && e.min_inlier_fraction <= 1.0))
  {
    fail("min_inlier_fraction", std::to_string(e.min_inlier_fraction), "must be in (0, 1]");
  }
  if (!(e.corner_sigma >= 0.0))
  {
    fail("corner_sigma", std::to_string(e.corner_sigma), "must be >= 0 (pixels; 0 = estimated)");
  }
  if (!(registrar_params_.repeat_max_mahalanobis > 0.0))
  {
    fail("repeat_max_mahalanobis", std::to_string(registrar_params_.repeat_max_mahalanobis), "must be > 0");
  }
  e.min_inliers = std::min<unsigned>(e.min_inliers, static_cast<unsigned>(std::max(min_frames_, 1)));
  registrar_params_.family = tag_family_;
  registrar_params_.world_frame = world_frame_;
  registrar_params_.reference_tag = reference_tag_;
  registrar_params_.tag_size = tag_size_;

  // Detector.
  detector_params_.family = tag_family_;
  get("quad_decimate", &detector_params_.quad_decimate);
  get("quad_sigma", &detector_params_.quad_sigma);
  get("refine_edges", &detector_params_.refine_edges);
  get("refine_corners", &detector_params_.refine_corners);
  get("decode_sharpening", &detector_params_.decode_sharpening);
  get("nthreads", &detector_params_.nthreads);
  if (detector_params_.nthreads < 1)
  {
    fail("nthreads", std::to_string(detector_params_.nthreads), "must be >= 1 (detector threads)");
  }
  detector_params_.max_hamming = gates_.max_hamming;
  if (ok)
  {
    std::string error;
    detector_ = Detector::create(detector_params_, &error);
    if (!detector_)
    {
      fail("detector settings", tag_family_, error);
    }
  }
  return ok;
}

bool RegistrationRos::start()
{
  if (!readParameters())
  {
    return false;
  }
  registrar_ = std::make_unique<Registrar>(registrar_params_);
  image_topic_ = nh_.resolveName("camera/image_raw");  // before any callback can read it

  markers_pub_ = pnh_.advertise<visualization_msgs::MarkerArray>("markers", 1, true);
  report_pub_ = pnh_.advertise<std_msgs::String>("report", 1, true);
  detections_pub_ = pnh_.advertise<tagloc_msgs::TagDetectionArray>("detections", 10);
  ros::NodeHandle srv_nh(pnh_);
  srv_nh.setCallbackQueue(&service_queue_);
  register_srv_ = srv_nh.advertiseService("register_pair", &RegistrationRos::registerPairCallback, this);
  save_srv_ = srv_nh.advertiseService("save_map", &RegistrationRos::saveMapCallback, this);
  reset_srv_ = srv_nh.advertiseService("reset", &RegistrationRos::resetCallback, this);
  service_spinner_ = std::make_unique<ros::AsyncSpinner>(1, &service_queue_);
  service_spinner_->start();

  publishMap();  // also the connected tags for ~detections, before the first image
  it_ = std::make_unique<image_transport::ImageTransport>(nh_);
  const image_transport::TransportHints hints("raw", ros::TransportHints(), pnh_);
  camera_sub_ = it_->subscribeCamera("camera/image_raw", static_cast<uint32_t>(queue_size_),
                                     &RegistrationRos::imageCallback, this, hints);
  diagnostics_.setHardwareID("camera " + image_topic_);
  diagnostics_.add("registration", this, &RegistrationRos::diagnose);
  diagnostics_timer_ = pnh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { diagnostics_.update(); });
  NODELET_INFO_STREAM("registering " << tag_family_ << " tags of " << tag_size_ << " m from " << image_topic_
                                     << " (reference tag " << reference_tag_ << ", world frame " << world_frame_
                                     << "); call " << pnh_.resolveName("register_pair"));
  return true;
}

const CameraModel* RegistrationRos::cameraFor(const sensor_msgs::CameraInfo& info, std::string* error)
{
  const bool same = camera_info_.width == info.width && camera_info_.height == info.height &&
                    camera_info_.K == info.K && camera_info_.D == info.D &&
                    camera_info_.distortion_model == info.distortion_model;
  if (!same || (!camera_ && camera_error_.empty()))
  {
    camera_info_ = info;
    camera_error_.clear();
    camera_.reset();
    if (info.K[0] == 0.0)
    {
      camera_error_ =
          "camera_info K is all zero (uncalibrated camera): calibrate it (camera_calibration) and publish "
          "the calibration on camera_info";
    }
    else
    {
      std::string why;
      camera_ =
          CameraModel::create(static_cast<int>(info.width), static_cast<int>(info.height),
                              std::vector<double>(info.K.begin(), info.K.end()), info.distortion_model, info.D, &why);
      if (!camera_)
      {
        camera_error_ = "camera_info rejected: " + why;
      }
    }
    if (!camera_error_.empty())
    {
      NODELET_ERROR_STREAM(camera_error_);
    }
  }
  *error = camera_error_;
  return camera_ ? &*camera_ : nullptr;
}

void RegistrationRos::checkCameraFrame(const std::string& frame_id)
{
  if (last_frame_id_ && *last_frame_id_ == frame_id)
  {
    return;
  }
  last_frame_id_ = frame_id;
  std::string report;  // the diagnostics follow the frame; the log says it once
  if (!camera_frame_.empty() && frame_id != camera_frame_)
  {
    report = "images on " + image_topic_ + " are in frame '" + frame_id +
             "' but ~camera_frame (the launch's camera_frame arg, the child of the camera-mount tf) is '" +
             camera_frame_ + "': ~detections carry the image's frame '" + frame_id +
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
  if (!(preview_rate_ > 0.0) || detections_pub_.getNumSubscribers() == 0)
  {
    return false;
  }
  const auto now = std::chrono::steady_clock::now();
  if (now < next_preview_)
  {
    return false;
  }
  // Steady cadence (a frame a little late does not push the next one back); after a pause at least half a period.
  const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(1.0 / preview_rate_));
  next_preview_ = std::max(next_preview_ + period, now + period / 2);
  return true;
}

void RegistrationRos::countBadImage(unsigned long serial, const std::string& problem)
{
  std::lock_guard<std::mutex> lock(mutex_);
  if (request_.active && request_.serial == serial)
  {
    ++request_.bad_images;
    request_.image_problem = problem;
  }
}

void RegistrationRos::imageCallback(const sensor_msgs::ImageConstPtr& image,
                                    const sensor_msgs::CameraInfoConstPtr& info)
{
  checkCameraFrame(image->header.frame_id);
  std::string camera_error;
  const CameraModel* camera = cameraFor(*info, &camera_error);
  // A frame of the running call is always processed; any other only for the preview, when one is due.
  unsigned long call = 0;  // serial of the call this frame belongs to, 0 = none
  {
    std::lock_guard<std::mutex> lock(mutex_);
    camera_problem_ = camera_error;
    if (request_.active && !request_.done)
    {
      if (image->header.stamp < request_.start)
      {
        ++request_.old_images;
      }
      else
      {
        call = request_.serial;
        ++request_.images;
        if (!camera)
        {
          ++request_.bad_images;
          request_.image_problem = camera_error;
        }
      }
    }
  }
  if (!camera || (call == 0 && !previewDue()))
  {
    return;
  }
  if (camera->width() != static_cast<int>(image->width) || camera->height() != static_cast<int>(image->height))
  {
    const std::string problem = "the image is " + std::to_string(image->width) + "x" + std::to_string(image->height) +
                                " but camera_info says " + std::to_string(camera->width()) + "x" +
                                std::to_string(camera->height());
    countBadImage(call, problem);
    NODELET_ERROR_STREAM_THROTTLE(5.0, problem);
    return;
  }
  cv_bridge::CvImageConstPtr gray;
  try
  {
    gray = image->encoding == sensor_msgs::image_encodings::MONO8 ? cv_bridge::toCvShare(image)
                                                                  : cv_bridge::toCvShare(image, "mono8");
  }
  catch (const cv_bridge::Exception& ex)
  {
    const std::string problem =
        "image encoding '" + image->encoding + "' cannot be converted to mono8: " + std::string(ex.what());
    countBadImage(call, problem);
    NODELET_ERROR_STREAM_THROTTLE(5.0, problem);
    return;
  }

  std::vector<Detection> detections;
  try
  {
    detections = detector_->detect(gray->image, cv::Rect(), camera);
  }
  catch (const std::exception& ex)  // never let an exception out of a nodelet callback
  {
    NODELET_ERROR_STREAM_THROTTLE(5.0, "tag detection failed: " << ex.what());
    return;
  }
  // Every detected tag: best planar pose and the gates.
  std::vector<std::optional<TagObservation>> obs(detections.size());
  std::vector<GateResult> gate(detections.size(), GateResult::kPass);
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    obs[i] = estimateTagPose(detections[i], tag_size_, *camera);
    gate[i] = obs[i] ? checkGates(*obs[i], *camera, gates_) : GateResult::kReprojectionError;
  }

  tagloc_msgs::TagDetectionArray array;
  array.header = image->header;
  array.detections.resize(detections.size());
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (std::size_t i = 0; i < detections.size(); ++i)
    {
      array.detections[i].in_map = connected_.count(detections[i].id) > 0;
    }
    // The running call takes the frame: its own frames, and a preview frame stamped after a call that started while
    // it was processed. A call that ended (or was replaced) meanwhile takes nothing.
    const bool joins = call == 0 && request_.active && !request_.done && image->header.stamp >= request_.start;
    if (joins)
    {
      call = request_.serial;
      ++request_.images;
    }
    if (call != 0 && request_.active && !request_.done && request_.serial == call)
    {
      // The first detection of each id of the pair (an id seen twice in one image: the first).
      int index[2] = {-1, -1};
      const int ids[2] = {request_.parent, request_.child};
      for (std::size_t i = 0; i < detections.size(); ++i)
      {
        for (int k = 0; k < 2; ++k)
        {
          if (detections[i].id == ids[k] && index[k] < 0)
          {
            index[k] = static_cast<int>(i);
          }
        }
      }
      TagStats* stats[2] = {&request_.parent_stats, &request_.child_stats};
      for (int k = 0; k < 2; ++k)
      {
        if (index[k] >= 0)
        {
          ++stats[k]->seen;
          const GateResult g = gate[index[k]];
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
      if (index[0] >= 0 && index[1] >= 0)
      {
        ++request_.both_seen;
        if (gate[index[0]] == GateResult::kPass && gate[index[1]] == GateResult::kPass)
        {
          PairFrame f;
          f.stamp = image->header.stamp.toSec();
          f.parent = *obs[index[0]];
          f.child = *obs[index[1]];
          f.camera = *camera;
          request_.frames.push_back(f);
          array.detections[index[0]].used = true;
          array.detections[index[1]].used = true;
          if (request_.frames.size() >= request_.min_frames)
          {
            request_.done = true;
            frames_cv_.notify_all();
          }
        }
      }
    }
  }

  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    const Detection& det = detections[i];
    tagloc_msgs::TagDetection& d = array.detections[i];
    d.id = det.id;
    d.size = tag_size_;
    for (int k = 0; k < 4; ++k)
    {
      d.corners[k].x = det.corners[k].x();
      d.corners[k].y = det.corners[k].y();
    }
    d.decision_margin = det.decision_margin;
    d.hamming = det.hamming;
    if (obs[i])  // else (no pose could be computed) pose and its figures stay zero, quaternion included
    {
      d.pose = tf2::toMsg(obs[i]->T_cam_tag);
      d.reprojection_error = obs[i]->reprojection_error;
      d.ambiguity_ratio = obs[i]->ambiguity_ratio;
      d.distance = obs[i]->distance;
      d.viewing_angle = obs[i]->viewing_angle;
    }
  }
  detections_pub_.publish(array);
}

std::string RegistrationRos::explainFailure(const Request& r, double timeout) const
{
  std::ostringstream m;
  const std::string in = " in " + fmt(timeout) + " s";
  const std::string have = std::to_string(r.frames.size()) + " of " + std::to_string(r.min_frames) +
                           " frames had both tags passing the quality gates";
  if (r.images == 0)
  {
    m << "no images on " << image_topic_ << in << (r.old_images ? " (only images stamped before the call)" : "") << "; "
      << have << "; check that the camera publishes (rostopic hz " << image_topic_ << ") and the topic remapping";
    return m.str();
  }
  if (r.bad_images == r.images)
  {
    m << r.image_problem << "; " << have;
    return m.str();
  }
  const auto notSeen = [&](int id, const TagStats& s, int other, const TagStats& o)
  {
    m << "tag " << id << " not seen" << in << " (" << r.images << " images; tag " << other << " seen in " << o.seen
      << "); " << have << "; point the camera so that tags " << r.parent << " and " << r.child
      << " are both fully in view, or step back";
    (void)s;
  };
  if (r.parent_stats.seen == 0 && r.child_stats.seen == 0)
  {
    m << "tags " << r.parent << " and " << r.child << " not seen" << in << " (" << r.images << " images); " << have
      << "; point the camera at both tags (right ids? family " << tag_family_ << ", " << tag_size_ << " m)";
    return m.str();
  }
  if (r.parent_stats.seen == 0)
  {
    notSeen(r.parent, r.parent_stats, r.child, r.child_stats);
    return m.str();
  }
  if (r.child_stats.seen == 0)
  {
    notSeen(r.child, r.child_stats, r.parent, r.parent_stats);
    return m.str();
  }
  m << "only " << have << in << " (" << r.images << " images, both tags detected in " << r.both_seen << ")";
  bool any = false;
  for (int k = 0; k < 2; ++k)
  {
    const TagStats& s = k == 0 ? r.parent_stats : r.child_stats;
    std::ostringstream reasons;
    for (int g = 1; g < kNumGateResults; ++g)
    {
      if (s.failed[g])
      {
        reasons << (reasons.tellp() > 0 ? ", " : "") << s.failed[g] << "x "
                << describeGate(static_cast<GateResult>(g), gates_);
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

bool RegistrationRos::registerPairCallback(tagloc_msgs::RegisterPair::Request& req,
                                           tagloc_msgs::RegisterPair::Response& res)
{
  res.success = false;
  res.frames_used = 0;
  res.child_in_parent = tf2::toMsg(Eigen::Isometry3d::Identity());
  const int max_id = familyMaxId(tag_family_);
  if (req.parent_id == req.child_id)
  {
    res.message = "parent_id and child_id are both " + std::to_string(req.parent_id) + ": register two different tags";
    return true;
  }
  for (int id : {req.parent_id, req.child_id})
  {
    if (id < 0 || id > max_id)
    {
      res.message = "tag " + std::to_string(id) + " is not a " + tag_family_ + " id (0.." + std::to_string(max_id) +
                    "); check the ids printed on the tags and ~tag_family";
      return true;
    }
  }
  const unsigned min_frames = req.min_frames > 0 ? req.min_frames : static_cast<unsigned>(min_frames_);
  const double timeout = req.timeout > 0.0 ? req.timeout : timeout_;
  if (!std::isfinite(timeout))
  {
    res.message = "timeout must be a finite number of seconds (0 = ~timeout)";
    return true;
  }

  Request finished;
  bool timed_out = false;
  std::string aborted;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    // Under simulated time the clock may not have started yet: wait (bounded) for it.
    const auto wall_start = std::chrono::steady_clock::now();
    const auto stall = std::chrono::duration<double>(clock_stall_timeout_);
    while (ros::Time::now().isZero() && !shutting_down_ && ros::ok())
    {
      if (std::chrono::steady_clock::now() - wall_start > stall)
      {
        aborted = "ROS time is zero for " + fmt(clock_stall_timeout_) +
                  " s: /use_sim_time is set but nothing publishes /clock (play the bag with --clock)";
        break;
      }
      frames_cv_.wait_for(lock, std::chrono::milliseconds(20));
    }
    if (aborted.empty())
    {
      request_ = Request();
      request_.serial = ++calls_;
      request_.parent = req.parent_id;
      request_.child = req.child_id;
      request_.min_frames = min_frames;
      request_.start = ros::Time::now();
      request_.active = true;
      ros::Time last_now = request_.start;
      auto last_change = std::chrono::steady_clock::now();
      while (!request_.done)
      {
        if (shutting_down_ || !ros::ok())
        {
          aborted = "shutting down";
          break;
        }
        const ros::Time now = ros::Time::now();
        if (now < request_.start)
        {
          request_.start = now;  // time jumped back (a bag restarted): count from here
        }
        if ((now - request_.start).toSec() >= timeout)
        {
          timed_out = true;
          break;
        }
        if (now != last_now)
        {
          last_now = now;
          last_change = std::chrono::steady_clock::now();
        }
        else if (std::chrono::steady_clock::now() - last_change > stall)
        {
          aborted = "ROS time stood still for " + fmt(clock_stall_timeout_) + " s (a paused bag or a stopped /clock)";
          break;
        }
        frames_cv_.wait_for(lock, std::chrono::milliseconds(10));
      }
      request_.active = false;
      finished = std::move(request_);
      request_ = Request();
    }
  }
  if (!aborted.empty())
  {
    res.message = "register_pair " + std::to_string(req.parent_id) + " -> " + std::to_string(req.child_id) +
                  " aborted: " + aborted + "; " + std::to_string(finished.frames.size()) + " of " +
                  std::to_string(min_frames) + " frames collected; nothing changed";
    NODELET_WARN_STREAM(res.message);
    return true;
  }
  if (timed_out || finished.frames.size() < min_frames)
  {
    res.message = explainFailure(finished, timeout);
    {
      std::lock_guard<std::mutex> lock(map_mutex_);
      last_call_ = res.message;
      last_call_ok_ = false;
    }
    NODELET_WARN_STREAM("register_pair " << req.parent_id << " -> " << req.child_id << " failed: " << res.message);
    return true;
  }

  AddPairResult result;
  try
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    result = registrar_->addPair(req.parent_id, req.child_id, finished.frames);
  }
  catch (const std::exception& ex)  // addPair commits only at its end: the map is unchanged
  {
    result = AddPairResult();
    result.message = std::string("internal error while estimating the pair (map unchanged): ") + ex.what();
  }
  res.success = result.ok;
  res.message = result.message;
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    last_call_ = result.message;
    last_call_ok_ = result.ok;
  }
  if (result.ok)
  {
    res.frames_used = result.frames_used;
    res.child_in_parent = tf2::toMsg(result.edge.T_parent_child);
    res.translation_std = result.edge.translation_std;
    res.rotation_std = result.edge.rotation_std;
    NODELET_INFO_STREAM(res.message);
    if (result.closes_loop)
    {
      std::lock_guard<std::mutex> lock(map_mutex_);
      last_loop_ = result;
    }
    publishMap();
  }
  else
  {
    res.frames_used = 0;
    res.translation_std = result.estimate.spread.translation_std;
    res.rotation_std = result.estimate.spread.rotation_std;
    NODELET_WARN_STREAM("register_pair " << req.parent_id << " -> " << req.child_id << " failed: " << res.message);
  }
  return true;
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
  status.add("reference tag", reference_tag_);
  status.add("world frame", world_frame_);
  status.add("camera frame", frame_mismatch.empty() ? camera_frame_ : frame_mismatch);
}

bool RegistrationRos::saveMapCallback(tagloc_msgs::SaveMap::Request& req, tagloc_msgs::SaveMap::Response& res)
{
  std::string path = req.path;
  if (path.empty())
  {
    pnh_.getParam("map_path", map_path_);  // picks up a rosparam set since start
    path = map_path_;
  }
  res.path = path;
  TagMap map;
  std::set<int> unreachable;
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    map = registrar_->map();
    unreachable = registrar_->unreachable();
  }
  std::string error;
  bool saved = false;
  try
  {
    saved = saveTagMap(path, map, &error);
  }
  catch (const std::exception& ex)
  {
    error = ex.what();
  }
  if (!saved)
  {
    res.success = false;
    res.num_tags = 0;
    res.message = "map not saved to " + path + ": " + error + "; any previous file there is unchanged";
    NODELET_ERROR_STREAM(res.message);
    return true;
  }
  res.success = true;
  res.num_tags = static_cast<uint32_t>(map.tags.size());
  std::ostringstream m;
  m << "saved " << map.tags.size() << " tags and " << map.edges.size() << " edges to " << path;
  if (!unreachable.empty())
  {
    m << "; not saved (registered but not connected to reference tag " << reference_tag_ << "):";
    for (int id : unreachable)
    {
      m << " " << id;
    }
  }
  res.message = m.str();
  NODELET_INFO_STREAM(res.message);
  return true;
}

bool RegistrationRos::resetCallback(std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res)
{
  {
    std::lock_guard<std::mutex> lock(map_mutex_);
    registrar_->reset();
    last_loop_ = AddPairResult();
  }
  publishMap();
  res.success = true;
  res.message =
      "all registrations forgotten; the map holds the reference tag " + std::to_string(reference_tag_) + " only";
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
  std::vector<geometry_msgs::TransformStamped> transforms;
  visualization_msgs::MarkerArray markers;
  visualization_msgs::Marker clear;
  clear.header.frame_id = world_frame_;
  clear.header.stamp = stamp;
  clear.action = visualization_msgs::Marker::DELETEALL;
  markers.markers.push_back(clear);
  int marker_id = 0;
  for (const auto& [id, tag] : map.tags)
  {
    geometry_msgs::TransformStamped t;
    t.header.stamp = stamp;
    t.header.frame_id = world_frame_;
    t.child_frame_id = "tag_" + std::to_string(id);
    const geometry_msgs::Pose p = tf2::toMsg(tag.T_world_tag);
    t.transform.translation.x = p.position.x;
    t.transform.translation.y = p.position.y;
    t.transform.translation.z = p.position.z;
    t.transform.rotation = p.orientation;
    transforms.push_back(t);

    visualization_msgs::Marker box;
    box.header.frame_id = world_frame_;
    box.header.stamp = stamp;
    box.ns = "tags";
    box.id = marker_id++;
    box.type = visualization_msgs::Marker::CUBE;
    box.action = visualization_msgs::Marker::ADD;
    box.pose = p;
    box.scale.x = tag.size;
    box.scale.y = tag.size;
    box.scale.z = 0.01;
    box.color.r = box.color.g = box.color.b = id == map.reference_tag ? 1.0f : 0.85f;
    box.color.a = 0.9f;
    markers.markers.push_back(box);

    visualization_msgs::Marker label = box;
    label.ns = "labels";
    label.id = marker_id++;
    label.type = visualization_msgs::Marker::TEXT_VIEW_FACING;
    label.pose = tf2::toMsg(tag.T_world_tag * Eigen::Translation3d(0.0, 0.75 * tag.size, 0.05));
    label.scale.x = label.scale.y = 0.0;
    label.scale.z = 0.12;
    label.color.r = label.color.g = label.color.b = 1.0f;
    label.color.a = 1.0f;
    label.text = (id == map.reference_tag ? "ref " : "") + std::to_string(id);
    markers.markers.push_back(label);
  }
  for (std::size_t i = 0; i < map.edges.size(); ++i)
  {
    const MapEdge& e = map.edges[i];
    if (!map.hasTag(e.parent) || !map.hasTag(e.child))
    {
      continue;
    }
    visualization_msgs::Marker line;
    line.header.frame_id = world_frame_;
    line.header.stamp = stamp;
    line.ns = "pairs";
    line.id = marker_id++;
    line.type = visualization_msgs::Marker::LINE_LIST;
    line.action = visualization_msgs::Marker::ADD;
    line.pose.orientation.w = 1.0;
    line.scale.x = 0.02;
    geometry_msgs::Point a, b;
    const Eigen::Vector3d pa = map.tags.at(e.parent).T_world_tag.translation();
    const Eigen::Vector3d pb = map.tags.at(e.child).T_world_tag.translation();
    a.x = pa.x();
    a.y = pa.y();
    a.z = pa.z();
    b.x = pb.x();
    b.y = pb.y();
    b.z = pb.z();
    line.points = {a, b};
    // Green (tight) to red (at the spread limits).
    const PairEstimatorParams& lim = registrar_params_.estimator;
    const double q =
        std::min(1.0, std::max(e.translation_std / lim.max_translation_std, e.rotation_std / lim.max_rotation_std));
    line.color.r = static_cast<float>(q);
    line.color.g = static_cast<float>(1.0 - q);
    line.color.b = 0.0f;
    line.color.a = 1.0f;
    markers.markers.push_back(line);
  }
  tf_broadcaster_.sendTransform(transforms);
  markers_pub_.publish(markers);

  // ~report: the figures behind the map (YAML), for operators and tests.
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
  if (loop.closes_loop)
  {
    y << "loop_closure: {parent: " << loop.edge.parent << ", child: " << loop.edge.child
      << ", translation_error: " << loop.loop_translation_error << ", rotation_error: " << loop.loop_rotation_error
      << ", translation_bound: " << loop.loop_translation_bound << ", rotation_bound: " << loop.loop_rotation_bound
      << "}\n";
  }
  std_msgs::String report;
  report.data = y.str();
  report_pub_.publish(report);
}

}  // namespace tagloc
