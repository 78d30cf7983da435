"""Tests of feasibility.py against answers known without it. Run from bench/peers:
bench/.venv/bin/python -m unittest test_feasibility (bench/peers/run --smoke runs it)."""

import json
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

import numpy as np

import feasibility
import ocp
from test_ocp import make_case, write_inputs

HERE = Path(__file__).resolve().parent


def case_with_sphere(center, radius, N=5, velocity=(0.0, 0.0, 0.0)):
    return make_case(N=N, spheres=[{"center": list(center), "velocity": list(velocity),
                                    "radius": radius}])


def least_violation(case, step=0, random_plans=2):
    solvers, bounds = feasibility.feasibility_solvers(case)
    return feasibility.least_violation(case, step, solvers, bounds, random_plans)


class LeastViolation(unittest.TestCase):
    def test_a_sphere_rising_under_the_drone_is_best_escaped_at_full_thrust(self):
        # Level, at rest, the attitude references fixed at 0 (u_min = u_max): the thrust only
        # lifts, and every z_k grows with every thrust, so full thrust at every stage
        # maximises every stage's height at once. The sphere rises faster (5 m/s) than the
        # drone can climb, so no plan clears it, and the least violation is the full-thrust
        # plan's. None of the starts is that plan (hover, the midpoint and the braking plan
        # have less thrust, random plans are below the maximum), so IPOPT must find it.
        case = case_with_sphere([0.0, -2.0, -2.0], 1.0, N=10, velocity=(0.0, 0.0, 5.0))
        case.states[0] = [0.0, -2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        case.u_min[1:] = 0.0
        case.u_max[1:] = 0.0
        full_thrust = case.input_box()[1]
        expected = float(ocp.constraints(case, 0, full_thrust).max())
        self.assertGreater(expected, 0.1)  # infeasible: the test is about the optimum
        for name, start in feasibility.starts(case, 0, 2).items():
            self.assertGreater(float(ocp.constraints(case, 0, start).max()), expected + 1e-3,
                               name)
        best = least_violation(case)
        self.assertAlmostEqual(best["s"], expected, delta=1e-7)
        self.assertIn("/", best["start"])  # found by a solve, not a start
        # u_{N-1} moves no position (explicit Euler), so only the first N - 1 thrusts count.
        np.testing.assert_allclose(best["u"][0:3 * (case.N - 1):3], case.u_max[0], atol=1e-5)

    def test_a_shell_no_start_clears_is_cleared_by_a_solve(self):
        # The drone flies level at 1 m/s along +y towards a sphere 1.85 m ahead (keep-out
        # radius 1.5 m; N = 20, 1 s). Every start flies into the shell (the braking plan least,
        # by 0.22 m^2); braking and climbing together clear it (s* = -0.09 m^2 when written).
        case = case_with_sphere([0.0, 0.0, 0.0], 1.0, N=20)
        case.states[0] = [0.0, -2.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        case.centers0[0] = [0.0, -2.0 + 1.85, 1.0]
        for name, start in feasibility.starts(case, 0, 2).items():
            self.assertGreater(float(ocp.constraints(case, 0, start).max()), 0.2, name)
        best = least_violation(case)
        self.assertLess(best["s"], -0.05)
        u = np.asarray(best["u"])
        lo, hi = case.input_box()
        self.assertTrue(np.all(u >= lo - 1e-12))
        self.assertTrue(np.all(u <= hi + 1e-12))
        self.assertAlmostEqual(float(ocp.constraints(case, 0, u).max()), best["s"], delta=1e-12)

    def test_a_shell_around_the_first_predicted_position_is_its_keep_out_radius_squared(self):
        # p_1 = p_0 + ts v_0 does not depend on the inputs: with the sphere centred there,
        # c_1 = (r + r_s)^2 for every plan and no stage is deeper.
        case = case_with_sphere([0.0, 0.0, 0.0], 1.0)
        x0 = case.states[0]
        case.centers0[0] = x0[0:3] + case.ts * x0[3:6]
        self.assertAlmostEqual(least_violation(case)["s"], 1.5 ** 2, delta=1e-9)


class CommandLine(unittest.TestCase):
    def run_tool(self, *args):
        return subprocess.run([sys.executable, str(HERE / "feasibility.py"), *args],
                              capture_output=True, text=True, check=False)

    def test_bad_input_exits_2_with_a_message(self):
        with tempfile.TemporaryDirectory() as tmp:
            cases, not_json = write_inputs(tmp)
            no_spheres = Path(tmp) / "empty.json"
            no_spheres.write_text(json.dumps({"cases": [make_case(spheres=[]).data]}))
            for args, message in [
                ([str(Path(tmp) / "missing.json")], "not a peer_cases file"),
                ([str(not_json)], "not a peer_cases file"),
                ([str(cases), "--case", "nope"], "no case named nope"),
                ([str(cases), "--steps", "1-0"], "need 0 <= A <= B"),
                ([str(cases), "--steps", "x"], "must be A-B or K"),
                ([str(cases), "--steps", "0-5"], "need 0 <= A <= B"),
                ([str(cases), "--random", "-1"], "--random must be >= 0"),
                ([str(cases), "--out", str(Path(tmp) / "no" / "such.json")], "no such folder"),
                ([str(no_spheres)], "has no spheres"),
            ]:
                result = self.run_tool(*args)
                self.assertEqual(result.returncode, 2, (args, result.stderr))
                self.assertIn(message, result.stderr, args)

    def test_one_step_prints_its_row_and_writes_the_results(self):
        with tempfile.TemporaryDirectory() as tmp:
            cases = Path(tmp) / "cases.json"
            cases.write_text(json.dumps({"cases": [make_case().data]}))
            out = Path(tmp) / "out.json"
            result = self.run_tool(str(cases), "--steps", "1", "--random", "0", "--out", str(out))
            self.assertEqual(result.returncode, 0, result.stderr)
            self.assertIn("   1   0.05", result.stdout)
            steps = json.loads(out.read_text())["steps"]
            self.assertEqual([s["step"] for s in steps], [1])
            self.assertEqual(len(steps[0]["inputs"]), 3 * 5)


if __name__ == "__main__":
    unittest.main()
