#include "sidestep/solver/box_lq.hpp"

namespace sidestep {

// The double integrator's size (6 states, 3 inputs), used by the linear MPC.
template class BoxLqSolver<6, 3>;

}  // namespace sidestep
