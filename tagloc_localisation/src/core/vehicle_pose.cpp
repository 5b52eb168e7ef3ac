#include "tagloc_localisation/vehicle_pose.h"

#include "tagloc_localisation/se3.h"

namespace tagloc
{
Eigen::Isometry3d vehiclePoseFromTag(const Eigen::Isometry3d& T_world_tag, const Eigen::Isometry3d& T_cam_tag,
                                     const Eigen::Isometry3d& T_base_cam)
{
  return vehiclePoseFromCamera(cameraPoseFromTag(T_world_tag, T_cam_tag), T_base_cam);
}

Eigen::Isometry3d cameraPoseFromTag(const Eigen::Isometry3d& T_world_tag, const Eigen::Isometry3d& T_cam_tag)
{
  return T_world_tag * invert(T_cam_tag);
}

Eigen::Isometry3d vehiclePoseFromCamera(const Eigen::Isometry3d& T_world_cam, const Eigen::Isometry3d& T_base_cam)
{
  return T_world_cam * invert(T_base_cam);
}

double reliabilityScore(const TagObservation& observation, const TagChoiceWeights& weights)
{
  return observation.distance / weights.distance_scale + observation.viewing_angle / weights.angle_scale;
}

int mostReliableTag(const std::vector<TagObservation>& observations, const TagChoiceWeights& weights)
{
  int best = -1;
  double best_score = 0.0;
  for (std::size_t i = 0; i < observations.size(); ++i)
  {
    const double s = reliabilityScore(observations[i], weights);
    if (best < 0 || s < best_score)
    {
      best = static_cast<int>(i);
      best_score = s;
    }
  }
  return best;
}

}  // namespace tagloc
