// The obstacle tracker, driven by the simulated obstacle sensor: the assignment against
// brute force, the Kalman filter against a batch least-squares solution, NEES over a Monte
// Carlo, association of two spheres passing close, ageing out, a sphere appearing mid-run,
// capacity, and the Sphere it hands the controller. GIVEN / WHEN / THEN.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <span>
#include <stdexcept>
#include <vector>

#include "sidestep/estimation/obstacle_tracker.hpp"
#include "sidestep/sim/obstacle_sensor.hpp"

namespace sidestep {
namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

constexpr double kDt = 0.05;  // s, a 20 Hz sensor
constexpr double kInf = std::numeric_limits<double>::infinity();

SensingConfig sensing(double range, double sigma) {
  SensingConfig config;
  config.range = range;
  config.sigma = sigma;
  return config;
}

TrackerParams tracker_params(double sigma, double process_noise) {
  TrackerParams params;
  params.capacity = 4;
  params.max_detections = 4;
  params.measurement_sigma = sigma;
  params.process_noise = process_noise;
  params.initial_velocity_std = 2.0;
  params.max_age = 1.0;
  return params;
}

const ObstacleTrack* find_track(const ObstacleTracker& tracker, std::uint64_t id) {
  for (const ObstacleTrack& track : tracker.tracks())
    if (track.id == id) return &track;
  return nullptr;
}

// ---------------------------------------------------------------------------------------
// The assignment

TEST(LinearAssignment, FindsTheBruteForceOptimumOnRandomMatrices) {
  // GIVEN random cost matrices of sizes 1..7, some with many equal entries
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> uniform(0.0, 10.0);
  LinearAssignment assignment(7);
  for (int trial = 0; trial < 300; ++trial) {
    const int n = 1 + trial % 7;
    Eigen::MatrixXd cost(7, 7);
    for (int i = 0; i < 7; ++i)
      for (int j = 0; j < 7; ++j)
        cost(i, j) = trial % 3 == 0 ? std::floor(uniform(rng) / 3.0) : uniform(rng);
    // WHEN the Hungarian method solves the top-left n x n block
    std::vector<int> row_to_column(7, -1);
    const double total = assignment.solve(cost, n, row_to_column);
    // THEN it is a permutation whose cost is the minimum over all n! permutations
    std::vector<int> permutation(static_cast<std::size_t>(n));
    std::iota(permutation.begin(), permutation.end(), 0);
    double best = kInf;
    do {
      double sum = 0.0;
      for (int i = 0; i < n; ++i) sum += cost(i, permutation[static_cast<std::size_t>(i)]);
      best = std::min(best, sum);
    } while (std::next_permutation(permutation.begin(), permutation.end()));
    std::vector<int> columns(row_to_column.begin(), row_to_column.begin() + n);
    std::sort(columns.begin(), columns.end());
    for (int i = 0; i < n; ++i) ASSERT_EQ(columns[static_cast<std::size_t>(i)], i) << trial;
    double sum = 0.0;
    for (int i = 0; i < n; ++i) sum += cost(i, row_to_column[static_cast<std::size_t>(i)]);
    EXPECT_NEAR(total, sum, 1e-12) << "trial " << trial;
    EXPECT_NEAR(total, best, 1e-9) << "trial " << trial;
  }
}

TEST(LinearAssignment, ReturnsNaNOnANonFiniteCostInsteadOfLooping) {
  // GIVEN a matrix with a NaN row WHEN solved THEN NaN comes back (and the call returns)
  LinearAssignment assignment(3);
  Eigen::MatrixXd cost = Eigen::MatrixXd::Ones(3, 3);
  cost.row(1).setConstant(std::numeric_limits<double>::quiet_NaN());
  std::vector<int> row_to_column(3, -1);
  EXPECT_TRUE(std::isnan(assignment.solve(cost, 3, row_to_column)));
}

// ---------------------------------------------------------------------------------------
// One sphere: the filter against batch least squares

// The batch solution for x = [c(T), v] from detections z_k at t_k (T = the last t_k) with no
// process noise: z_k = c(T) - (T - t_k) v + n_k, a flat prior on c and v ~ N(0, s_v^2 I),
// which is what a track started at the first detection with v = 0 assumes.
struct Batch {
  Vector6d mean;
  Matrix6d covariance;
};
Batch batch_least_squares(const std::vector<double>& times,
                          const std::vector<Eigen::Vector3d>& centres, double sigma,
                          double velocity_std) {
  const double last = times.back();
  Matrix6d information = Matrix6d::Zero();
  information.bottomRightCorner<3, 3>().diagonal().setConstant(1.0 / (velocity_std * velocity_std));
  Vector6d information_vector = Vector6d::Zero();
  for (std::size_t k = 0; k < times.size(); ++k) {
    Eigen::Matrix<double, 3, 6> h;
    h << Eigen::Matrix3d::Identity(), -(last - times[k]) * Eigen::Matrix3d::Identity();
    information += h.transpose() * h / (sigma * sigma);
    information_vector += h.transpose() * centres[k] / (sigma * sigma);
  }
  Batch batch;
  batch.covariance = information.inverse();
  batch.mean = batch.covariance * information_vector;
  return batch;
}

// Drives a sensor and a tracker on one sphere for `steps` scans; returns the batch solution
// of the same detections.
Batch track_one_sphere(const Sphere& truth, double sigma, int steps, ObstacleTracker& tracker,
                       std::vector<double>* position_variance_trace = nullptr) {
  ObstacleSensor sensor(sensing(kInf, sigma), 11, 1);
  std::vector<double> times;
  std::vector<Eigen::Vector3d> centres;
  const std::vector<Sphere> spheres = {truth};
  for (int k = 0; k < steps; ++k) {
    const double t = k * kDt;
    const auto detections = sensor.detect(t, Eigen::Vector3d::Zero(), spheres);
    for (const ObstacleDetection& d : detections) {
      times.push_back(d.time);
      centres.push_back(d.center);
    }
    tracker.step(t, detections);
    if (position_variance_trace && !tracker.tracks().empty())
      position_variance_trace->push_back(tracker.tracks()[0].position_covariance().trace());
  }
  return batch_least_squares(times, centres, sigma, tracker.params().initial_velocity_std);
}

TEST(ObstacleTracker, StaticSphereConvergesToItsCentreWithShrinkingCovariance) {
  // GIVEN a static sphere, sigma 0.1 m, no process noise
  const Sphere truth{Eigen::Vector3d(3.0, -2.0, 1.5), Eigen::Vector3d::Zero(), 0.8};
  ObstacleTracker tracker(tracker_params(0.1, 0.0));
  std::vector<double> trace;
  // WHEN 5 s of detections at 20 Hz are tracked
  const Batch batch = track_one_sphere(truth, 0.1, 100, tracker, &trace);
  // THEN one track, equal to the batch least-squares solution of the same detections
  ASSERT_EQ(tracker.tracks().size(), 1u);
  const ObstacleTrack& track = tracker.tracks()[0];
  Vector6d state;
  state << track.center, track.velocity;
  EXPECT_LT((state - batch.mean).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((track.covariance - batch.covariance).cwiseAbs().maxCoeff(), 1e-12);
  // ... within 4 sigma of the true centre, the covariance never growing from scan to scan
  // (scans 1 and 2 tie: with s_v dt = sigma the prior makes both 2 sigma^2 / 3 per axis),
  // and the centre's variance below a single detection's by more than 10x after 100
  for (int i = 0; i < 3; ++i)
    EXPECT_LT(std::abs(track.center(i) - truth.center(i)), 4.0 * std::sqrt(track.covariance(i, i)));
  for (std::size_t k = 1; k < trace.size(); ++k)
    EXPECT_LE(trace[k], trace[k - 1] * (1.0 + 1e-12)) << "scan " << k;
  EXPECT_LT(trace.back(), 0.1 * 3.0 * 0.1 * 0.1);
  EXPECT_EQ(track.detections, 100);
  EXPECT_DOUBLE_EQ(track.radius, 0.8);
}

TEST(ObstacleTracker, MovingSphereVelocityIsEstimatedWithinFourSigmaAndMatchesBatch) {
  // GIVEN a sphere moving at (0.8, -0.5, 0.2) m/s, sigma 0.05 m, no process noise
  const Sphere truth{Eigen::Vector3d(5.0, 4.0, 2.0), Eigen::Vector3d(0.8, -0.5, 0.2), 0.5};
  ObstacleTracker tracker(tracker_params(0.05, 0.0));
  // WHEN 4 s of detections are tracked
  const Batch batch = track_one_sphere(truth, 0.05, 80, tracker);
  // THEN the estimate equals the batch solution and the velocity is within 4 sigma of the
  // truth, with a velocity std of a few cm/s (batch: sigma sqrt(12 / (n T^2)) ~ 0.01 m/s)
  ASSERT_EQ(tracker.tracks().size(), 1u);
  const ObstacleTrack& track = tracker.tracks()[0];
  Vector6d state;
  state << track.center, track.velocity;
  EXPECT_LT((state - batch.mean).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((track.covariance - batch.covariance).cwiseAbs().maxCoeff(), 1e-12);
  const double t = tracker.time();
  for (int i = 0; i < 3; ++i) {
    const double velocity_std = std::sqrt(track.covariance(3 + i, 3 + i));
    EXPECT_LT(velocity_std, 0.02);
    EXPECT_LT(std::abs(track.velocity(i) - truth.velocity(i)), 4.0 * velocity_std) << "axis " << i;
    EXPECT_LT(std::abs(track.center(i) - truth.center_at(t)(i)),
              4.0 * std::sqrt(track.covariance(i, i)));
  }
}

TEST(ObstacleTracker, AsSpherePredictsTheTrackedCentreAtAnyTime) {
  // GIVEN a track of a moving sphere at t = 2 s
  const Sphere truth{Eigen::Vector3d(1.0, 2.0, 3.0), Eigen::Vector3d(0.5, 0.0, -0.25), 0.4};
  ObstacleTracker tracker(tracker_params(0.05, 0.1));
  track_one_sphere(truth, 0.05, 41, tracker);
  ASSERT_EQ(tracker.tracks().size(), 1u);
  const ObstacleTrack& track = tracker.tracks()[0];
  ASSERT_DOUBLE_EQ(track.time, 2.0);
  // WHEN it is expressed as a Sphere in the t = 0 convention
  const Sphere sphere = track.as_sphere();
  // THEN center_at(t') = c(2) + v (t' - 2) for any t', and spheres() hands out the same
  for (const double t_prime : {0.0, 2.0, 3.5}) {
    const Eigen::Vector3d expected = track.center + (t_prime - 2.0) * track.velocity;
    EXPECT_LT((sphere.center_at(t_prime) - expected).norm(), 1e-12);
  }
  ASSERT_EQ(tracker.spheres().size(), 1u);
  EXPECT_EQ(tracker.spheres()[0].center, sphere.center);
  EXPECT_EQ(tracker.spheres()[0].velocity, sphere.velocity);
  EXPECT_EQ(tracker.spheres()[0].radius, 0.4);
}

TEST(ObstacleTracker, OnePredictOverTwoIntervalsEqualsTwoPredictsAndMatchesTheClosedForm) {
  // GIVEN two trackers holding the same fresh track, process noise q = 0.7 m/s^2/sqrt(Hz)
  TrackerParams params = tracker_params(0.1, 0.7);
  ObstacleTracker once(params);
  ObstacleTracker twice(params);
  const ObstacleDetection detection{0.0, Eigen::Vector3d(1.0, 0.0, 0.0), 0.5, -1};
  once.update(std::span<const ObstacleDetection>(&detection, 1));
  twice.update(std::span<const ObstacleDetection>(&detection, 1));
  // WHEN one predicts to 0.6 s at once and the other via 0.2 s
  once.predict(0.6);
  twice.predict(0.2);
  twice.predict(0.6);
  // THEN the covariances agree, and equal F P0 F' + q^2 [T^3/3, T^2/2; T^2/2, T] per axis
  const Matrix6d& p = once.tracks()[0].covariance;
  EXPECT_LT((p - twice.tracks()[0].covariance).cwiseAbs().maxCoeff(), 1e-12);
  const double T = 0.6, q2 = 0.49, s2 = 0.01, v2 = 4.0;
  EXPECT_NEAR(p(0, 0), s2 + T * T * v2 + q2 * T * T * T / 3.0, 1e-12);
  EXPECT_NEAR(p(0, 3), T * v2 + q2 * T * T / 2.0, 1e-12);
  EXPECT_NEAR(p(3, 3), v2 + q2 * T, 1e-12);
  EXPECT_NEAR(p(0, 1), 0.0, 1e-15);
}

// ---------------------------------------------------------------------------------------
// Consistency over a Monte Carlo

TEST(ObstacleTracker, NeesOverAMonteCarloIsConsistentWithChiSquareSixDof) {
  // GIVEN 400 runs of a sphere whose true acceleration is white noise of density q (drawn
  // independently of the filter's formulas: a piecewise-constant acceleration over 50
  // substeps of each scan, variance q^2 / h), whose initial velocity is drawn from the
  // track's prior N(0, s_v^2 I), seen by the sensor with sigma 0.1 m at 10 Hz
  constexpr int kRuns = 400;
  constexpr int kScans = 40;
  constexpr int kSubsteps = 50;
  constexpr double kScanDt = 0.1;  // s
  constexpr double kQ = 0.5;       // m/s^2/sqrt(Hz)
  constexpr double kSigma = 0.1;   // m
  TrackerParams params = tracker_params(kSigma, kQ);
  params.initial_velocity_std = 1.0;
  params.association_gate = 40.0;  // p ~ 1e-8 to gate out a right detection: one track always
  std::vector<double> nees_sum(kScans, 0.0);
  std::mt19937_64 truth_rng(99);
  std::normal_distribution<double> standard_normal(0.0, 1.0);
  const double h = kScanDt / kSubsteps;
  for (int run = 0; run < kRuns; ++run) {
    ObstacleSensor sensor(sensing(kInf, kSigma), 1000 + static_cast<std::uint64_t>(run), 1);
    ObstacleTracker tracker(params);
    Eigen::Vector3d centre(4.0, -1.0, 2.0);
    Eigen::Vector3d velocity;
    for (int i = 0; i < 3; ++i)
      velocity(i) = params.initial_velocity_std * standard_normal(truth_rng);
    for (int k = 0; k < kScans; ++k) {
      const double t = k * kScanDt;
      if (k > 0) {
        for (int s = 0; s < kSubsteps; ++s) {
          Eigen::Vector3d acceleration;
          for (int i = 0; i < 3; ++i)
            acceleration(i) = kQ / std::sqrt(h) * standard_normal(truth_rng);
          centre += h * velocity + 0.5 * h * h * acceleration;
          velocity += h * acceleration;
        }
      }
      // WHEN the sensor sees the current truth (as a sphere whose centre is c at t) and the
      // tracker takes the scan
      const std::vector<Sphere> truth = {Sphere{centre - t * velocity, velocity, 0.5}};
      tracker.step(t, sensor.detect(t, Eigen::Vector3d::Zero(), truth));
      ASSERT_EQ(tracker.tracks().size(), 1u) << "run " << run << " scan " << k;
      nees_sum[static_cast<std::size_t>(k)] += tracker.tracks()[0].nees(centre, velocity);
    }
  }
  // THEN at every scan the mean NEES, (1/M) chi-square with 6M dof if the filter is
  // consistent, is within 3.5 of its std (sqrt(12 / M) = 0.17) of 6
  const double bound = 3.5 * std::sqrt(12.0 / kRuns);
  for (int k = 0; k < kScans; ++k) {
    EXPECT_NEAR(nees_sum[static_cast<std::size_t>(k)] / kRuns, 6.0, bound) << "scan " << k;
  }
}

// ---------------------------------------------------------------------------------------
// Association, life and death of tracks

TEST(ObstacleTracker, TwoSpheresPassingCloseKeepTheirTracksWhateverTheDetectionOrder) {
  // GIVEN two spheres of radius 0.3 m on opposite courses at 1 m/s that pass 0.8 m apart at
  // t = 5 s, sigma 0.05 m, and two trackers, the second given the detections reversed
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(0.0, 0.0, 2.0), Eigen::Vector3d(1.0, 0.0, 0.0), 0.3},
      Sphere{Eigen::Vector3d(10.0, 0.8, 2.0), Eigen::Vector3d(-1.0, 0.0, 0.0), 0.3}};
  ObstacleSensor sensor(sensing(kInf, 0.05), 21, 2);
  ObstacleTracker tracker(tracker_params(0.05, 0.1));
  ObstacleTracker reversed(tracker_params(0.05, 0.1));
  std::uint64_t track_of[2] = {0, 0};  // truth index -> track id, from the first scan
  for (int k = 0; k < 200; ++k) {
    const double t = k * kDt;
    const auto detections = sensor.detect(t, Eigen::Vector3d(5.0, -5.0, 2.0), truth);
    ASSERT_EQ(detections.size(), 2u);
    // WHEN both track for 10 s
    const TrackerUpdateStats stats = tracker.step(t, detections);
    const std::vector<ObstacleDetection> backwards(detections.rbegin(), detections.rend());
    reversed.step(t, k == 0 ? detections : std::span<const ObstacleDetection>(backwards));
    if (k == 0) {
      track_of[0] = tracker.tracks()[0].id;
      track_of[1] = tracker.tracks()[1].id;
      continue;
    }
    // THEN both detections update a track at every scan, each track stays on its own
    // sphere (within 4 sigma of the true centre, well under the 0.8 m between them) ...
    EXPECT_EQ(stats.matched, 2) << "t = " << t;
    ASSERT_EQ(tracker.tracks().size(), 2u) << "t = " << t;
    for (int j = 0; j < 2; ++j) {
      const ObstacleTrack* track = find_track(tracker, track_of[j]);
      ASSERT_NE(track, nullptr);
      const double error = (track->center - truth[static_cast<std::size_t>(j)].center_at(t)).norm();
      EXPECT_LT(error, 4.0 * std::sqrt(track->position_covariance().trace())) << "t = " << t;
      // ... and the reversed order changes nothing
      const ObstacleTrack* twin = find_track(reversed, track_of[j]);
      ASSERT_NE(twin, nullptr);
      EXPECT_EQ(twin->center, track->center);
      EXPECT_EQ(twin->covariance, track->covariance);
    }
  }
  for (int j = 0; j < 2; ++j) {
    const ObstacleTrack* track = find_track(tracker, track_of[j]);
    for (int i = 0; i < 3; ++i) {
      EXPECT_LT(std::abs(track->velocity(i) - truth[static_cast<std::size_t>(j)].velocity(i)),
                4.0 * std::sqrt(track->covariance(3 + i, 3 + i)));
    }
  }
}

TEST(ObstacleTracker, NearestNeighbourTakesTheGlobalOptimumNotTheGreedyPair) {
  // GIVEN two tracks at x = 0 and x = 1 (fresh, same covariance) and detections at 0.55
  // and 1.6: greedy would pair track 1 with 0.55 (d = 0.45) and leave 1.6 (0.6 from track 1
  // but 1.6 from track 0) to track 0 or a new track; the optimum is 0 - 0.55, 1 - 1.6
  TrackerParams params = tracker_params(0.5, 0.0);
  ObstacleTracker tracker(params);
  const std::vector<ObstacleDetection> start = {
      {0.0, Eigen::Vector3d(0.0, 0.0, 0.0), 0.3, -1},
      {0.0, Eigen::Vector3d(1.0, 0.0, 0.0), 0.3, -1}};
  tracker.update(start);
  const std::uint64_t id0 = tracker.tracks()[0].id, id1 = tracker.tracks()[1].id;
  // WHEN the next scan (same time, so no prediction) brings them
  const std::vector<ObstacleDetection> scan = {
      {0.0, Eigen::Vector3d(0.55, 0.0, 0.0), 0.3, -1},
      {0.0, Eigen::Vector3d(1.6, 0.0, 0.0), 0.3, -1}};
  const TrackerUpdateStats stats = tracker.update(scan);
  // THEN both are matched, each to the neighbour of the optimal assignment: with equal
  // covariances each track moves half way (gain 1/2) towards its detection
  EXPECT_EQ(stats.matched, 2);
  EXPECT_EQ(stats.started, 0);
  EXPECT_NEAR(find_track(tracker, id0)->center.x(), 0.275, 1e-12);
  EXPECT_NEAR(find_track(tracker, id1)->center.x(), 1.3, 1e-12);
}

TEST(ObstacleTracker, SphereLeavingRangeCoastsThenAgesOutAfterMaxAge) {
  // GIVEN range 5 m, a sphere of radius 0.5 m at x = 3.02 m receding at 1 m/s (its surface
  // leaves range at t = 2.48 s, so the last detection is at 2.45 s) and max_age 0.5 s
  ObstacleSensor sensor(sensing(5.0, 0.05), 4, 1);
  TrackerParams params = tracker_params(0.05, 0.1);
  params.max_age = 0.5;
  ObstacleTracker tracker(params);
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(3.02, 0.0, 0.0), Eigen::Vector3d(1.0, 0.0, 0.0), 0.5}};
  for (int k = 0; k < 80; ++k) {
    const double t = k * kDt;
    // WHEN the tracker takes every scan
    tracker.step(t, sensor.detect(t, Eigen::Vector3d::Zero(), truth));
    // THEN the track lives while t - 2.45 <= 0.5 (through step 59, t = 2.95 s), still
    // predicting the sphere well, and is gone from step 60 on
    if (k <= 59) {
      ASSERT_EQ(tracker.tracks().size(), 1u) << "t = " << t;
      const ObstacleTrack& track = tracker.tracks()[0];
      EXPECT_LT((track.center - truth[0].center_at(t)).norm(),
                4.0 * std::sqrt(track.position_covariance().trace()))
          << "t = " << t;
      if (k >= 49) {
        EXPECT_NEAR(track.time_since_detection(), t - 49 * kDt, 1e-9);
      }
    } else {
      EXPECT_TRUE(tracker.tracks().empty()) << "t = " << t;
      EXPECT_TRUE(tracker.spheres().empty());
    }
  }
  EXPECT_EQ(tracker.tracks_lost(), 1u);
}

TEST(ObstacleTracker, NewSphereAppearingMidRunStartsATrackInTheSameScan) {
  // GIVEN range 6 m, a static sphere in range from the start and a second one approaching
  // at 2 m/s from 20 m (radius 1 m: in range once 19 - 2 t <= 6, i.e. from t = 6.5 s, step 130)
  ObstacleSensor sensor(sensing(6.0, 0.05), 8, 2);
  ObstacleTracker tracker(tracker_params(0.05, 0.1));
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(0.0, 3.0, 0.0), Eigen::Vector3d::Zero(), 1.0},
      Sphere{Eigen::Vector3d(20.0, 0.0, 0.0), Eigen::Vector3d(-2.0, 0.0, 0.0), 1.0}};
  std::uint64_t first_id = 0;
  for (int k = 0; k < 140; ++k) {
    const double t = k * kDt;
    const auto detections = sensor.detect(t, Eigen::Vector3d::Zero(), truth);
    // WHEN the tracker takes every scan
    const TrackerUpdateStats stats = tracker.step(t, detections);
    if (k == 0) first_id = tracker.tracks()[0].id;
    // THEN there is one track until step 130 and two from step 130 on; the new one starts
    // in its first scan at the detection itself, at rest, and the first is untouched
    if (k < 130) {
      ASSERT_EQ(tracker.tracks().size(), 1u) << "t = " << t;
      continue;
    }
    ASSERT_EQ(tracker.tracks().size(), 2u) << "t = " << t;
    EXPECT_NE(find_track(tracker, first_id), nullptr);
    EXPECT_EQ(find_track(tracker, first_id)->detections, k + 1);
    if (k == 130) {
      EXPECT_EQ(stats.started, 1);
      EXPECT_EQ(stats.matched, 1);
      ASSERT_EQ(detections.size(), 2u);
      const ObstacleTrack& fresh = tracker.tracks()[1];
      EXPECT_EQ(fresh.center, detections[1].center);
      EXPECT_EQ(fresh.velocity, Eigen::Vector3d::Zero());
      EXPECT_DOUBLE_EQ(fresh.age(), 0.0);
      // the controller sees it at once
      ASSERT_EQ(tracker.spheres().size(), 2u);
      EXPECT_LT((tracker.spheres()[1].center_at(t) - truth[1].center_at(t)).norm(),
                4.0 * 0.05 * std::sqrt(3.0));
    }
  }
}

TEST(ObstacleTracker, AFullTrackerReplacesTheStalestTrackOrDropsTheDetection) {
  // GIVEN a tracker with room for two tracks, both updated at t = 0
  TrackerParams params = tracker_params(0.05, 0.1);
  params.capacity = 2;
  params.max_detections = 3;
  params.max_age = 10.0;
  ObstacleTracker tracker(params);
  const auto detection = [](double t, double x) {
    return ObstacleDetection{t, Eigen::Vector3d(x, 0.0, 0.0), 0.5, -1};
  };
  const std::vector<ObstacleDetection> first = {detection(0.0, 0.0), detection(0.0, 5.0)};
  tracker.step(0.0, first);
  const std::uint64_t id_a = tracker.tracks()[0].id, id_b = tracker.tracks()[1].id;
  // WHEN a third obstacle shows up while both are still seen
  const std::vector<ObstacleDetection> crowded = {detection(0.1, 0.0), detection(0.1, 5.0),
                                                  detection(0.1, 10.0)};
  const TrackerUpdateStats full = tracker.step(0.1, crowded);
  // THEN its detection is dropped
  EXPECT_EQ(full.matched, 2);
  EXPECT_EQ(full.dropped, 1);
  EXPECT_EQ(tracker.tracks().size(), 2u);
  // WHEN the first is no longer seen and the third is
  const std::vector<ObstacleDetection> later = {detection(0.2, 5.0), detection(0.2, 10.0)};
  const TrackerUpdateStats replaced = tracker.step(0.2, later);
  // THEN the third replaces the first (the one longest without a detection)
  EXPECT_EQ(replaced.replaced, 1);
  EXPECT_EQ(replaced.started, 1);
  EXPECT_EQ(find_track(tracker, id_a), nullptr);
  ASSERT_NE(find_track(tracker, id_b), nullptr);
  ASSERT_EQ(tracker.tracks().size(), 2u);
  const ObstacleTrack& fresh =
      tracker.tracks()[0].id == id_b ? tracker.tracks()[1] : tracker.tracks()[0];
  EXPECT_EQ(fresh.center, Eigen::Vector3d(10.0, 0.0, 0.0));
  EXPECT_EQ(fresh.detections, 1);
}

TEST(ObstacleTracker, IgnoresDetectionsNotStampedAtItsTimeAndPredictionsBackwards) {
  ObstacleTracker tracker(tracker_params(0.05, 0.1));
  const std::vector<ObstacleDetection> stale = {{0.5, Eigen::Vector3d(1.0, 0.0, 0.0), 0.5, -1}};
  // GIVEN a tracker at t = 1 WHEN handed a detection from t = 0.5 THEN it is ignored
  tracker.predict(1.0);
  const TrackerUpdateStats stats = tracker.update(stale);
  EXPECT_EQ(stats.stale_detections, 1);
  EXPECT_TRUE(tracker.tracks().empty());
  // ... and a prediction back in time is refused
  EXPECT_FALSE(tracker.predict(0.5));
  EXPECT_DOUBLE_EQ(tracker.time(), 1.0);
}

TEST(ObstacleTracker, AResetToANonFiniteTimeKeepsItsClockAndStillIgnoresStaleDetections) {
  ObstacleTracker tracker(tracker_params(0.05, 0.1));
  const std::vector<ObstacleDetection> now = {{1.0, Eigen::Vector3d(1.0, 0.0, 0.0), 0.5, -1}};
  const std::vector<ObstacleDetection> stale = {{0.5, Eigen::Vector3d(1.0, 0.0, 0.0), 0.5, -1}};
  tracker.predict(1.0);
  tracker.update(now);
  ASSERT_EQ(tracker.tracks().size(), 1u);
  // GIVEN a reset to NaN WHEN a detection from another time arrives THEN the clock is still
  // 1 s and the detection is stale (with a NaN clock every time stamp compared as current)
  EXPECT_FALSE(tracker.reset(std::numeric_limits<double>::quiet_NaN()));
  EXPECT_TRUE(tracker.tracks().empty());
  EXPECT_DOUBLE_EQ(tracker.time(), 1.0);
  EXPECT_FALSE(tracker.reset(kInf));
  EXPECT_DOUBLE_EQ(tracker.time(), 1.0);
  EXPECT_EQ(tracker.update(stale).stale_detections, 1);
  EXPECT_TRUE(tracker.tracks().empty());
  // A finite reset moves the clock.
  EXPECT_TRUE(tracker.reset(0.5));
  EXPECT_DOUBLE_EQ(tracker.time(), 0.5);
  EXPECT_EQ(tracker.update(stale).stale_detections, 0);
  EXPECT_EQ(tracker.tracks().size(), 1u);
}

bool throws_invalid_argument(const TrackerParams& params) {
  try {
    ObstacleTracker tracker(params);
  } catch (const std::invalid_argument&) {
    return true;
  }
  return false;
}

TEST(ObstacleTracker, RejectsParametersOutsideTheirRangesAtSetup) {
  const TrackerParams good = tracker_params(0.05, 0.1);
  EXPECT_NO_THROW(ObstacleTracker{good});
  const auto rejects = [&](auto change) {
    TrackerParams params = good;
    change(params);
    return throws_invalid_argument(params);
  };
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.capacity = 0; }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.max_detections = 0; }));
  // Above the bound: capacity + max_detections overflowed int before any check (UBSan).
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.capacity = std::numeric_limits<int>::max(); }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.max_detections = kMaxTrackerSize + 1; }));
  EXPECT_FALSE(rejects([](TrackerParams& p) { p.capacity = p.max_detections = kMaxTrackerSize; }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.process_noise = -1.0; }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.measurement_sigma = 0.0; }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.initial_velocity_std = 0.0; }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.association_gate = 0.0; }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.radius_gate = -1.0; }));
  EXPECT_TRUE(rejects([](TrackerParams& p) { p.max_age = -1.0; }));
}

}  // namespace
}  // namespace sidestep
