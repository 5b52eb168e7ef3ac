// Standalone localisation node (no nodelet manager needed): the same LocalisationRos as the nodelet.
#include <ros/ros.h>

#include "tagloc_localisation/localisation_ros.h"

int main(int argc, char** argv)
{
  ros::init(argc, argv, "tagloc_localisation");
  ros::NodeHandle nh, pnh("~");
  tagloc::LocalisationRos localisation(nh, pnh, ros::this_node::getName());
  if (!localisation.ok())
  {
    return 1;
  }
  ros::spin();
  return 0;
}
