// The guidance step (RoutePlanner::plan + reference) allocates nothing after setup, through
// every route status: a free line (Direct), a new search (Planned), the kept route repaired
// as the drone moves (Kept), moving spheres, a blocked target (NoPath), and non-finite input.

#include "counting_allocator.hpp"  // the one include of this executable

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <limits>
#include <set>
#include <vector>

#include "sidestep/guidance/route_planner.hpp"

namespace sidestep {
namespace {

using alloc_testing::AllocationGuard;
using Eigen::Vector3d;

TEST(GuidanceStepAlloc, PlanAndReferenceAllocateNothing) {
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.8, .max_spheres = 8});
  const Vector3d target(2.0, 10.0, 5.0);
  // A sphere on the path, two moving across it, and (for the NoPath case) six boxing the target.
  std::vector<Sphere> field = {
      Sphere{Vector3d(0.0, 8.0, 2.0), Vector3d::Zero(), 2.0},
      Sphere{Vector3d(1.0, 3.0, 2.0), Vector3d(0.5, 0.0, 0.0), 0.8},
      Sphere{Vector3d(-2.0, 5.0, 3.0), Vector3d(0.0, 0.0, 0.4), 0.6}};
  std::vector<Sphere> enclosed;
  for (int axis = 0; axis < 3; ++axis)
    for (double sign : {-1.0, 1.0}) {
      Vector3d c = target;
      c(axis) += sign * 1.6;
      enclosed.push_back(Sphere{c, Vector3d::Zero(), 1.0});
    }
  std::array<Vector3d, 21> refs{};
  std::set<RouteStatus> seen;  // filled after the guarded loop
  std::array<RouteStatus, 260> statuses{};
  double sink = 0.0;

  AllocationGuard guard;
  Vector3d drone(0.0, -2.0, 1.0);
  for (int k = 0; k < 200; ++k) {  // fly along the reference: Planned, then Kept
    const double t = 0.05 * k;
    const Route& route = planner.plan(drone, target, field, t);
    planner.reference(drone, 3.0, 0.05, refs, 2.0);
    drone = refs[1];
    statuses[static_cast<std::size_t>(k)] = planner.stats().status;
    sink += route.length + planner.progress(drone);
  }
  planner.reset();
  planner.plan(Vector3d(0, -2, 1), Vector3d(0, -2, 4), field, 0.0);  // a free line
  statuses[200] = planner.stats().status;
  planner.plan(Vector3d(0, -2, 1), target, enclosed, 0.0);
  statuses[201] = planner.stats().status;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  planner.plan(Vector3d(nan, 0, 0), target, field, 0.0);
  statuses[202] = planner.stats().status;
  EXPECT_EQ(guard.allocations(), 0u);

  for (int k = 0; k < 203; ++k) seen.insert(statuses[static_cast<std::size_t>(k)]);
  // The run exercised what it claims to.
  EXPECT_TRUE(seen.count(RouteStatus::Planned));
  EXPECT_TRUE(seen.count(RouteStatus::Kept));
  EXPECT_TRUE(seen.count(RouteStatus::Direct));
  EXPECT_EQ(statuses[201], RouteStatus::NoPath);
  EXPECT_EQ(statuses[202], RouteStatus::NoPath);
  EXPECT_LT((drone - target).norm(), 0.5);  // the carrot got there
  EXPECT_TRUE(std::isfinite(sink));
}

}  // namespace
}  // namespace sidestep
