#pragma once
// Sphere fields shared by the tests and the benchmarks (tests/guidance, tests/sim,
// bench/bench_route_planner.cpp), so that a test and the benchmark it backs build the same
// field.

#include <Eigen/Core>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "sidestep/model/sphere.hpp"

namespace sidestep::fixtures {

/// `count` spheres (count >= 1) across the line from (0, 0, 0) to (30, 0, 0): the first, of
/// radius 2 at (15, 0.2, -0.1), blocks the line; the others are drawn (seed 11) in the box
/// x 3..27, y and z -6..6, radius 0.5..1.5, and kept only when they stand more than 1.5 m
/// from both ends. At 100 or more they fill the box, and no route through it fits a control
/// step's planning budget (RoutePlannerParams::max_search_work).
/// One draw per statement: the order in which a call's arguments are evaluated is
/// unspecified, and g++ and clang++ drew different fields when the three coordinates were
/// drawn in one constructor call (g++ takes them right to left, which this order keeps).
inline std::vector<Sphere> dense_field(int count) {
  const Eigen::Vector3d start = Eigen::Vector3d::Zero(), target(30, 0, 0);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<Sphere> spheres = {Sphere{Eigen::Vector3d(15, 0.2, -0.1), Eigen::Vector3d::Zero(), 2.0}};
  while (static_cast<int>(spheres.size()) < count) {
    const double z = -6 + 12 * unit(rng);
    const double y = -6 + 12 * unit(rng);
    const double x = 3 + 24 * unit(rng);
    const double radius = 0.5 + unit(rng);
    const Sphere sphere{Eigen::Vector3d(x, y, z), Eigen::Vector3d::Zero(), radius};
    if (sphere.clearance(start, 0) > 1.5 && sphere.clearance(target, 0) > 1.5) spheres.push_back(sphere);
  }
  return spheres;
}

/// `count` touching spheres of radius 1.2 on a sphere of radius 5 about the origin (a golden
/// spiral): an enclosure no route enters, whose proof takes a lazy graph search millions of
/// segment tests (the route planner's worst case for its work budget).
inline std::vector<Sphere> enclosing_shell(int count = 64) {
  std::vector<Sphere> shell;
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int k = 0; k < count; ++k) {
    const double z = 1.0 - (2.0 * k + 1.0) / count, rho = std::sqrt(1.0 - z * z), phi = golden * k;
    shell.push_back(
        Sphere{5.0 * Eigen::Vector3d(rho * std::cos(phi), rho * std::sin(phi), z), Eigen::Vector3d::Zero(), 1.2});
  }
  return shell;
}

/// `count` spheres (count >= 1): `count - 1` of radius 0.5 in a grid 100 wide at 2.5 m spacing,
/// 40 m above the line from (0, 0, 0) to (30, 0, 0), then one of radius 2 at (15, 0.2, -0.1)
/// across it. A large field whose route passes one sphere (the route planner's smoothing cost
/// in a large field).
inline std::vector<Sphere> far_grid(int count) {
  std::vector<Sphere> spheres;
  for (int i = 0; i < count - 1; ++i)
    spheres.push_back(Sphere{Eigen::Vector3d(-10.0 + 2.5 * (i % 100), -32.5 + 2.5 * (i / 100), 40.0),
                             Eigen::Vector3d::Zero(), 0.5});
  spheres.push_back(Sphere{Eigen::Vector3d(15, 0.2, -0.1), Eigen::Vector3d::Zero(), 2.0});
  return spheres;
}

}  // namespace sidestep::fixtures
