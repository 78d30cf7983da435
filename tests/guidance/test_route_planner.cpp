// The route planner against the analytic shortest path around one sphere
// (tangent - great-circle arc - tangent), an exact collision check of every segment, a
// brute-force lattice search, and its hysteresis.

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <queue>
#include <random>
#include <stdexcept>
#include <vector>

#include "../support/sphere_fields.hpp"
#include "sidestep/guidance/route_planner.hpp"

namespace sidestep {
namespace {

using Eigen::Vector3d;

// Shortest path from s to g outside the ball (c, radius): the straight segment if it is free,
// else tangent - arc - tangent in the plane through s, g and c.
double analytic_length(const Vector3d& s, const Vector3d& g, const Vector3d& c, double radius) {
  if (segment_point_distance(s, g, c) >= radius) return (g - s).norm();
  const double ds = (s - c).norm();
  const double dg = (g - c).norm();
  const double angle = std::acos(std::clamp((s - c).dot(g - c) / (ds * dg), -1.0, 1.0));
  const double arc = angle - std::acos(radius / ds) - std::acos(radius / dg);
  return std::sqrt(ds * ds - radius * radius) + std::sqrt(dg * dg - radius * radius) +
         radius * std::max(arc, 0.0);
}

// Smallest clearance (m) of the route from each sphere inflated by `inflation`, at time t.
double route_clearance(const Route& route, const std::vector<Sphere>& spheres, double inflation,
                       double t) {
  double clearance = INFINITY;
  for (int i = 0; i + 1 < route.size; ++i)
    for (const Sphere& sphere : spheres)
      clearance = std::min(clearance, segment_point_distance(route.points[i], route.points[i + 1],
                                                             sphere.center_at(t)) -
                                          (sphere.radius + inflation));
  return clearance;
}

// The point of the polyline at arc length s (clamped to its ends).
Vector3d point_along(const Route& route, double s) {
  for (int i = 0; i + 1 < route.size; ++i) {
    const double length = (route.points[i + 1] - route.points[i]).norm();
    if (s <= length && length > 0.0) return route.points[i] + s / length * (route.points[i + 1] - route.points[i]);
    s -= length;
  }
  return route.points[route.size - 1];
}

double polyline_length(const Route& route) {
  double length = 0.0;
  for (int i = 0; i + 1 < route.size; ++i) length += (route.points[i + 1] - route.points[i]).norm();
  return length;
}

// Unit vector of the route's largest deviation from the line start-target: which side it takes.
Vector3d side_of(const Route& route, const Vector3d& s, const Vector3d& g) {
  const Vector3d axis = (g - s).normalized();
  Vector3d best = Vector3d::Zero();
  for (int i = 0; i < route.size; ++i) {
    Vector3d offset = route.points[i] - s;
    offset -= offset.dot(axis) * axis;
    if (offset.norm() > best.norm()) best = offset;
  }
  return best.normalized();
}

// Dijkstra on a cubic lattice of spacing h with every primitive step in [-3, 3]^3 (metrication
// error well under 2 %), each edge checked exactly against the inflated spheres.
double lattice_length(const Vector3d& s, const Vector3d& g, const std::vector<Sphere>& spheres,
                      double inflation, const Vector3d& lo, const Vector3d& hi, double h) {
  const Eigen::Vector3i dims = ((hi - lo) / h).array().round().cast<int>() + 1;
  const auto index_of = [&](const Eigen::Vector3i& q) { return (q.z() * dims.y() + q.y()) * dims.x() + q.x(); };
  const auto point_of = [&](const Eigen::Vector3i& q) { return Vector3d(lo + h * q.cast<double>()); };
  const auto cell_of = [&](const Vector3d& p) { return Eigen::Vector3i(((p - lo) / h).array().round().cast<int>()); };
  std::vector<Eigen::Vector3i> steps;
  for (int x = -3; x <= 3; ++x)
    for (int y = -3; y <= 3; ++y)
      for (int z = -3; z <= 3; ++z)
        if (std::gcd(std::gcd(std::abs(x), std::abs(y)), std::abs(z)) == 1) steps.emplace_back(x, y, z);
  const auto free = [&](const Vector3d& a, const Vector3d& b) {
    for (const Sphere& sphere : spheres)
      if (segment_point_distance(a, b, sphere.center) < sphere.radius + inflation) return false;
    return true;
  };
  const int total = dims.prod();
  std::vector<double> dist(total, INFINITY);
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
  const int source = index_of(cell_of(s));
  const int sink = index_of(cell_of(g));
  dist[source] = 0.0;
  queue.emplace(0.0, source);
  while (!queue.empty()) {
    const auto [d, v] = queue.top();
    queue.pop();
    if (d > dist[v]) continue;
    if (v == sink) return d;
    const Eigen::Vector3i q(v % dims.x(), (v / dims.x()) % dims.y(), v / (dims.x() * dims.y()));
    const Vector3d p = point_of(q);
    for (const Eigen::Vector3i& step : steps) {
      const Eigen::Vector3i r = q + step;
      if ((r.array() < 0).any() || (r.array() >= dims.array()).any()) continue;
      const int w = index_of(r);
      const double candidate = d + h * step.cast<double>().norm();
      if (candidate >= dist[w]) continue;
      if (!free(p, point_of(r))) continue;
      dist[w] = candidate;
      queue.emplace(candidate, w);
    }
  }
  return INFINITY;
}

TEST(RoutePlanner, StraightSegmentWhenNothingBlocksIt) {
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.5, .max_spheres = 4});
  const Vector3d s(0, 0, 0), g(10, 0, 0);
  // Surface 2.0 m from the line: clear with a 0.5 m inflation.
  const std::vector<Sphere> spheres = {Sphere{Vector3d(5, 3, 0), Vector3d::Zero(), 1.0}};
  const Route& route = planner.plan(s, g, spheres, 0.0);
  EXPECT_EQ(planner.stats().status, RouteStatus::Direct);
  ASSERT_EQ(route.size, 2);
  EXPECT_EQ(route.points[0], s);
  EXPECT_EQ(route.points[1], g);
  EXPECT_DOUBLE_EQ(route.length, 10.0);
}

TEST(RoutePlanner, SingleSphereIsWithinOnePercentOfTangentArcTangent) {
  struct Case {
    Vector3d s, g, c;
    double r;
  };
  const std::vector<Case> cases = {
      {Vector3d(0, 0, 0), Vector3d(12, 0, 0), Vector3d(6, 0, 0), 2.0},         // centred
      {Vector3d(0, -2, 1), Vector3d(2, 10, 5), Vector3d(1.2, 8, 3.5), 2.0},     // near-centred, 3-D
      {Vector3d(0, 0, 0), Vector3d(10, 0, 0), Vector3d(4, 0.8, -0.5), 1.5},    // off-centre
      {Vector3d(0, 0, 0), Vector3d(10, 2, -1), Vector3d(1.8, 0.45, -0.1), 1.0}, // start close
      {Vector3d(-3, 4, 2), Vector3d(6, -5, -1), Vector3d(1, 0, 0.5), 3.0},     // oblique, large
      {Vector3d(0, 0, 0), Vector3d(3, 0, 0), Vector3d(1.5, 0, 0), 0.9},        // wraps far round
  };
  const double inflation = 0.5;
  for (const Case& c : cases) {
    RoutePlanner planner(RoutePlannerParams{.inflation = inflation, .max_spheres = 2});
    const std::vector<Sphere> spheres = {Sphere{c.c, Vector3d::Zero(), c.r}};
    const Route& route = planner.plan(c.s, c.g, spheres, 0.0);
    const double exact = analytic_length(c.s, c.g, c.c, c.r + inflation);
    EXPECT_EQ(planner.stats().status, RouteStatus::Planned);
    EXPECT_EQ(route.points[0], c.s);
    EXPECT_EQ(route.points[route.size - 1], c.g);
    EXPECT_NEAR(route.length, polyline_length(route), 1e-9);
    EXPECT_GE(route_clearance(route, spheres, inflation, 0.0), -1e-9);
    // Any free path is at least the geodesic; the planner is within 1 % of it.
    EXPECT_GE(route.length, exact - 1e-9);
    EXPECT_LE(route.length, 1.01 * exact) << "exact " << exact;
  }
}

TEST(RoutePlanner, EverySegmentClearsEverySphereInRandomFields) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double inflation = 0.6;
  for (int trial = 0; trial < 30; ++trial) {
    const int count = 5 + trial;
    std::vector<Sphere> spheres;
    for (int j = 0; j < count; ++j) {
      // One draw per statement: the order of draws in one call's arguments is unspecified.
      Vector3d center;
      for (int i = 0; i < 3; ++i) center(i) = unit(rng);
      center = Vector3d(2, -8, -8) + center.cwiseProduct(Vector3d(26, 16, 16));
      const double radius = 0.5 + 1.5 * unit(rng);
      spheres.push_back(Sphere{center, Vector3d::Zero(), radius});
    }
    const Vector3d s(0, 0, 0), g(30, 0, 0);
    std::erase_if(spheres, [&](const Sphere& sp) {
      return sp.clearance(s, 0) < inflation + 0.1 || sp.clearance(g, 0) < inflation + 0.1;
    });
    RoutePlanner planner(RoutePlannerParams{.inflation = inflation, .max_spheres = 64});
    const Route& route = planner.plan(s, g, spheres, 0.0);
    ASSERT_NE(planner.stats().status, RouteStatus::NoPath) << "trial " << trial;
    EXPECT_EQ(route.points[0], s);
    EXPECT_EQ(route.points[route.size - 1], g);
    EXPECT_GE(route_clearance(route, spheres, inflation, 0.0), -1e-9) << "trial " << trial;
    EXPECT_NEAR(route.length, polyline_length(route), 1e-9);
    EXPECT_GE(route.length, (g - s).norm());
  }
}

TEST(RoutePlanner, NoLongerThanABruteForceLatticeSearchOnSmallFields) {
  struct Case {
    std::vector<Sphere> spheres;
  };
  const std::vector<Case> cases = {
      {{Sphere{Vector3d(3, 0.3, 0), Vector3d::Zero(), 1.2}, Sphere{Vector3d(7, -0.5, 0.4), Vector3d::Zero(), 1.5}}},
      {{Sphere{Vector3d(5, 1.2, 0), Vector3d::Zero(), 1.0}, Sphere{Vector3d(5, -1.2, 0), Vector3d::Zero(), 1.0},
        Sphere{Vector3d(5, 0, 1.8), Vector3d::Zero(), 1.0}}},
      {{Sphere{Vector3d(4, 0, 0), Vector3d::Zero(), 2.0}, Sphere{Vector3d(7.5, 0.5, -1), Vector3d::Zero(), 1.0}}},
  };
  const double inflation = 0.25;
  const Vector3d s(0, 0, 0), g(10, 0, 0);
  for (const Case& c : cases) {
    RoutePlanner planner(RoutePlannerParams{.inflation = inflation, .max_spheres = 4});
    const Route& route = planner.plan(s, g, c.spheres, 0.0);
    ASSERT_EQ(planner.stats().status, RouteStatus::Planned);
    EXPECT_GE(route_clearance(route, c.spheres, inflation, 0.0), -1e-9);
    const double lattice =
        lattice_length(s, g, c.spheres, inflation, Vector3d(-1, -5, -5), Vector3d(11, 5, 5), 0.25);
    ASSERT_TRUE(std::isfinite(lattice));
    // The lattice is an upper bound of the optimum within its metrication error (< 2 %).
    EXPECT_LE(route.length, 1.01 * lattice) << "lattice " << lattice;
    EXPECT_GE(route.length, 0.97 * lattice) << "lattice " << lattice;
  }
}

TEST(RoutePlanner, KeepsItsSideAroundACentredSphereUnderPerturbedStarts) {
  const Vector3d s(0, 0, 0), g(12, 0, 0);
  const std::vector<Sphere> spheres = {Sphere{Vector3d(6, 0, 0), Vector3d::Zero(), 2.0}};
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.05);
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.5, .max_spheres = 2});
  const Vector3d first_side = side_of(planner.plan(s, g, spheres, 0.0), s, g);
  ASSERT_EQ(planner.stats().status, RouteStatus::Planned);
  // Without hysteresis (a fresh plan every time) the perturbed starts pick different sides...
  RoutePlanner fresh(RoutePlannerParams{.inflation = 0.5, .max_spheres = 2});
  double fresh_min_dot = 1.0;
  int kept = 0;
  double planner_min_dot = 1.0;
  for (int i = 0; i < 100; ++i) {
    Vector3d start = s;
    for (int j = 0; j < 3; ++j) start(j) += noise(rng);  // one draw per statement
    fresh.reset();
    fresh_min_dot = std::min(fresh_min_dot, side_of(fresh.plan(start, g, spheres, 0.0), s, g).dot(first_side));
    const Route& route = planner.plan(start, g, spheres, 0.0);
    kept += planner.stats().status == RouteStatus::Kept;
    planner_min_dot = std::min(planner_min_dot, side_of(route, s, g).dot(first_side));
    EXPECT_GE(route_clearance(route, spheres, 0.5, 0.0), -1e-9);
  }
  EXPECT_LT(fresh_min_dot, 0.5);
  // ...with it, every replan keeps the first side.
  EXPECT_EQ(kept, 100);
  EXPECT_GT(planner_min_dot, 0.9);
}

TEST(RoutePlanner, SwitchesSideWhenTheOtherIsMuchShorter) {
  const Vector3d s(0, 0, 0), g(12, 0, 0);
  std::vector<Sphere> spheres = {Sphere{Vector3d(6, 0, 0), Vector3d::Zero(), 2.0}};
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.5, .max_spheres = 2, .switch_fraction = 0.05});
  const Vector3d side = side_of(planner.plan(s, g, spheres, 0.0), s, g);
  // Move the sphere 1.5 m towards the side taken: going round the other way is much shorter.
  spheres[0].center += 1.5 * side;
  const Route& route = planner.plan(s, g, spheres, 0.0);
  EXPECT_EQ(planner.stats().status, RouteStatus::Planned);
  EXPECT_LT(side_of(route, s, g).dot(side), -0.9);
  EXPECT_LE(route.length, 1.01 * analytic_length(s, g, spheres[0].center, 2.5));
}

TEST(RoutePlanner, MovingSphereIsAvoidedOverTheLookAhead) {
  const Vector3d s(0, 0, 0), g(12, 0, 0);
  // Crosses the line at t = 1.5 s; planned at t = 1 with a 1 s look-ahead.
  const std::vector<Sphere> spheres = {Sphere{Vector3d(6, -1.5, 0), Vector3d(0, 1.0, 0), 1.0}};
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.5, .max_spheres = 2, .lookahead = 1.0});
  const Route& route = planner.plan(s, g, spheres, 1.0);
  ASSERT_EQ(planner.stats().status, RouteStatus::Planned);
  for (double tau = 0.0; tau <= 1.0 + 1e-12; tau += 0.05)
    EXPECT_GE(route_clearance(route, spheres, 0.5, 1.0 + tau), -1e-9) << "tau " << tau;
}

TEST(RoutePlanner, CarrotPointsLieOnTheRouteAtTheGivenSpacing) {
  const Vector3d s(0, 0, 0), g(12, 0, 0);
  const std::vector<Sphere> spheres = {Sphere{Vector3d(6, 0.3, 0), Vector3d::Zero(), 2.0}};
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.5, .max_spheres = 2});
  const Route& route = planner.plan(s, g, spheres, 0.0);
  std::vector<Vector3d> refs(21);
  // From a point just off the route's start.
  const Vector3d position = s + Vector3d(0.0, 0.0, 0.05);
  planner.reference(position, 2.0, 0.05, refs);
  for (std::size_t k = 0; k < refs.size(); ++k) {
    // On the route (distance to the polyline ~0) and k * 0.1 m along it from the projection.
    double to_route = INFINITY;
    for (int i = 0; i + 1 < route.size; ++i)
      to_route = std::min(to_route, segment_point_distance(route.points[i], route.points[i + 1], refs[k]));
    EXPECT_LT(to_route, 1e-9);
    EXPECT_NEAR(planner.progress(refs[k]), planner.progress(position) + 0.1 * static_cast<double>(k), 1e-9);
  }
  // Beyond the end the carrot is the target.
  planner.reference(g - Vector3d(0.05, 0, 0), 2.0, 0.05, refs);
  EXPECT_EQ(refs.back(), g);
  EXPECT_NEAR(planner.point_at(route.length + 5.0).x(), g.x(), 0.0);
}

// With a deceleration the carrot moves at `speed` until the braking curve of that rate,
// v(s) = sqrt(2 a (L - s)), falls below it, then follows the curve into the target: each step
// is dt * min(speed, v(s_k)), so the spacing shrinks and the stage references end at the target.
TEST(RoutePlanner, CarrotSlowsOnTheBrakingCurveOfItsDeceleration) {
  const Vector3d s(0, 0, 0), g(0, 4, 0);  // no spheres: the straight route, length 4
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.5, .max_spheres = 2});
  planner.plan(s, g, {}, 0.0);
  constexpr double kSpeed = 3.0, kDt = 0.05, kDecel = 2.0;
  std::vector<Vector3d> refs(61);
  planner.reference(s, kSpeed, kDt, refs, kDecel);
  double expected = 0.0;
  bool braked = false;
  for (std::size_t k = 0; k + 1 < refs.size(); ++k) {
    const double remaining = 4.0 - refs[k].y();
    EXPECT_NEAR(refs[k].y(), std::min(expected, 4.0), 1e-12) << "k " << k;
    const double braking = std::sqrt(2.0 * kDecel * std::max(remaining, 0.0));
    const double step = refs[k + 1].y() - refs[k].y();
    EXPECT_LE(step, kDt * std::min(kSpeed, braking) + 1e-12) << "k " << k;
    if (remaining > kSpeed * kSpeed / (2.0 * kDecel) + kSpeed * kDt) {
      EXPECT_NEAR(step, kSpeed * kDt, 1e-12);
    }
    braked = braked || (remaining > 0.05 && step < 0.5 * kSpeed * kDt);
    expected += kDt * std::min(kSpeed, braking);
  }
  EXPECT_TRUE(braked);
  EXPECT_NEAR(refs.back().y(), 4.0, 1e-3);  // 3 s: long past the stop
  // deceleration 0: constant spacing up to the target.
  planner.reference(s, kSpeed, kDt, refs, 0.0);
  EXPECT_NEAR(refs[10].y(), 1.5, 1e-12);
  EXPECT_NEAR(refs[26].y(), 3.9, 1e-12);
  EXPECT_EQ(refs[27], g);
}

TEST(RoutePlanner, FindsARouteWhenPushedInsideTheMargin) {
  const Vector3d g(12, 0, 0);
  const std::vector<Sphere> spheres = {Sphere{Vector3d(6, 0, 0), Vector3d::Zero(), 2.0}};
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.5, .max_spheres = 2});
  const Vector3d start(3.8, 0.3, 0.0);  // 2.22 m from the centre: outside r, inside r + inflation
  const Route& route = planner.plan(start, g, spheres, 0.0);
  EXPECT_EQ(planner.stats().status, RouteStatus::Planned);
  EXPECT_EQ(route.points[route.size - 1], g);
  // Clear of the true sphere, and of the sphere shrunk to the start's distance.
  const double shrunk = (start - spheres[0].center).norm() - 2.0;
  EXPECT_GE(route_clearance(route, spheres, shrunk - 1e-5, 0.0), -1e-9);
}

TEST(RoutePlanner, NoPathWhenTheTargetIsEnclosed) {
  const Vector3d s(0, 0, 0), g(10, 0, 0);
  const std::vector<Sphere> spheres = sidestep::fixtures::boxed_in(g);
  RoutePlanner planner(RoutePlannerParams{.inflation = 0.3, .max_spheres = 8});
  const Route& route = planner.plan(s, g, spheres, 0.0);
  EXPECT_EQ(planner.stats().status, RouteStatus::NoPath);
  EXPECT_EQ(route.size, 2);
}

// Without a route the carrot stops where the straight segment first enters an inflated sphere
// (the analytic entry of the line into the one on it, here the box's near face), and every
// reference is outside every inflated sphere; before, it ran on into the box at the guidance
// speed. A start inside an inflated sphere, with the segment going deeper, holds the carrot at
// the start; a route's carrot still ends at the target.
TEST(RoutePlanner, WithoutARouteTheCarrotHoldsShortOfTheSpheres) {
  const Vector3d start(0, 0.3, 0), target(10, 0, 0);
  const std::vector<Sphere> box = sidestep::fixtures::boxed_in(target);
  const RoutePlannerParams params{.inflation = 0.3, .max_spheres = 8};
  RoutePlanner planner(params);
  const Route& route = planner.plan(start, target, box, 0.0);
  ASSERT_EQ(planner.stats().status, RouteStatus::NoPath);
  ASSERT_EQ(route.size, 2);
  EXPECT_EQ(route.points[1], target);  // the route is still the straight segment
  // The line start + s d meets the ball (8.5, 0, 0), radius 1.5, at the smaller root.
  const Vector3d d = (target - start).normalized();
  const Vector3d offset = start - Vector3d(8.5, 0, 0);
  const double b = d.dot(offset);
  const double entry = -b - std::sqrt(b * b - (offset.squaredNorm() - 1.5 * 1.5));
  EXPECT_NEAR(planner.reference_end(), entry, 1e-12);
  EXPECT_LT(planner.reference_end(), route.length - 2.0);

  std::vector<Vector3d> carrot(41);
  planner.reference(start, 3.0, 0.1, carrot, 2.0);
  const Vector3d stop = start + entry * d;
  EXPECT_LT((carrot.back() - stop).norm(), 1e-9);
  for (const Vector3d& point : carrot) {
    EXPECT_LE((point - start).norm(), entry + 1e-9);
    for (const Sphere& sphere : box) EXPECT_GE((point - sphere.center).norm(), sphere.radius + 0.3 - 1e-9);
  }
  // From past the stop (pushed along the line), the carrot is brought back to it.
  planner.reference(stop + 0.1 * d, 3.0, 0.1, carrot, 2.0);
  for (const Vector3d& point : carrot) EXPECT_LT((point - stop).norm(), 1e-9);

  // Inside the near sphere's inflation, heading in: held at the start.
  const Vector3d inside(8.5 - 1.2 - 0.1, 0.0, 0.0);
  planner.plan(inside, target, box, 0.0);
  ASSERT_EQ(planner.stats().status, RouteStatus::NoPath);
  EXPECT_EQ(planner.reference_end(), 0.0);
  planner.reference(inside, 3.0, 0.1, carrot, 2.0);
  for (const Vector3d& point : carrot) EXPECT_EQ(point, inside);

  // A route's carrot ends at the target.
  RoutePlanner open(params);
  const std::vector<Sphere> one = {box[0]};
  const Route& around = open.plan(start, target, one, 0.0);
  ASSERT_EQ(open.stats().status, RouteStatus::Planned);
  EXPECT_EQ(open.reference_end(), around.length);
}

// A search that finds no route spends its whole budget. After it, the next no_path_retry plans
// test only the straight segment and give NoPath at once (a small part of the work), the one
// after searches again; a moved target or reset() ends the wait; no_path_retry = 0 searches at
// every plan. A straight segment that comes free during the wait is still taken (Direct).
TEST(RoutePlanner, AfterANoPathTheNextPlansWaitBeforeSearchingAgain) {
  const int n = 64;
  const std::vector<Sphere> shell = sidestep::fixtures::enclosing_shell(n);
  const Vector3d start(20, 0, 0), target = Vector3d::Zero();
  const RoutePlannerParams params{.max_spheres = n, .max_search_work = 2'000'000, .no_path_retry = 4};
  RoutePlanner planner(params);
  const auto plan_from = [&](const Vector3d& from, const Vector3d& to) {
    planner.plan(from, to, shell, 0.0);
    return planner.stats();
  };
  RoutePlannerStats first = plan_from(start, target);
  ASSERT_EQ(first.status, RouteStatus::NoPath);
  ASSERT_TRUE(first.search_exhausted);
  EXPECT_FALSE(first.search_skipped);
  for (int k = 0; k < params.no_path_retry; ++k) {
    const RoutePlannerStats waiting = plan_from(start + Vector3d(0, 0.01 * k, 0), target);
    EXPECT_EQ(waiting.status, RouteStatus::NoPath) << "plan " << k;
    EXPECT_TRUE(waiting.search_skipped) << "plan " << k;
    EXPECT_LT(waiting.search_work + waiting.smoothing_work, params.max_search_work / 100) << "plan " << k;
  }
  const RoutePlannerStats again = plan_from(start, target);
  EXPECT_FALSE(again.search_skipped);
  EXPECT_TRUE(again.search_exhausted);

  const RoutePlannerStats moved = plan_from(start, Vector3d(0.5, 0, 0));  // the target moved
  EXPECT_FALSE(moved.search_skipped);
  EXPECT_TRUE(moved.search_exhausted);
  planner.reset();
  EXPECT_FALSE(plan_from(start, Vector3d(0.5, 0, 0)).search_skipped);
  // Waiting, from a start inside the shell, whose segment to the target is free: Direct, which
  // ends the wait.
  EXPECT_EQ(plan_from(Vector3d(1, 0, 0), Vector3d(0.5, 0, 0)).status, RouteStatus::Direct);
  EXPECT_FALSE(plan_from(start, Vector3d(0.5, 0, 0)).search_skipped);

  RoutePlannerParams every = params;
  every.no_path_retry = 0;
  RoutePlanner eager(every);
  for (int k = 0; k < 3; ++k) {
    eager.plan(start, target, shell, 0.0);
    EXPECT_TRUE(eager.stats().search_exhausted) << "plan " << k;
  }
}

// A target enclosed by a shell of 64 touching spheres: the lazy search re-tested the blocked
// edges of every node against every closed one (1.96 million segment tests, 0.6 s in Release,
// at every step of a flight). It now stops at its work budget, without a route.
TEST(RoutePlanner, ASearchStopsAtItsWorkBudgetWithoutARoute) {
  const int n = 64;
  const std::vector<Sphere> shell = sidestep::fixtures::enclosing_shell(n);
  const RoutePlannerParams params{.max_spheres = n};
  RoutePlanner planner(params);
  const Vector3d start(20, 0, 0), target = Vector3d::Zero();
  const Route& route = planner.plan(start, target, shell, 0.0);
  EXPECT_EQ(planner.stats().status, RouteStatus::NoPath);
  EXPECT_TRUE(planner.stats().search_exhausted);
  // Over the budget by at most the last spend (a relaxation of every node, or the setup's).
  const long long nodes = 2 + n * params.samples_per_sphere;
  EXPECT_LE(planner.stats().search_work, params.max_search_work + nodes * (n + 1));
  EXPECT_LT(planner.stats().edge_checks, params.max_search_work / (n + 1) + 1);
  ASSERT_EQ(route.size, 2);
  EXPECT_EQ(route.points[0], start);
  EXPECT_EQ(route.points[1], target);

  // A truly enclosed target the search proves quickly is NoPath within the budget.
  const std::vector<Sphere> box = sidestep::fixtures::boxed_in(Vector3d(10, 0, 0));
  RoutePlanner boxed(RoutePlannerParams{.inflation = 0.3, .max_spheres = 8});
  boxed.plan(Vector3d::Zero(), Vector3d(10, 0, 0), box, 0.0);
  EXPECT_EQ(boxed.stats().status, RouteStatus::NoPath);
  EXPECT_FALSE(boxed.stats().search_exhausted);
}

// With a kept route that is still free, a search out of work keeps it; with none, the route is
// the straight segment. The budget here is what the first plan spent: eleven spheres (ten of
// them far away) cost more at setup alone.
TEST(RoutePlanner, ASearchOutOfWorkKeepsAFreeRouteOrGivesNone) {
  const Vector3d start(0, 0, 0), target(20, 0, 0);
  std::vector<Sphere> spheres = {Sphere{Vector3d(10, 0.1, 0), Vector3d::Zero(), 2.0}};
  RoutePlanner measure(RoutePlannerParams{.max_spheres = 16});
  measure.plan(start, target, spheres, 0.0);
  ASSERT_EQ(measure.stats().status, RouteStatus::Planned);
  const long long work = measure.stats().search_work;
  ASSERT_GT(work, 0);

  RoutePlanner planner(RoutePlannerParams{.max_spheres = 16, .max_search_work = work});
  const Route first = planner.plan(start, target, spheres, 0.0);
  ASSERT_EQ(planner.stats().status, RouteStatus::Planned);
  EXPECT_FALSE(planner.stats().search_exhausted);
  for (int j = 0; j < 10; ++j) spheres.push_back(Sphere{Vector3d(2.0 * j, 0, 100), Vector3d::Zero(), 1.0});
  const Vector3d moved(0.05, 0.0, 0.0);
  const Route& kept = planner.plan(moved, target, spheres, 0.0);
  EXPECT_TRUE(planner.stats().search_exhausted);
  EXPECT_LE(planner.stats().search_work, work);  // the charge that did not fit is not counted
  EXPECT_EQ(planner.stats().status, RouteStatus::Kept);
  EXPECT_EQ(kept.points[0], moved);
  EXPECT_NEAR(kept.length, first.length, 0.1);
  EXPECT_GE(route_clearance(kept, spheres, 0.8, 0.0), -1e-9);

  planner.reset();  // no kept route
  const Route& none = planner.plan(moved, target, spheres, 0.0);
  EXPECT_TRUE(planner.stats().search_exhausted);
  EXPECT_LE(planner.stats().search_work, work);
  EXPECT_EQ(planner.stats().status, RouteStatus::NoPath);
  EXPECT_EQ(none.size, 2);
}

// 1000 spheres (the loader's most), one of them across the start-target line and the rest far
// off it: checking all 48002 nodes against all 1000 spheres would spend 4.8 times the whole
// budget at setup (no route), so only the spheres nearest the line carry nodes, and the route
// is the one round the blocking sphere, within 2 % of tangent-arc-tangent and clear of all.
TEST(RoutePlanner, ALargeFieldGetsARouteFromItsNearestSpheres) {
  const Vector3d start(0, 0, 0), target(30, 0, 0);
  const Sphere blocking{Vector3d(15, 0.2, -0.1), Vector3d::Zero(), 2.0};
  std::vector<Sphere> spheres;
  for (int i = 0; i < 999; ++i)  // a 37 x 27 grid 40 m above the line
    spheres.push_back(Sphere{Vector3d(-10.0 + 2.5 * (i % 37), -32.5 + 2.5 * (i / 37), 40.0), Vector3d::Zero(), 0.5});
  spheres.insert(spheres.begin() + 500, blocking);  // not first: the order must not matter
  const RoutePlannerParams params{.inflation = 0.7, .max_spheres = 1000};
  RoutePlanner planner(params);
  const Route& route = planner.plan(start, target, spheres, 0.0);
  ASSERT_EQ(planner.stats().status, RouteStatus::Planned);
  EXPECT_FALSE(planner.stats().search_exhausted);
  EXPECT_LE(planner.stats().search_work, params.max_search_work);
  EXPECT_GE(route_clearance(route, spheres, params.inflation, 0.0), -1e-9);
  const double shortest = analytic_length(start, target, blocking.center, blocking.radius + params.inflation);
  EXPECT_LT(route.length, 1.02 * shortest);
  EXPECT_GE(route.length, shortest - 1e-9);
}

// 10000 spheres (the planner's most), one across the line and the rest in a grid 40 m above
// it. The smoothing tests the segments near the route only against the spheres near it (the
// same answers: the rest cannot touch them): 1.9e4 units of work here, where testing each
// against all 10000 spheres made a plan take 0.18 s (and now would exceed its share and leave
// the route less taut).
TEST(RoutePlanner, SmoothingInALargeFieldTestsOnlyTheSpheresNearTheRoute) {
  const Vector3d start(0, 0, 0), target(30, 0, 0);
  const std::vector<Sphere> spheres = sidestep::fixtures::far_grid(kMaxRouteSpheres);
  const Sphere& blocking = spheres.back();
  const RoutePlannerParams params{.inflation = 0.7, .max_spheres = kMaxRouteSpheres};
  RoutePlanner planner(params);
  const Route& route = planner.plan(start, target, spheres, 0.0);
  ASSERT_EQ(planner.stats().status, RouteStatus::Planned);
  EXPECT_FALSE(planner.stats().smoothing_cut);
  EXPECT_LT(planner.stats().smoothing_work, 100'000);
  EXPECT_LE(planner.stats().search_work + planner.stats().smoothing_work, params.max_search_work);
  EXPECT_GE(route_clearance(route, spheres, params.inflation, 0.0), -1e-9);
  const double shortest = analytic_length(start, target, blocking.center, blocking.radius + params.inflation);
  EXPECT_LT(route.length, 1.02 * shortest);
}

// A search that takes the whole budget leaves the smoothing a quarter of it: 200 small spheres
// near the line, whose smoothing takes 2.8e6 units, get 1.4e6. The smoothing stops within
// its share, and the route is still free of every sphere, shorter than the graph's path and
// no shorter than the route smoothed in full; the next plan keeps it.
TEST(RoutePlanner, ASmoothingOutOfWorkLeavesAFreeRouteWithinItsShare) {
  const Vector3d start(0, 0, 0), target(30, 0, 0);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<Sphere> spheres;
  while (spheres.size() < 200) {
    const double x = 3 + 24 * unit(rng);
    const double y = -4 + 8 * unit(rng);
    const double z = -4 + 8 * unit(rng);
    const double radius = 0.15 + 0.2 * unit(rng);
    const Sphere sphere{Vector3d(x, y, z), Vector3d::Zero(), radius};
    if (sphere.clearance(start, 0) > 1 && sphere.clearance(target, 0) > 1) spheres.push_back(sphere);
  }
  RoutePlannerParams params{.inflation = 0.2, .max_spheres = 200};
  RoutePlanner full(params);
  const Route smoothed = full.plan(start, target, spheres, 0.0);
  ASSERT_EQ(full.stats().status, RouteStatus::Planned);
  ASSERT_FALSE(full.stats().smoothing_cut);
  const long long search = full.stats().search_work;
  ASSERT_GT(full.stats().smoothing_work, search / 4) << "the smoothing fits a quarter of the budget";

  params.max_search_work = search;  // the search's own need: a quarter left, or a little more
  RoutePlanner starved(params);
  const Route& cut = starved.plan(start, target, spheres, 0.0);
  ASSERT_EQ(starved.stats().status, RouteStatus::Planned);
  EXPECT_LE(starved.stats().search_work, search);  // its setup may select the nearest spheres
  EXPECT_TRUE(starved.stats().smoothing_cut);
  EXPECT_LE(starved.stats().smoothing_work, search / 4);
  EXPECT_GE(route_clearance(cut, spheres, params.inflation, 0.0), -1e-9);
  EXPECT_EQ(cut.points[0], start);
  EXPECT_EQ(cut.points[cut.size - 1], target);
  EXPECT_LE(cut.length, starved.stats().search_length + 1e-9);
  EXPECT_GE(cut.length, smoothed.length - 1e-9);

  // The next plan, 5 cm on: its new route's smoothing runs out again, but the kept route was
  // repaired before it and is kept (the hysteresis does not depend on what is left).
  const Route first = cut;
  const Vector3d moved = start + 0.05 * (first.points[1] - start).normalized();
  const Route& next = starved.plan(moved, target, spheres, 0.0);
  EXPECT_TRUE(starved.stats().smoothing_cut);
  EXPECT_EQ(starved.stats().status, RouteStatus::Kept);
  EXPECT_EQ(next.points[0], moved);
  EXPECT_GE(route_clearance(next, spheres, params.inflation, 0.0), -1e-9);
  EXPECT_LE(next.length, first.length);
}

TEST(RoutePlanner, RejectsBadParameters) {
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.inflation = -1.0}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.max_spheres = -1}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.samples_per_sphere = 4}), std::invalid_argument);
  // 2 + max_spheres * samples_per_sphere overflowed int (UBSan) for 50 million spheres.
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.max_spheres = 50'000'000}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.samples_per_sphere = kMaxRouteSamples + 1}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.switch_fraction = 1.0}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.max_search_work = 0}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.lookahead = NAN}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.keep_slack = -0.1}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.keep_slack = NAN}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.no_path_retry = -1}), std::invalid_argument);
  EXPECT_THROW(RoutePlanner(RoutePlannerParams{.no_path_retry = kMaxNoPathRetry + 1}), std::invalid_argument);
}

// A wall of 117 spheres whose one hole is off the line (fixtures::wall_with_hole): a control
// step's search (a budget of 1e5 here) gives up on it, and the mission plan before the flight
// (plan_with_budget) finds the way through the hole. The steps then keep that route while the
// drone strays from it by up to 0.17 m per axis and the spheres grow and shrink by 5 mm from
// step to step (an uncertainty margin that rises between two estimates): every route starts
// at the drone, ends at the target, passes through the hole and clears the spheres inflated
// by inflation - keep_slack, and each step spends at most its own budget again. (Near the
// hole a step's search finds a route of its own, and past the wall the way is direct.) Without the
// slack (keep_slack 0) a route tangent to a sphere that grew is dropped, and the step has none.
TEST(RoutePlanner, AWallThatDefeatsAStepsSearchIsCrossedOnTheMissionPlansRoute) {
  const Vector3d start(0, 0, 0), target(12, 0, 0);
  const std::vector<Sphere> wall = sidestep::fixtures::wall_with_hole();
  const RoutePlannerParams params{.inflation = 0.4, .max_spheres = 117, .max_search_work = 100'000};
  RoutePlanner step_only(params);
  step_only.plan(start, target, wall, 0.0);
  ASSERT_EQ(step_only.stats().status, RouteStatus::NoPath);
  ASSERT_TRUE(step_only.stats().search_exhausted);

  // The steps' plans along the mission route; returns how many had no route.
  const auto fly = [&](double keep_slack) {
    RoutePlannerParams with_slack = params;
    with_slack.keep_slack = keep_slack;
    RoutePlanner planner(with_slack);
    const Route mission = planner.plan_with_budget(start, target, wall, 0.0, 400'000'000);
    EXPECT_EQ(planner.stats().status, RouteStatus::Planned);
    EXPECT_GE(route_clearance(mission, wall, params.inflation, 0.0), -1e-9);
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> offset(-0.17, 0.17);
    int none = 0, kept = 0;
    for (int k = 1; k <= 40; ++k) {
      std::vector<Sphere> spheres = wall;
      for (Sphere& sphere : spheres) sphere.radius += 0.005 * (k % 2);
      const auto clear = [&](const Vector3d& p) {
        return std::all_of(spheres.begin(), spheres.end(), [&](const Sphere& sphere) {
          return (p - sphere.center).norm() - sphere.radius > params.inflation;
        });
      };
      Vector3d here = mission.points[0];
      for (;;) {  // a point near the mission route, outside the inflated spheres
        const double dx = offset(rng);
        const double dy = offset(rng);
        const double dz = offset(rng);
        here = point_along(mission, mission.length * k / 45.0) + Vector3d(dx, dy, dz);
        if (clear(here)) break;
      }
      const Route& route = planner.plan(here, target, spheres, 0.0);
      EXPECT_LE(planner.stats().search_work, params.max_search_work) << "step " << k;
      if (planner.stats().status == RouteStatus::NoPath) {
        ++none;
        continue;
      }
      if (planner.stats().status == RouteStatus::Kept) ++kept;
      EXPECT_EQ(route.points[0], here);
      EXPECT_EQ(route.points[route.size - 1], target);
      EXPECT_GE(route_clearance(route, spheres, params.inflation - keep_slack, 0.0), -1e-9)
          << "step " << k;
      // Through the hole: where the route crosses the wall's plane.
      for (const Vector3d& crossing : sidestep::fixtures::plane_crossings(route, 6.0)) {
        EXPECT_NEAR(crossing.y(), 2.0, 0.4) << "step " << k;
        EXPECT_NEAR(crossing.z(), 0.4, 0.4) << "step " << k;
      }
    }
    if (keep_slack > 0.0) {
      EXPECT_GE(kept, 15);  // the rest: Planned near the hole, Direct past it
    }
    return none;
  };
  EXPECT_EQ(fly(params.keep_slack), 0);
  EXPECT_GT(fly(0.0), 0);
}

}  // namespace
}  // namespace sidestep
