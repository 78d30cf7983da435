#pragma once
// Builds the controller a scenario asks for (setup time: may allocate and throw).

#include <memory>

#include "sidestep/io/scenario.hpp"
#include "sidestep/ocp/controller.hpp"

namespace sidestep {

/// The scenario's controller for model M. Throws std::invalid_argument for combinations the
/// loader rejects (e.g. linear_mpc on thrust_attitude).
template <class Model>
std::unique_ptr<Controller<Model>> make_controller(const Scenario& scenario);

}  // namespace sidestep
