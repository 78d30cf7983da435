#pragma once
// What a solve ended with. A solve never throws: it returns one of these.

#include <string_view>

namespace sidestep {

enum class SolverStatus {
  Converged,      ///< stopping criteria met to tolerance
  MaxIterations,  ///< iteration budget used up before tolerance
  /// The augmented Lagrangian's outer rounds (AlmParams::max_outer_iterations) used up before
  /// the constraints met their tolerance; the inner iterations were not.
  MaxRounds,
  /// No descent left in floating point before the tolerance: the step the solver's model
  /// gives changes the cost by less than its rounding error (Gauss-Newton's rounding floor);
  /// more iterations would not help.
  Stalled,
  TimeLimit,      ///< wall-clock budget used up before tolerance
  NotFinite,      ///< a cost, gradient or iterate became NaN/Inf; the iterate is not to be used
  Infeasible,     ///< the problem has no feasible point (e.g. a QP with crossed bounds)
  Fallback,       ///< the controller did not use the solver's answer (see the controller's docs)
};

/// The number of SolverStatus values (Fallback is the last), for tables indexed by status.
inline constexpr int kSolverStatusCount = static_cast<int>(SolverStatus::Fallback) + 1;

/// The status word written to trajectory.csv (SPEC 5): `converged`, `max_iterations`, ...
constexpr std::string_view to_string(SolverStatus status) {
  switch (status) {
    case SolverStatus::Converged: return "converged";
    case SolverStatus::MaxIterations: return "max_iterations";
    case SolverStatus::MaxRounds: return "max_rounds";
    case SolverStatus::Stalled: return "stalled";
    case SolverStatus::TimeLimit: return "time_limit";
    case SolverStatus::NotFinite: return "not_finite";
    case SolverStatus::Infeasible: return "infeasible";
    case SolverStatus::Fallback: return "fallback";
  }
  return "unknown";
}

}  // namespace sidestep
