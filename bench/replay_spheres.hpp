#pragma once
// The extra spheres of the replay benchmarks (bench/bench_nmpc.cpp, bench/peers/peer_cases.cpp),
// one rule for both, so that their "field" cases pose the same problems.

#include <Eigen/Core>
#include <Eigen/Geometry>  // cross
#include <algorithm>
#include <cstddef>
#include <vector>

#include "sidestep/io/scenario.hpp"

namespace sidestep::bench {

/// Adds num_spheres - 1 spheres to the scenario's one, around `path` (the positions of the
/// seed's own run at this horizon), at points spread evenly between 1 s in and 2.5 m before
/// the target: every third (from the first) reaches 0.3 m into its keep-out shell, so that
/// the new run must bend around it and its constraints are active; the others stand 1 m
/// clear of it, off to alternating sides.
inline void add_spheres(Scenario& s, int num_spheres, const std::vector<Eigen::Vector3d>& path) {
  const int added = num_spheres - 1;
  if (added <= 0 || path.size() < 2) return;
  const std::size_t first = std::min<std::size_t>(20, path.size() - 1);
  std::size_t last = first;
  while (last + 1 < path.size() && (path[last] - s.target_position).norm() > 2.5) ++last;
  for (int j = 0; j < added; ++j) {
    const std::size_t k = first + static_cast<std::size_t>((last - first) * (j + 0.5) / added);
    const Eigen::Vector3d heading = (path[std::min(k + 1, path.size() - 1)] - path[k - 1]);
    Eigen::Vector3d side = heading.cross(Eigen::Vector3d::UnitZ());
    if (side.norm() < 1e-9) side = Eigen::Vector3d::UnitX();
    side.normalize();
    const Eigen::Vector3d up = side.cross(heading).normalized();
    const bool reaching = j % 3 == 0;
    const double sign = (j / 2) % 2 == 0 ? 1.0 : -1.0;
    Sphere sphere;
    sphere.radius = reaching ? 0.4 : 0.6;
    const double keep_out = sphere.radius + s.safety_margin;
    const double distance = reaching ? keep_out - 0.3 : keep_out + 1.0;
    const Eigen::Vector3d lateral = sign * (j % 2 == 0 ? side : up);
    sphere.center = path[k] + distance * lateral;
    s.obstacles.push_back(sphere);
  }
}

}  // namespace sidestep::bench
