#pragma once
// Builds the controller a scenario asks for (setup time: may allocate and throw).

#include <memory>

#include "sidestep/io/scenario.hpp"
#include "sidestep/ocp/controller.hpp"

namespace sidestep {

struct NmpcParams;  // ocp/nmpc.hpp

/// The NMPC's parameters for a scenario (horizon, weights, bounds, safety margin, one
/// obstacle slot per scenario sphere, solver settings and method), as make_controller uses
/// them; e.g. for a benchmark that builds its own Nmpc.
NmpcParams nmpc_params(const Scenario& scenario);

/// The scenario's controller for model M. Throws std::invalid_argument for combinations the
/// loader rejects (e.g. linear_mpc on thrust_attitude).
template <class Model>
std::unique_ptr<Controller<Model>> make_controller(const Scenario& scenario);

}  // namespace sidestep
