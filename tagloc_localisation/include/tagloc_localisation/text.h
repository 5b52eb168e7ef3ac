/**
 * @file text.h
 * @brief Number formatting for the human-readable messages of every tagloc component (localisation, registration,
 * their diagnostics and service answers), so that a figure reads the same wherever it is printed.
 */
#pragma once

#include <cmath>
#include <sstream>
#include <string>

namespace tagloc
{
namespace text
{
/// Degrees per radian, for messages that give angles in degrees.
constexpr double kRadToDeg = 180.0 / M_PI;

/// v with exactly `precision` decimals (fixed notation), e.g. fixed(2.3456, 2) = "2.35".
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
