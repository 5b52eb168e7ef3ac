#include "tagloc_localisation/attitude.h"

#include <algorithm>
#include <cmath>

namespace tagloc
{
Eigen::Vector3d downInImu(const Eigen::Quaterniond& q_G_imu)
{
  return q_G_imu.normalized().conjugate() * -Eigen::Vector3d::UnitZ();
}

bool AttitudeBuffer::add(const AttitudeSample& sample)
{
  const double n = sample.q_G_imu.norm();
  if (!std::isfinite(sample.stamp) || !sample.q_G_imu.coeffs().allFinite() || n < 0.9 || n > 1.1)
  {
    return false;
  }
  if (!samples_.empty() && !(sample.stamp > samples_.back().stamp))
  {
    return false;
  }
  AttitudeSample s = sample;
  s.q_G_imu.normalize();
  samples_.push_back(s);
  while (samples_.size() > 1 && samples_.front().stamp < s.stamp - history_)
  {
    samples_.pop_front();
  }
  return true;
}

std::optional<Eigen::Quaterniond> AttitudeBuffer::attitudeAt(double stamp) const
{
  if (samples_.empty() || !std::isfinite(stamp))
  {
    return std::nullopt;
  }
  const double reach = 0.5 * max_gap_;
  if (stamp >= samples_.back().stamp)
  {
    return stamp - samples_.back().stamp <= reach ? std::optional(samples_.back().q_G_imu) : std::nullopt;
  }
  if (stamp <= samples_.front().stamp)
  {
    return samples_.front().stamp - stamp <= reach ? std::optional(samples_.front().q_G_imu) : std::nullopt;
  }
  // first sample newer than stamp; its predecessor is at or before it
  const auto after = std::upper_bound(samples_.begin(), samples_.end(), stamp,
                                      [](double s, const AttitudeSample& a) { return s < a.stamp; });
  const auto before = after - 1;
  const double gap = after->stamp - before->stamp;
  if (gap > max_gap_)
  {
    return std::nullopt;
  }
  const double f = (stamp - before->stamp) / gap;
  return before->q_G_imu.slerp(f, after->q_G_imu).normalized();
}

std::optional<Eigen::Vector3d> AttitudeBuffer::downAt(double stamp) const
{
  const auto q = attitudeAt(stamp);
  if (!q)
  {
    return std::nullopt;
  }
  return downInImu(*q);
}

std::optional<double> AttitudeBuffer::newestStamp() const
{
  if (samples_.empty())
  {
    return std::nullopt;
  }
  return samples_.back().stamp;
}

bool ScalarBuffer::add(double stamp, double value)
{
  if (!std::isfinite(stamp) || !std::isfinite(value))
  {
    return false;
  }
  if (!samples_.empty() && !(stamp > samples_.back().first))
  {
    return false;
  }
  samples_.emplace_back(stamp, value);
  while (samples_.size() > 1 && samples_.front().first < stamp - history_)
  {
    samples_.pop_front();
  }
  return true;
}

std::optional<double> ScalarBuffer::valueAt(double stamp) const
{
  if (samples_.empty() || !std::isfinite(stamp))
  {
    return std::nullopt;
  }
  const double reach = 0.5 * max_gap_;
  if (stamp >= samples_.back().first)
  {
    return stamp - samples_.back().first <= reach ? std::optional(samples_.back().second) : std::nullopt;
  }
  if (stamp <= samples_.front().first)
  {
    return samples_.front().first - stamp <= reach ? std::optional(samples_.front().second) : std::nullopt;
  }
  const auto after = std::upper_bound(samples_.begin(), samples_.end(), stamp,
                                      [](double s, const std::pair<double, double>& a) { return s < a.first; });
  const auto before = after - 1;
  const double gap = after->first - before->first;
  if (gap > max_gap_)
  {
    return std::nullopt;
  }
  const double f = (stamp - before->first) / gap;
  return before->second + f * (after->second - before->second);
}

std::optional<double> ScalarBuffer::newestStamp() const
{
  if (samples_.empty())
  {
    return std::nullopt;
  }
  return samples_.back().first;
}

}  // namespace tagloc
