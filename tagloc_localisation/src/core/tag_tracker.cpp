#include "tagloc_localisation/tag_tracker.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "tagloc_localisation/se3.h"

#ifdef __linux__
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>
#endif

namespace tagloc
{
namespace
{
/// Nice value of the search thread (0 = the caller's; 19 = lowest priority).
constexpr int kSearchNice = 10;

double msSince(const std::chrono::steady_clock::time_point& t0)
{
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

int idOf(int id)
{
  return id;
}
template <typename T>
int idOf(const T& tag)
{
  return tag.id;
}

// Merges overlapping windows until none overlap (a handful of windows: quadratic is fine); a merged window keeps the
// smallest tag side of its parts.
template <typename W>
std::vector<W> mergeOverlapping(std::vector<W> windows)
{
  bool merged = true;
  while (merged)
  {
    merged = false;
    for (std::size_t i = 0; i < windows.size() && !merged; ++i)
    {
      for (std::size_t j = i + 1; j < windows.size(); ++j)
      {
        if ((windows[i].rect & windows[j].rect).area() > 0)
        {
          windows[i].rect |= windows[j].rect;
          windows[i].min_side = std::min(windows[i].min_side, windows[j].min_side);
          windows.erase(windows.begin() + static_cast<long>(j));
          merged = true;
          break;
        }
      }
    }
  }
  return windows;
}

/// Box side of a detection (pixels): the larger extent of its corners.
double boxSide(const Detection& d, double* umin, double* vmin, double* umax, double* vmax)
{
  *umin = *vmin = 1e18;
  *umax = *vmax = -1e18;
  for (const auto& c : d.corners)
  {
    *umin = std::min(*umin, c.x());
    *umax = std::max(*umax, c.x());
    *vmin = std::min(*vmin, c.y());
    *vmax = std::max(*vmax, c.y());
  }
  return std::max(*umax - *umin, *vmax - *vmin);
}
}  // namespace

std::unique_ptr<TagTracker> TagTracker::create(const DetectorParams& full_frame, const TagTrackerParams& params,
                                               std::string* error)
{
  auto fail = [error](const std::string& msg) -> std::unique_ptr<TagTracker>
  {
    if (error)
    {
      *error = msg;
    }
    return nullptr;
  };
  if (params.full_frame_every < 0)
  {
    return fail("full_frame_every must be >= 0, got " + std::to_string(params.full_frame_every));
  }
  if (!(params.margin_fraction >= 0.0) || !(params.min_margin_px >= 0.0) || !(params.min_tag_px >= 0.0) ||
      !(params.small_tag_px >= 0.0))
  {
    return fail("window margins, min_tag_px and small_tag_px must be >= 0");
  }
  if (!(params.search_period >= 0.0))
  {
    return fail("search_period must be >= 0, got " + std::to_string(params.search_period));
  }
  if (!(params.max_prediction_age > 0.0))
  {
    return fail("max_prediction_age must be > 0, got " + std::to_string(params.max_prediction_age));
  }
  if (!(params.acquisition_quad_decimate == 0.0 || params.acquisition_quad_decimate >= 1.0))
  {
    return fail("acquisition_quad_decimate must be 0 or >= 1, got " + std::to_string(params.acquisition_quad_decimate));
  }
  std::unique_ptr<TagTracker> t(new TagTracker());
  t->params_ = params;
  t->full_ = Detector::create(full_frame, error);
  if (!t->full_)
  {
    return nullptr;
  }
  DetectorParams w = full_frame;
  w.quad_decimate = params.window_quad_decimate;
  t->window_ = Detector::create(w, error);
  if (!t->window_)
  {
    return nullptr;
  }
  w.quad_decimate = 1.0;
  t->window_full_res_ = Detector::create(w, error);
  if (!t->window_full_res_)
  {
    return nullptr;
  }
  if (params.acquisition_quad_decimate >= 1.0 && params.acquisition_quad_decimate != full_frame.quad_decimate)
  {
    w.quad_decimate = params.acquisition_quad_decimate;
    t->acquire_ = Detector::create(w, error);
    if (!t->acquire_)
    {
      return nullptr;
    }
  }
  t->family_ = full_frame.family;
  return t;
}

std::vector<Detection> TagTracker::acquire(const cv::Mat& gray, const CameraModel& camera, bool* fell_back) const
{
  *fell_back = false;
  if (acquire_)
  {
    std::vector<Detection> coarse = acquire_->detect(gray, cv::Rect(), &camera);
    if (std::any_of(coarse.begin(), coarse.end(), [this](const Detection& d) { return isMapTag(d.id); }))
    {
      return coarse;
    }
    *fell_back = true;
  }
  return full_->detect(gray, cv::Rect(), &camera);
}

void TagTracker::setMap(const TagMap& map)
{
  tags_.clear();
  tags_.reserve(map.tags.size());
  for (const auto& kv : map.tags)
  {
    TrackedTag t;
    t.id = kv.first;
    t.centre_world = kv.second.T_world_tag.translation();
    t.normal_world = kv.second.T_world_tag.linear().col(2);
    t.radius = kv.second.size * std::sqrt(0.5);
    const auto corners = tagCornersInTagFrame(kv.second.size);
    for (int k = 0; k < 4; ++k)
    {
      t.corners_world[k] = kv.second.T_world_tag * corners[k];
    }
    tags_.push_back(t);
  }
  reset();
}

void TagTracker::reset()
{
  history_ = 0;
  frames_since_full_ = 0;
  frames_since_search_ = 0;
  last_search_stamp_ = -1e300;
  seeds_.clear();
}

void TagTracker::update(const Eigen::Isometry3d& T_world_cam, double stamp)
{
  if (history_ > 0 && stamp <= stamp_last_)
  {
    history_ = 0;  // time went backwards (bag restarted): start again
    last_search_stamp_ = -1e300;
  }
  T_world_cam_prev_ = T_world_cam_last_;
  stamp_prev_ = stamp_last_;
  T_world_cam_last_ = T_world_cam;
  stamp_last_ = stamp;
  history_ = std::min(history_ + 1, 2);
}

bool TagTracker::predictPose(double stamp, Eigen::Isometry3d* T_world_cam) const
{
  if (history_ == 0 || stamp < stamp_last_ || stamp - stamp_last_ > params_.max_prediction_age)
  {
    return false;
  }
  *T_world_cam = T_world_cam_last_;
  const double dt_prev = stamp_last_ - stamp_prev_;
  if (params_.constant_velocity && history_ >= 2 && dt_prev > 1e-6 &&
      stamp_last_ - stamp_prev_ <= params_.max_prediction_age)
  {
    // Constant velocity in the camera frame: the last motion, scaled to the time since the last pose.
    const Eigen::Isometry3d T_prev_last = invert(T_world_cam_prev_) * T_world_cam_last_;
    const Vector6d v = toVector(T_prev_last) * ((stamp - stamp_last_) / dt_prev);
    *T_world_cam = T_world_cam_last_ * fromVector(v);
  }
  return true;
}

std::vector<cv::Rect> TagTracker::predictWindows(const CameraModel& camera, const Eigen::Isometry3d& T_world_cam,
                                                 int* predicted, int* candidates) const
{
  std::vector<cv::Rect> rects;
  for (const Window& w : mergeOverlapping(predict(camera, T_world_cam, predicted, candidates, nullptr)))
  {
    rects.push_back(w.rect);
  }
  return rects;
}

TagTracker::Window TagTracker::windowAround(double umin, double vmin, double umax, double vmax, double margin_scale,
                                            const cv::Rect& image) const
{
  const double side = std::max(umax - umin, vmax - vmin);
  const double m = margin_scale * std::max(params_.min_margin_px, params_.margin_fraction * side);
  // Origins on multiples of 8 pixels: the detector's threshold tiles then line up with the full frame's.
  const int x0 = (static_cast<int>(std::floor(std::max(0.0, umin - m))) / 8) * 8;
  const int y0 = (static_cast<int>(std::floor(std::max(0.0, vmin - m))) / 8) * 8;
  const int x1 = static_cast<int>(std::ceil(std::min<double>(image.width, umax + m)));
  const int y1 = static_cast<int>(std::ceil(std::min<double>(image.height, vmax + m)));
  Window w;
  w.rect = cv::Rect(x0, y0, std::max(0, x1 - x0), std::max(0, y1 - y0)) & image;
  w.min_side = side;
  return w;
}

int mapTagsInView(const TagMap& map, const CameraModel& camera, const Eigen::Isometry3d& T_world_cam,
                  double min_side_px)
{
  const Eigen::Isometry3d T_cam_world = invert(T_world_cam);
  // rays beyond the image's pinhole cone (grown for the distortion) are not projected: a lens model far outside its
  // field of view can fold them back into the image
  const double tan_x = 1.2 * std::max(camera.cx(), camera.width() - camera.cx()) / camera.fx();
  const double tan_y = 1.2 * std::max(camera.cy(), camera.height() - camera.cy()) / camera.fy();
  int n = 0;
  for (const auto& kv : map.tags)
  {
    const MapTag& tag = kv.second;
    if (tag.T_world_tag.linear().col(2).dot(T_world_cam.translation() - tag.T_world_tag.translation()) <= 0.0)
    {
      continue;  // seen from behind
    }
    const auto corners = tagCornersInTagFrame(tag.size);
    double umin = 1e18, vmin = 1e18, umax = -1e18, vmax = -1e18;
    bool inside = true;
    for (int k = 0; k < 4 && inside; ++k)
    {
      const Eigen::Vector3d p = T_cam_world * (tag.T_world_tag * corners[k]);
      if (!(p.z() > 0.05) || std::abs(p.x()) > tan_x * p.z() || std::abs(p.y()) > tan_y * p.z())
      {
        inside = false;
        break;
      }
      const Eigen::Vector2d uv = camera.project(p);
      inside = uv.allFinite() && uv.x() >= 0.0 && uv.y() >= 0.0 && uv.x() <= camera.width() - 1.0 &&
               uv.y() <= camera.height() - 1.0;
      umin = std::min(umin, uv.x());
      umax = std::max(umax, uv.x());
      vmin = std::min(vmin, uv.y());
      vmax = std::max(vmax, uv.y());
    }
    if (inside && std::max(umax - umin, vmax - vmin) >= min_side_px)
    {
      ++n;
    }
  }
  return n;
}

std::vector<TagTracker::Window> TagTracker::predict(const CameraModel& camera, const Eigen::Isometry3d& T_world_cam,
                                                    int* predicted, int* candidates, std::vector<int>* ids) const
{
  std::vector<Window> rects;
  int n_pred = 0, n_cand = 0;
  const Eigen::Isometry3d T_cam_world = invert(T_world_cam);
  const Eigen::Matrix3d R = T_cam_world.linear();
  const Eigen::Vector3d t = T_cam_world.translation();
  const Eigen::Vector3d cam_world = T_world_cam.translation();
  const double W = camera.width(), H = camera.height();
  // Half-angle of a cone that holds the whole image (from the corner rays of the pinhole part), as a cosine.
  const double tan_x = std::max(camera.cx(), W - camera.cx()) / camera.fx();
  const double tan_y = std::max(camera.cy(), H - camera.cy()) / camera.fy();
  const double tan_cone = std::sqrt(tan_x * tan_x + tan_y * tan_y) * 1.2;  // distortion and the tag's extent
  const double f = std::max(camera.fx(), camera.fy());
  const cv::Rect image(0, 0, camera.width(), camera.height());
  for (const TrackedTag& tag : tags_)
  {
    // Cheap visibility test on the centre: in front, within the cone (grown by the tag's radius), facing the camera,
    // big enough at its distance.
    const Eigen::Vector3d c = R * tag.centre_world + t;
    if (c.z() <= -tag.radius)
    {
      continue;
    }
    const double lateral = std::hypot(c.x(), c.y());
    if (lateral > tan_cone * std::max(c.z(), 0.0) + tag.radius)
    {
      continue;
    }
    if (tag.normal_world.dot(cam_world - tag.centre_world) <= 0.0)
    {
      continue;  // seen from behind
    }
    const double range = c.norm();
    if (2.0 * tag.radius * f / std::max(range, 1e-6) < params_.min_tag_px)
    {
      continue;
    }
    ++n_cand;
    double umin = 1e18, vmin = 1e18, umax = -1e18, vmax = -1e18;
    bool in_front = true;
    for (int k = 0; k < 4; ++k)
    {
      const Eigen::Vector3d p = R * tag.corners_world[k] + t;
      if (p.z() < 0.05)
      {
        in_front = false;
        break;
      }
      const Eigen::Vector2d uv = camera.project(p);
      umin = std::min(umin, uv.x());
      umax = std::max(umax, uv.x());
      vmin = std::min(vmin, uv.y());
      vmax = std::max(vmax, uv.y());
    }
    if (!in_front || !std::isfinite(umin) || !std::isfinite(vmin) || !std::isfinite(umax) || !std::isfinite(vmax))
    {
      continue;
    }
    const double side = std::max(umax - umin, vmax - vmin);
    if (side < params_.min_tag_px || umax < 0 || vmax < 0 || umin > W || vmin > H)
    {
      continue;
    }
    const Window w = windowAround(umin, vmin, umax, vmax, 1.0, image);
    if (w.rect.width >= 16 && w.rect.height >= 16)
    {
      rects.push_back(w);
      ++n_pred;
      if (ids)
      {
        ids->push_back(tag.id);
      }
    }
  }
  if (predicted)
  {
    *predicted = n_pred;
  }
  if (candidates)
  {
    *candidates = n_cand;
  }
  return rects;
}

bool TagTracker::isMapTag(int id) const
{
  // tags_ is sorted by id (from the map's std::map): a binary search, not a pass over the map.
  return std::binary_search(tags_.begin(), tags_.end(), id,
                            [](const auto& a, const auto& b) { return idOf(a) < idOf(b); });
}

TrackedFrame TagTracker::track(const cv::Mat& gray, const CameraModel& camera, double stamp)
{
  TrackedFrame out;
  ++frames_since_search_;
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<Window> windows;
  std::vector<int> predicted_ids;
  Eigen::Isometry3d T_world_cam;
  const bool have_pose = params_.enabled && predictPose(stamp, &T_world_cam);
  if (have_pose)
  {
    windows = predict(camera, T_world_cam, &out.predicted, &out.candidates, &predicted_ids);
  }
  // Seeds: tags of the last full-frame search without a predicted window (margins doubled: frames have passed).
  const cv::Rect image(0, 0, camera.width(), camera.height());
  if (params_.enabled && stamp >= seeds_stamp_ && stamp - seeds_stamp_ <= params_.max_prediction_age)
  {
    for (const Detection& d : seeds_)
    {
      if (std::find(predicted_ids.begin(), predicted_ids.end(), d.id) != predicted_ids.end())
      {
        continue;
      }
      double umin, vmin, umax, vmax;
      boxSide(d, &umin, &vmin, &umax, &vmax);
      const Window w = windowAround(umin, vmin, umax, vmax, 2.0, image);
      if (w.rect.width >= 16 && w.rect.height >= 16)
      {
        windows.push_back(w);
        ++out.seeded;
      }
    }
  }
  seeds_.clear();
  windows = mergeOverlapping(windows);
  out.predict_ms = msSince(t0);
  const auto t1 = std::chrono::steady_clock::now();
  bool map_tag = false;
  for (const Window& w : windows)
  {
    const bool full_res = w.min_side < params_.small_tag_px;
    out.windows.push_back(w.rect);
    out.window_full_res.push_back(full_res);
    for (const Detection& d : (full_res ? window_full_res_ : window_)->detect(gray, w.rect, &camera))
    {
      const bool dup =
          std::any_of(out.detections.begin(), out.detections.end(), [&d](const Detection& e) { return e.id == d.id; });
      if (!dup)
      {
        map_tag = map_tag || isMapTag(d.id);
        out.detections.push_back(d);
      }
    }
  }
  out.detect_ms = msSince(t1);
  if (map_tag)
  {
    std::sort(out.detections.begin(), out.detections.end(),
              [](const Detection& a, const Detection& b) { return a.id < b.id; });
    return out;
  }
  out.lost = have_pose;
  out.needs_search = true;
  out.detections.clear();
  return out;
}

bool TagTracker::searchDue(double stamp) const
{
  return (params_.full_frame_every > 0 && frames_since_search_ >= params_.full_frame_every) ||
         (params_.search_period > 0.0 && stamp - last_search_stamp_ >= params_.search_period);
}

void TagTracker::searchStarted(double stamp)
{
  last_search_stamp_ = stamp;
  frames_since_search_ = 0;
}

void TagTracker::addSeeds(const std::vector<Detection>& detections, double stamp)
{
  seeds_ = detections;
  seeds_stamp_ = stamp;
}

TrackedFrame TagTracker::detect(const cv::Mat& gray, const CameraModel& camera, double stamp)
{
  TrackedFrame out;
  const bool due = (params_.full_frame_every > 0 && frames_since_full_ + 1 >= params_.full_frame_every);
  if (params_.enabled && !due)
  {
    out = track(gray, camera, stamp);
    if (!out.needs_search)
    {
      ++frames_since_full_;
      return out;
    }
    out.needs_search = false;
  }
  const auto t1 = std::chrono::steady_clock::now();
  out.detections = full_->detect(gray, cv::Rect(), &camera);
  out.detect_ms += msSince(t1);
  out.full_frame = true;
  frames_since_full_ = 0;
  return out;
}

std::unique_ptr<FullFrameSearch> FullFrameSearch::create(const DetectorParams& params, Done done, std::string* error)
{
  std::unique_ptr<FullFrameSearch> s(new FullFrameSearch());
  s->detector_ = Detector::create(params, error);
  if (!s->detector_)
  {
    return nullptr;
  }
  s->done_ = std::move(done);
  s->thread_ = std::thread(&FullFrameSearch::run, s.get());
  return s;
}

FullFrameSearch::~FullFrameSearch()
{
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable())
  {
    thread_.join();
  }
}

bool FullFrameSearch::submit(Job job)
{
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_ || has_job_ || running_)
    {
      return false;
    }
    job_ = std::move(job);
    has_job_ = true;
  }
  wake_.notify_one();
  return true;
}

bool FullFrameSearch::busy() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return has_job_ || running_;
}

void FullFrameSearch::run()
{
#ifdef __linux__
  // Below the image callback: on busy cores a tracked frame goes first, the background search waits.
  setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), kSearchNice);
#endif
  while (true)
  {
    Result result;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      wake_.wait(lock, [this] { return stop_ || has_job_; });
      if (stop_)
      {
        return;
      }
      result.job = std::move(job_);
      job_ = Job();
      has_job_ = false;
      running_ = true;
    }
    const auto t0 = std::chrono::steady_clock::now();
    try
    {
      result.detections = detector_->detect(result.job.gray, cv::Rect(), result.job.camera.get());
    }
    catch (const std::exception& e)
    {
      result.error = e.what();
    }
    catch (...)
    {
      result.error = "unknown exception";
    }
    result.detect_ms = msSince(t0);
    try
    {
      done_(std::move(result));
    }
    catch (...)
    {
      // the callback owns its errors; nothing may leave this thread
    }
    std::lock_guard<std::mutex> lock(mutex_);
    running_ = false;
  }
}

}  // namespace tagloc
