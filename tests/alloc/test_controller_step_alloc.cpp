// The whole controller step allocates nothing after setup (SPEC: "no allocation inside a
// solve or step"): the NMPC on both models, with one and four spheres (one of them moving),
// through the solver's converged, budget and clock exits and the fallback path; the linear
// MPC's solve; and the controllers as the simulator builds them (make_controller).
//
// Each test flies a small closed loop (the plant is DiscreteModel::step with RK4 or the exact
// hold, outside the measured region) and counts, with the process-wide counting allocator
// (counting_allocator.hpp: operator new and the malloc family, so Eigen's dynamic
// temporaries too), the allocations made inside every single step() / solve() call.
// Run with SIDESTEP_ALLOC_ABORT=1 under a debugger to stop at the first offending allocation.

#include "counting_allocator.hpp"  // the one translation unit of this executable that does

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <memory>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include "sidestep/io/scenario.hpp"
#include "sidestep/model/discrete_model.hpp"
#include "sidestep/model/double_integrator.hpp"
#include "sidestep/model/sphere.hpp"
#include "sidestep/model/thrust_attitude.hpp"
#include "sidestep/ocp/controller.hpp"
#include "sidestep/ocp/linear_mpc.hpp"
#include "sidestep/ocp/nmpc.hpp"
#include "sidestep/sim/controller_factory.hpp"
#include "sidestep/solver/status.hpp"

namespace sidestep {
namespace {

using alloc_testing::AllocationGuard;

constexpr double kDt = 0.05;         // s, the seed's NMPC sample time
constexpr int kMeasuredSteps = 200;  // 10 s of flight at 20 Hz
constexpr double kBoundSlack = 1e-12;

// ---- the seed's static-obstacle setting (SPEC 3) and a harder four-sphere variant ----

const Eigen::Vector3d kStartPosition(0.0, -2.0, 1.0);  // m
const Eigen::Vector3d kStartVelocity(0.2, 0.2, 0.1);   // m/s
const Eigen::Vector3d kTarget(2.0, 10.0, 5.0);         // m

Sphere make_sphere(const Eigen::Vector3d& center, double radius,
                   const Eigen::Vector3d& velocity = Eigen::Vector3d::Zero()) {
  Sphere sphere;
  sphere.center = center;
  sphere.radius = radius;
  sphere.velocity = velocity;
  return sphere;
}

std::vector<Sphere> seed_sphere() { return {make_sphere({0.0, 8.0, 2.0}, 2.0)}; }

// The seed's sphere, the dynamic-obstacle scenario's moving sphere, and two smaller ones
// (one moving) near the path.
std::vector<Sphere> four_spheres() {
  return {make_sphere({0.0, 8.0, 2.0}, 2.0),
          make_sphere({2.0, 0.0, 0.0}, 2.0, {-0.05, 0.6, 0.2}),
          make_sphere({4.0, 5.0, 3.0}, 1.0),
          make_sphere({-3.0, 6.0, 4.0}, 1.0, {0.1, -0.1, 0.0})};
}

CostWeights seed_weights() {
  CostWeights weights;
  weights.position = 3.0;
  weights.velocity = 0.0;
  weights.input = 0.0;
  weights.terminal_position = 10.0;
  weights.terminal_velocity = 0.0;
  return weights;
}

// [T (m/s^2), phi_ref, theta_ref (rad)], the seed's.
const Eigen::Vector3d kThrustAttitudeMin(5.0, -0.35, -0.35);
const Eigen::Vector3d kThrustAttitudeMax(13.5, 0.35, 0.35);
// Accelerations (m/s^2) for the double integrator flying the same course.
const Eigen::Vector3d kDoubleIntegratorMin(-2.0, -2.0, -2.0);
const Eigen::Vector3d kDoubleIntegratorMax(2.0, 2.0, 2.0);

NmpcParams seed_nmpc_params(int horizon, int max_obstacles, Integrator integrator,
                            const Eigen::Vector3d& input_min, const Eigen::Vector3d& input_max) {
  NmpcParams params;
  params.horizon = horizon;
  params.sample_time = kDt;
  params.integrator = integrator;
  params.weights = seed_weights();
  params.input_min = input_min;
  params.input_max = input_max;
  params.safety_margin = 0.5;
  params.max_obstacles = max_obstacles;
  params.tolerance = 1e-5;
  params.max_iterations = 500;
  params.time_limit = 0.05;
  return params;
}

ThrustAttitude::State thrust_attitude_start() {
  ThrustAttitude::State x;
  x << kStartPosition, kStartVelocity, 1.0, 0.5;  // roll, pitch (rad), the seed's
  return x;
}

DoubleIntegrator::State double_integrator_start() {
  DoubleIntegrator::State x;
  x << kStartPosition, kStartVelocity;
  return x;
}

// ---- what a measured loop saw ----

struct LoopReport {
  int steps = 0;
  int steps_that_allocated = 0;
  std::uint64_t allocations = 0;
  int first_allocating_step = -1;
  std::uint64_t first_step_allocations = 0;
  std::uint64_t first_step_operator_news = 0;
  std::uint64_t first_step_last_size = 0;  // bytes
  int inputs_out_of_bounds = 0;
  int non_finite_inputs = 0;
  long long iterations = 0;
  std::array<int, kSolverStatusCount> status_counts{};  // by SolverStatus
  double initial_distance = 0.0;       // m, to the target
  double final_distance = 0.0;         // m
  double min_clearance = std::numeric_limits<double>::infinity();  // m, true position to surface

  // Called right after the measured call, before anything else can allocate.
  void record_allocations(int step, const AllocationGuard& guard) {
    const std::uint64_t count = guard.allocations();
    ++steps;
    if (count == 0) return;
    ++steps_that_allocated;
    allocations += count;
    if (first_allocating_step < 0) {
      first_allocating_step = step;
      first_step_allocations = count;
      first_step_operator_news = guard.operator_news();
      first_step_last_size = AllocationGuard::last_size();
    }
  }

  void record_command(const Eigen::Vector3d& u, SolverStatus status, int step_iterations,
                      const Eigen::Vector3d& u_min, const Eigen::Vector3d& u_max) {
    if (!u.allFinite()) ++non_finite_inputs;
    if ((u.array() < u_min.array() - kBoundSlack).any() ||
        (u.array() > u_max.array() + kBoundSlack).any()) {
      ++inputs_out_of_bounds;
    }
    ++status_counts[static_cast<std::size_t>(status)];
    iterations += step_iterations;
  }

  int count(SolverStatus status) const { return status_counts[static_cast<std::size_t>(status)]; }

  std::string describe() const {
    std::ostringstream out;
    out << steps << " measured steps, " << steps_that_allocated << " allocated (" << allocations
        << " allocations in all)";
    if (first_allocating_step >= 0) {
      out << "; first at step " << first_allocating_step << ": " << first_step_allocations
          << " allocations, " << first_step_operator_news
          << " through operator new (the rest malloc/Eigen), latest " << first_step_last_size
          << " bytes";
    }
    out << "; statuses:";
    for (std::size_t s = 0; s < status_counts.size(); ++s) {
      if (status_counts[s] > 0) {
        out << ' ' << to_string(static_cast<SolverStatus>(s)) << '=' << status_counts[s];
      }
    }
    out << "; iterations " << iterations << "; distance to target " << initial_distance << " -> "
        << final_distance << " m; min clearance " << min_clearance << " m";
    return out.str();
  }
};

double clearance(const Eigen::Vector3d& p, double t, std::span<const Sphere> spheres) {
  double c = std::numeric_limits<double>::infinity();
  for (const Sphere& s : spheres) c = std::min(c, s.clearance(p, t));
  return c;
}

struct NoHook {
  void operator()() const {}
};

// Flies `steps` measured controller steps after one unmeasured first step, the plant
// integrating the applied input with `plant`. `spheres_at(k)` gives the spheres step k sees;
// `after_warm_up()` is called once, between the unmeasured step and the first measured one.
template <class Model, class SpheresAt, class AfterWarmUp = NoHook>
LoopReport fly(Controller<Model>& controller, const DiscreteModel<Model>& plant,
               typename Model::State x, const Eigen::Vector3d& target, int steps,
               const Eigen::Vector3d& u_min, const Eigen::Vector3d& u_max,
               SpheresAt spheres_at, std::span<const Sphere> all_spheres,
               AfterWarmUp after_warm_up = {}) {
  const double dt = plant.sample_time();
  LoopReport report;
  report.initial_distance = (x.template head<3>() - target).norm();
  ControlCommand command = controller.step(x, 0.0, target, spheres_at(0));  // warm-up
  x = plant.step(x, command.u);
  after_warm_up();
  for (int k = 1; k <= steps; ++k) {
    const double t = k * dt;
    const std::span<const Sphere> spheres = spheres_at(k);
    {
      const AllocationGuard guard;
      command = controller.step(x, t, target, spheres);
      report.record_allocations(k, guard);
    }
    report.record_command(command.u, command.status, command.iterations, u_min, u_max);
    x = plant.step(x, command.u);
    report.min_clearance =
        std::min(report.min_clearance, clearance(x.template head<3>(), t + dt, all_spheres));
  }
  report.final_distance = (x.template head<3>() - target).norm();
  std::printf("[ report   ] %s\n", report.describe().c_str());
  return report;
}

template <class Model>
LoopReport fly(Controller<Model>& controller, const DiscreteModel<Model>& plant,
               const typename Model::State& x0, const Eigen::Vector3d& target, int steps,
               const Eigen::Vector3d& u_min, const Eigen::Vector3d& u_max,
               std::span<const Sphere> spheres) {
  return fly(controller, plant, x0, target, steps, u_min, u_max,
             [spheres](int) { return spheres; }, spheres);
}

// The loop was real: inputs within bounds, solver work done, the converged exit taken and
// the vehicle got closer to the target. Without this a controller that returned at once
// (and so allocated nothing) would pass. (How many steps converge depends on the 50 ms
// clock and so on the machine's load: only "some" is asserted.)
void expect_real_flight(const LoopReport& report) {
  EXPECT_EQ(report.steps, kMeasuredSteps);
  EXPECT_EQ(report.non_finite_inputs, 0);
  EXPECT_EQ(report.inputs_out_of_bounds, 0);
  EXPECT_GE(report.iterations, report.steps);  // Newton on the linear model: 1 per step
  EXPECT_GT(report.count(SolverStatus::Converged), 0) << report.describe();
  EXPECT_EQ(report.count(SolverStatus::Fallback), 0) << report.describe();
  EXPECT_LT(report.final_distance, 0.5 * report.initial_distance) << report.describe();
}

// ---- the counter works in this executable ----

void* volatile g_sink = nullptr;

TEST(AllocationCounterInThisBinary, CountsAVectorPushBackAndAnEigenTemporary) {
  std::vector<double> values;
  {
    AllocationGuard guard;
    values.push_back(1.0);
    g_sink = values.data();
    EXPECT_GE(guard.allocations(), 1u);
  }
  if (alloc_testing::kCountsMalloc) {
    const Eigen::VectorXd a = Eigen::VectorXd::Ones(30);
    AllocationGuard guard;
    const Eigen::VectorXd b = 2.0 * a;
    g_sink = const_cast<double*>(b.data());
    EXPECT_EQ(guard.allocations(), 1u);
  }
}

// The harness measures inside step(): a controller that allocates there is caught.
class AllocatingController final : public Controller<DoubleIntegrator> {
 public:
  ControlCommand step(const State& x, double, const Eigen::Vector3d& target,
                      std::span<const Sphere>) override {
    const Eigen::VectorXd error = target - x.head<3>();  // a dynamic-size vector
    history_.push_back(error.norm());                              // and a growing vector
    ControlCommand command;
    command.u = (0.1 * (target - x.head<3>()) - 0.5 * x.tail<3>()).cwiseMax(-2.0).cwiseMin(2.0);
    command.iterations = 2;
    return command;
  }
  void reset() override { history_.clear(); }

 private:
  std::vector<double> history_;
};

TEST(MeasuringHarness, CatchesAControllerThatAllocatesInsideStep) {
  AllocatingController controller;
  const DiscreteModel<DoubleIntegrator> plant(DoubleIntegrator{}, Integrator::Exact, kDt);
  const LoopReport report = fly<DoubleIntegrator>(controller, plant, double_integrator_start(),
                                                  kTarget, 20, kDoubleIntegratorMin,
                                                  kDoubleIntegratorMax, std::span<const Sphere>());
  EXPECT_EQ(report.steps, 20);
  // Eigen's temporary mallocs on every step (when malloc is counted); the vector grows at
  // least on the first measured step (the warm-up step's 1-element buffer is full).
  EXPECT_GE(report.steps_that_allocated, alloc_testing::kCountsMalloc ? 20 : 1);
  EXPECT_EQ(report.first_allocating_step, 1);
}

// ---- NMPC on the thrust-attitude model ----

struct NmpcCase {
  int horizon;
  int spheres;  // 1: the seed's; 4: four_spheres()
  Integrator integrator;
};

std::string case_name(const testing::TestParamInfo<NmpcCase>& info) {
  return "N" + std::to_string(info.param.horizon) + "_" + std::to_string(info.param.spheres) +
         "spheres_" + std::string(to_string(info.param.integrator));
}

std::vector<Sphere> spheres_for(int count) { return count == 1 ? seed_sphere() : four_spheres(); }

class ThrustAttitudeNmpcStep : public testing::TestWithParam<NmpcCase> {};

TEST_P(ThrustAttitudeNmpcStep, AllocatesNothingInAnyOf200ClosedLoopSteps) {
  const NmpcCase c = GetParam();
  const std::vector<Sphere> spheres = spheres_for(c.spheres);
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{},
                            seed_nmpc_params(c.horizon, c.spheres, c.integrator,
                                             kThrustAttitudeMin, kThrustAttitudeMax));
  const DiscreteModel<ThrustAttitude> plant(ThrustAttitude{}, Integrator::Rk4, kDt);
  ASSERT_NE(nmpc.solver().gauss_newton(), nullptr);  // the Gauss-Newton inner solver
  // Interior QP starts (interior_start_horizon) in the measured steps only.
  const auto interior_qps = [&nmpc] { return nmpc.solver().gauss_newton()->interior_qps(); };
  int interior_after_warm_up = 0;
  const LoopReport report = fly<ThrustAttitude>(
      nmpc, plant, thrust_attitude_start(), kTarget, kMeasuredSteps, kThrustAttitudeMin,
      kThrustAttitudeMax, [&](int) { return std::span<const Sphere>(spheres); }, spheres,
      [&] { interior_after_warm_up = interior_qps(); });
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  expect_real_flight(report);
  EXPECT_GT(report.min_clearance, 0.0) << "collision: " << report.describe();
  // The measured steps took the interior start exactly when the horizon asks for it. Only
  // the Euler model's Newton QP carries the dynamics' curvature and so can be non-convex,
  // which is what starts the next QP inside; with RK4 it never starts at any horizon, and a
  // count of 0 would check nothing.
  const int measured_interior_qps = interior_qps() - interior_after_warm_up;
  if (c.integrator == Integrator::Euler) {
    if (c.horizon >= GaussNewtonParams{}.interior_start_horizon) {
      EXPECT_GT(measured_interior_qps, 0);
    } else {
      EXPECT_EQ(measured_interior_qps, 0);
    }
  }
  RecordProperty("measured_interior_qps", measured_interior_qps);
}

INSTANTIATE_TEST_SUITE_P(SeedSettings, ThrustAttitudeNmpcStep,
                         testing::Values(NmpcCase{20, 1, Integrator::Euler},
                                         NmpcCase{40, 1, Integrator::Euler},
                                         NmpcCase{14, 1, Integrator::Euler},
                                         NmpcCase{20, 4, Integrator::Euler},
                                         NmpcCase{14, 4, Integrator::Euler},
                                         NmpcCase{14, 4, Integrator::Rk4}),
                         case_name);

// ---- NMPC on the double integrator ----

class DoubleIntegratorNmpcStep : public testing::TestWithParam<NmpcCase> {};

TEST_P(DoubleIntegratorNmpcStep, AllocatesNothingInAnyOf200ClosedLoopSteps) {
  const NmpcCase c = GetParam();
  const std::vector<Sphere> spheres = spheres_for(c.spheres);
  Nmpc<DoubleIntegrator> nmpc(DoubleIntegrator{},
                              seed_nmpc_params(c.horizon, c.spheres, c.integrator,
                                               kDoubleIntegratorMin, kDoubleIntegratorMax));
  const DiscreteModel<DoubleIntegrator> plant(DoubleIntegrator{}, Integrator::Exact, kDt);
  const LoopReport report = fly<DoubleIntegrator>(nmpc, plant, double_integrator_start(),
                                                  kTarget, kMeasuredSteps, kDoubleIntegratorMin,
                                                  kDoubleIntegratorMax, spheres);
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  expect_real_flight(report);
  EXPECT_GT(report.min_clearance, 0.0) << "collision: " << report.describe();
}

INSTANTIATE_TEST_SUITE_P(SeedSettings, DoubleIntegratorNmpcStep,
                         testing::Values(NmpcCase{20, 1, Integrator::Euler},
                                         NmpcCase{14, 1, Integrator::Euler},
                                         NmpcCase{20, 4, Integrator::Euler},
                                         NmpcCase{14, 4, Integrator::Exact}),
                         case_name);

// ---- the solver's other exits and the controller's other paths ----

TEST(NmpcStep, AllocatesNothingWhenEveryStepEndsOnTheIterationBudget) {
  NmpcParams params = seed_nmpc_params(20, 4, Integrator::Euler, kThrustAttitudeMin,
                                       kThrustAttitudeMax);
  params.max_iterations = 3;
  params.tolerance = 1e-13;  // below what 3 Newton iterations reach from a shifted plan
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, params);
  const DiscreteModel<ThrustAttitude> plant(ThrustAttitude{}, Integrator::Rk4, kDt);
  const std::vector<Sphere> spheres = four_spheres();
  const LoopReport report = fly<ThrustAttitude>(nmpc, plant, thrust_attitude_start(), kTarget,
                                                50, kThrustAttitudeMin, kThrustAttitudeMax,
                                                spheres);
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  // A step whose plan saturates every input has an exactly zero residual and converges.
  EXPECT_GE(report.count(SolverStatus::MaxIterations), 45) << report.describe();
  EXPECT_EQ(report.count(SolverStatus::MaxIterations) + report.count(SolverStatus::Converged), 50)
      << report.describe();
  EXPECT_EQ(report.inputs_out_of_bounds, 0);
}

TEST(NmpcStep, AllocatesNothingWhenEveryStepEndsOnTheClock) {
  NmpcParams params = seed_nmpc_params(20, 4, Integrator::Euler, kThrustAttitudeMin,
                                       kThrustAttitudeMax);
  params.time_limit = 1e-9;  // s: spent before the first iteration ends
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, params);
  const DiscreteModel<ThrustAttitude> plant(ThrustAttitude{}, Integrator::Rk4, kDt);
  const std::vector<Sphere> spheres = four_spheres();
  const LoopReport report = fly<ThrustAttitude>(nmpc, plant, thrust_attitude_start(), kTarget,
                                                50, kThrustAttitudeMin, kThrustAttitudeMax,
                                                spheres);
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  EXPECT_EQ(report.count(SolverStatus::TimeLimit), 50) << report.describe();
  EXPECT_EQ(report.inputs_out_of_bounds, 0);
}

TEST(NmpcStep, AllocatesNothingWhenTheNumberOfSpheresChangesBetweenSteps) {
  // Capacity 4; steps see 0, 1, 2, 4, 6 (more than the capacity: the first 4 are taken) and 3
  // spheres in turn, as with a sensing range: the multipliers are reset or shifted each time.
  std::vector<Sphere> six = four_spheres();
  six.push_back(make_sphere({6.0, 12.0, 6.0}, 1.0));
  six.push_back(make_sphere({-4.0, 0.0, 2.0}, 1.0, {0.0, 0.3, 0.0}));
  const std::array<std::size_t, 6> counts{0, 1, 2, 4, 6, 3};
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, seed_nmpc_params(20, 4, Integrator::Euler,
                                                                kThrustAttitudeMin,
                                                                kThrustAttitudeMax));
  const DiscreteModel<ThrustAttitude> plant(ThrustAttitude{}, Integrator::Rk4, kDt);
  const std::span<const Sphere> all(six);
  const LoopReport report = fly<ThrustAttitude>(
      nmpc, plant, thrust_attitude_start(), kTarget, kMeasuredSteps, kThrustAttitudeMin,
      kThrustAttitudeMax,
      [&](int k) { return all.first(counts[static_cast<std::size_t>(k / 3) % counts.size()]); },
      std::span<const Sphere>());
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  EXPECT_EQ(report.inputs_out_of_bounds, 0);
  EXPECT_GT(report.count(SolverStatus::Converged), 0) << report.describe();
}

// The fallback path (SPEC: a non-finite state must not make the controller throw or
// allocate): non-finite state, target and time, on a warm and on a fresh controller, then
// the recovery step, and reset().
template <class Model>
void expect_fallback_allocates_nothing(Nmpc<Model>& nmpc, const typename Model::State& x0,
                                       std::span<const Sphere> spheres) {
  using State = typename Model::State;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  State bad_state = x0;
  bad_state(1) = nan;
  State infinite_state = x0;
  infinite_state(3) = inf;
  const Eigen::Vector3d bad_target(nan, 10.0, 5.0);

  struct Call {
    const char* name;
    State x;
    double t;
    Eigen::Vector3d target;
    bool expect_fallback;
  };
  const Call calls[] = {
      {"NaN state on a fresh controller", bad_state, 0.0, kTarget, true},
      {"first finite step", x0, 0.0, kTarget, false},
      {"second finite step", x0, kDt, kTarget, false},
      {"NaN state on a warm controller", bad_state, 2 * kDt, kTarget, true},
      {"infinite state", infinite_state, 3 * kDt, kTarget, true},
      {"NaN target", x0, 4 * kDt, bad_target, true},
      {"infinite time", x0, inf, kTarget, true},
      {"recovery step", x0, 5 * kDt, kTarget, false},
  };
  for (const Call& call : calls) {
    ControlCommand command;
    std::uint64_t allocations = 0;
    {
      const AllocationGuard guard;
      command = nmpc.step(call.x, call.t, call.target, spheres);
      allocations = guard.allocations();
    }
    EXPECT_EQ(allocations, 0u) << call.name;
    EXPECT_EQ(command.status == SolverStatus::Fallback, call.expect_fallback)
        << call.name << ": " << to_string(command.status);
    EXPECT_TRUE(command.u.allFinite()) << call.name;
  }
  std::uint64_t allocations = 0;
  {
    const AllocationGuard guard;
    nmpc.reset();
    const ControlCommand command = nmpc.step(bad_state, 6 * kDt, kTarget, spheres);
    allocations = guard.allocations();
    EXPECT_EQ(command.status, SolverStatus::Fallback);
  }
  EXPECT_EQ(allocations, 0u) << "reset() and a fallback step after it";
}

TEST(NmpcStep, FallbackOnNonFiniteInputsAllocatesNothingOnEitherModel) {
  const std::vector<Sphere> spheres = four_spheres();
  Nmpc<ThrustAttitude> thrust_attitude(
      ThrustAttitude{},
      seed_nmpc_params(20, 4, Integrator::Euler, kThrustAttitudeMin, kThrustAttitudeMax));
  expect_fallback_allocates_nothing(thrust_attitude, thrust_attitude_start(), spheres);
  Nmpc<DoubleIntegrator> double_integrator(
      DoubleIntegrator{},
      seed_nmpc_params(14, 4, Integrator::Euler, kDoubleIntegratorMin, kDoubleIntegratorMax));
  expect_fallback_allocates_nothing(double_integrator, double_integrator_start(), spheres);
}

TEST(NmpcStep, TheFirstStepAfterConstructionAllocatesNothing) {
  const std::vector<Sphere> spheres = four_spheres();
  Nmpc<ThrustAttitude> nmpc(ThrustAttitude{}, seed_nmpc_params(20, 4, Integrator::Euler,
                                                                kThrustAttitudeMin,
                                                                kThrustAttitudeMax));
  std::uint64_t allocations = 0;
  SolverStatus status = SolverStatus::Fallback;
  {
    const AllocationGuard guard;
    status = nmpc.step(thrust_attitude_start(), 0.0, kTarget, spheres).status;
    allocations = guard.allocations();
  }
  EXPECT_EQ(allocations, 0u);
  EXPECT_NE(status, SolverStatus::Fallback);
}

// ---- the linear MPC (double integrator, box-constrained LQ) ----

struct LinearCase {
  int horizon;
  Integrator integrator;
};

class LinearMpcSolve : public testing::TestWithParam<LinearCase> {};

// The seed's linear-free scenario (SPEC 3.1), with a second target half-way so that the
// active set and the cached Riccati factors change mid-flight.
TEST_P(LinearMpcSolve, AllocatesNothingInAnyOf200ClosedLoopSolves) {
  const LinearCase c = GetParam();
  LinearMpcParams params;
  params.horizon = c.horizon;
  params.sample_time = 0.2;
  params.integrator = c.integrator;
  params.weights = CostWeights{1.0, 1.0, 1.0, 1.0, 1.0};
  params.input_min = Eigen::Vector3d(-0.7349, -1.9760, -0.0755);
  params.input_max = Eigen::Vector3d(0.7349, 1.9760, 0.0755);
  LinearMpc mpc(params);
  const DiscreteModel<DoubleIntegrator> plant(DoubleIntegrator{}, Integrator::Exact, 0.2);
  DoubleIntegrator::State x;
  x << 6.0, 3.0, 5.0, 0.6241, 0.6791, 0.3955;
  const Eigen::Vector3d first_target = Eigen::Vector3d::Zero();
  const Eigen::Vector3d second_target(-3.0, 4.0, 1.0);

  LoopReport report;
  report.initial_distance = (x.head<3>() - first_target).norm();
  x = plant.step(x, mpc.solve(x, first_target).u);  // unmeasured first solve
  int active_bound_steps = 0;
  double distance_at_switch = 0.0;  // m, to the second target when it is set
  for (int k = 1; k <= kMeasuredSteps; ++k) {
    const Eigen::Vector3d& target = k <= kMeasuredSteps / 2 ? first_target : second_target;
    if (k == kMeasuredSteps / 2 + 1) distance_at_switch = (x.head<3>() - second_target).norm();
    LinearMpc::Result result;
    {
      const AllocationGuard guard;
      result = mpc.solve(x, target);
      report.record_allocations(k, guard);
    }
    report.record_command(result.u, result.status, result.iterations, params.input_min,
                          params.input_max);
    if ((result.u.array() <= params.input_min.array()).any() ||
        (result.u.array() >= params.input_max.array()).any()) {
      ++active_bound_steps;
    }
    x = plant.step(x, result.u);
  }
  report.final_distance = (x.head<3>() - second_target).norm();
  std::printf("[ report   ] %s; %d steps with a bound active\n", report.describe().c_str(),
              active_bound_steps);
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  EXPECT_EQ(report.inputs_out_of_bounds, 0);
  EXPECT_EQ(report.count(SolverStatus::Converged), kMeasuredSteps) << report.describe();
  EXPECT_GT(active_bound_steps, 10);  // the box mattered
  // The z input bound (0.0755 m/s^2) is tight: 20 s do not settle, but they get closer.
  EXPECT_LT(report.final_distance, 0.5 * distance_at_switch) << report.describe();

  // The fallback: a non-finite state, then a recovery solve.
  DoubleIntegrator::State bad = x;
  bad(0) = std::numeric_limits<double>::quiet_NaN();
  std::uint64_t allocations = 0;
  SolverStatus fallback_status = SolverStatus::Converged;
  SolverStatus recovery_status = SolverStatus::Fallback;
  {
    const AllocationGuard guard;
    fallback_status = mpc.solve(bad, second_target).status;
    recovery_status = mpc.solve(x, second_target).status;
    mpc.reset();
    allocations = guard.allocations();
  }
  EXPECT_EQ(allocations, 0u);
  EXPECT_EQ(fallback_status, SolverStatus::Fallback);
  EXPECT_EQ(recovery_status, SolverStatus::Converged);
}

INSTANTIATE_TEST_SUITE_P(SeedLinearFree, LinearMpcSolve,
                         testing::Values(LinearCase{8, Integrator::Euler},
                                         LinearCase{8, Integrator::Exact},
                                         LinearCase{50, Integrator::Exact}),
                         [](const testing::TestParamInfo<LinearCase>& info) {
                           return "N" + std::to_string(info.param.horizon) + "_" +
                                  std::string(to_string(info.param.integrator));
                         });

// ---- the controllers as the simulator builds them ----

Scenario nmpc_scenario(ModelKind model) {
  Scenario s;
  s.name = "alloc";
  s.model = model;
  s.dt = kDt;
  s.start_position = kStartPosition;
  s.start_velocity = kStartVelocity;
  s.target_position = kTarget;
  s.obstacles = four_spheres();
  s.safety_margin = 0.5;
  s.controller.type = ControllerKind::Nmpc;
  s.controller.horizon = 14;
  s.controller.integrator = Integrator::Euler;
  s.controller.weights = seed_weights();
  if (model == ModelKind::ThrustAttitude) {
    s.controller.input_min = kThrustAttitudeMin;
    s.controller.input_max = kThrustAttitudeMax;
  } else {
    s.controller.input_min = kDoubleIntegratorMin;
    s.controller.input_max = kDoubleIntegratorMax;
  }
  return s;
}

TEST(FactoryControllerStep, ThrustAttitudeNmpcAllocatesNothingInAnyOf200Steps) {
  const Scenario s = nmpc_scenario(ModelKind::ThrustAttitude);
  const std::unique_ptr<Controller<ThrustAttitude>> controller = make_controller<ThrustAttitude>(s);
  const DiscreteModel<ThrustAttitude> plant(ThrustAttitude{}, Integrator::Rk4, kDt);
  const LoopReport report =
      fly<ThrustAttitude>(*controller, plant, thrust_attitude_start(), kTarget, kMeasuredSteps,
                          kThrustAttitudeMin, kThrustAttitudeMax, s.obstacles);
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  expect_real_flight(report);
}

TEST(FactoryControllerStep, DoubleIntegratorNmpcAllocatesNothingInAnyOf200Steps) {
  const Scenario s = nmpc_scenario(ModelKind::DoubleIntegrator);
  const std::unique_ptr<Controller<DoubleIntegrator>> controller =
      make_controller<DoubleIntegrator>(s);
  const DiscreteModel<DoubleIntegrator> plant(DoubleIntegrator{}, Integrator::Exact, kDt);
  const LoopReport report =
      fly<DoubleIntegrator>(*controller, plant, double_integrator_start(), kTarget,
                            kMeasuredSteps, kDoubleIntegratorMin, kDoubleIntegratorMax,
                            s.obstacles);
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  expect_real_flight(report);
}

TEST(FactoryControllerStep, LinearMpcAllocatesNothingInAnyOf200Steps) {
  Scenario s;
  s.name = "alloc-linear";
  s.model = ModelKind::DoubleIntegrator;
  s.dt = 0.2;
  s.controller.type = ControllerKind::LinearMpc;
  s.controller.horizon = 8;
  s.controller.integrator = Integrator::Euler;
  s.controller.weights = CostWeights{1.0, 1.0, 1.0, 1.0, 1.0};
  s.controller.input_min = Eigen::Vector3d(-0.7349, -1.9760, -0.0755);
  s.controller.input_max = Eigen::Vector3d(0.7349, 1.9760, 0.0755);
  const std::unique_ptr<Controller<DoubleIntegrator>> controller =
      make_controller<DoubleIntegrator>(s);
  const DiscreteModel<DoubleIntegrator> plant(DoubleIntegrator{}, Integrator::Exact, 0.2);
  DoubleIntegrator::State x0;
  x0 << 6.0, 3.0, 5.0, 0.6241, 0.6791, 0.3955;
  const LoopReport report =
      fly<DoubleIntegrator>(*controller, plant, x0, Eigen::Vector3d::Zero(), kMeasuredSteps,
                            s.controller.input_min, s.controller.input_max,
                            std::span<const Sphere>());
  EXPECT_EQ(report.allocations, 0u) << report.describe();
  expect_real_flight(report);
}

}  // namespace
}  // namespace sidestep
