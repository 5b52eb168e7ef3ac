// tagloc_localisation/LocalisationNodelet: builds the ROS wrapper in onInit(); everything else is in LocalisationRos.
#include <nodelet/nodelet.h>

#include <memory>
#include <pluginlib/class_list_macros.hpp>

#include "tagloc_localisation/localisation_ros.h"

namespace tagloc
{
class LocalisationNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    localisation_ = std::make_unique<LocalisationRos>(getNodeHandle(), getPrivateNodeHandle(), getName());
  }
  std::unique_ptr<LocalisationRos> localisation_;
};
}  // namespace tagloc

PLUGINLIB_EXPORT_CLASS(tagloc::LocalisationNodelet, nodelet::Nodelet)
