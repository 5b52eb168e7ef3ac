/**
 * @file numeric.h
 * @brief The numerical primitives every tagloc estimator shares: the inverse of a symmetric positive semi-definite
 * 6x6 matrix (information <-> covariance) with its treatment of near-zero eigenvalues, and the one central-difference
 * Jacobian for the derivatives that have no closed form here (lens distortion and projection through it), and the
 * standard deviation of a 3x3 covariance along its weakest direction.
 * ROS-free (symmetricInverse is in se3.cpp).
 */
#pragma once

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <optional>

namespace tagloc
{
/// What symmetricInverse does with an eigenvalue at or below its floor.
enum class SmallEigenvalues
{
  kFail,   ///< no result: the matrix is singular to the floor (also when the largest eigenvalue is not positive)
  kDrop,   ///< that direction gets 0 (pseudo-inverse): no information, or no covariance, along it
  kClamp,  ///< the eigenvalue is raised to the floor
};

/**
 * @brief Inverse (or, with square_root, the symmetric inverse square root) of a symmetric positive semi-definite
 * 6x6 matrix through the eigen-decomposition of its symmetric part, 0.5 (M + M^T) = V diag(l) V^T:
 * V diag(f(l_i)) V^T with f(l) = 1 / l (1 / sqrt(l)), symmetrised. Eigenvalues at or below
 * floor = max(absolute_floor, relative_floor * max_i |l_i|) are treated as `small` says.
 * @return nothing only with SmallEigenvalues::kFail, when an eigenvalue is at or below the floor (or not a number)
 * or the largest is not positive.
 */
std::optional<Eigen::Matrix<double, 6, 6>> symmetricInverse(const Eigen::Matrix<double, 6, 6>& M,
                                                            SmallEigenvalues small, double relative_floor = 1e-12,
                                                            double absolute_floor = 0.0, bool square_root = false);

/**
 * @brief Jacobian of f at x by central differences: column k = (f(x + h e_k) - f(x - h e_k)) / (2 h).
 * @tparam M size of f's value (an Eigen::Matrix<double, M, 1>), N size of x
 * For what has no closed form here (lens distortion, projection through it); where an analytic Jacobian exists
 * (pose algebra: se3.h's adjoint) or Ceres differentiates, use that instead.
 */
template <int M, int N, typename F>
Eigen::Matrix<double, M, N> centralDifference(const F& f, const Eigen::Matrix<double, N, 1>& x, double h)
{
  Eigen::Matrix<double, M, N> J;
  for (int k = 0; k < N; ++k)
  {
    Eigen::Matrix<double, N, 1> d = Eigen::Matrix<double, N, 1>::Zero();
    d(k) = h;
    J.col(k) = (f(x + d) - f(x - d)) / (2.0 * h);
  }
  return J;
}

/// The standard deviation of the 3x3 covariance P along its weakest direction: the square root of its largest
/// eigenvalue (not a number when that is negative).
inline double largestSigma(const Eigen::Matrix3d& P)
{
  return std::sqrt(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(P, Eigen::EigenvaluesOnly).eigenvalues()(2));
}

}  // namespace tagloc
