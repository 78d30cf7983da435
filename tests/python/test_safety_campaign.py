"""The safety campaign (scripts/campaign) in CI: 200 of its randomised flights.

The README's 10,000-flight figures come from `scripts/campaign` with its default size; this
runs the same command, with the same randomisation and seed, for its first 200 runs and
asserts the outcomes the campaign is there to show: no collision, at least 99 % of flights
reach their target, no input bound exceeded, and no solve over its deadline.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_two_hundred_randomised_flights_never_collide_and_reach_their_targets(tmp_path):
    out = tmp_path / "campaign"
    completed = subprocess.run(
        ["bash", str(REPO / "scripts" / "campaign"), "200", str(out)],
        env={**os.environ, "PYTHON": sys.executable},
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert completed.returncode == 0, completed.stderr
    stats = json.loads((out / "stats.json").read_text())
    with (out / "runs.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert stats["runs"] == len(rows) == 200

    # What was flown: 1-5 spheres, moving and static, start and target spread.
    spheres = [json.loads(r["scenario_json"])["obstacles"] for r in rows]
    assert {len(s) for s in spheres} == {1, 2, 3, 4, 5}
    speeds = [sum(v * v for v in sphere["velocity"]) ** 0.5 for s in spheres for sphere in s]
    assert 0.15 < sum(speed == 0.0 for speed in speeds) / len(speeds) < 0.45
    assert max(speeds) > 0.8
    assert len({r["noise_seed"] for r in rows}) == 200

    # What it must show.
    assert stats["collisions"] == 0
    assert all(r["collision"] == "false" for r in rows)
    assert stats["min_clearance_m"]["min"] > 0.0
    assert stats["reached"] >= 198, [r["run"] for r in rows if r["reached"] != "true"]
    assert stats["input_bound_violations"] == 0
    assert stats["deadline_misses"] == 0
    assert stats["collision_rate_upper"] < 0.015  # 0 in 200 at 95 %: 1.49 %
