// tagloc_registration/RegistrationNodelet: builds the RegistrationRos wrapper (all the work is there).
#include <nodelet/nodelet.h>
#include <pluginlib/class_list_macros.hpp>

#include <memory>

#include "tagloc_registration/registration_ros.h"

namespace tagloc
{
class RegistrationNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    registration_ = std::make_unique<RegistrationRos>(getNodeHandle(), getPrivateNodeHandle(), getName());
    if (!registration_->start())
    {
      NODELET_FATAL("registration not started: fix the parameter named above and reload the nodelet");
    }
  }

  std::unique_ptr<RegistrationRos> registration_;
};
}  // namespace tagloc

PLUGINLIB_EXPORT_CLASS(tagloc::RegistrationNodelet, nodelet::Nodelet)
