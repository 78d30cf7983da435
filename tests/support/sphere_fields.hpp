#pragma once
// Sphere fields shared by the tests and the benchmarks (tests/guidance, tests/sim,
// bench/bench_route_planner.cpp), so that a test and the benchmark it backs build the same
// field.

#include <Eigen/Core>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "sidestep/guidance/route_planner.hpp"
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

/// Six spheres of radius 1.2 boxing `target` in at 1.5 m along each axis (touching once
/// inflated by 0.3 m).
inline std::vector<Sphere> boxed_in(const Eigen::Vector3d& target) {
  std::vector<Sphere> spheres;
  for (int axis = 0; axis < 3; ++axis)
    for (double sign : {-1.0, 1.0}) {
      Eigen::Vector3d c = target;
      c[axis] += sign * 1.5;
      spheres.push_back(Sphere{c, Eigen::Vector3d::Zero(), 1.2});
    }
  return spheres;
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

/// A wall across the line from (0, 0, 0) to (12, 0, 0): spheres of radius 0.5 on an 11 x 11
/// grid of spacing 0.8 m in the plane x = 6 (y and z from -4 to 4), with the four about
/// (6, 2.0, 0.4) left out, so that the only way through is a hole in it off the line. Inflated
/// by 0.4 m (the closed loop's planner with a safety margin of 0.1 m) the spheres overlap and
/// the hole leaves a free ball of radius 0.36 m. 117 spheres: too many for a step's search to
/// find the hole with a budget of 1e5, not for the mission plan's 4e8.
inline std::vector<Sphere> wall_with_hole() {
  std::vector<Sphere> spheres;
  for (int iy = -5; iy <= 5; ++iy) {
    for (int iz = -5; iz <= 5; ++iz) {
      if ((iy == 2 || iy == 3) && (iz == 0 || iz == 1)) continue;
      spheres.push_back(Sphere{Eigen::Vector3d(6.0, 0.8 * iy, 0.8 * iz), Eigen::Vector3d::Zero(), 0.5});
    }
  }
  return spheres;
}

/// Where the route's segments cross the plane at this x (a wall's), in route order; a segment
/// lying in the plane does not count.
inline std::vector<Eigen::Vector3d> plane_crossings(const Route& route, double x) {
  std::vector<Eigen::Vector3d> crossings;
  for (int i = 0; i + 1 < route.size; ++i) {
    const Eigen::Vector3d& a = route.points[i];
    const Eigen::Vector3d& b = route.points[i + 1];
    if ((a.x() - x) * (b.x() - x) > 0.0 || a.x() == b.x()) continue;
    crossings.push_back(a + (x - a.x()) / (b.x() - a.x()) * (b - a));
  }
  return crossings;
}

}  // namespace sidestep::fixtures
