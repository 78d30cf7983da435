#pragma once
// Multi-obstacle tracker (issue 4 item 2, SPEC 2 `sensing`): one constant-velocity Kalman
// filter per sphere, fed by centre detections, with global-nearest-neighbour association.
//
// Track state x = [c (3, m), v (3, m/s)] at the tracker's time t, covariance P (6 x 6).
//   Prediction over dt: F = [I dt I; 0 I], P <- F P F' + Q(dt) with the continuous white-noise
//   acceleration model (acceleration spectral density q^2, q = process_noise):
//     Q(dt) = q^2 [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I].
//   It is the exact integral of the continuous model, so one predict over 2 dt equals two
//   predicts over dt: tracks can be predicted to any time (a coasting track, a sensor at
//   another rate) without the result depending on how time was cut.
//   Update: z = c + n, n ~ N(0, sigma^2 I3) (H = [I3 0]), Joseph form as in ekf.hpp.
//
// Association, once per scan: cost d2_ij = nu' S^-1 nu (S = P_cc + R, chi-square with 3 dof)
// between track i and detection j; a pair is allowed when d2_ij <= association_gate and
// |r_j - r_i| <= radius_gate. The scan's assignment minimises the sum of d2 over matched
// pairs plus gate/2 per unmatched track and per unmatched detection (a pair is worth
// matching only inside the gate), solved exactly by the Hungarian method (LinearAssignment),
// so it does not depend on the order of the detections.
//
// Life of a track: an unmatched detection starts one at once (no confirmation delay: the
// controller must react to a new obstacle in the same step), with c = z, v = 0,
// P = diag(sigma^2 I, initial_velocity_std^2 I). A track that has had no detection for more
// than max_age (s) is dropped at the next predict. With every slot taken, a new detection
// replaces the track that has gone longest without one (if that one was not updated in
// this scan); otherwise it is dropped and counted.
//
// Allocation-free after setup (every buffer is sized by the capacities); no step throws.

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "sidestep/model/sphere.hpp"

namespace sidestep {

/// One obstacle detection, as the sensor delivers it (sim/obstacle_sensor.hpp).
struct ObstacleDetection {
  double time = 0.0;                               ///< time of the measurement (s)
  Eigen::Vector3d center{Eigen::Vector3d::Zero()};  ///< measured centre, inertial (m)
  double radius = 1.0;                             ///< measured radius (m), > 0
  /// Which true obstacle this came from (index into the simulator's list), for logging and
  /// tests only: the tracker never reads it. -1 when unknown.
  int truth_index = -1;
};

/// Upper bound of TrackerParams::capacity and max_detections: the assignment's cost matrix
/// is (capacity + max_detections) squared (at the bound, 2000 x 2000 doubles, 32 MB).
inline constexpr int kMaxTrackerSize = 1000;

struct TrackerParams {
  int capacity = 16;        ///< most live tracks, in [1, kMaxTrackerSize]
  /// Most detections one update takes (the rest are ignored), in [1, kMaxTrackerSize].
  int max_detections = 16;
  /// q, spectral density of the obstacle's white acceleration on each axis (m/s^2/sqrt(Hz),
  /// i.e. m s^-3/2): over dt the velocity random-walks by q sqrt(dt) (m/s). >= 0.
  double process_noise = 0.1;
  double measurement_sigma = 0.05;  ///< std of each detected centre coordinate (m), > 0
  double initial_velocity_std = 2.0;  ///< 1-sigma of a new track's velocity per axis (m/s), > 0
  /// A pair is allowed when its d2 (chi-square, 3 dof) is at most this: 11.34 at 99 %,
  /// 16.27 at 99.9 %. > 0.
  double association_gate = 16.27;
  /// A pair is allowed when the radii differ by at most this (m); infinity: radius ignored.
  double radius_gate = std::numeric_limits<double>::infinity();
  double max_age = 1.0;  ///< a track with no detection for longer than this is dropped (s), >= 0
};

/// One live track at the tracker's time.
struct ObstacleTrack {
  std::uint64_t id = 0;  ///< unique over the tracker's life, from 1
  double time = 0.0;     ///< time of the estimate (s)
  Eigen::Vector3d center{Eigen::Vector3d::Zero()};    ///< c(time) (m)
  Eigen::Vector3d velocity{Eigen::Vector3d::Zero()};  ///< v (m/s)
  double radius = 1.0;  ///< the last detected radius (m)
  /// P of [c, v] (6 x 6; m^2, m^2/s, m^2/s^2).
  Eigen::Matrix<double, 6, 6> covariance{Eigen::Matrix<double, 6, 6>::Identity()};
  double first_detection_time = 0.0;  ///< s
  double last_detection_time = 0.0;   ///< s
  int detections = 0;                 ///< updates so far, including the one that started it

  /// P_cc, the centre's covariance (3 x 3, m^2); what a margin is inflated with.
  Eigen::Matrix3d position_covariance() const { return covariance.topLeftCorner<3, 3>(); }
  /// sqrt of the largest eigenvalue of P_cc (m): the centre's 1-sigma along its worst axis.
  double position_std_bound() const;
  /// Time since the track started (s).
  double age() const { return time - first_detection_time; }
  /// Time since the last detection (s); 0 right after an update.
  double time_since_detection() const { return time - last_detection_time; }
  /// The track as a Sphere in SPEC 1's t = 0 convention: center0 = c(time) - v time, so
  /// center_at(t') = c(time) + v (t' - time).
  Sphere as_sphere() const { return Sphere{center - time * velocity, velocity, radius}; }
  /// (x - truth)' P^-1 (x - truth) for x = [c, v] (-), chi-square with 6 dof if consistent.
  double nees(const Eigen::Vector3d& true_center, const Eigen::Vector3d& true_velocity) const;
};

/// What one update() did.
struct TrackerUpdateStats {
  int detections = 0;  ///< detections taken (at most max_detections, stamped at time())
  int stale_detections = 0;  ///< ignored: not stamped at time(), or not finite
  int matched = 0;     ///< detections that updated a track
  int started = 0;     ///< tracks started (including ones that replaced a stale track)
  int replaced = 0;    ///< stale tracks replaced by a new one because every slot was taken
  int dropped = 0;     ///< unmatched detections with no slot for a track
};

/// Minimum-cost assignment on a square matrix (the Hungarian method in its shortest
/// augmenting path form, O(n^3)). Workspace sized at construction; solve allocates nothing.
class LinearAssignment {
 public:
  /// Throws std::invalid_argument when max_size < 1 (setup only).
  explicit LinearAssignment(int max_size);

  /// For the n x n top-left block of cost (finite entries), writes row_to_column[i], the
  /// column assigned to row i, for i < n, and returns the total cost (NaN, row_to_column
  /// unspecified, if a cost is not finite). n <= max_size and row_to_column.size() >= n are
  /// the caller's responsibility.
  double solve(const Eigen::Ref<const Eigen::MatrixXd>& cost, int n, std::span<int> row_to_column);

  int max_size() const { return max_size_; }

 private:
  int max_size_;
  // 1-based, as in the textbook form; index 0 is the virtual start column/row.
  std::vector<double> row_potential_;     // n + 1
  std::vector<double> column_potential_;  // n + 1
  std::vector<int> column_owner_;         // n + 1: the row matched to column j, 0 = none
  std::vector<int> previous_column_;      // n + 1
  std::vector<double> min_slack_;         // n + 1
  std::vector<char> column_used_;         // n + 1
};

class ObstacleTracker {
 public:
  /// Throws std::invalid_argument on a parameter outside its documented range (setup only).
  /// No tracks; clock at time (s).
  explicit ObstacleTracker(const TrackerParams& params, double time = 0.0);

  /// Predicts every track to t (s) and drops those with no detection for more than max_age.
  /// A t before time() is ignored (returns false).
  bool predict(double t);

  /// Associates detections taken at time() with the tracks, updates the matched ones and
  /// starts tracks from the rest. Detections stamped more than kTimeTolerance away from
  /// time(), or not finite, are ignored; beyond max_detections, too.
  TrackerUpdateStats update(std::span<const ObstacleDetection> detections);

  /// predict(t), then update(detections): one sensor scan at t.
  TrackerUpdateStats step(double t, std::span<const ObstacleDetection> detections) {
    predict(t);
    return update(detections);
  }

  /// Drops every track (ids keep counting); clock at time (s). A non-finite time leaves the
  /// clock where it was and returns false (the tracks are dropped all the same): a NaN clock
  /// would have taken detections of any time stamp.
  bool reset(double time = 0.0);

  /// Live tracks, in slot order (a new track takes the next free slot, or the slot of the
  /// track it replaced; identify tracks by id); valid until the next predict/update/reset.
  std::span<const ObstacleTrack> tracks() const {
    return {tracks_.data(), static_cast<std::size_t>(live_)};
  }
  /// The live tracks as Spheres (ObstacleTrack::as_sphere, same order), ready for
  /// Controller::step; valid until the next predict/update/reset.
  std::span<const Sphere> spheres() const {
    return {spheres_.data(), static_cast<std::size_t>(live_)};
  }

  double time() const { return time_; }
  const TrackerParams& params() const { return params_; }
  /// Tracks dropped so far because they went max_age without a detection.
  std::uint64_t tracks_lost() const { return tracks_lost_; }

  static constexpr double kTimeTolerance = 1e-9;  ///< s

 private:
  void start_track(int slot, const ObstacleDetection& detection);
  void remove_track(int slot);
  void refresh_spheres();

  TrackerParams params_;
  double time_ = 0.0;
  int live_ = 0;
  std::uint64_t next_id_ = 1;
  std::uint64_t tracks_lost_ = 0;
  std::vector<ObstacleTrack> tracks_;  // capacity; the first live_ are live
  std::vector<Sphere> spheres_;        // capacity

  // Association workspace.
  std::vector<int> detection_index_;  // max_detections: the accepted detections' indices
  std::vector<char> detection_matched_;  // max_detections: updated a track in this scan
  std::vector<char> track_updated_;   // capacity: updated in this scan
  Eigen::MatrixXd cost_;              // (capacity + max_detections) squared
  std::vector<int> assignment_;       // capacity + max_detections
  LinearAssignment assigner_;
};

}  // namespace sidestep
