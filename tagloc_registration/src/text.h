/**
 * @file text.h
 * @brief Number formatting for the messages of tagloc_registration (internal header).
 */
#pragma once

#include <cmath>
#include <sstream>
#include <string>

namespace tagloc
{
namespace text
{
constexpr double kRadToDeg = 180.0 / M_PI;

/// v with exactly `precision` decimals, e.g. fixed(2.3456, 2) = "2.35".
inline std::string fixed(double v, int precision)
{
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}
}  // namespace text
}  // namespace tagloc
