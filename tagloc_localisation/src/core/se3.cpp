#include "tagloc_localisation/se3.h"

#include "tagloc_localisation/numeric.h"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <stdexcept>

namespace tagloc
{
Eigen::Isometry3d compose(const Eigen::Isometry3d& T_a_b, const Eigen::Isometry3d& T_b_c)
{
  return T_a_b * T_b_c;
}

Eigen::Isometry3d invert(const Eigen::Isometry3d& T_a_b)
{
  Eigen::Isometry3d T_b_a = Eigen::Isometry3d::Identity();
  T_b_a.linear() = T_a_b.linear().transpose();
  T_b_a.translation() = -(T_b_a.linear() * T_a_b.translation());
  return T_b_a;
}

Eigen::Isometry3d fromTranslationQuaternion(const Eigen::Vector3d& t, const Eigen::Quaterniond& q)
{
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = t;
  return T;
}

Eigen::Quaterniond quaternionOf(const Eigen::Isometry3d& T)
{
  Eigen::Quaterniond q(T.linear());
  q.normalize();
  if (q.w() < 0)
  {
    q.coeffs() *= -1.0;
  }
  return q;
}

Eigen::Matrix3d rotationFromRollPitchYaw(double roll, double pitch, double yaw)
{
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::Vector3d rollPitchYawOf(const Eigen::Matrix3d& R)
{
  // R = Rz(yaw) Ry(pitch) Rx(roll): R(2,0) = -sin(pitch), |cos(pitch)| = |(R(0,0), R(1,0))|. atan2 keeps pitch
  // accurate near +-pi/2, where asin is ill-conditioned.
  const double cp = std::hypot(R(0, 0), R(1, 0));
  const double pitch = std::atan2(-R(2, 0), cp);
  double roll, yaw;
  if (cp > 1e-10)
  {
    roll = std::atan2(R(2, 1), R(2, 2));
    yaw = std::atan2(R(1, 0), R(0, 0));
  }
  else
  {
    // Gimbal lock: only yaw - roll (pitch +pi/2) or yaw + roll (pitch -pi/2) is defined; put it all in yaw.
    roll = 0.0;
    yaw = std::atan2(-R(0, 1), R(1, 1));
  }
  return Eigen::Vector3d(roll, pitch, yaw);
}

Eigen::Isometry3d fromXyzYawPitchRoll(double x, double y, double z, double yaw, double pitch, double roll)
{
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = rotationFromRollPitchYaw(roll, pitch, yaw);
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}

Eigen::Isometry3d lookAt(const Eigen::Vector3d& position, const Eigen::Vector3d& target, const Eigen::Vector3d& up)
{
  const Eigen::Vector3d z = (target - position).normalized();
  Eigen::Vector3d x = z.cross(up);
  if (x.norm() < 1e-6)
  {
    x = z.cross(Eigen::Vector3d::UnitY());
  }
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = position;
  return T;
}

double rotationAngle(const Eigen::Matrix3d& R)
{
  // atan2 form is accurate near 0 and pi, unlike acos((trace - 1) / 2).
  const Eigen::Vector3d axis_sin(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  return std::atan2(0.5 * axis_sin.norm(), 0.5 * (R.trace() - 1.0));
}

double rotationDistance(const Eigen::Isometry3d& T_a, const Eigen::Isometry3d& T_b)
{
  return rotationAngle(T_a.linear().transpose() * T_b.linear());
}

Vector6d toVector(const Eigen::Isometry3d& T)
{
  Vector6d v;
  v.head<3>() = T.translation();
  const Eigen::AngleAxisd aa(T.linear());
  v.tail<3>() = aa.angle() * aa.axis();
  return v;
}

Eigen::Isometry3d fromVector(const Vector6d& v)
{
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d rv = v.tail<3>();
  const double angle = rv.norm();
  if (angle > 0.0)
  {
    T.linear() = Eigen::AngleAxisd(angle, rv / angle).toRotationMatrix();
  }
  T.translation() = v.head<3>();
  return T;
}

Eigen::Matrix3d expRotation(const Eigen::Vector3d& w)
{
  const double angle = w.norm();
  if (angle < 1e-15)
  {
    return Eigen::Matrix3d::Identity() + skew(w);
  }
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

Eigen::Vector3d logRotation(const Eigen::Matrix3d& R)
{
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

Eigen::Matrix3d skew(const Eigen::Vector3d& v)
{
  Eigen::Matrix3d S;
  S << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return S;
}

Matrix6d adjoint(const Eigen::Isometry3d& T)
{
  Matrix6d A = Matrix6d::Zero();
  A.topLeftCorner<3, 3>() = T.linear();
  A.topRightCorner<3, 3>() = skew(T.translation()) * T.linear();
  A.bottomRightCorner<3, 3>() = T.linear();
  return A;
}

std::optional<Eigen::Matrix<double, 6, 6>> symmetricInverse(const Eigen::Matrix<double, 6, 6>& M,
                                                            SmallEigenvalues small, double relative_floor,
                                                            double absolute_floor, bool square_root)
{
  using Matrix6 = Eigen::Matrix<double, 6, 6>;
  using Vector6 = Eigen::Matrix<double, 6, 1>;
  const Eigen::SelfAdjointEigenSolver<Matrix6> solver(0.5 * (M + M.transpose()));
  const Vector6& l = solver.eigenvalues();
  const double floor = std::max(absolute_floor, relative_floor * l.cwiseAbs().maxCoeff());
  if (small == SmallEigenvalues::kFail && !(l.maxCoeff() > 0.0))
  {
    return std::nullopt;
  }
  Vector6 f;
  for (int i = 0; i < 6; ++i)
  {
    double v = l(i);
    if (!(v > floor))
    {
      if (small == SmallEigenvalues::kFail)
      {
        return std::nullopt;
      }
      if (small == SmallEigenvalues::kDrop)
      {
        f(i) = 0.0;
        continue;
      }
      v = std::max(v, floor);
    }
    f(i) = square_root ? 1.0 / std::sqrt(v) : 1.0 / v;
  }
  const Matrix6 inv = solver.eigenvectors() * f.asDiagonal() * solver.eigenvectors().transpose();
  return Matrix6(0.5 * (inv + inv.transpose()));
}

namespace
{
void checkWeights(std::size_t n, const std::vector<double>& weights, const char* what)
{
  if (n == 0)
  {
    throw std::invalid_argument(std::string(what) + ": nothing to average");
  }
  if (!weights.empty() && weights.size() != n)
  {
    throw std::invalid_argument(std::string(what) + ": " + std::to_string(weights.size()) + " weights for " +
                                std::to_string(n) + " items");
  }
  for (double w : weights)
  {
    if (!(w >= 0.0) || !std::isfinite(w))
    {
      throw std::invalid_argument(std::string(what) + ": weights must be finite and >= 0");
    }
  }
}
}  // namespace

Eigen::Quaterniond averageQuaternions(const std::vector<Eigen::Quaterniond>& quaternions,
                                      const std::vector<double>& weights)
{
  checkWeights(quaternions.size(), weights, "averageQuaternions");
  Eigen::Matrix4d M = Eigen::Matrix4d::Zero();
  for (std::size_t i = 0; i < quaternions.size(); ++i)
  {
    const Eigen::Vector4d q = quaternions[i].normalized().coeffs();
    M += (weights.empty() ? 1.0 : weights[i]) * q * q.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> solver(M);
  const Eigen::Vector4d v = solver.eigenvectors().col(3);  // eigenvalues ascending
  Eigen::Quaterniond q(v(3), v(0), v(1), v(2));            // coeffs() order is x y z w
  q.normalize();
  if (q.w() < 0)
  {
    q.coeffs() *= -1.0;
  }
  return q;
}

Eigen::Isometry3d averagePoses(const std::vector<Eigen::Isometry3d>& poses, const std::vector<double>& weights)
{
  checkWeights(poses.size(), weights, "averagePoses");
  std::vector<Eigen::Quaterniond> qs;
  qs.reserve(poses.size());
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double wsum = 0.0;
  for (std::size_t i = 0; i < poses.size(); ++i)
  {
    const double w = weights.empty() ? 1.0 : weights[i];
    t += w * poses[i].translation();
    wsum += w;
    qs.emplace_back(poses[i].linear());
  }
  if (!(wsum > 0.0))
  {
    throw std::invalid_argument("averagePoses: the weights sum to zero");
  }
  return fromTranslationQuaternion(t / wsum, averageQuaternions(qs, weights));
}

PoseSpread poseSpread(const std::vector<Eigen::Isometry3d>& poses, const Eigen::Isometry3d& mean)
{
  PoseSpread s;
  if (poses.empty())
  {
    return s;
  }
  double st = 0.0, sr = 0.0;
  for (const auto& T : poses)
  {
    st += (T.translation() - mean.translation()).squaredNorm();
    const double a = rotationDistance(T, mean);
    sr += a * a;
  }
  s.translation_std = std::sqrt(st / poses.size());
  s.rotation_std = std::sqrt(sr / poses.size());
  return s;
}

}  // namespace tagloc
