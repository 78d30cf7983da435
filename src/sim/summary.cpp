#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <vector>

#include "sidestep/guidance/route_planner.hpp"
#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/sim/closed_loop.hpp"

namespace sidestep {
namespace {

// Nearest-rank percentile of an unsorted sample (q in [0, 1]).
double percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double rank = std::ceil(q * static_cast<double>(values.size()));
  const std::size_t index = static_cast<std::size_t>(std::max(1.0, rank)) - 1;
  return values[std::min(index, values.size() - 1)];
}

double median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const std::size_t n = values.size();
  return n % 2 == 1 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

bool outside_bounds(const Eigen::Vector3d& u, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  return (u.array() < lo.array()).any() || (u.array() > hi.array()).any();
}

}  // namespace

RunSummary summarize(const Scenario& s, const RunLog& log) {
  RunSummary out;
  out.scenario = s.name;
  out.steps = static_cast<int>(log.steps.size());
  out.straight_line_distance = (s.target_position - s.start_position).norm();
  for (const ScenarioIssue& warning : scenario_warnings(s)) {
    out.warnings.push_back(warning.key_path + ": " + warning.message);
  }
  out.scenario_warnings = out.warnings.size();
  bool no_route = false;
  {
    RoutePlannerParams params;
    params.inflation = s.safety_margin;
    params.max_spheres = static_cast<int>(s.obstacles.size());
    params.lookahead = 0.0;  // the spheres as they stand at t = 0
    // Once per run, not in a control step (~0.3 s for a dense field of 150 spheres that a
    // step's search gives up on), as the flight's mission plan.
    params.max_search_work = mission_search_work(s);
    RoutePlanner planner(params);
    const Route& route = planner.plan(s.start_position, s.target_position, s.obstacles, 0.0);
    // NoPath's route is the straight segment through the spheres: no length to report.
    if (planner.stats().status != RouteStatus::NoPath) out.shortest_path_length = route.length;
    no_route = planner.stats().status == RouteStatus::NoPath;
  }
  if (log.steps.empty()) return out;
  // A run whose numbers stopped being numbers says so: the figures below then mean little.
  const auto first_not_finite = [&log](auto&& finite) -> const StepRecord* {
    for (const StepRecord& row : log.steps) {
      if (!finite(row)) return &row;
    }
    return nullptr;
  };
  const auto diverged = [&out, &log](const char* what, const StepRecord& row) {
    char text[256];
    std::snprintf(text, sizeof(text),
                  "%s is not finite from t = %g s (step k = %zu of %zu) on: the run diverged (dt too "
                  "large for the model, or extreme values), and the figures from it mean little",
                  what, row.t, static_cast<std::size_t>(&row - log.steps.data()), log.steps.size());
    out.warnings.push_back(text);
  };
  if (const StepRecord* row = first_not_finite([](const StepRecord& r) {
        return r.position.allFinite() && r.velocity.allFinite() && r.attitude.allFinite();
      })) {
    diverged("state: the true state", *row);
  }
  if (const StepRecord* row = first_not_finite([](const StepRecord& r) {
        return !r.has_estimate || (r.est_position.allFinite() && r.est_velocity.allFinite() &&
                                   r.est_position_std.allFinite());
      })) {
    diverged("estimator: the filter's estimate", *row);
  } else if (const StepRecord* row = first_not_finite([](const StepRecord& r) {
               return !r.has_estimate || std::isfinite(r.nees);
             })) {
    // A finite estimate whose NEES overflows: the filter's state or covariance has run away
    // (the attitude of an unstable Euler prediction, which no position fix observes).
    diverged("estimator: the filter's NEES", *row);
  }

  std::size_t reach_index = log.steps.size() - 1;
  for (std::size_t k = 0; k < log.steps.size(); ++k) {
    if ((log.steps[k].position - s.target_position).norm() <= s.target_tolerance) {
      out.time_to_target = log.steps[k].t;
      reach_index = k;
      break;
    }
  }
  out.final_position_error = (log.steps.back().position - s.target_position).norm();
  out.reached = out.time_to_target.has_value() && out.final_position_error <= s.target_tolerance;
  if (no_route && !out.reached) {  // why the target was not reached
    char text[320];
    std::snprintf(text, sizeof(text),
                  "guidance: no route reaches the target around the spheres as they stand at t = 0 "
                  "(inflated by the safety margin, searched with %lld work units): the target is "
                  "enclosed, or the field needs a larger guidance.max_search_work",
                  mission_search_work(s));
    out.warnings.push_back(text);
  }

  for (std::size_t k = 0; k < reach_index; ++k) {
    out.path_length += (log.steps[k + 1].position - log.steps[k].position).norm();
  }

  const int n_obstacles = static_cast<int>(s.obstacles.size());
  if (n_obstacles > 0) {
    double min_clearance = INFINITY;
    for (std::size_t k = 0; k < log.steps.size(); ++k) {
      for (int j = 0; j < n_obstacles; ++j) {
        const Eigen::Vector3d center =
            log.obstacle_centers.row(static_cast<Eigen::Index>(k)).segment<3>(3 * j).transpose();
        const double clearance = (log.steps[k].position - center).norm() -
                                 s.obstacles[static_cast<std::size_t>(j)].radius;
        min_clearance = std::min(min_clearance, clearance);
      }
    }
    out.min_clearance = min_clearance;
    out.collision = min_clearance < 0.0;
  }

  std::vector<double> solve_ms;
  solve_ms.reserve(log.steps.size());
  const double deadline_ms = s.dt * 1000.0;
  for (const StepRecord& row : log.steps) {
    solve_ms.push_back(row.solve_ms);
    if (row.solve_ms > deadline_ms) ++out.deadline_misses;
    if (outside_bounds(row.u, s.controller.input_min, s.controller.input_max)) {
      ++out.input_bound_violations;
    }
    if (row.status != SolverStatus::Converged) ++out.steps_not_converged;
    if (row.status == SolverStatus::TimeLimit) ++out.time_limit_hits;
    if (row.fallback == FallbackKind::ShiftedPlan) ++out.fallback_shifted_plan;
    if (row.fallback == FallbackKind::Braking) ++out.fallback_braking;
    out.max_constraint_violation = std::max(out.max_constraint_violation, row.constraint_violation);
  }
  out.solve_time_ms.median = median(solve_ms);
  out.solve_time_ms.p99 = percentile(solve_ms, 0.99);
  out.solve_time_ms.max = *std::max_element(solve_ms.begin(), solve_ms.end());

  if (log.steps.front().has_estimate) {
    EstimationSummary est;
    double squared_error = 0.0, squared_gnss_error = 0.0, nees_sum = 0.0, nis_sum = 0.0;
    int fixes = 0, nis_count = 0;
    for (const StepRecord& row : log.steps) {
      squared_error += (row.est_position - row.position).squaredNorm();
      nees_sum += row.nees;
      if (row.has_gnss) {
        squared_gnss_error += (row.gnss - row.position).squaredNorm();
        ++fixes;
        if (!row.gnss_accepted) ++est.gnss_rejected;
        if (row.gnss_reset) ++est.filter_resets;
        if (row.gnss_accepted && std::isfinite(row.nis)) {
          nis_sum += row.nis;
          ++nis_count;
        }
      }
    }
    const double n = static_cast<double>(log.steps.size());
    est.position_rmse = std::sqrt(squared_error / n);
    est.gnss_rmse = fixes > 0 ? std::sqrt(squared_gnss_error / fixes) : 0.0;
    est.nees_mean = nees_sum / n;
    est.nis_mean = nis_count > 0 ? nis_sum / nis_count : 0.0;
    est.gnss_fixes = fixes;
    out.estimation = est;
  }
  return out;
}

}  // namespace sidestep
