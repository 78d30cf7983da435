// The uncertainty margin against hand-computed values.

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <vector>

#include "sidestep/guidance/obstacle_margins.hpp"

namespace sidestep {
namespace {

TEST(ObstacleMargins, LargestVarianceIsTheLargestEigenvalue) {
  // A covariance with eigenvalues 0.04, 0.09, 0.25 in a rotated frame.
  const Eigen::Matrix3d rotation =
      Eigen::AngleAxisd(0.7, Eigen::Vector3d(1.0, 2.0, -0.5).normalized()).toRotationMatrix();
  const Eigen::Matrix3d p = rotation * Eigen::Vector3d(0.04, 0.25, 0.09).asDiagonal() *
                            rotation.transpose();
  EXPECT_NEAR(largest_variance(p), 0.25, 1e-12);
  EXPECT_EQ(largest_variance(Eigen::Matrix3d::Constant(NAN)), 0.0);
}

TEST(ObstacleMargins, GrowsEachRadiusByKSigmasOfTheRelativePosition) {
  const std::vector<Sphere> spheres = {
      Sphere{Eigen::Vector3d(1.0, 2.0, 3.0), Eigen::Vector3d(0.1, 0.0, 0.0), 1.0},
      Sphere{Eigen::Vector3d(-1.0, 0.0, 0.0), Eigen::Vector3d::Zero(), 2.0}};
  const std::vector<Eigen::Matrix3d> tracks = {
      Eigen::Vector3d(0.16, 0.01, 0.01).asDiagonal(),  // worst axis std 0.4
      Eigen::Matrix3d::Zero()};
  const Eigen::Matrix3d drone = Eigen::Vector3d(0.01, 0.09, 0.04).asDiagonal();  // std 0.3
  std::vector<Sphere> out(2);
  ASSERT_EQ(inflate_for_uncertainty(spheres, tracks, drone, UncertaintyMargin{3.0, 10.0}, out), 2);
  EXPECT_NEAR(out[0].radius, 1.0 + 3.0 * std::sqrt(0.16 + 0.09), 1e-12);  // 1 + 3 * 0.5
  EXPECT_NEAR(out[1].radius, 2.0 + 3.0 * 0.3, 1e-12);
  EXPECT_EQ(out[0].center, spheres[0].center);
  EXPECT_EQ(out[0].velocity, spheres[0].velocity);
  // Without track covariances only the drone counts; the cap holds; k = 0 changes nothing.
  inflate_for_uncertainty(spheres, {}, drone, UncertaintyMargin{3.0, 0.5}, out);
  EXPECT_NEAR(out[0].radius, 1.5, 1e-12);
  inflate_for_uncertainty(spheres, tracks, drone, UncertaintyMargin{0.0, 10.0}, out);
  EXPECT_EQ(out[0].radius, 1.0);
}

TEST(ObstacleMargins, HeavierNoiseNeverShrinksTheMargin) {
  const std::vector<Sphere> spheres = {Sphere{}};
  std::vector<Sphere> out(1);
  double previous = 0.0;
  for (double std = 0.0; std <= 1.0; std += 0.05) {
    const Eigen::Matrix3d p = (std * std) * Eigen::Matrix3d::Identity();
    inflate_for_uncertainty(spheres, std::vector<Eigen::Matrix3d>{p}, p, UncertaintyMargin{}, out);
    EXPECT_GE(out[0].radius, previous);
    previous = out[0].radius;
  }
}

}  // namespace
}  // namespace sidestep
