#include "sidestep/guidance/route_planner.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

#include "sidestep/model/checks.hpp"

namespace sidestep {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();
constexpr char kOpen = 0;
constexpr char kClosed = 1;
constexpr char kInvalid = 2;
// A sphere that contains the start or the target shrinks to this fraction of its distance.
constexpr double kShrink = 1.0 - 1e-6;
// Points closer than this (m) are one point: a rejoined route does not repeat one.
constexpr double kSamePoint = 1e-9;

}  // namespace

double segment_point_distance(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                              const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a;
  const double length_sq = ab.squaredNorm();
  double s = 0.0;
  if (length_sq > 0.0) s = std::clamp((c - a).dot(ab) / length_sq, 0.0, 1.0);
  return (a + s * ab - c).norm();
}

RoutePlanner::RoutePlanner(const RoutePlannerParams& params) : params_(params) {
  if (!finite_nonnegative(params.inflation))
    throw std::invalid_argument("RoutePlanner: inflation must be finite and >= 0");
  if (!finite_nonnegative(params.keep_slack))
    throw std::invalid_argument("RoutePlanner: keep_slack must be finite and >= 0");
  // The upper bounds keep 2 + max_spheres * samples_per_sphere (the graph's nodes) and the
  // samples' O(samples^2) setup within int and within reason.
  if (params.max_spheres < 0 || params.max_spheres > kMaxRouteSpheres)
    throw std::invalid_argument("RoutePlanner: max_spheres must be in [0, " + std::to_string(kMaxRouteSpheres) + "]");
  if (params.samples_per_sphere < 12 || params.samples_per_sphere > kMaxRouteSamples)
    throw std::invalid_argument("RoutePlanner: samples_per_sphere must be in [12, " +
                                std::to_string(kMaxRouteSamples) + "]");
  if (!finite_nonnegative(params.lookahead))
    throw std::invalid_argument("RoutePlanner: lookahead must be finite and >= 0");
  if (!(params.switch_fraction >= 0.0 && params.switch_fraction < 1.0))
    throw std::invalid_argument("RoutePlanner: switch_fraction must be in [0, 1)");
  if (!finite_positive(params.target_tolerance))
    throw std::invalid_argument("RoutePlanner: target_tolerance must be finite and > 0");
  if (params.smoothing_sweeps < 0)
    throw std::invalid_argument("RoutePlanner: smoothing_sweeps must be >= 0");
  if (params.max_search_work < 1)
    throw std::invalid_argument("RoutePlanner: max_search_work must be >= 1");
  if (params.no_path_retry < 0 || params.no_path_retry > kMaxNoPathRetry)
    throw std::invalid_argument("RoutePlanner: no_path_retry must be in [0, " + std::to_string(kMaxNoPathRetry) + "]");

  // Fibonacci lattice on the unit sphere.
  const int samples = params.samples_per_sphere;
  unit_samples_.resize(static_cast<std::size_t>(samples));
  const double golden_angle = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int k = 0; k < samples; ++k) {
    const double z = 1.0 - (2.0 * k + 1.0) / samples;
    const double rho = std::sqrt(std::max(0.0, 1.0 - z * z));
    const double phi = golden_angle * k;
    unit_samples_[k] = Eigen::Vector3d(rho * std::cos(phi), rho * std::sin(phi), z);
  }
  // Largest nearest-neighbour angle theta; lifting the samples by 1 / cos(theta) lets chords
  // of angle up to 2 theta (the lattice's neighbours, not only the nearest) clear the sphere.
  double worst_cos = 1.0;
  for (int i = 0; i < samples; ++i) {
    double best_cos = -1.0;
    for (int j = 0; j < samples; ++j)
      if (j != i) best_cos = std::max(best_cos, unit_samples_[i].dot(unit_samples_[j]));
    worst_cos = std::min(worst_cos, best_cos);
  }
  lift_ = 1.0 / std::max(worst_cos, 0.5);

  const auto nodes = static_cast<std::size_t>(2 + params.max_spheres * samples);
  balls_.resize(static_cast<std::size_t>(params.max_spheres));
  ball_order_.resize(static_cast<std::size_t>(params.max_spheres));
  near_balls_.resize(static_cast<std::size_t>(params.max_spheres));
  node_position_.resize(nodes);
  cost_.resize(nodes);
  heuristic_.resize(nodes);
  parent_.resize(nodes);
  state_.resize(nodes);
  verified_.resize(nodes);
  heap_.resize(nodes);
  heap_index_.resize(nodes);
  closed_list_.resize(nodes);
  repair_.resize(nodes);
  path_buffer_.resize(nodes + 2 * Route::kCapacity);
}

bool RoutePlanner::segment_free(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const {
  return blocking_ball(a, b, nullptr, num_balls_) < 0;
}

int RoutePlanner::blocking_ball(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const int* subset,
                                int count, double slack) const {
  const Eigen::Vector3d ab = b - a;
  const double length_sq = ab.squaredNorm();
  for (int i = 0; i < count; ++i) {
    const int j = subset != nullptr ? subset[i] : i;
    const Ball& ball = balls_[j];
    const Eigen::Vector3d ac = ball.center - a;
    double s = 0.0;
    if (length_sq > 0.0) s = std::clamp(ac.dot(ab) / length_sq, 0.0, 1.0);
    const double radius = ball.radius - slack;
    if (radius > 0.0 && (s * ab - ac).squaredNorm() < radius * radius) return j;
  }
  return -1;
}

bool RoutePlanner::afford(long long units) {
  if (stats_.smoothing_work + units > smoothing_budget_) {
    stats_.smoothing_cut = true;
    return false;
  }
  stats_.smoothing_work += units;
  return true;
}

void RoutePlanner::select_near_balls(const Eigen::Vector3d* buffer, int n) {
  num_near_ = 0;
  near_lo_ = Eigen::Vector3d::Zero();
  near_hi_ = -Eigen::Vector3d::Ones();  // empty: every test takes every ball
  if (n < 1 || !afford(static_cast<long long>(num_balls_) + n)) return;
  Eigen::Vector3d lo = buffer[0], hi = buffer[0];
  for (int i = 1; i < n; ++i) {
    lo = lo.cwiseMin(buffer[i]);
    hi = hi.cwiseMax(buffer[i]);
  }
  // The margin leaves room for the tightening's moves; a segment that leaves the box is
  // tested against every ball.
  const Eigen::Vector3d margin = Eigen::Vector3d::Constant(0.25 * (hi - lo).norm());
  near_lo_ = lo - margin;
  near_hi_ = hi + margin;
  // Within 1.5 radii: subdivide() asks which balls come that close to a segment.
  for (int j = 0; j < num_balls_; ++j) {
    const Ball& ball = balls_[j];
    const Eigen::Vector3d outside = (near_lo_ - ball.center).cwiseMax(ball.center - near_hi_).cwiseMax(0.0);
    if (outside.squaredNorm() < 2.25 * ball.radius * ball.radius) near_balls_[num_near_++] = j;
  }
}

int RoutePlanner::smoothing_blocker(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double slack) {
  // A segment whose ends are in the (convex) box lies in it, and only a ball within its
  // radius of the box can meet it: the near balls give the same first blocker as all of them.
  const bool inside = (a.array() >= near_lo_.array()).all() && (a.array() <= near_hi_.array()).all() &&
                      (b.array() >= near_lo_.array()).all() && (b.array() <= near_hi_.array()).all();
  const int count = inside ? num_near_ : num_balls_;
  if (!afford(count + 1LL)) return kUnaffordable;
  return blocking_ball(a, b, inside ? near_balls_.data() : nullptr, count, slack);
}

// ---- indexed binary min-heap on cost_ + heuristic_ ----

void RoutePlanner::heap_sift_up(int index) {
  const int node = heap_[index];
  const double key = cost_[node] + heuristic_[node];
  while (index > 0) {
    const int up = (index - 1) / 2;
    const int other = heap_[up];
    if (cost_[other] + heuristic_[other] <= key) break;
    heap_[index] = other;
    heap_index_[other] = index;
    index = up;
  }
  heap_[index] = node;
  heap_index_[node] = index;
}

void RoutePlanner::heap_sift_down(int index) {
  const int node = heap_[index];
  const double key = cost_[node] + heuristic_[node];
  while (true) {
    int child = 2 * index + 1;
    if (child >= heap_size_) break;
    const auto child_key = [&](int c) { return cost_[heap_[c]] + heuristic_[heap_[c]]; };
    if (child + 1 < heap_size_ && child_key(child + 1) < child_key(child)) ++child;
    if (child_key(child) >= key) break;
    heap_[index] = heap_[child];
    heap_index_[heap_[index]] = index;
    index = child;
  }
  heap_[index] = node;
  heap_index_[node] = index;
}

void RoutePlanner::heap_push_or_decrease(int node) {
  if (heap_index_[node] < 0) {
    heap_[heap_size_] = node;
    heap_index_[node] = heap_size_;
    ++heap_size_;
  }
  heap_sift_up(heap_index_[node]);
}

int RoutePlanner::heap_pop() {
  const int top = heap_[0];
  heap_index_[top] = -1;
  --heap_size_;
  if (heap_size_ > 0) {
    heap_[0] = heap_[heap_size_];
    heap_index_[heap_[0]] = 0;
    heap_sift_down(0);
  }
  return top;
}

// ---- lazy A* on the visibility graph ----

bool RoutePlanner::search(const Eigen::Vector3d& start, const Eigen::Vector3d& target) {
  const int samples = params_.samples_per_sphere;
  // The work budget (this plan's, budget_): false, and nothing charged, when
  // `units` more would exceed it, so that search_work never reads above the budget.
  const long long segment_cost = num_balls_ + 1;
  const auto spend = [&](long long units) {
    if (units > budget_ - stats_.search_work) {
      stats_.search_exhausted = true;
      return false;
    }
    stats_.search_work += units;
    return true;
  };
  // Which balls carry nodes: all of them, in order, when checking every node against every
  // ball fits in a quarter of the budget; else the ones nearest the start-target segment, as
  // many as fit. Far spheres seldom shape the route, and the edges still test them all (so
  // a field of 1000 spheres still gets a route: setting up all 48002 nodes would spend 4.8
  // times the default budget).
  const long long setup_share = budget_ / 4;
  num_node_balls_ = num_balls_;
  if ((2 + static_cast<long long>(num_balls_) * samples) * segment_cost > setup_share) {
    const long long fit = (setup_share / segment_cost - 2) / samples;
    num_node_balls_ = static_cast<int>(std::clamp<long long>(fit, 1, num_balls_));
  }
  const bool nearest_only = num_node_balls_ < num_balls_;
  if (nearest_only) {
    if (!spend(2LL * num_balls_)) return false;
    for (int j = 0; j < num_balls_; ++j)
      ball_order_[j] = {segment_point_distance(start, target, balls_[j].center) - balls_[j].radius, j};
    std::partial_sort(ball_order_.begin(), ball_order_.begin() + num_node_balls_, ball_order_.begin() + num_balls_);
  }
  num_nodes_ = 2 + num_node_balls_ * samples;
  if (!spend(static_cast<long long>(num_nodes_) * segment_cost)) return false;
  node_position_[0] = start;
  node_position_[1] = target;
  for (int i = 0; i < num_node_balls_; ++i) {
    const Ball& ball = balls_[nearest_only ? ball_order_[i].second : i];
    for (int k = 0; k < samples; ++k)
      node_position_[2 + i * samples + k] = ball.center + (lift_ * ball.radius) * unit_samples_[k];
  }
  for (int v = 0; v < num_nodes_; ++v) {
    cost_[v] = kInfinity;
    parent_[v] = -1;
    verified_[v] = 0;
    heap_index_[v] = -1;
    heuristic_[v] = (node_position_[v] - target).norm();
    state_[v] = kOpen;
    if (v >= 2) {
      for (int j = 0; j < num_balls_; ++j) {
        if ((node_position_[v] - balls_[j].center).squaredNorm() <
            balls_[j].radius * balls_[j].radius) {
          state_[v] = kInvalid;
          break;
        }
      }
    }
  }
  heap_size_ = 0;
  num_closed_ = 0;
  cost_[0] = 0.0;
  verified_[0] = 1;
  heap_push_or_decrease(0);

  while (heap_size_ > 0) {
    const int v = heap_pop();
    if (!verified_[v]) {
      ++stats_.edge_checks;
      if (!spend(segment_cost)) return false;
      if (segment_free(node_position_[parent_[v]], node_position_[v])) {
        verified_[v] = 1;
      } else {
        // Best closed parent with a free edge, cheapest first.
        if (!spend(num_closed_)) return false;
        int candidates = 0;
        for (int i = 0; i < num_closed_; ++i) {
          const int c = closed_list_[i];
          repair_[candidates++] = {cost_[c] + (node_position_[c] - node_position_[v]).norm(), c};
        }
        auto* first = repair_.data();
        auto* last = first + candidates;
        std::make_heap(first, last, std::greater<>{});
        int best = -1;
        while (last != first) {
          std::pop_heap(first, last, std::greater<>{});
          --last;
          ++stats_.edge_checks;
          if (!spend(segment_cost)) return false;
          if (segment_free(node_position_[last->second], node_position_[v])) {
            best = last->second;
            cost_[v] = last->first;
            break;
          }
        }
        parent_[v] = best;
        if (best < 0) {
          cost_[v] = kInfinity;  // unreachable for now; a later expansion may relax it
          continue;
        }
        verified_[v] = 1;
        heap_push_or_decrease(v);
        continue;
      }
    }
    state_[v] = kClosed;
    closed_list_[num_closed_++] = v;
    ++stats_.expansions;
    if (v == 1) return true;
    if (!spend(num_nodes_)) return false;
    const Eigen::Vector3d& p = node_position_[v];
    for (int w = 1; w < num_nodes_; ++w) {
      if (state_[w] != kOpen) continue;
      const double candidate = cost_[v] + (node_position_[w] - p).norm();
      if (candidate < cost_[w]) {
        cost_[w] = candidate;
        parent_[w] = v;
        verified_[w] = 0;
        heap_push_or_decrease(w);
      }
    }
  }
  return false;
}

// ---- smoothing ----

int RoutePlanner::string_pull(Eigen::Vector3d* buffer, int n) {
  if (n <= 2) return n;
  int out = 1;
  int i = 0;
  while (i < n - 1) {
    int j = n - 1;
    // Out of work, every test fails and the next point is kept (its segment is free).
    while (j > i + 1 && !smoothing_free(buffer[i], buffer[j])) --j;
    buffer[out++] = buffer[j];  // out <= j, so this never overwrites an unread point
    i = j;
  }
  return out;
}

int RoutePlanner::subdivide(Eigen::Vector3d* buffer, int n, int capacity) {
  // Split a segment in two while it runs within half a radius of a ball and is longer than
  // kSplitRatio radii: a taut polyline with chords of angle theta round an arc is long by
  // ~theta^2 / 12 of the arc, 1 % at theta = 0.35. Length-based, so replanning a kept route
  // does not grow it.
  constexpr double kSplitRatio = 0.35;
  for (int round = 0; round < 4; ++round) {
    bool split_any = false;
    for (int i = 0; i + 1 < n && n < capacity; ++i) {
      const double length = (buffer[i + 1] - buffer[i]).norm();
      // The points are the polyline's and their midpoints, all in the near box.
      if (!afford(num_near_ + 1LL)) return n;
      bool split = false;
      for (int m = 0; m < num_near_ && !split; ++m) {
        const Ball& ball = balls_[near_balls_[m]];
        split = length > kSplitRatio * ball.radius &&
                segment_point_distance(buffer[i], buffer[i + 1], ball.center) < 1.5 * ball.radius;
      }
      if (!split) continue;
      for (int k = n; k > i + 1; --k) buffer[k] = buffer[k - 1];
      buffer[i + 1] = 0.5 * (buffer[i] + buffer[i + 2]);
      ++n;
      ++i;  // the two halves are looked at in the next round
      split_any = true;
    }
    if (!split_any) break;
  }
  return n;
}

void RoutePlanner::tighten(Eigen::Vector3d* buffer, int n) {
  for (int i = 1; i + 1 < n; ++i)
    step_[i] = 0.25 * std::min((buffer[i] - buffer[i - 1]).norm(), (buffer[i + 1] - buffer[i]).norm());
  const auto free_pair = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                             const Eigen::Vector3d& y) { return smoothing_free(a, y) && smoothing_free(y, b); };
  for (int sweep = 0; sweep < params_.smoothing_sweeps && !stats_.smoothing_cut; ++sweep) {
    double gained = 0.0;
    double total = 0.0;
    for (int i = 1; i + 1 < n; ++i) {
      const Eigen::Vector3d& a = buffer[i - 1];
      const Eigen::Vector3d& b = buffer[i + 1];
      const Eigen::Vector3d x = buffer[i];
      const double to_a = (a - x).norm();
      const double to_b = (b - x).norm();
      const double current = to_a + to_b;
      total += current;
      if (to_a < 1e-12 || to_b < 1e-12) continue;
      Eigen::Vector3d descent = (a - x) / to_a + (b - x) / to_b;  // minus the length gradient
      const double slope = descent.norm();
      if (slope < 1e-9) continue;  // already straight
      descent /= slope;
      bool moved = false;
      for (int attempt = 0; attempt < 2 && !moved; ++attempt) {
        const double step = step_[i];
        Eigen::Vector3d y = x + step * descent;
        const int first = smoothing_blocker(a, y);
        const int second = smoothing_blocker(y, b);
        if (first == kUnaffordable || second == kUnaffordable) break;  // out of work: x stays
        const int blocker = std::max(first, second);
        if (blocker >= 0) {
          // Restore: scale y away from the ball in the way by the least factor (bisection)
          // that frees both segments; this keeps the tangential part of the step.
          const Eigen::Vector3d c = balls_[blocker].center;
          double lo = 1.0;
          double hi = 1.0;
          bool found = false;
          for (int grow = 0; grow < 6 && !found; ++grow) {
            hi *= 1.0 + (grow == 0 ? 0.05 : 1.0);
            found = free_pair(a, b, c + hi * (y - c));
          }
          if (found) {
            for (int bisection = 0; bisection < 12; ++bisection) {
              const double mid = 0.5 * (lo + hi);
              if (free_pair(a, b, c + mid * (y - c))) hi = mid; else lo = mid;
            }
            y = c + hi * (y - c);
          } else {
            y = x;  // give up this step
          }
        }
        const double length = (a - y).norm() + (b - y).norm();
        if (length < current - 1e-12 && (blocker < 0 || free_pair(a, b, y))) {
          buffer[i] = y;
          gained += current - length;
          moved = true;
        } else {
          step_[i] *= 0.5;
        }
      }
      if (moved) step_[i] = std::min(1.5 * step_[i], 0.5 * std::min(to_a, to_b));
    }
    if (gained <= 1e-7 * total) break;  // converged
  }
}

void RoutePlanner::smooth(Eigen::Vector3d* buffer, int n, Route& out) {
  select_near_balls(buffer, n);
  n = string_pull(buffer, n);
  if (n > Route::kCapacity) n = Route::kCapacity;  // cannot happen for sane fields; see plan()
  n = subdivide(buffer, n, Route::kCapacity);
  tighten(buffer, n);
  n = string_pull(buffer, n);
  out.size = n;
  out.length = 0.0;
  for (int i = 0; i < n; ++i) {
    out.points[i] = buffer[i];
    if (i > 0) out.length += (buffer[i] - buffer[i - 1]).norm();
  }
}

// ---- plan ----

bool RoutePlanner::route_free_from(int from) {
  for (int j = from; j + 1 < route_.size; ++j)
    if (!smoothing_free(route_.points[j], route_.points[j + 1], keep_slack())) return false;
  return true;
}

bool RoutePlanner::rejoin_route(const Eigen::Vector3d& start) {
  const RoutePoint nearest = nearest_on_route(start);
  const int segment = nearest.segment;
  const Eigen::Vector3d& rejoin = nearest.point;
  const Eigen::Vector3d& next = route_.points[segment + 1];
  // start, rejoin, then points segment + 1..size - 1.
  if (route_.size - segment + 1 > Route::kCapacity) return false;
  // [rejoin, next] is part of the route's own segment.
  if (!smoothing_free(start, rejoin) || !smoothing_free(rejoin, next, keep_slack()) ||
      !route_free_from(segment + 1))
    return false;
  kept_.size = 0;
  kept_.points[kept_.size++] = start;
  // Not where it would repeat a point (the start on the route, or nearest at a waypoint).
  if ((rejoin - start).norm() > kSamePoint && (rejoin - next).norm() > kSamePoint)
    kept_.points[kept_.size++] = rejoin;
  for (int j = segment + 1; j < route_.size; ++j) kept_.points[kept_.size++] = route_.points[j];
  return true;
}

const Route& RoutePlanner::plan_with_budget(const Eigen::Vector3d& start,
                                            const Eigen::Vector3d& target,
                                            std::span<const Sphere> spheres, double t,
                                            long long max_search_work) {
  no_path_wait_ = 0;  // it always searches
  return plan_within(start, target, spheres, t, std::max(1LL, max_search_work));
}

const Route& RoutePlanner::plan(const Eigen::Vector3d& start, const Eigen::Vector3d& target,
                                std::span<const Sphere> spheres, double t) {
  return plan_within(start, target, spheres, t, params_.max_search_work);
}

const Route& RoutePlanner::plan_within(const Eigen::Vector3d& start, const Eigen::Vector3d& target,
                                       std::span<const Sphere> spheres, double t, long long budget) {
  stats_ = RoutePlannerStats{};
  budget_ = budget;
  const auto straight = [&](RouteStatus status) {
    route_.size = 2;
    route_.points[0] = start;
    route_.points[1] = target;
    route_.length = (target - start).norm();
    reference_end_ = route_.length;
    stats_.status = status;
  };
  // No route: the straight segment, whose reference holds short of the spheres on it.
  const auto no_path = [&] {
    straight(RouteStatus::NoPath);
    reference_end_ = first_entry(start, target, spheres, t);
    has_route_ = false;
  };
  if (!start.allFinite() || !target.allFinite() || !std::isfinite(t)) {
    straight(RouteStatus::NoPath);
    has_route_ = false;
    return route_;
  }

  // Planning balls: the sweep over [t, t + lookahead], shrunk off the start and the target.
  num_balls_ = 0;
  const int count = std::min<int>(static_cast<int>(spheres.size()), params_.max_spheres);
  for (int j = 0; j < count; ++j) {
    Ball ball = swept_ball(spheres[j], t);
    if (!ball.center.allFinite() || !std::isfinite(ball.radius)) continue;
    const double nearest = std::min((start - ball.center).norm(), (target - ball.center).norm());
    ball.radius = std::min(ball.radius, kShrink * nearest);
    if (ball.radius <= 1e-9) continue;
    balls_[num_balls_++] = ball;
  }

  if ((target - last_target_).norm() > params_.target_tolerance) {
    has_route_ = false;
    no_path_wait_ = 0;
  }
  last_target_ = target;

  if (segment_free(start, target)) {
    straight(RouteStatus::Direct);
    has_route_ = true;
    no_path_wait_ = 0;
    return route_;
  }
  if (no_path_wait_ > 0) {  // a recent search found no route: not again yet
    --no_path_wait_;
    stats_.search_skipped = true;
    no_path();
    return route_;
  }

  // New route from the graph.
  bool found = search(start, target);
  // The smoothing and the repair spend what the search left, and at least a quarter of the
  // budget (the kept route is repaired when the search ran out): a plan spends at most
  // 1.25 max_search_work.
  smoothing_budget_ = std::max(budget_ - stats_.search_work, budget_ / 4);

  // The previous route, repaired: the current start, then the farthest previous waypoint it
  // sees (or, seeing none, the route's nearest point: rejoin_route); every later segment must
  // still be free of the spheres inflated by inflation - keep_slack. Its tests are charged
  // like the smoothing's (out of work, it is not kept), and come before the new route's
  // smoothing, so that what that smoothing spends does not decide whether the kept route
  // survives (the hysteresis).
  bool kept = false;
  if (has_route_ && route_.size >= 2) {
    path_buffer_[0] = start;
    for (int j = 0; j < route_.size; ++j) path_buffer_[1 + j] = route_.points[j];
    select_near_balls(path_buffer_.data(), route_.size + 1);
    int from = -1;
    for (int j = route_.size - 1; j >= 1 && from < 0; --j)
      if (smoothing_free(start, route_.points[j])) from = j;
    if (from >= 1) {
      if (route_free_from(from)) {  // at most route_.size points: start, then points from..size - 1
        kept_.size = 0;
        kept_.points[kept_.size++] = start;
        for (int j = from; j < route_.size; ++j) kept_.points[kept_.size++] = route_.points[j];
        kept = true;
      }
    } else {
      kept = rejoin_route(start);
    }
  }

  if (found) {
    int n = 0;
    for (int v = 1; v >= 0; v = parent_[v]) ++n;
    int i = n;
    for (int v = 1; v >= 0; v = parent_[v]) path_buffer_[--i] = node_position_[v];
    stats_.search_length = cost_[1];
    smooth(path_buffer_.data(), n, candidate_);
    found = candidate_.size <= Route::kCapacity && candidate_.points[candidate_.size - 1] == target;
  }
  if (kept) {  // re-tightened with what is left (out of work, as repaired: every segment is free)
    const int n = kept_.size;
    std::copy(kept_.points.begin(), kept_.points.begin() + n, path_buffer_.begin());
    smooth(path_buffer_.data(), n, kept_);
  }

  if (kept && (!found || candidate_.length >= (1.0 - params_.switch_fraction) * kept_.length)) {
    route_ = kept_;
    stats_.status = RouteStatus::Kept;
  } else if (found) {
    route_ = candidate_;
    stats_.status = RouteStatus::Planned;
  } else {
    no_path();
    no_path_wait_ = params_.no_path_retry;
    return route_;
  }
  has_route_ = true;
  reference_end_ = route_.length;
  return route_;
}

RoutePlanner::Ball RoutePlanner::swept_ball(const Sphere& sphere, double t) const {
  const double half = 0.5 * params_.lookahead;
  return Ball{sphere.center_at(t + half), sphere.radius + params_.inflation + sphere.velocity.norm() * half};
}

double RoutePlanner::first_entry(const Eigen::Vector3d& start, const Eigen::Vector3d& target,
                                 std::span<const Sphere> spheres, double t) const {
  const Eigen::Vector3d ab = target - start;
  const double length = ab.norm();
  if (!(length > 0.0)) return 0.0;
  const Eigen::Vector3d d = ab / length;
  const int count = std::min<int>(static_cast<int>(spheres.size()), params_.max_spheres);
  double entry = length;
  for (int j = 0; j < count; ++j) {
    const Ball ball = swept_ball(spheres[j], t);
    if (!ball.center.allFinite() || !std::isfinite(ball.radius)) continue;
    // |start + s d - center|^2 = radius^2: s^2 + 2 b s + c = 0.
    const Eigen::Vector3d offset = start - ball.center;
    const double b = d.dot(offset);
    const double c = offset.squaredNorm() - ball.radius * ball.radius;
    if (c <= 0.0) {  // the start is inside: held where it is if the segment goes deeper
      if (b < 0.0) return 0.0;
      continue;
    }
    const double discriminant = b * b - c;
    if (b >= 0.0 || discriminant < 0.0) continue;  // moving away, or missing it
    entry = std::min(entry, -b - std::sqrt(discriminant));
  }
  return entry;
}

// ---- carrot ----

RoutePlanner::RoutePoint RoutePlanner::nearest_on_route(const Eigen::Vector3d& position) const {
  RoutePoint best;
  if (route_.size > 0) best.point = route_.points[0];
  double best_distance = kInfinity;
  double s = 0.0;
  for (int i = 0; i + 1 < route_.size; ++i) {
    const Eigen::Vector3d ab = route_.points[i + 1] - route_.points[i];
    const double length = ab.norm();
    double along = 0.0;
    if (length > 0.0) along = std::clamp((position - route_.points[i]).dot(ab) / length, 0.0, length);
    const Eigen::Vector3d point = route_.points[i] + (length > 0.0 ? along / length : 0.0) * ab;
    const double distance = (point - position).squaredNorm();
    if (distance < best_distance) {
      best_distance = distance;
      best = RoutePoint{i, s + along, point};
    }
    s += length;
  }
  return best;
}

double RoutePlanner::progress(const Eigen::Vector3d& position) const {
  return nearest_on_route(position).arc_length;
}

Eigen::Vector3d RoutePlanner::point_at(double s) const {
  if (route_.size == 0) return Eigen::Vector3d::Zero();
  if (s <= 0.0) return route_.points[0];
  for (int i = 0; i + 1 < route_.size; ++i) {
    const Eigen::Vector3d ab = route_.points[i + 1] - route_.points[i];
    const double length = ab.norm();
    if (s <= length) return route_.points[i] + (length > 0.0 ? s / length : 0.0) * ab;
    s -= length;
  }
  return route_.points[route_.size - 1];
}

void RoutePlanner::reference(const Eigen::Vector3d& position, double speed, double sample_time,
                             std::span<Eigen::Vector3d> out, double deceleration) const {
  if (route_.size == 0) {
    std::fill(out.begin(), out.end(), position);
    return;
  }
  const double end = reference_end_;
  double s = std::min(progress(position), end);
  for (std::size_t k = 0; k < out.size(); ++k) {
    out[k] = point_at(s);
    double v = speed;
    if (deceleration > 0.0) v = std::min(v, std::sqrt(2.0 * deceleration * std::max(end - s, 0.0)));
    s = std::min(s + v * sample_time, end);
  }
}

}  // namespace sidestep
