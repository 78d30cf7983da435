#pragma once
// Guidance (issue 5): a shortest collision-free route from the drone to the target around
// the inflated spheres, and a carrot sampler that turns it into the NMPC's per-stage
// position references. The NMPC's 1 s horizon only sees the obstacle in front of it; the
// route tells it which way round to go and keeps it from stalling in front of a sphere
// centred on the start-target line.
//
// Method, and why:
//  * One sphere: the exact shortest path lies in the plane through start, target and centre
//    (tangent - great-circle arc - tangent). Several spheres have no closed form, and a fine
//    3-D lattice costs O(volume / h^3) with a metrication error of several per cent unless
//    its neighbourhood is large. A visibility graph over sample points on the spheres is exact
//    up to the sampling and its size depends only on the number of spheres, so it is used:
//  1. Nodes: start, target and `samples_per_sphere` points of a Fibonacci lattice on each
//     inflated sphere, lifted by a factor 1 + delta (delta from the lattice spacing, fixed at
//     setup) so chords between neighbouring points clear the sphere. Points inside another
//     sphere are dropped. In a field too large for a quarter of the search's work budget
//     (above ~230 spheres with the defaults), only the spheres nearest the start-target
//     segment carry nodes; every edge is still tested against every sphere.
//  2. Search: A* on the complete graph with lazy edge checks (an edge is tested against all
//     spheres only when its end node is popped; if it is blocked, the node takes its best
//     closed parent with a free edge and is re-queued: Lazy Theta*/LWA*). Heuristic: the
//     straight distance to the target (consistent). A plan tests O(expanded nodes) edges
//     instead of O(V^2).
//  3. Smoothing: string pulling (keep the farthest visible vertex), then each vertex is
//     subdivided and "tightened" (moved along the descent direction of the length, sliding
//     along the sphere it touches, while both of its segments stay free), then string pulling
//     again. Every accepted move keeps every segment outside every inflated sphere (exact
//     segment-sphere distance), so the result is collision-free by construction, and it tends
//     to the taut string of its homotopy: within ~1 % of tangent-arc-tangent on one sphere.
//  * Moving spheres are planned as the ball that covers their sweep over
//    [t, t + lookahead]: centre c(t + lookahead / 2), radius r + inflation +
//    |w| lookahead / 2. Conservative, and exact for static spheres.
//  * A sphere that contains the start or the target (a drone pushed into the margin) is shrunk
//    for planning to just exclude that point, so a route still exists; the NMPC's hard
//    constraint pushes the drone out.
//  * Hysteresis: each plan also repairs the previous route (current start, then the farthest
//    previous waypoint visible from it, or, with none in sight, the route's nearest point;
//    the rest unchanged) and re-tightens it. The new search result replaces it only if
//    shorter by more than `switch_fraction`, or if the old route is blocked, or the target
//    moved. Two mirror-image routes around a centred sphere differ in length by far less than
//    that, so perturbed starts never flip the side. The old route's own segments are tested
//    against the spheres inflated by inflation - keep_slack: the tightening leaves a route
//    tangent to its spheres, and the closed loop's spheres grow and shrink by millimetres
//    with the uncertainty margin of each estimate.
//  * Mission plan: plan_with_budget() plans once with a larger budget, before the flight.
//    Where a step's search runs out (a wall of spheres with one hole), the steps keep that
//    route (the hysteresis) instead of flying at the wall with no route.
//
// Memory: everything is sized in the constructor from max_spheres and samples_per_sphere;
// plan() and reference() allocate nothing and never throw.
// Time: plan() runs at every control step. Its search spends at most max_search_work (setup,
// segment tests, relaxations); the smoothing and the kept route's repair then spend what the
// search left, and at least a quarter of it, so a plan spends at most 1.25 max_search_work
// (and max_search_work whenever the search takes at most three quarters). The smoothing tests a segment that stays
// near its polyline only against the spheres near it (exact: the others cannot touch it), so
// it costs little in a large field; out of work, it stops where it is, with a route that is
// still free (every accepted change is), only less taut.

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <span>
#include <vector>

#include "sidestep/model/sphere.hpp"

namespace sidestep {

/// Upper bounds of RoutePlannerParams::max_spheres and samples_per_sphere.
inline constexpr int kMaxRouteSpheres = 10000;
inline constexpr int kMaxRouteSamples = 1000;
/// Upper bound of RoutePlannerParams::no_path_retry.
inline constexpr int kMaxNoPathRetry = 1000000;

struct RoutePlannerParams {
  /// Added to every radius (m), >= 0. Use at least the NMPC's safety radius r_s plus a buffer,
  /// so the reference stays off the controller's constraint.
  double inflation = 0.8;
  int max_spheres = 64;           ///< spheres a plan takes (the first ones passed), in [0, kMaxRouteSpheres]
  int samples_per_sphere = 48;    ///< graph nodes per sphere, in [12, kMaxRouteSamples] (resolution)
  double lookahead = 1.0;         ///< (s) >= 0; a moving sphere covers its sweep over this time
  double switch_fraction = 0.1;   ///< a new route must be this much shorter to replace the kept one, [0, 1)
  double target_tolerance = 1e-3; ///< (m) > 0; a target that moves more drops the kept route
  /// (m) >= 0, at most `inflation` counts: the kept route stays while it clears the spheres
  /// inflated by inflation - keep_slack, so that a sphere that grows by less (an uncertainty
  /// margin that rises by a millimetre between two estimates) does not drop a route that the
  /// tightening left tangent to it, where a step's search may find no other (a wall of
  /// spheres with a hole). New routes and the smoothing's changes keep the full inflation.
  /// Keep it below the buffer that `inflation` adds to the NMPC's safety radius (the
  /// simulator's: 0.3 m), so that a kept route still stays off the controller's constraint.
  double keep_slack = 0.1;
  int smoothing_sweeps = 40;      ///< tightening sweeps per subdivision round, >= 0
  /// Work one plan may spend, >= 1: a segment tested against b spheres costs b + 1, a node
  /// checked against them at setup b + 1, an expansion's relaxation of V nodes V (1-3 ns a
  /// unit on the 2-core CI machine: the default is ~28 ms at most, over half of a 0.05 s step;
  /// bench_route_planner's enclosed case). The search spends first; a search that runs out
  /// stops without a route (see RouteStatus::NoPath); unbounded, a target enclosed by 64
  /// spheres took 0.6 s every step. The smoothing and the kept route's repair spend what it
  /// left, at least a quarter of this (stats().smoothing_work); out of work, the route is left
  /// less taut (stats().smoothing_cut), or the kept route is not repaired. Before they were
  /// budgeted and tested only the near spheres, a plan past one sphere in a field of 10000
  /// took 0.18 s, nearly all of it smoothing (now 18 ms).
  long long max_search_work = 10'000'000;
  /// Plans after a NoPath that do not search again, in [0, kMaxNoPathRetry]: each tests the
  /// straight segment only (Direct, else NoPath at once, stats().search_skipped). A moved
  /// target, reset() and plan_with_budget() end the wait. A search that finds no route spends
  /// its whole budget, and in a field with none (an enclosed target) it did so at every step:
  /// in scenarios/enclosed-target.yaml a median step of 28.1 ms, 0.26 ms with the wait.
  /// Searching again every 10th plan (2 Hz in a 20 Hz loop) is a global planner's rate over
  /// an MPC.
  /// 0: search at every plan.
  int no_path_retry = 10;
};

enum class RouteStatus {
  Direct,   ///< the straight segment is free
  Planned,  ///< a new route from the graph search
  Kept,     ///< the previous route, repaired and re-tightened (hysteresis)
  /// No route: the target cannot be reached (enclosed), or the search ran out of work before
  /// it found one (stats().search_exhausted) and there is no kept route that is still free,
  /// or a recent NoPath's wait (RoutePlannerParams::no_path_retry). The route is the straight
  /// segment; its reference holds short of the first inflated sphere on it (reference_end()).
  NoPath
};

/// A polyline of fixed capacity: points[0] is the start, points[size - 1] the target.
struct Route {
  static constexpr int kCapacity = 64;
  std::array<Eigen::Vector3d, kCapacity> points{};  ///< waypoints (m), first `size` used
  int size = 0;
  double length = 0.0;  ///< sum of segment lengths (m)

  std::span<const Eigen::Vector3d> waypoints() const {
    return {points.data(), static_cast<std::size_t>(size)};
  }
};

struct RoutePlannerStats {
  RouteStatus status = RouteStatus::NoPath;
  int expansions = 0;       ///< A* nodes closed
  int edge_checks = 0;      ///< segment-vs-all-spheres tests in the search
  double search_length = 0; ///< length of the raw graph path (m), 0 if not searched
  long long search_work = 0;     ///< work the search spent, <= RoutePlannerParams::max_search_work
  bool search_exhausted = false; ///< the search stopped at max_search_work
  long long smoothing_work = 0;  ///< work the smoothing and the kept route's repair spent
  bool smoothing_cut = false;    ///< they stopped at their share (see max_search_work)
  bool search_skipped = false;   ///< NoPath without a search: a recent NoPath's wait (no_path_retry)
};

/// Distance (m) from point c to the segment [a, b].
double segment_point_distance(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                              const Eigen::Vector3d& c);

class RoutePlanner {
 public:
  /// Sizes every workspace; throws std::invalid_argument on a bad parameter.
  explicit RoutePlanner(const RoutePlannerParams& params = {});

  /// Plans from `start` to `target` around `spheres` as seen at time t (s) (see the header for
  /// moving spheres and the hysteresis). Allocation-free; never throws; the search stops at
  /// max_search_work. Non-finite input gives NoPath and the straight segment.
  const Route& plan(const Eigen::Vector3d& start, const Eigen::Vector3d& target,
                    std::span<const Sphere> spheres, double t);

  /// As plan(), with `max_search_work` (>= 1; smaller counts as 1) in place of the
  /// parameter's for this plan only: the plan before the flight (the mission plan), which may
  /// take far longer than a control step. Its route is the one the next plan() keeps while it
  /// is still free (the hysteresis): in a field whose search exceeds a step's budget (a wall
  /// of spheres with a hole), the flight then follows it instead of getting NoPath at every
  /// step. Allocation-free; never throws.
  const Route& plan_with_budget(const Eigen::Vector3d& start, const Eigen::Vector3d& target,
                                std::span<const Sphere> spheres, double t, long long max_search_work);

  /// Forgets the previous route (no hysteresis on the next plan) and a NoPath's wait.
  void reset() {
    has_route_ = false;
    no_path_wait_ = 0;
  }

  const Route& route() const { return route_; }
  const RoutePlannerStats& stats() const { return stats_; }
  const RoutePlannerParams& params() const { return params_; }

  /// Arc length (m) along the route of the point of the route closest to `position`.
  double progress(const Eigen::Vector3d& position) const;

  /// Point of the route at arc length s (m), clamped to [0, length].
  Eigen::Vector3d point_at(double s) const;

  /// Arc length (m) where reference() stops: the route's length, except on NoPath, where the
  /// straight segment runs into the spheres: there it is where the segment first enters one
  /// of them, inflated and swept as the search sees them (0 when the start is inside one and
  /// the segment goes deeper). A route-less drone is then brought to a stop in front of the
  /// spheres, instead of being pulled into their keep-out shells, which a short horizon at
  /// speed cannot always respect.
  double reference_end() const { return reference_end_; }

  /// Carrot sampler: out[k] = point_at(s_k), for the NMPC's stage references k = 0..N
  /// (out.size() = N + 1), with s_0 = min(progress(position), end), end = reference_end(), and
  ///   s_{k+1} = s_k + sample_time * min(speed, sqrt(2 * deceleration * (end - s_k))):
  /// the carrot moves at `speed` and, with deceleration > 0 (m/s^2), slows down on its approach
  /// as a body braking at that rate would, so that a short horizon that cannot see the stop
  /// is not handed a reference it can only overshoot. deceleration = 0: constant speed up to
  /// reference_end() (the target, unless NoPath). Points past it are the point there. Before
  /// any plan, every point is `position`. Allocation-free.
  void reference(const Eigen::Vector3d& position, double speed, double sample_time,
                 std::span<Eigen::Vector3d> out, double deceleration = 0.0) const;

 private:
  struct Ball {
    Eigen::Vector3d center;
    double radius;
  };

  // kUnaffordable: the smoothing's budget cannot pay for the test (the segment counts as
  // blocked).
  static constexpr int kUnaffordable = -2;

  bool segment_free(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const;
  // First ball (lowest index) of balls_[subset[0..count)] (of balls_[0..count) when subset
  // is null) that the segment enters, or -1; each ball's radius less `slack` (>= 0).
  int blocking_ball(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const int* subset, int count,
                    double slack = 0.0) const;
  // The smoothing's segment test: the same answer as blocking_ball over every ball, from the
  // near balls when both ends are in the near box; charged to the plan's work budget
  // (kUnaffordable when it cannot pay).
  int smoothing_blocker(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double slack = 0.0);
  bool smoothing_free(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double slack = 0.0) {
    return smoothing_blocker(a, b, slack) == -1;
  }
  // The sphere inflated and swept over [t, t + lookahead] (a planning ball before the shrink
  // off the start and the target).
  Ball swept_ball(const Sphere& sphere, double t) const;
  // Where the segment [start, target] first enters one of the first max_spheres swept balls,
  // not shrunk off the start and the target (see reference_end()); the segment's length when
  // it enters none.
  double first_entry(const Eigen::Vector3d& start, const Eigen::Vector3d& target,
                     std::span<const Sphere> spheres, double t) const;
  // The slack of the kept route's own segments (RoutePlannerParams::keep_slack).
  double keep_slack() const { return std::min(params_.keep_slack, params_.inflation); }
  // The point of the route nearest `position`: its segment, the arc length there, the point.
  struct RoutePoint {
    int segment = 0;
    double arc_length = 0.0;
    Eigen::Vector3d point = Eigen::Vector3d::Zero();
  };
  RoutePoint nearest_on_route(const Eigen::Vector3d& position) const;
  // plan() with `budget` in place of max_search_work (the search's, and the smoothing's share).
  const Route& plan_within(const Eigen::Vector3d& start, const Eigen::Vector3d& target,
                           std::span<const Sphere> spheres, double t, long long budget);
  bool afford(long long units);
  // The near box (the polyline's bounding box, grown by a quarter of its diagonal) and the
  // balls within 1.5 radii of it, in index order.
  void select_near_balls(const Eigen::Vector3d* buffer, int n);
  bool search(const Eigen::Vector3d& start, const Eigen::Vector3d& target);
  // The kept route's repair when no later waypoint is in sight of the start (the drone pushed
  // off the route, or a sphere's edge now hiding the next waypoint): the start, the nearest
  // point of the route, then the rest of it, into kept_, if all of that is still free. Charged
  // as the smoothing; uses the near balls the repair selected.
  bool rejoin_route(const Eigen::Vector3d& start);
  // Whether the previous route's segments from waypoint `from` on are still free of the balls
  // shrunk by keep_slack (the kept route's repair; charged as the smoothing).
  bool route_free_from(int from);
  // Polyline in `buffer` (n points): string pulling in place, returns the new count.
  int string_pull(Eigen::Vector3d* buffer, int n);
  int subdivide(Eigen::Vector3d* buffer, int n, int capacity);
  void tighten(Eigen::Vector3d* buffer, int n);
  // Shortcut + subdivide + tighten + shortcut; writes the result into `out`.
  void smooth(Eigen::Vector3d* buffer, int n, Route& out);
  void heap_push_or_decrease(int node);
  int heap_pop();
  void heap_sift_up(int index);
  void heap_sift_down(int index);

  RoutePlannerParams params_;
  double lift_ = 1.0;  // sample radius / sphere radius
  int num_balls_ = 0;
  std::vector<Ball> balls_;                     // max_spheres
  // max_spheres: (clearance from the start-target segment, ball), sorted only when the
  // nearest spheres are selected; then its first num_node_balls_ carry the graph's nodes,
  // else balls 0..num_node_balls_ - 1 do (see search()).
  std::vector<std::pair<double, int>> ball_order_;
  int num_node_balls_ = 0;
  std::vector<int> near_balls_;                 // max_spheres: the smoothing's near balls
  int num_near_ = 0;
  long long budget_ = 0;                        // this plan's max_search_work
  long long smoothing_budget_ = 0;              // work the smoothing and the repair may spend
  Eigen::Vector3d near_lo_{Eigen::Vector3d::Zero()};  // the near box; empty (lo > hi) when unset
  Eigen::Vector3d near_hi_{-Eigen::Vector3d::Ones()};
  std::vector<Eigen::Vector3d> unit_samples_;   // samples_per_sphere
  // Graph workspace, V = 2 + max_spheres * samples_per_sphere (0 start, 1 target).
  std::vector<Eigen::Vector3d> node_position_;  // V
  std::vector<double> cost_;                    // V, g (m)
  std::vector<double> heuristic_;               // V, h (m)
  std::vector<int> parent_;                     // V
  std::vector<char> state_;                     // V: 0 open/unseen, 1 closed, 2 invalid
  std::vector<char> verified_;                  // V: edge parent->node known free
  std::vector<int> heap_;                       // V
  std::vector<int> heap_index_;                 // V, -1 when not in the heap
  std::vector<int> closed_list_;                // V
  std::vector<std::pair<double, int>> repair_;  // V
  int num_nodes_ = 0;
  int heap_size_ = 0;
  int num_closed_ = 0;
  std::vector<Eigen::Vector3d> path_buffer_;    // V + capacity, polyline scratch
  std::array<double, Route::kCapacity> step_{}; // tightening step per vertex (m)

  Route route_;
  Route candidate_;
  Route kept_;
  bool has_route_ = false;
  double reference_end_ = 0.0;  // see reference_end()
  int no_path_wait_ = 0;        // plans left that do not search (no_path_retry)
  Eigen::Vector3d last_target_{Eigen::Vector3d::Zero()};
  RoutePlannerStats stats_;
};

}  // namespace sidestep
