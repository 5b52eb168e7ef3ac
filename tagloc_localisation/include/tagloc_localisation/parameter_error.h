/**
 * @file parameter_error.h
 * @brief A parameter that is out of range, as the nodelets' parameter checks report it (ROS-free).
 */
#pragma once

#include <string>

namespace tagloc
{
/// A parameter that is out of range: its name, its value as text and what it must be.
struct ParameterError
{
  std::string name;
  std::string value;
  std::string why;
};

}  // namespace tagloc
