/**
 * tagloc_evaluate_localiser: both per-image estimators (fused and the paper's best_tag) on rendered sequences of a
 * scene against the exact ground truth, per frame class, in one process (renderer, core detector, tag poses,
 * Localiser; no ROS master).
 *
 *   tagloc_evaluate_localiser --scene NAME|FILE.yaml [--adversarial N [--first-seed S]] [--fps F] [--decimate D]
 *                             [--frames-csv FILE] [--explain-mm E] [--imu] [--per-image] [--tag-noise-test P]
 *                             [--set NAME=VALUE]...
 *
 * Without --adversarial the scene's own localisation path is played (the bags' frames); with it, the seeded
 * adversarial episodes of tagloc_bringup/adversarial.h. Frames are rendered as tagloc_make_bags renders them (motion
 * blur, frame seeds 1000000 + k), detected on the full frame (refine_corners on, the scene's camera) and given to a
 * fused and a best_tag Localiser with the localisation.yaml defaults and the exact map.
 *
 * Frame classes, from the truth alone (tags whose whole printed square is in the image and faces the camera):
 * `one tag` exactly one; `far frontal` one, >= 2.5 m and <= 10 deg off its normal; `grazing beside near` two or
 * more, one of them >= 55 deg off its normal; `several good` two or more, none >= 55 deg.
 * Per class and estimator: frames, localised, position error RMS / max, rotation error RMS / max, mean NEES, and
 * for fused the frames more than 3 sigma (its own position covariance) worse than best_tag. Lock-ins: runs of
 * frames with a rotation error above 2 deg longer than 3 frames while a second usable tag (<= 60 deg, >= 25 px) is
 * in view, or longer than 10 frames at all.
 * --imu adds a third estimator, fused+imu: the fused one with the scene's simulated IMU (tagloc_bringup/inertial.h)
 * along the path as its attitude prior (AttitudeAiding, the nodelet's defaults) and the truth map's gravity; and the
 * odometry (OdometryFilter, the nodelet's defaults) fed with that IMU's rates, fused+imu's poses and the simulated
 * pressure sensor's depth, evaluated at every image's stamp (after its pose), split by the time since its last
 * accepted pose.
 * --per-image adds "fused per image": the fused estimator without its motion filter (LocaliserParams::motion_filter
 * false), each image's pose alone, as the fused one was before the filter; the CSV's image_* columns are its.
 * --tag-noise-test P sets LocaliserParams::tag_noise_test of the fused estimators (the nodelet's ~tag_noise_test; 0 =
 * every tag keeps its corner model), for A/B runs against the default: the same as --set tag_noise_test=P.
 * --set NAME=VALUE (repeatable) sets one parameter of the fused estimators, for A/B runs: a numeric or boolean
 * localiser parameter of the nodelet by its ROS name (e.g. decisive_chi2, evidence_time), or a constant of the
 * corner-noise model as corner_noise/NAME (fit_scale, floor_px, small_tag_px, oblique_px, blur_px, blur_width0_px,
 * low_contrast_px, unrefined_sigma_px; corner_noise.h).
 * --explain-mm E prints, for every frame whose fused position error exceeds E mm, each detection against the truth:
 * distance, viewing angle, size, corner error (pixels, largest of the four), the refinement's corner sigma, the pose
 * NEES its corner errors imply under the corner-noise model (impliedPoseNees; 6 = consistent), its corners'
 * chi-square at the exact pose and at the fused image pose, the NEES of that image pose's T_cam_tag against the exact
 * one under the corners' information there (tagPoseInformation; right perturbation in the tag frame), and what the
 * fused estimator did with it; per frame also the candidate poses the image left, the alternatives' probability and
 * (with --per-image, else -1) the per-image estimator's NEES.
 */
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <string>
#include <type_traits>
#include <vector>

#include "tagloc_bringup/adversarial.h"
#include "tagloc_bringup/inertial.h"
#include "tagloc_bringup/renderer.h"
#include "tagloc_bringup/scene.h"
#include "tagloc_bringup/trajectory.h"
#include "tagloc_localisation/attitude.h"
#include "tagloc_localisation/detector.h"
#include "tagloc_localisation/fused_pose.h"
#include "tagloc_localisation/localisation_params.h"
#include "tagloc_localisation/numeric.h"
#include "tagloc_localisation/odometry_filter.h"
#include "tagloc_localisation/se3.h"
#include "tagloc_localisation/tag_pose.h"
#include "tagloc_localisation/tag_tracker.h"

using namespace tagloc;
using namespace tagloc::sim;

namespace
{
/**
 * Applies one --set NAME=VALUE to the fused estimators' parameters (see the file's comment); false with *error
 * naming what is wrong.
 */
bool setParameter(const std::string& assignment, LocaliserParams* params, std::string* error)
{
  const std::size_t eq = assignment.find('=');
  const std::string name = assignment.substr(0, eq);
  const std::string text = eq == std::string::npos ? "" : assignment.substr(eq + 1);
  char* end = nullptr;
  const double value = std::strtod(text.c_str(), &end);
  const bool number = !text.empty() && end && *end == '\0' && std::isfinite(value);
  const bool boolean = text == "true" || text == "false";
  const std::map<std::string, double*> noise = {{"corner_noise/fit_scale", &params->noise.fit_scale},
                                                {"corner_noise/floor_px", &params->noise.floor_px},
                                                {"corner_noise/small_tag_px", &params->noise.small_tag_px},
                                                {"corner_noise/oblique_px", &params->noise.oblique_px},
                                                {"corner_noise/blur_px", &params->noise.blur_px},
                                                {"corner_noise/blur_width0_px", &params->noise.blur_width0_px},
                                                {"corner_noise/low_contrast_px", &params->noise.low_contrast_px},
                                                {"corner_noise/unrefined_sigma_px", &params->noise.unrefined_sigma_px}};
  bool found = false, ok = false;
  if (const auto it = noise.find(name); it != noise.end())
  {
    found = true;
    ok = number;
    if (ok)
    {
      *it->second = value;
    }
  }
  LocalisationParams all;
  all.localiser = *params;
  visitParameters(all,
                  [&](const std::string& key, auto& field)
                  {
                    using T = std::decay_t<decltype(field)>;
                    if (key != name || found)
                    {
                      return;
                    }
                    found = true;
                    if constexpr (std::is_same_v<T, bool>)
                    {
                      ok = boolean;
                      field = text == "true";
                    }
                    else if constexpr (std::is_arithmetic_v<T>)
                    {
                      ok = number;
                      field = static_cast<T>(value);
                    }
                  });
  if (!found || !ok)
  {
    *error = !found ? "--set " + assignment + ": no such parameter"
                    : "--set " + assignment + ": not a value of that parameter (a number, or true / false)";
    return false;
  }
  *params = all.localiser;
  return true;
}

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

struct Stats
{
  int n = 0, localised = 0;
  double e2 = 0.0, emax = 0.0, r2 = 0.0, rmax = 0.0, nees = 0.0, esum = 0.0;
  int worse3 = 0;
  void add(double e, double r, double ne)
  {
    ++localised;
    e2 += e * e;
    esum += e;
    emax = std::max(emax, e);
    r2 += r * r;
    rmax = std::max(rmax, r);
    nees += std::isfinite(ne) ? ne : 1e6;
  }
};

/// Lock-in counter over one estimator's frames.
struct LockIns
{
  int run = 0, run_with_second = 0;
  bool counted = false;
  std::vector<unsigned> frames;  ///< the frame at which each lock-in was counted (one per lock-in)
  void add(bool bad, bool second_usable, unsigned frame)
  {
    if (!bad)
    {
      run = run_with_second = 0;
      counted = false;
      return;
    }
    ++run;
    run_with_second = second_usable ? run_with_second + 1 : 0;
    if (!counted && (run > 10 || run_with_second > 3))
    {
      counted = true;
      frames.push_back(frame);
    }
  }
};

// fused+imu+odometry: what ~pose gives with the IMU (the odometry's estimate at the image after its pose)
const char* kEstimators[] = {"fused", "best_tag", "fused+imu", "fused per image", "fused+imu+odometry"};
const char* kClasses[] = {"one tag", "far frontal", "grazing beside near", "several good", "all with a tag"};
}  // namespace

int main(int argc, char** argv)
{
  std::string scene_arg, frames_csv;
  AdversarialOptions adv;
  adv.count = 0;
  double fps = 10.0, decimate = 2.0, explain_mm = -1.0;
  bool with_imu = false, with_per_image = false;
  std::vector<std::string> assignments;
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    const bool has = i + 1 < argc;
    if (a == "--scene" && has)
      scene_arg = argv[++i];
    else if (a == "--adversarial" && has)
      adv.count = static_cast<unsigned>(std::max(0, std::atoi(argv[++i])));
    else if (a == "--first-seed" && has)
      adv.first_seed = static_cast<unsigned>(std::max(0, std::atoi(argv[++i])));
    else if (a == "--fps" && has)
      fps = std::atof(argv[++i]);
    else if (a == "--decimate" && has)
      decimate = std::atof(argv[++i]);
    else if (a == "--frames-csv" && has)
      frames_csv = argv[++i];
    else if (a == "--explain-mm" && has)
      explain_mm = std::atof(argv[++i]);
    else if (a == "--imu")
      with_imu = true;
    else if (a == "--per-image")
      with_per_image = true;
    else if (a == "--tag-noise-test" && has)
      assignments.push_back(std::string("tag_noise_test=") + argv[++i]);
    else if (a == "--set" && has)
      assignments.push_back(argv[++i]);
    else
    {
      std::cerr << "usage: tagloc_evaluate_localiser --scene NAME|FILE.yaml [--adversarial N [--first-seed S]] "
                   "[--fps F] [--decimate D] [--frames-csv FILE] [--explain-mm E] [--imu] [--per-image] "
                   "[--tag-noise-test P] [--set NAME=VALUE]...\n";
      return 2;
    }
  }
  Scene scene;
  std::string error;
  if (scene_arg.empty() || !(fps > 0.0) || !loadScene(resolveScenePath(scene_arg), &scene, &error))
  {
    std::cerr << "tagloc_evaluate_localiser: " << (error.empty() ? "--scene and a positive --fps needed" : error)
              << "\n";
    return 2;
  }
  if (adv.count > 0)
  {
    std::vector<AdversarialEpisode> episodes;
    if (!makeAdversarialPath(&scene, adv, &episodes, &error))
    {
      std::cerr << "tagloc_evaluate_localiser: " << error << "\n";
      return 1;
    }
    std::printf("tagloc_evaluate_localiser: %zu adversarial episodes (seeds %u-%u)\n", episodes.size(), adv.first_seed,
                adv.first_seed + adv.count - 1);
  }
  auto path = LocalisationPath::create(scene, &error);
  if (!path)
  {
    std::cerr << "tagloc_evaluate_localiser: " << error << "\n";
    return 1;
  }
  Renderer renderer(scene);
  const CameraModel& camera = renderer.camera();
  DetectorParams dp;
  dp.family = scene.family;
  dp.quad_decimate = decimate;
  auto detector = Detector::create(dp, &error);
  if (!detector)
  {
    std::cerr << "tagloc_evaluate_localiser: " << error << "\n";
    return 1;
  }
  const TagMap map = scene.truthMap();
  const Eigen::Isometry3d T_map_scene = invert(scene.T_scene_map());
  LocaliserParams fp, bp;
  for (const std::string& assignment : assignments)
  {
    if (!setParameter(assignment, &fp, &error))
    {
      std::cerr << "tagloc_evaluate_localiser: " << error << "\n";
      return 2;
    }
  }
  bp.estimator = Estimator::kBestTag;
  LocaliserParams ip = fp;
  ip.motion_filter = false;
  Localiser fused(fp), best(bp), aided(fp), per_image(ip);
  // --imu: the scene's simulated IMU (inertial.h) along the path, and the truth map's gravity (the scene's -z)
  std::vector<int> active = {0, 1};
  if (with_imu)
  {
    active.push_back(2);
    active.push_back(4);
  }
  if (with_per_image)
  {
    active.push_back(3);
  }
  int motion_restarts = 0;
  AttitudeBuffer imu_buffer(1e9, 0.1);
  InertialSequence inertial;
  std::size_t next_reading = 0, next_pressure = 0;
  // the nodelet's defaults, with the scene's water
  LocalisationParams nodelet_params;
  nodelet_params.water_density = scene.water.density;
  finalise(&nodelet_params);
  OdometryFilter odometry{nodelet_params.odometry_filter};
  odometry.setImuMount(scene.imu.T_base_imu);
  odometry.setGravity(map.gravity ? std::optional<Eigen::Vector3d>(map.gravity->down) : std::nullopt);
  odometry.setReferenceDepth(map.reference_depth ? std::optional<double>(map.reference_depth->depth) : std::nullopt,
                             map.reference_depth ? map.reference_depth->sigma : 0.0);
  // odometry at the images: [0] while poses come (the last accepted within 0.15 s), [1] 0.15-1 s since one,
  // [2] 1-2 s, [3] 2-5 s, [4] more; with the frames it was stopped in
  const char* kSince[] = {"poses coming (< 0.15 s)", "0.15-1 s without", "1-2 s without", "2-5 s without",
                          "> 5 s without"};
  Stats odo[5];
  int odo_stopped = 0, odo_refused = 0;  // images whose pose the odometry refused (fused+imu+odometry: its prediction)
  int odo_predicted = 0;  // images without a pose of their own that got the prediction (the nodelet's rule)
  // the nodelet's default pressure noise, in metres of this scene's water
  const double depth_sigma = waterColumn(nodelet_params.pressure_sigma, scene.water.density);
  AttitudeAiding aiding{AttitudeAidingParams()};
  const Eigen::Vector3d down_world = T_map_scene.linear() * -Eigen::Vector3d::UnitZ();
  const Eigen::Matrix3d R_cam_imu = (invert(scene.T_base_cam) * scene.imu.T_base_imu).linear();
  if (with_imu)
  {
    inertial = simulateInertialForImages(scene, *path, scene.start_time + 1000.0, path->duration(), 7);
    for (const ImuSample& s : inertial.imu)
    {
      imu_buffer.add({s.stamp, s.q_G_imu});
    }
  }
  int one_tag_over_1deg[5] = {0, 0, 0, 0, 0};
  int aided_with_prior = 0, aided_with_heading = 0, aided_refused_conflict = 0;
  std::ofstream csv;
  if (!frames_csv.empty())
  {
    csv.open(frames_csv);
    csv << "frame,t,class,visible,fused_ok,fused_err,fused_rot_deg,fused_nees,fused_ambiguous,best_ok,best_err,"
           "best_rot_deg,best_nees,image_err,image_rot_deg,image_nees,imu_ok,imu_err,imu_rot_deg,imu_nees,imu_image_"
           "err,imu_image_rot_deg,odom_err,odom_rot_deg,odom_nees,odom_position_nees,odom_rotation_nees\n";
  }
  Stats stats[5][5];
  LockIns locks[5];
  std::vector<unsigned> worse_frames[5];  // frames more than 3 sigma worse than best_tag, per estimator
  int frames_with_tag = 0;
  const unsigned n = static_cast<unsigned>(std::floor(path->duration() * fps + 1e-9)) + 1;
  for (unsigned k = 0; k < n; ++k)
  {
    const double t = k / fps;
    const double stamp = scene.start_time + 1000.0 + t;
    const Eigen::Isometry3d T_scene_cam = path->cameraPose(t);
    const cv::Mat img =
        renderer.render(exposurePoses(*path, t, scene.exposure, camera, scene.effects.motion_blur), 1000000 + k);
    const Eigen::Isometry3d truth = T_map_scene * T_scene_cam * invert(scene.T_base_cam);
    // errors of a pose of base against the truth: metres, degrees
    const auto positionError = [&](const Eigen::Isometry3d& T)
    { return (T.translation() - truth.translation()).norm(); };
    const auto rotationError = [&](const Eigen::Isometry3d& T) { return rotationDistance(T, truth) / kDeg; };
    // classes from the truth
    int visible = 0, grazing = 0, usable_second = 0;
    bool far_frontal = false;
    const std::vector<TagView> views = tagViews(scene, camera, T_scene_cam, 0.0);
    for (const TagView& v : views)
    {
      if (!v.fully_visible)
      {
        continue;
      }
      ++visible;
      grazing += v.viewing_angle >= 55.0 * kDeg;
      usable_second += v.viewing_angle <= 60.0 * kDeg && v.size_px >= 25.0;
      far_frontal = v.distance >= 2.5 && v.viewing_angle <= 10.0 * kDeg;
    }
    std::vector<int> classes;
    if (visible == 1)
    {
      classes.push_back(0);
      if (far_frontal)
      {
        classes.push_back(1);
      }
    }
    if (visible >= 2)
    {
      classes.push_back(grazing > 0 ? 2 : 3);
    }
    if (visible >= 1)
    {
      classes.push_back(4);
      ++frames_with_tag;
    }
    std::vector<TagObservation> obs;
    const std::vector<Detection> detections = detector->detect(img, cv::Rect(), &camera);
    for (const Detection& d : detections)
    {
      const auto it = map.tags.find(d.id);
      const auto o = estimateTagPose(d, it != map.tags.end() ? it->second.size : scene.tag_size, camera);
      if (o)
      {
        obs.push_back(*o);
      }
    }
    PoseEstimate e[5] = {fused.estimate(obs, map, camera, scene.T_base_cam, stamp),
                         best.estimate(obs, map, camera, scene.T_base_cam, stamp), PoseEstimate(), PoseEstimate(),
                         PoseEstimate()};
    motion_restarts += e[0].motion == MotionUpdate::kRestarted;
    if (with_per_image)
    {
      e[3] = per_image.estimate(obs, map, camera, scene.T_base_cam, stamp);
    }
    if (with_imu)
    {
      std::optional<AttitudePrior> prior;
      ImuAttitude imu;
      if (const auto q = imu_buffer.attitudeAt(stamp))
      {
        imu.q_G_imu = *q;
        imu.R_cam_imu = R_cam_imu;
        prior = aiding.prior(stamp, imu, down_world, 0.001);
      }
      e[2] = aided.estimate(obs, map, camera, scene.T_base_cam, stamp, prior ? &*prior : nullptr);
      aided_with_prior += e[2].attitude_used;
      aided_with_heading += e[2].heading_used;
      aided_refused_conflict += e[2].refused_attitude;
      if (prior && e[2].valid)
      {
        aiding.update(stamp, imu, down_world, e[2].image_T_world_cam.linear(),
                      e[2].image_covariance.bottomRightCorner<3, 3>(), e[2].heading_used);
      }
      // the odometry: the IMU's readings and depths up to this image, then its pose
      for (; next_reading < inertial.imu.size() && inertial.imu[next_reading].stamp <= stamp + 1e-9; ++next_reading)
      {
        const ImuSample& r = inertial.imu[next_reading];
        InertialReading reading;
        reading.stamp = r.stamp;
        reading.angular_velocity = r.angular_velocity;
        reading.linear_acceleration = r.linear_acceleration;
        reading.down_imu = downInImu(r.q_G_imu);
        odometry.addReading(reading);
      }
      for (; next_pressure < inertial.pressure.size() && inertial.pressure[next_pressure].stamp <= stamp + 1e-9;
           ++next_pressure)
      {
        const PressureSample& p = inertial.pressure[next_pressure];
        odometry.addDepth(p.stamp,
                          depthFromPressure(p.fluid_pressure, scene.water.surface_pressure, scene.water.density),
                          depth_sigma);
      }
      e[4] = e[2];
      if (e[2].valid)
      {
        std::optional<OdometryEstimate> after;
        const OdometryUpdate u =
            odometry.addPose(stamp, e[2].image_T_world_base, e[2].image_covariance, &after, e[2].num_used);
        const std::optional<OdometryEstimate> as_pose = poseFromOdometry(u, after, e[2].image_covariance);
        odo_refused += u == OdometryUpdate::kRejected && as_pose;
        if (as_pose)
        {
          e[4].T_world_base = as_pose->T_world_base;
          e[4].covariance = as_pose->pose_covariance;
        }
      }
      else if (const std::optional<OdometryEstimate> prediction = odometry.estimateAt(stamp))
      {
        // as the nodelet: the prediction when it puts a map tag wholly in the image and is sure enough
        const int in_view =
            mapTagsInView(map, camera, prediction->T_world_base * scene.T_base_cam, nodelet_params.tracker.min_tag_px);
        if (const std::optional<OdometryEstimate> as_pose =
                poseWithoutImagePose(prediction, in_view, nodelet_params.predicted_pose_max_sigma))
        {
          e[4].valid = true;
          e[4].T_world_base = as_pose->T_world_base;
          e[4].covariance = as_pose->pose_covariance;
          ++odo_predicted;
        }
      }
      if (const std::optional<OdometryEstimate> o = odometry.estimate())
      {
        const int bin = o->since_pose < 0.15  ? 0
                        : o->since_pose < 1.0 ? 1
                        : o->since_pose < 2.0 ? 2
                        : o->since_pose < 5.0 ? 3
                                              : 4;
        Stats& s = odo[bin];
        ++s.n;
        s.add(positionError(o->T_world_base), rotationError(o->T_world_base),
              nees(poseError(truth, o->T_world_base), o->pose_covariance));
      }
      else
      {
        ++odo_stopped;
      }
    }
    double err[5] = {-1, -1, -1, -1, -1}, rot[5] = {-1, -1, -1, -1, -1}, ne[5] = {-1, -1, -1, -1, -1};
    for (int m : active)
    {
      if (e[m].valid)
      {
        err[m] = positionError(e[m].T_world_base);
        rot[m] = rotationError(e[m].T_world_base);
        ne[m] = nees(poseError(truth, e[m].T_world_base), e[m].covariance);
        for (int c : classes)
        {
          stats[c][m].add(err[m], rot[m], ne[m]);
        }
      }
      for (int c : classes)
      {
        ++stats[c][m].n;
      }
      locks[m].add(e[m].valid && rot[m] > 2.0, usable_second >= 2, k);
      one_tag_over_1deg[m] += visible == 1 && e[m].valid && rot[m] > 1.0;
    }
    for (int m : active)
    {
      if (m != 1 && e[m].valid && e[1].valid)
      {
        const double sigma = largestSigma(e[m].covariance.topLeftCorner<3, 3>());
        if (err[m] - err[1] > 3.0 * sigma)
        {
          worse_frames[m].push_back(k);
          for (int c : classes)
          {
            ++stats[c][m].worse3;
          }
        }
      }
    }
    if (explain_mm >= 0.0 && e[0].valid && 1e3 * err[0] > explain_mm)
    {
      // the camera's motion at the frame (central difference over 10 ms of the path)
      const Eigen::Isometry3d A = path->cameraPose(t - 0.005), B = path->cameraPose(t + 0.005);
      std::printf(
          "frame %u t %.1f: fused %.1f mm %.2f deg (sigma %.1f mm %.2f deg, NEES %.1f, %d used, start tag %d%s, "
          "%d candidates, alternatives' probability %.3g; per image NEES %.1f), best_tag %.1f mm; camera %.2f m/s %.1f "
          "deg/s\n",
          k, t, 1e3 * err[0], rot[0], 1e3 * largestSigma(e[0].covariance.topLeftCorner<3, 3>()),
          largestSigma(e[0].covariance.bottomRightCorner<3, 3>()) / kDeg, ne[0], e[0].num_used, e[0].initial_tag,
          e[0].initial_alt ? " alt" : "", e[0].candidates, e[0].alternative_probability, ne[3], 1e3 * err[1],
          (B.translation() - A.translation()).norm() / 0.01, rotationDistance(A, B) / 0.01 / kDeg);
      const CornerNoiseModel noise_model(fp.noise);
      for (const Detection& d : detections)
      {
        const TagView* v = nullptr;
        for (const TagView& w : views)
        {
          v = w.id == d.id ? &w : v;
        }
        const TagObservation* o = nullptr;  // the detection's own pose solution, as the localisers got it
        for (const TagObservation& x : obs)
        {
          o = x.detection.id == d.id ? &x : o;
        }
        double corner_err = -1.0, sigma = 0.0, edge = 0.0, saturation = 0.0, implied = -1.0, chi2_truth = -1.0,
               chi2_image = -1.0, tag_nees = -1.0;
        if (v)
        {
          std::array<Eigen::Vector2d, 4> errors;
          for (int c = 0; c < 4; ++c)
          {
            errors[c] = d.corners[c] - v->corners[c];
          }
          const CornerCovariances cov = noise_model.cornerCovariances(d, o);
          implied = impliedPoseNees(v->T_cam_tag, v->size, camera, cov, errors).value_or(-1.0);
          chi2_truth = 0.0;
          for (int c = 0; c < 4; ++c)
          {
            chi2_truth += errors[c].dot(cov[c].ldlt().solve(errors[c]));
          }
          // at the fused image pose: the corners' chi-square, and the tag-frame NEES of that pose against the truth
          // under the corners' information there
          if (const auto found = map.tags.find(d.id); found != map.tags.end())
          {
            const Eigen::Isometry3d T_cam_tag = invert(e[0].image_T_world_cam) * found->second.T_world_tag;
            const auto corners = tagCornersInTagFrame(v->size);
            chi2_image = 0.0;
            for (int c = 0; c < 4; ++c)
            {
              const Eigen::Vector2d at_image = d.corners[c] - camera.project(T_cam_tag * corners[c]);
              chi2_image += at_image.dot(cov[c].ldlt().solve(at_image));
            }
            if (const auto info = tagPoseInformation(T_cam_tag, v->size, camera, cov, &d.corners))
            {
              const Vector6d delta = toVector(invert(T_cam_tag) * v->T_cam_tag);
              tag_nees = delta.dot(*info * delta);
            }
          }
        }
        for (int c = 0; c < 4; ++c)
        {
          corner_err = v ? std::max(corner_err, (d.corners[c] - v->corners[c]).norm()) : -1.0;
          sigma = std::max(sigma, std::sqrt(d.fit_covariance[c].trace() / 2.0));
          edge = std::max(edge, d.edge_width[c]);
          saturation = std::max(saturation, d.saturation[c]);
        }
        std::string status = "not observed";
        for (const TagReport& r : e[0].tags)
        {
          if (r.id == d.id)
          {
            status = std::string(tagStatusName(r.status)) + " rms " + std::to_string(r.rms_px) + " px " + r.reason;
          }
        }
        std::printf(
            "  tag %d: %.2f m %.0f deg %.0f px, corner error %.3f px, fit sigma %.3f px, edge width %.2f px, "
            "saturated %.2f, margin %.0f, its corners' pose NEES %.1f, chi-square %.1f at the truth, %.1f at the "
            "image's pose, tag-frame NEES %.1f: %s\n",
            d.id, v ? v->distance : -1.0, v ? v->viewing_angle / kDeg : -1.0, v ? v->size_px : -1.0, corner_err, sigma,
            edge, saturation, d.decision_margin, implied, chi2_truth, chi2_image, tag_nees, status.c_str());
      }
    }
    if (csv)
    {
      csv << k << "," << t << "," << (classes.empty() ? -1 : classes.front()) << "," << visible << "," << e[0].valid
          << "," << err[0] << "," << rot[0] << "," << ne[0] << "," << e[0].ambiguous << "," << e[1].valid << ","
          << err[1] << "," << rot[1] << "," << ne[1] << "," << err[3] << "," << rot[3] << "," << ne[3] << ","
          << e[2].valid << "," << err[2] << "," << rot[2] << "," << ne[2] << ","
          << (e[2].valid ? positionError(e[2].image_T_world_base) : -1.0) << ","
          << (e[2].valid ? rotationError(e[2].image_T_world_base) : -1.0) << "," << err[4] << "," << rot[4] << ","
          << ne[4];
      // ~pose with the odometry: its position's and its rotation's NEES apart (3 dof each)
      const Vector6d d = e[4].valid ? poseError(truth, e[4].T_world_base) : Vector6d::Zero();
      const auto nees3 = [](const Eigen::Vector3d& x, const Eigen::Matrix3d& P) { return x.dot(P.ldlt().solve(x)); };
      csv << "," << (e[4].valid ? nees3(d.head<3>(), e[4].covariance.topLeftCorner<3, 3>()) : -1.0) << ","
          << (e[4].valid ? nees3(d.tail<3>(), e[4].covariance.bottomRightCorner<3, 3>()) : -1.0) << "\n";
    }
  }
  std::printf("tagloc_evaluate_localiser: scene %s, %s, %u frames at %.0f Hz, %d with a map tag fully visible\n",
              scene.name.c_str(), adv.count > 0 ? "adversarial episodes" : "its localisation path", n, fps,
              frames_with_tag);
  std::printf(
      "| frames | estimator | n | localised | RMS mm | mean mm | max mm | rot RMS deg | rot max deg | mean NEES | "
      "> 3 sigma worse than best_tag |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (int c = 0; c < 5; ++c)
  {
    for (int m : active)
    {
      const Stats& s = stats[c][m];
      if (s.n == 0)
      {
        continue;
      }
      const int L = std::max(1, s.localised);
      std::printf("| %s | %s | %d | %d (%.1f %%) | %.2f | %.2f | %.1f | %.3f | %.2f | %.2f | %s |\n", kClasses[c],
                  kEstimators[m], s.n, s.localised, 100.0 * s.localised / s.n, 1e3 * std::sqrt(s.e2 / L),
                  1e3 * s.esum / L, 1e3 * s.emax, std::sqrt(s.r2 / L), s.rmax, s.nees / L,
                  m != 1 ? std::to_string(s.worse3).c_str() : "");
    }
  }
  std::printf("fused: the motion filter restarted at %d images\n", motion_restarts);
  for (int m : active)
  {
    for (unsigned f : locks[m].frames)
    {
      std::printf("lock-in of %s counted at frame %u (t %.1f s)\n", kEstimators[m], f, f / fps);
    }
    for (unsigned f : worse_frames[m])
    {
      std::printf("%s more than 3 sigma worse than best_tag at frame %u (t %.1f s)\n", kEstimators[m], f, f / fps);
    }
  }
  std::printf("lock-ins: fused %zu, best_tag %zu", locks[0].frames.size(), locks[1].frames.size());
  if (with_imu)
  {
    std::printf(", fused+imu %zu, fused+imu+odometry %zu", locks[2].frames.size(), locks[4].frames.size());
  }
  if (with_per_image)
  {
    std::printf(", fused per image %zu", locks[3].frames.size());
  }
  std::printf("\nframes with one map tag in view localised with a rotation error above 1 deg: fused %d, best_tag %d",
              one_tag_over_1deg[0], one_tag_over_1deg[1]);
  if (with_per_image)
  {
    std::printf(", fused per image %d", one_tag_over_1deg[3]);
  }
  if (with_imu)
  {
    std::printf(", fused+imu %d, fused+imu+odometry %d", one_tag_over_1deg[2], one_tag_over_1deg[4]);
    std::printf(
        "\nfused+imu: %d estimates with the attitude prior (%d with a heading), %d refused as the corners and "
        "the IMU disagreed",
        aided_with_prior, aided_with_heading, aided_refused_conflict);
    std::printf(
        "\nodometry at the images (after their pose), by the time since its last accepted pose; stopped in %d "
        "of %u frames\n| since a pose | frames | RMS mm | mean mm | max mm | rot RMS deg | rot max deg | mean NEES (6 "
        "dof) |\n"
        "|---|---|---|---|---|---|---|---|\n",
        odo_stopped, n);
    for (int b = 0; b < 5; ++b)
    {
      const Stats& s = odo[b];
      const int L = std::max(1, s.localised);
      std::printf("| %s | %d | %.2f | %.2f | %.1f | %.3f | %.2f | %.2f |\n", kSince[b], s.n, 1e3 * std::sqrt(s.e2 / L),
                  1e3 * s.esum / L, 1e3 * s.emax, std::sqrt(s.r2 / L), s.rmax, s.nees / L);
    }
    const OdometryCounters& c = odometry.counters();
    std::printf(
        "odometry: poses accepted %lu, refused %lu, restarts after refused poses %lu, starts %lu, depths %lu / "
        "%lu refused, stops: IMU gap %lu, IMU out of range %lu, dead reckoning %lu, uncertain %lu; fused+imu+odometry "
        "is its prediction at %d images whose pose it refused and at %d without a pose of their own",
        c.poses_accepted, c.poses_rejected, c.restarts_rejected, c.starts, c.depths_accepted, c.depths_rejected,
        c.stops_imu_gap, c.stops_imu_range, c.stops_dead_reckoning, c.stops_uncertain, odo_refused, odo_predicted);
  }
  std::printf("\n");
  return 0;
}
