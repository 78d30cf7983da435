#pragma once
// What a solve ended with. A solve never throws: it returns one of these.

#include <string_view>

namespace sidestep {

enum class SolverStatus {
  Converged,      ///< stopping criteria met to tolerance
  MaxIterations,  ///< iteration budget used up before tolerance
  TimeLimit,      ///< wall-clock budget used up before tolerance
  NotFinite,      ///< a cost, gradient or iterate became NaN/Inf; the iterate is not to be used
  Infeasible,     ///< the problem has no feasible point (e.g. a QP with crossed bounds)
  Fallback,       ///< the controller did not use the solver's answer (see the controller's docs)
};

/// The status word written to trajectory.csv (SPEC 5): `converged`, `max_iterations`, ...
constexpr std::string_view to_string(SolverStatus status) {
  switch (status) {
    case SolverStatus::Converged: return "converged";
    case SolverStatus::MaxIterations: return "max_iterations";
    case SolverStatus::TimeLimit: return "time_limit";
    case SolverStatus::NotFinite: return "not_finite";
    case SolverStatus::Infeasible: return "infeasible";
    case SolverStatus::Fallback: return "fallback";
  }
  return "unknown";
}

}  // namespace sidestep
