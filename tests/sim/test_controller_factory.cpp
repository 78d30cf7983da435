// The controllers the simulator builds (sim/controller_factory.hpp), through the Controller
// interface an integrator calls: the per-stage overload with no references at all.

#include <gtest/gtest.h>

#include <span>
#include <string>

#include "sidestep/io/scenario_loader.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/sim/controller_factory.hpp"

namespace sidestep {
namespace {

Scenario load(const std::string& name) {
  return load_scenario(std::string(SIDESTEP_SOURCE_DIR) + "/scenarios/" + name + ".yaml");
}

template <class Model>
void expect_empty_references_fall_back(const Scenario& scenario) {
  const auto controller = make_controller<Model>(scenario);
  typename Model::State x = Model::State::Zero();
  x.template head<3>() = scenario.start_position;
  // The linear MPC's controller had no overload of its own and read references.back() of the
  // empty span (a segfault under ASan).
  const ControlCommand command =
      controller->step(x, 0.0, std::span<const Eigen::Vector3d>{}, std::span<const Sphere>{});
  EXPECT_EQ(command.status, SolverStatus::Fallback);
  ASSERT_TRUE(command.u.allFinite());
  EXPECT_TRUE((command.u.array() >= scenario.controller.input_min.array()).all());
  EXPECT_TRUE((command.u.array() <= scenario.controller.input_max.array()).all());
  // And it still flies the next, proper step.
  const Eigen::Vector3d target = scenario.target_position;
  const ControlCommand next = controller->step(x, scenario.dt, std::span<const Eigen::Vector3d>(&target, 1),
                                               std::span<const Sphere>{});
  EXPECT_EQ(next.status, SolverStatus::Converged);
}

TEST(ControllerFactory, NoReferencesIsAFallbackNotAReadBeforeTheSpan) {
  expect_empty_references_fall_back<DoubleIntegrator>(load("linear-free"));
  expect_empty_references_fall_back<ThrustAttitude>(load("nonlinear-free"));
}

}  // namespace
}  // namespace sidestep
