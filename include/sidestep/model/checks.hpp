#pragma once
// Value checks shared by the parameter validation of the models, the filters and the
// planner (setup only): a NaN fails both, as it fails every comparison.

#include <cmath>

namespace sidestep {

/// v is finite and >= 0.
inline bool finite_nonnegative(double v) { return std::isfinite(v) && v >= 0.0; }

/// v is finite and > 0.
inline bool finite_positive(double v) { return std::isfinite(v) && v > 0.0; }

}  // namespace sidestep
