// The perception step (obstacle sensor + tracker) allocates nothing after setup, through
// track starts, replacements when every slot is taken, and tracks ageing out.

#include "counting_allocator.hpp"  // the one include of this executable

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "sidestep/estimation/obstacle_tracker.hpp"
#include "sidestep/sim/obstacle_sensor.hpp"

namespace sidestep {
namespace {

using alloc_testing::AllocationGuard;

TEST(PerceptionStepAlloc, SensorDetectAndTrackerStepAllocateNothing) {
  SensingConfig config;
  config.range = 6.0;
  config.sigma = 0.05;
  ObstacleSensor sensor(config, 3, 3);
  TrackerParams params;
  params.capacity = 2;  // fewer slots than spheres: forces replacements
  params.max_detections = 3;
  params.max_age = 0.5;
  ObstacleTracker tracker(params);
  const std::vector<Sphere> truth = {
      Sphere{Eigen::Vector3d(0.0, 3.0, 0.0), Eigen::Vector3d::Zero(), 1.0},
      Sphere{Eigen::Vector3d(20.0, 0.0, 0.0), Eigen::Vector3d(-2.0, 0.0, 0.0), 1.0},
      Sphere{Eigen::Vector3d(3.0, 0.0, 0.0), Eigen::Vector3d(0.0, 0.0, 1.0), 0.5}};
  TrackerUpdateStats total;
  double sink = 0.0;  // uses every output, so nothing is optimised away
  AllocationGuard guard;
  for (int k = 0; k < 400; ++k) {
    const double t = 0.05 * k;
    const TrackerUpdateStats s = tracker.step(t, sensor.detect(t, Eigen::Vector3d::Zero(), truth));
    total.matched += s.matched;
    total.started += s.started;
    total.replaced += s.replaced;
    total.dropped += s.dropped;
    for (const ObstacleTrack& track : tracker.tracks()) {
      sink += track.nees(track.center, track.velocity) + track.position_std_bound();
    }
    sink += static_cast<double>(tracker.spheres().size());
  }
  EXPECT_EQ(guard.allocations(), 0u);
  // The run exercised what it claims to.
  EXPECT_GT(total.matched, 0);
  EXPECT_GT(total.started, 0);
  EXPECT_GT(total.replaced + total.dropped, 0);
  EXPECT_GT(tracker.tracks_lost(), 0u);
  EXPECT_TRUE(std::isfinite(sink));
}

}  // namespace
}  // namespace sidestep
