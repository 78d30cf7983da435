#include "sidestep/estimation/obstacle_tracker.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "sidestep/model/checks.hpp"

namespace sidestep {
namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

// Cost of a pair the gates forbid: larger than any sum of allowed costs (each <= gate, and
// the gates are bounded below), small enough that sums stay exact in double.
constexpr double kForbidden = 1e12;

double square(double v) { return v * v; }

void symmetrise(Matrix6d& m) { m = 0.5 * (m + m.transpose()).eval(); }

}  // namespace

double ObstacleTrack::position_std_bound() const {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen;
  eigen.computeDirect(position_covariance(), Eigen::EigenvaluesOnly);
  return std::sqrt(std::max(0.0, eigen.eigenvalues().maxCoeff()));
}

double ObstacleTrack::nees(const Eigen::Vector3d& true_center,
                           const Eigen::Vector3d& true_velocity) const {
  Vector6d error;
  error << center - true_center, velocity - true_velocity;
  const Eigen::LDLT<Matrix6d> factor(covariance);
  return error.dot(factor.solve(error));
}

// ---------------------------------------------------------------------------------------
// LinearAssignment

LinearAssignment::LinearAssignment(int max_size) : max_size_(max_size) {
  if (max_size < 1) throw std::invalid_argument("LinearAssignment: max_size must be >= 1");
  const auto size = static_cast<std::size_t>(max_size) + 1;
  row_potential_.assign(size, 0.0);
  column_potential_.assign(size, 0.0);
  column_owner_.assign(size, 0);
  previous_column_.assign(size, 0);
  min_slack_.assign(size, 0.0);
  column_used_.assign(size, 0);
}

double LinearAssignment::solve(const Eigen::Ref<const Eigen::MatrixXd>& cost, int n,
                               std::span<int> row_to_column) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const auto at = [](auto& v, int i) -> auto& { return v[static_cast<std::size_t>(i)]; };
  for (int j = 0; j <= n; ++j) {
    at(row_potential_, j) = 0.0;
    at(column_potential_, j) = 0.0;
    at(column_owner_, j) = 0;
    at(previous_column_, j) = 0;
  }
  // Rows are added one at a time; each grows the matching by a shortest augmenting path
  // in reduced costs (Dijkstra over columns), keeping the potentials dual feasible.
  for (int row = 1; row <= n; ++row) {
    at(column_owner_, 0) = row;
    int column = 0;
    for (int j = 0; j <= n; ++j) {
      at(min_slack_, j) = kInf;
      at(column_used_, j) = 0;
    }
    do {
      at(column_used_, column) = 1;
      const int owner = at(column_owner_, column);
      double delta = kInf;
      int next_column = 0;
      for (int j = 1; j <= n; ++j) {
        if (at(column_used_, j)) continue;
        const double reduced =
            cost(owner - 1, j - 1) - at(row_potential_, owner) - at(column_potential_, j);
        if (reduced < at(min_slack_, j)) {
          at(min_slack_, j) = reduced;
          at(previous_column_, j) = column;
        }
        if (at(min_slack_, j) < delta) {
          delta = at(min_slack_, j);
          next_column = j;
        }
      }
      for (int j = 0; j <= n; ++j) {
        if (at(column_used_, j)) {
          at(row_potential_, at(column_owner_, j)) += delta;
          at(column_potential_, j) -= delta;
        } else {
          at(min_slack_, j) -= delta;
        }
      }
      // Only non-finite costs leave no column to grow into; stop rather than loop forever.
      if (next_column == 0) return std::numeric_limits<double>::quiet_NaN();
      column = next_column;
    } while (at(column_owner_, column) != 0);
    do {  // flip the augmenting path
      const int previous = at(previous_column_, column);
      at(column_owner_, column) = at(column_owner_, previous);
      column = previous;
    } while (column != 0);
  }
  double total = 0.0;
  for (int j = 1; j <= n; ++j) {
    const int row = at(column_owner_, j);
    row_to_column[static_cast<std::size_t>(row - 1)] = j - 1;
    total += cost(row - 1, j - 1);
  }
  return total;
}

// ---------------------------------------------------------------------------------------
// ObstacleTracker

namespace {

/// The sizes, checked before any member is sized by them (their sum sizes the assigner).
const TrackerParams& checked_sizes(const TrackerParams& params) {
  if (params.capacity < 1 || params.capacity > kMaxTrackerSize) {
    throw std::invalid_argument("TrackerParams.capacity must be in [1, " + std::to_string(kMaxTrackerSize) +
                                "] (got " + std::to_string(params.capacity) + ")");
  }
  if (params.max_detections < 1 || params.max_detections > kMaxTrackerSize) {
    throw std::invalid_argument("TrackerParams.max_detections must be in [1, " + std::to_string(kMaxTrackerSize) +
                                "] (got " + std::to_string(params.max_detections) + ")");
  }
  return params;
}

}  // namespace

ObstacleTracker::ObstacleTracker(const TrackerParams& params, double time)
    : params_(checked_sizes(params)),
      time_(time),
      assigner_(params.capacity + params.max_detections) {
  if (!finite_nonnegative(params.process_noise))
    throw std::invalid_argument(
        "TrackerParams.process_noise must be finite and >= 0 (m/s^2/sqrt(Hz))");
  if (!finite_positive(params.measurement_sigma))
    throw std::invalid_argument("TrackerParams.measurement_sigma must be finite and > 0 (m)");
  if (!finite_positive(params.initial_velocity_std))
    throw std::invalid_argument("TrackerParams.initial_velocity_std must be finite and > 0 (m/s)");
  if (!finite_positive(params.association_gate))
    throw std::invalid_argument("TrackerParams.association_gate must be finite and > 0");
  if (!(params.radius_gate >= 0.0))
    throw std::invalid_argument("TrackerParams.radius_gate must be >= 0 (m; infinity: no gate)");
  if (!finite_nonnegative(params.max_age))
    throw std::invalid_argument("TrackerParams.max_age must be finite and >= 0 (s)");
  if (!std::isfinite(time)) throw std::invalid_argument("ObstacleTracker: time must be finite");

  const auto capacity = static_cast<std::size_t>(params.capacity);
  const auto detections = static_cast<std::size_t>(params.max_detections);
  tracks_.resize(capacity);
  spheres_.resize(capacity);
  track_updated_.assign(capacity, 0);
  detection_index_.assign(detections, 0);
  detection_matched_.assign(detections, 0);
  const int size = params.capacity + params.max_detections;
  cost_.setZero(size, size);
  assignment_.assign(static_cast<std::size_t>(size), 0);
}

bool ObstacleTracker::reset(double time) {
  live_ = 0;
  if (!std::isfinite(time)) return false;
  time_ = time;
  return true;
}

bool ObstacleTracker::predict(double t) {
  if (!std::isfinite(t) || t < time_ - kTimeTolerance) return false;
  const double dt = std::max(0.0, t - time_);
  time_ = t;
  if (dt > 0.0) {
    // F P F' + Q for F = [I dt I; 0 I] and Q = q^2 [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I].
    const double q2 = square(params_.process_noise);
    Matrix6d transition = Matrix6d::Identity();
    transition.topRightCorner<3, 3>().diagonal().setConstant(dt);
    Matrix6d process = Matrix6d::Zero();
    process.topLeftCorner<3, 3>().diagonal().setConstant(q2 * dt * dt * dt / 3.0);
    process.topRightCorner<3, 3>().diagonal().setConstant(q2 * dt * dt / 2.0);
    process.bottomLeftCorner<3, 3>().diagonal().setConstant(q2 * dt * dt / 2.0);
    process.bottomRightCorner<3, 3>().diagonal().setConstant(q2 * dt);
    for (int i = 0; i < live_; ++i) {
      ObstacleTrack& track = tracks_[static_cast<std::size_t>(i)];
      track.center += dt * track.velocity;
      track.covariance = transition * track.covariance * transition.transpose() + process;
      symmetrise(track.covariance);
    }
  }
  for (int i = 0; i < live_; ++i) tracks_[static_cast<std::size_t>(i)].time = time_;
  // Age out, keeping the survivors' order.
  for (int i = live_ - 1; i >= 0; --i) {
    const ObstacleTrack& track = tracks_[static_cast<std::size_t>(i)];
    if (track.time_since_detection() > params_.max_age + kTimeTolerance) {
      remove_track(i);
      ++tracks_lost_;
    }
  }
  refresh_spheres();
  return true;
}

void ObstacleTracker::remove_track(int slot) {
  for (int i = slot; i + 1 < live_; ++i)
    tracks_[static_cast<std::size_t>(i)] = tracks_[static_cast<std::size_t>(i) + 1];
  --live_;
}

void ObstacleTracker::start_track(int slot, const ObstacleDetection& detection) {
  ObstacleTrack& track = tracks_[static_cast<std::size_t>(slot)];
  track.id = next_id_++;
  track.time = time_;
  track.center = detection.center;
  track.velocity.setZero();
  track.radius = detection.radius;
  track.covariance.setZero();
  track.covariance.topLeftCorner<3, 3>().diagonal().setConstant(square(params_.measurement_sigma));
  track.covariance.bottomRightCorner<3, 3>().diagonal().setConstant(
      square(params_.initial_velocity_std));
  track.first_detection_time = time_;
  track.last_detection_time = time_;
  track.detections = 1;
}

TrackerUpdateStats ObstacleTracker::update(std::span<const ObstacleDetection> detections) {
  TrackerUpdateStats stats;
  int accepted = 0;
  for (std::size_t j = 0; j < detections.size(); ++j) {
    const ObstacleDetection& detection = detections[j];
    if (std::abs(detection.time - time_) > kTimeTolerance || !detection.center.allFinite() ||
        !std::isfinite(detection.radius)) {
      ++stats.stale_detections;
      continue;
    }
    if (accepted == params_.max_detections) break;
    detection_index_[static_cast<std::size_t>(accepted++)] = static_cast<int>(j);
  }
  stats.detections = accepted;
  const int tracks_before = live_;
  for (int i = 0; i < tracks_before; ++i) track_updated_[static_cast<std::size_t>(i)] = 0;
  for (int j = 0; j < accepted; ++j) detection_matched_[static_cast<std::size_t>(j)] = 0;
  if (accepted == 0) return stats;

  const double variance = square(params_.measurement_sigma);  // R = variance I3 (m^2)
  const double miss_cost = 0.5 * params_.association_gate;
  const auto detection_at = [&](int j) -> const ObstacleDetection& {
    return detections[static_cast<std::size_t>(detection_index_[static_cast<std::size_t>(j)])];
  };

  // Square problem of size T + D: rows are tracks then one dummy per detection, columns are
  // detections then one dummy per track.
  //   [track i, detection j]  d2_ij inside the gates, else forbidden;
  //   [track i, dummy i]      miss_cost (track i unmatched);
  //   [dummy j, detection j]  miss_cost (detection j unmatched);
  //   [dummy j, dummy i]      0.
  const int size = tracks_before + accepted;
  auto cost = cost_.topLeftCorner(size, size);
  cost.setConstant(kForbidden);
  cost.bottomRightCorner(accepted, tracks_before).setZero();
  for (int i = 0; i < tracks_before; ++i) cost(i, accepted + i) = miss_cost;
  for (int j = 0; j < accepted; ++j) cost(tracks_before + j, j) = miss_cost;
  for (int i = 0; i < tracks_before; ++i) {
    const ObstacleTrack& track = tracks_[static_cast<std::size_t>(i)];
    Eigen::Matrix3d innovation_cov = track.position_covariance();
    innovation_cov.diagonal().array() += variance;
    const Eigen::LLT<Eigen::Matrix3d> factor(innovation_cov);
    if (factor.info() != Eigen::Success) continue;
    for (int j = 0; j < accepted; ++j) {
      const ObstacleDetection& detection = detection_at(j);
      if (!(std::abs(detection.radius - track.radius) <= params_.radius_gate)) continue;
      const Eigen::Vector3d innovation = detection.center - track.center;
      const double d2 = innovation.dot(factor.solve(innovation));
      if (d2 <= params_.association_gate) cost(i, j) = d2;
    }
  }
  const std::span<int> assignment(assignment_.data(), static_cast<std::size_t>(size));
  const double total = assigner_.solve(cost_, size, assignment);
  if (!std::isfinite(total)) {
    // Unreachable with the finite costs built above; if it happens, match nothing.
    for (int i = 0; i < tracks_before; ++i) assignment_[static_cast<std::size_t>(i)] = accepted + i;
  }

  // Matched tracks: the Kalman update with the Joseph form.
  for (int i = 0; i < tracks_before; ++i) {
    const int j = assignment_[static_cast<std::size_t>(i)];
    if (j >= accepted || cost(i, j) >= kForbidden) continue;
    const ObstacleDetection& detection = detection_at(j);
    ObstacleTrack& track = tracks_[static_cast<std::size_t>(i)];
    Eigen::Matrix3d innovation_cov = track.position_covariance();
    innovation_cov.diagonal().array() += variance;
    const Eigen::LLT<Eigen::Matrix3d> factor(innovation_cov);
    const Eigen::Matrix<double, 6, 3> p_ht = track.covariance.leftCols<3>();
    const Eigen::Matrix<double, 6, 3> gain = factor.solve(p_ht.transpose()).transpose();
    Vector6d state;
    state << track.center, track.velocity;
    state += gain * (detection.center - track.center);
    track.center = state.head<3>();
    track.velocity = state.tail<3>();
    Matrix6d i_minus_kh = Matrix6d::Identity();
    i_minus_kh.leftCols<3>() -= gain;
    track.covariance =
        i_minus_kh * track.covariance * i_minus_kh.transpose() + variance * gain * gain.transpose();
    symmetrise(track.covariance);
    track.radius = detection.radius;
    track.last_detection_time = time_;
    ++track.detections;
    track_updated_[static_cast<std::size_t>(i)] = 1;
    detection_matched_[static_cast<std::size_t>(j)] = 1;
    ++stats.matched;
  }

  // Unmatched detections start tracks, in detection order.
  for (int j = 0; j < accepted; ++j) {
    if (detection_matched_[static_cast<std::size_t>(j)]) continue;
    int slot = -1;
    if (live_ < params_.capacity) {
      slot = live_++;
    } else {
      // Every slot taken: replace the track longest without a detection, if it was not
      // updated in this scan (tracks started in this scan sit beyond tracks_before).
      double longest = -1.0;
      for (int i = 0; i < tracks_before; ++i) {
        const ObstacleTrack& track = tracks_[static_cast<std::size_t>(i)];
        if (track_updated_[static_cast<std::size_t>(i)]) continue;
        if (track.time_since_detection() > longest) {
          longest = track.time_since_detection();
          slot = i;
        }
      }
      if (slot >= 0) {
        track_updated_[static_cast<std::size_t>(slot)] = 1;
        ++stats.replaced;
      }
    }
    if (slot < 0) {
      ++stats.dropped;
      continue;
    }
    start_track(slot, detection_at(j));
    ++stats.started;
  }
  refresh_spheres();
  return stats;
}

void ObstacleTracker::refresh_spheres() {
  for (int i = 0; i < live_; ++i)
    spheres_[static_cast<std::size_t>(i)] = tracks_[static_cast<std::size_t>(i)].as_sphere();
}

}  // namespace sidestep
