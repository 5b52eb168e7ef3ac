/**
 * @file se3.h
 * @brief SE(3) helpers on Eigen::Isometry3d used by every tagloc component.
 *
 * Naming: T_a_b is the pose of frame b in frame a (the paper's H_b^a); it maps points given in b to a:
 * p_a = T_a_b * p_b, and T_a_c = T_a_b * T_b_c. Lengths in metres, angles in radians.
 */
#pragma once

#include <Eigen/Geometry>
#include <vector>

namespace tagloc
{
/// 6-vector [x y z rx ry rz]: translation and rotation vector (angle-axis), metres and radians.
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

/// T_a_c = T_a_b * T_b_c.
Eigen::Isometry3d compose(const Eigen::Isometry3d& T_a_b, const Eigen::Isometry3d& T_b_c);

/// T_b_a from T_a_b (exact rigid inverse: R^T, -R^T t).
Eigen::Isometry3d invert(const Eigen::Isometry3d& T_a_b);

/// Pose from a translation and a quaternion (normalised here; the quaternion need not be unit).
Eigen::Isometry3d fromTranslationQuaternion(const Eigen::Vector3d& t, const Eigen::Quaterniond& q);

/// Unit quaternion of the rotation of T, with w >= 0.
Eigen::Quaterniond quaternionOf(const Eigen::Isometry3d& T);

/// Rotation from roll, pitch, yaw (radians): R = Rz(yaw) * Ry(pitch) * Rx(roll) (REP-103 fixed axes X-Y-Z).
Eigen::Matrix3d rotationFromRollPitchYaw(double roll, double pitch, double yaw);

/// [roll, pitch, yaw] of R, inverse of rotationFromRollPitchYaw; pitch in [-pi/2, pi/2].
Eigen::Vector3d rollPitchYawOf(const Eigen::Matrix3d& R);

/// Pose from `x y z yaw pitch roll`, the order of tf's static_transform_publisher and the camera_mount arg.
Eigen::Isometry3d fromXyzYawPitchRoll(double x, double y, double z, double yaw, double pitch, double roll);

/// Pose of a REP-103 optical frame (z forward, x right, y down) at `position` looking at `target`: z toward the
/// target, x = z x `up` (the image x horizontal with respect to `up`), y = z x x. A target straight along `up` uses
/// +y as up instead.
Eigen::Isometry3d lookAt(const Eigen::Vector3d& position, const Eigen::Vector3d& target,
                         const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ());

/// Rotation angle of R in [0, pi].
double rotationAngle(const Eigen::Matrix3d& R);

/// Rotation angle between the rotations of two poses, radians in [0, pi].
double rotationDistance(const Eigen::Isometry3d& T_a, const Eigen::Isometry3d& T_b);

/**
 * @brief [t, rotation vector] of T (rotation vector = angle * axis, angle in [0, pi]).
 *
 * This is tagloc's one 6-vector layout of a pose: the parameter blocks of every Ceres problem (the fused
 * localiser's T_cam_world, the pose graph's T_world_tag) hold toVector(T) and are read back with fromVector (an
 * Eigen::Map<Vector6d> of the block, or a Vector6d whose data() is the block), and the perturbations of every 6x6
 * covariance in tagloc are in it: delta = [dt, drotvec] with T * fromVector(delta) (right, in T's child frame) unless a
 * function says otherwise.
 */
Vector6d toVector(const Eigen::Isometry3d& T);

/// Inverse of toVector.
Eigen::Isometry3d fromVector(const Vector6d& v);

/// Rotation of the rotation vector w (angle |w| about w / |w|, radians): SO(3)'s exponential map.
Eigen::Matrix3d expRotation(const Eigen::Vector3d& w);

/// Rotation vector of R (angle in [0, pi] times the axis): SO(3)'s logarithm, inverse of expRotation.
Eigen::Vector3d logRotation(const Eigen::Matrix3d& R);

/// Skew-symmetric matrix of v: skew(v) * w = v x w.
Eigen::Matrix3d skew(const Eigen::Vector3d& v);

/**
 * @brief Adjoint of T in the [t, rotvec] layout: [[R, skew(t) R], [0, R]], so that to first order in delta
 * T * fromVector(delta) = fromVector(adjoint(T) * delta) * T. The Jacobians of pose algebra under right perturbations
 * follow from it: inv(T * fromVector(d)) = inv(T) * fromVector(-adjoint(T) * d), and
 * inv(A * fromVector(d)) * B = (inv(A) * B) * fromVector(-adjoint(inv(B) * A) * d).
 */
Matrix6d adjoint(const Eigen::Isometry3d& T);

/**
 * @brief Weighted average of unit quaternions by the eigenvector method (Markley et al. 2007):
 * the eigenvector of sum_i w_i q_i q_i^T with the largest eigenvalue. Sign-invariant (q and -q
 * count the same). Weights must be >= 0; empty weights mean all 1.
 * @throw std::invalid_argument when quaternions is empty or the sizes differ.
 */
Eigen::Quaterniond averageQuaternions(const std::vector<Eigen::Quaterniond>& quaternions,
                                      const std::vector<double>& weights = {});

/**
 * @brief Weighted average of poses: translations by the weighted mean, rotations by averageQuaternions.
 * @throw std::invalid_argument when poses is empty or the sizes differ.
 */
Eigen::Isometry3d averagePoses(const std::vector<Eigen::Isometry3d>& poses, const std::vector<double>& weights = {});

/// Spread of poses about their mean: RMS translation deviation (m) and RMS rotation angle deviation (rad).
struct PoseSpread
{
  double translation_std = 0.0;
  double rotation_std = 0.0;
};

/// RMS deviation of each pose from mean (translation in metres, rotation angle in radians).
PoseSpread poseSpread(const std::vector<Eigen::Isometry3d>& poses, const Eigen::Isometry3d& mean);

}  // namespace tagloc
