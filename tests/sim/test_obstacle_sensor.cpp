// The simulated obstacle sensor: range measured from the drone to the sphere's surface,
// the noise statistics of the reported centre, the exact radius, determinism per seed and
// noise that does not depend on which spheres are in range. GIVEN / WHEN / THEN.

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <span>
#include <stdexcept>
#include <vector>

#include "sidestep/sim/obstacle_sensor.hpp"

namespace sidestep {
namespace {

SensingConfig make_config(double range, double sigma) {
  SensingConfig config;
  config.range = range;
  config.sigma = sigma;
  return config;
}

TEST(ObstacleSensor, RangeIsMeasuredFromTheDroneToTheSurfaceNotTheCentre) {
  // GIVEN a range of 8 m and a sphere of radius 2 m whose centre is 9.99 m away (surface
  // 7.99 m) and another whose centre is 10.01 m away (surface 8.01 m)
  ObstacleSensor sensor(make_config(8.0, 0.05), 1, 2);
  const Eigen::Vector3d drone(1.0, -2.0, 3.0);
  const Eigen::Vector3d direction = Eigen::Vector3d(1.0, 2.0, -2.0).normalized();
  const std::vector<Sphere> truth = {
      Sphere{drone + 10.01 * direction, Eigen::Vector3d::Zero(), 2.0},
      Sphere{drone - 9.99 * direction, Eigen::Vector3d::Zero(), 2.0}};
  // WHEN it detects
  const auto detections = sensor.detect(0.0, drone, truth);
  // THEN only the second is seen, although both centres are beyond 8 m
  ASSERT_EQ(detections.size(), 1u);
  EXPECT_EQ(detections[0].truth_index, 1);
  EXPECT_FALSE(sensor.in_range(truth[0], drone, 0.0));
  EXPECT_TRUE(sensor.in_range(truth[1], drone, 0.0));
}

TEST(ObstacleSensor, OutOfRangeGivesNothingAndAnApproachingSphereAppearsAtTheAnalyticTime) {
  // GIVEN range 5 m and a sphere of radius 1 m 20 m away closing at 2 m/s: its surface is
  // 19 - 2 t from the drone, so it comes into range at t* = 7 s
  constexpr double kDt = 0.05;
  ObstacleSensor sensor(make_config(5.0, 0.1), 3, 1);
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(20.0, 0.0, 0.0), Eigen::Vector3d(-2.0, 0.0, 0.0), 1.0}};
  // WHEN it detects every 50 ms for 10 s
  for (int k = 0; k < 200; ++k) {
    const double t = k * kDt;
    const auto detections = sensor.detect(t, Eigen::Vector3d::Zero(), truth);
    // THEN nothing before t*, one detection from t* on
    const double surface = 19.0 - 2.0 * t;
    if (surface > 5.0 + 1e-9) {
      EXPECT_TRUE(detections.empty()) << "t = " << t;
    } else if (surface < 5.0 - 1e-9) {
      ASSERT_EQ(detections.size(), 1u) << "t = " << t;
      EXPECT_EQ(detections[0].time, t);
    }
  }
}

TEST(ObstacleSensor, CentreNoiseIsZeroMeanWithTheConfiguredStdAndTheRadiusIsExact) {
  // GIVEN sigma 0.2 m and a moving sphere always in range
  constexpr double kSigma = 0.2;
  constexpr int kDraws = 20000;
  ObstacleSensor sensor(make_config(100.0, kSigma), 2024, 1);
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(4.0, -3.0, 2.0), Eigen::Vector3d(0.3, 0.1, -0.2), 0.75}};
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  Eigen::Vector3d sum_squares = Eigen::Vector3d::Zero();
  double normalised_squares = 0.0;
  // WHEN it detects many times
  for (int k = 0; k < kDraws; ++k) {
    const double t = 0.001 * k;  // 20 s: the sphere stays within 12 m
    const auto detections = sensor.detect(t, Eigen::Vector3d::Zero(), truth);
    ASSERT_EQ(detections.size(), 1u);
    EXPECT_EQ(detections[0].radius, 0.75);
    const Eigen::Vector3d error = detections[0].center - truth[0].center_at(t);
    sum += error;
    sum_squares += error.cwiseProduct(error);
    normalised_squares += error.squaredNorm() / (kSigma * kSigma);
  }
  // THEN per axis the mean is within 4 standard errors (sigma / sqrt(n)) of zero and the
  // std within 4 of its standard errors (sigma / sqrt(2 n)) of sigma; and the sum of
  // |e|^2 / sigma^2, chi-square with 3n dof (mean 3n, std sqrt(6n)), is within 4 std of 3n.
  const Eigen::Vector3d mean = sum / kDraws;
  const Eigen::Vector3d std = (sum_squares / kDraws - mean.cwiseProduct(mean)).cwiseSqrt();
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(mean(i)), 4.0 * kSigma / std::sqrt(kDraws)) << "axis " << i;
    EXPECT_NEAR(std(i) / kSigma, 1.0, 4.0 / std::sqrt(2.0 * kDraws)) << "axis " << i;
  }
  EXPECT_NEAR(normalised_squares, 3.0 * kDraws, 4.0 * std::sqrt(6.0 * kDraws));
}

TEST(ObstacleSensor, ZeroSigmaReportsTheTrueCentreExactly) {
  // GIVEN sigma 0
  ObstacleSensor sensor(make_config(10.0, 0.0), 5, 1);
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(1.0, 2.0, 3.0), Eigen::Vector3d(-1.0, 0.5, 0.0), 0.5}};
  // WHEN it detects at t = 1.5 s
  const auto detections = sensor.detect(1.5, Eigen::Vector3d::Zero(), truth);
  // THEN the centre is c0 + w t
  ASSERT_EQ(detections.size(), 1u);
  EXPECT_EQ(detections[0].center, Eigen::Vector3d(-0.5, 2.75, 3.0));
}

// The noise vectors (detection minus truth) of sphere 0 over `steps` calls.
std::vector<Eigen::Vector3d> noise_of_first_sphere(ObstacleSensor& sensor,
                                                   const std::vector<Sphere>& truth, int steps) {
  std::vector<Eigen::Vector3d> noise;
  for (int k = 0; k < steps; ++k) {
    const double t = 0.1 * k;
    for (const ObstacleDetection& detection : sensor.detect(t, Eigen::Vector3d::Zero(), truth)) {
      if (detection.truth_index == 0) noise.push_back(detection.center - truth[0].center_at(t));
    }
  }
  return noise;
}

TEST(ObstacleSensor, NoiseOfOneSphereDoesNotDependOnWhetherAnotherIsInRange) {
  // GIVEN two sensors with the same seed, sphere 0 always in range, and sphere 1 in range
  // for the first sensor but crossing out of range half way for the second
  const Sphere near_sphere{Eigen::Vector3d(2.0, 0.0, 0.0), Eigen::Vector3d::Zero(), 0.5};
  const std::vector<Sphere> staying = {
      near_sphere, Sphere{Eigen::Vector3d(0.0, 3.0, 0.0), Eigen::Vector3d::Zero(), 0.5}};
  const std::vector<Sphere> leaving = {
      near_sphere, Sphere{Eigen::Vector3d(0.0, 3.0, 0.0), Eigen::Vector3d(0.0, 2.0, 0.0), 0.5}};
  ObstacleSensor first(make_config(6.0, 0.1), 77, 2);
  ObstacleSensor second(make_config(6.0, 0.1), 77, 2);
  // WHEN both detect for 10 s
  const auto a = noise_of_first_sphere(first, staying, 100);
  const auto b = noise_of_first_sphere(second, leaving, 100);
  // THEN sphere 0 gets the very same noise from both
  ASSERT_EQ(a.size(), 100u);
  ASSERT_EQ(b.size(), 100u);
  for (std::size_t k = 0; k < a.size(); ++k) EXPECT_EQ(a[k], b[k]) << "step " << k;
  // (and sphere 1 did leave range in the second: its surface passes 6 m at t = 1.75 s)
  EXPECT_FALSE(second.in_range(leaving[1], Eigen::Vector3d::Zero(), 1.8));
}

TEST(ObstacleSensor, SameSeedGivesTheSameDetectionsAndAnotherSeedDifferentOnes) {
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(1.0, 1.0, 1.0), Eigen::Vector3d(0.1, 0.0, 0.0), 0.5}};
  ObstacleSensor first(make_config(10.0, 0.1), 42, 1);
  ObstacleSensor second(make_config(10.0, 0.1), 42, 1);
  ObstacleSensor other(make_config(10.0, 0.1), 43, 1);
  const auto a = noise_of_first_sphere(first, truth, 50);
  const auto b = noise_of_first_sphere(second, truth, 50);
  const auto c = noise_of_first_sphere(other, truth, 50);
  int differing = 0;
  for (std::size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k], b[k]);
    differing += (a[k] - c[k]).cwiseAbs().minCoeff() > 0.0 ? 1 : 0;
  }
  EXPECT_EQ(differing, 50);
}

TEST(ObstacleSensor, StopBlindsTheSensorUntilStartWithoutShiftingTheNoise) {
  // GIVEN two sensors with the same seed, the second stopped from step 10 to 30
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(3.0, 0.0, 0.0), Eigen::Vector3d::Zero(), 0.5}};
  ObstacleSensor reference(make_config(10.0, 0.1), 9, 1);
  ObstacleSensor sensor(make_config(10.0, 0.1), 9, 1);
  for (int k = 0; k < 50; ++k) {
    if (k == 10) sensor.stop();
    if (k == 30) sensor.start();
    const double t = 0.1 * k;
    // WHEN both detect
    const auto expected = reference.detect(t, Eigen::Vector3d::Zero(), truth);
    const auto detections = sensor.detect(t, Eigen::Vector3d::Zero(), truth);
    // THEN it sees nothing while stopped, and afterwards exactly what the reference sees
    ASSERT_EQ(expected.size(), 1u);
    if (k >= 10 && k < 30) {
      EXPECT_TRUE(detections.empty()) << "step " << k;
    } else {
      ASSERT_EQ(detections.size(), 1u) << "step " << k;
      EXPECT_EQ(detections[0].center, expected[0].center) << "step " << k;
    }
  }
}

TEST(ObstacleSensor, ConsidersOnlyTheFirstCapacitySpheres) {
  // GIVEN a sensor sized for two spheres, handed three in range
  ObstacleSensor sensor(make_config(10.0, 0.1), 1, 2);
  const std::vector<Sphere> truth(3, Sphere{Eigen::Vector3d(1.0, 0.0, 0.0),
                                            Eigen::Vector3d::Zero(), 0.5});
  // WHEN it detects THEN it reports the first two
  const auto detections = sensor.detect(0.0, Eigen::Vector3d::Zero(), truth);
  ASSERT_EQ(detections.size(), 2u);
  EXPECT_EQ(detections[0].truth_index, 0);
  EXPECT_EQ(detections[1].truth_index, 1);
}

TEST(ObstacleSensor, RejectsANonPositiveRangeANegativeSigmaOrNoCapacityAtSetup) {
  EXPECT_THROW(ObstacleSensor(make_config(0.0, 0.1), 1, 1), std::invalid_argument);
  EXPECT_THROW(ObstacleSensor(make_config(std::nan(""), 0.1), 1, 1), std::invalid_argument);
  EXPECT_THROW(ObstacleSensor(make_config(8.0, -0.1), 1, 1), std::invalid_argument);
  EXPECT_THROW(ObstacleSensor(make_config(8.0, 0.1), 1, 0), std::invalid_argument);
  EXPECT_NO_THROW(ObstacleSensor(make_config(std::numeric_limits<double>::infinity(), 0.0), 1, 1));
}

}  // namespace
}  // namespace sidestep
