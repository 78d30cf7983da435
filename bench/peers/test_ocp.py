"""Tests of ocp.py, the one model/cost/constraint definition every solver is scored by and
the peers' problems are built from. Run: bench/.venv/bin/python -m unittest test_ocp
(from bench/peers; bench/peers/run --smoke runs it). sidestep's own cost of its plans is
checked against ocp.cost in peers.py solve as well (to 1e-9, every step)."""

import json
import math
import tempfile
import unittest
from pathlib import Path

import numpy as np

import ocp


def make_case(N=5, spheres=None, velocity_weight=0.0, input_weight=0.0):
    spheres = spheres if spheres is not None else [
        {"center": [0.0, 3.0, 1.0], "velocity": [0.0, 0.5, 0.0], "radius": 1.0}]
    return ocp.Case({
        "name": "test", "N": N, "dt": 0.05, "integrator": "euler",
        "model": {"name": "thrust_attitude", "drag": [0.1, 0.1, 0.2], "gain": [1.0, 1.0],
                  "tau": [0.5, 0.5], "gravity": 9.81},
        "weights": {"position": 3.0, "velocity": velocity_weight, "input": input_weight,
                    "terminal_position": 10.0, "terminal_velocity": 0.0},
        "input_min": [5.0, -0.35, -0.35], "input_max": [13.5, 0.35, 0.35],
        "input_reference": [9.81, 0.0, 0.0], "safety_margin": 0.5, "spheres": spheres,
        "target": [2.0, 10.0, 5.0],
        "solver": {"tolerance": 1e-5, "constraint_tolerance": 1e-3, "max_iterations": 500,
                   "time_limit": 0.05, "method": "newton"},
        "times": [0.0, 0.05],
        "states": [[0.0, -2.0, 1.0, 0.2, 0.2, 0.1, 1.0, 0.5],
                   [0.01, -1.99, 1.0, 0.2, 0.21, 0.1, 0.9, 0.45]],
    })


def write_inputs(folder):
    """For the command-line tests of the tools: a cases file holding make_case() and a file
    that is not JSON, in `folder`; returns their paths."""
    cases = Path(folder) / "cases.json"
    cases.write_text(json.dumps({"cases": [make_case().data]}))
    not_json = Path(folder) / "bad.json"
    not_json.write_text("{")
    return cases, not_json


class Model(unittest.TestCase):
    def test_hover_at_rest_is_an_equilibrium(self):
        case = make_case()
        x = np.array([1.0, 2.0, 3.0, 0, 0, 0, 0, 0])
        np.testing.assert_allclose(ocp.euler_step(case, x, np.array([9.81, 0, 0])), x, atol=1e-15)

    def test_euler_step_matches_the_spec_equations_by_hand(self):
        case = make_case()
        x = np.array([0.0, 0.0, 0.0, 1.0, -1.0, 0.5, 0.2, -0.1])
        u = np.array([12.0, 0.3, -0.2])
        ts = 0.05
        vx = 1.0 + ts * (math.cos(0.2) * math.sin(-0.1) * 12.0 - 0.1 * 1.0)
        vy = -1.0 + ts * (-math.sin(0.2) * 12.0 - 0.1 * -1.0)
        vz = 0.5 + ts * (math.cos(0.2) * math.cos(-0.1) * 12.0 - 0.2 * 0.5 - 9.81)
        phi = 0.2 + ts * (0.3 - 0.2) / 0.5
        theta = -0.1 + ts * (-0.2 + 0.1) / 0.5
        expected = [ts * 1.0, ts * -1.0, ts * 0.5, vx, vy, vz, phi, theta]
        np.testing.assert_allclose(ocp.euler_step(case, x, u), expected, rtol=1e-14, atol=1e-15)

    def test_cost_sums_stage_and_terminal_terms(self):
        # From rest at the target with hover inputs nothing moves: the cost is 0; one metre
        # off in x it is (N qp + qN) * 1 m^2.
        case = make_case(N=4)
        case.states[0] = np.concatenate([case.target, np.zeros(5)])
        hover = case.hover()
        self.assertEqual(ocp.cost(case, 0, hover), 0.0)
        case.states[0][0] += 1.0
        self.assertAlmostEqual(ocp.cost(case, 0, hover), 4 * 3.0 + 10.0, places=12)

    def test_violation_is_the_keep_out_depth_in_square_metres(self):
        # A sphere whose centre sits on the hover path at every stage: c = (r + r_s)^2.
        case = make_case(N=3, spheres=[{"center": [2.0, 10.0, 5.0], "velocity": [0, 0, 0],
                                        "radius": 1.0}])
        case.states[0] = np.concatenate([case.target, np.zeros(5)])
        self.assertAlmostEqual(ocp.violation(case, 0, case.hover()), 1.5 ** 2, places=12)
        np.testing.assert_allclose(ocp.constraints(case, 0, case.hover()), [2.25] * 3)

    def test_stage_centres_move_with_the_sphere(self):
        case = make_case(N=2)
        centers = case.stage_centers(1.0)  # c0 + w (t0 + k ts), k = 1, 2
        np.testing.assert_allclose(centers[:, 0, :], [[0, 3 + 0.5 * 1.05, 1], [0, 3 + 0.5 * 1.1, 1]])

    def test_input_box_repeats_the_stage_box_for_every_stage(self):
        case = make_case(N=4)
        lo, hi = case.input_box()
        self.assertEqual(lo.shape, (ocp.NU * 4,))
        self.assertEqual(hi.shape, (ocp.NU * 4,))
        for k in range(4):
            np.testing.assert_array_equal(lo[3 * k:3 * k + 3], [5.0, -0.35, -0.35])
            np.testing.assert_array_equal(hi[3 * k:3 * k + 3], [13.5, 0.35, 0.35])

    def test_load_case_names_the_file_and_what_is_wrong(self):
        with tempfile.TemporaryDirectory() as tmp:
            cases, not_json = write_inputs(tmp)
            self.assertEqual(ocp.load_case(str(cases)).name, "test")
            self.assertEqual(ocp.load_case(str(cases), "test").N, 5)
            for path, name, message in [(str(not_json), None, "not a peer_cases file"),
                                        (str(cases), "nope", "no case named nope")]:
                with self.assertRaises(ocp.CaseFileError) as raised:
                    ocp.load_case(path, name)
                self.assertIn(path, str(raised.exception))
                self.assertIn(message, str(raised.exception))

    def test_shift_repeats_the_last_stage(self):
        case = make_case(N=3)
        u = np.arange(9.0)
        np.testing.assert_array_equal(ocp.shift(case, u), [3, 4, 5, 6, 7, 8, 6, 7, 8])


class CasadiProblems(unittest.TestCase):
    def setUp(self):
        self.case = make_case(N=6, velocity_weight=0.5, input_weight=0.2, spheres=[
            {"center": [0.0, 3.0, 1.0], "velocity": [0.0, 0.5, 0.0], "radius": 1.0},
            {"center": [1.0, -1.0, 1.0], "velocity": [0.1, 0.0, 0.0], "radius": 0.5}])
        rng = np.random.default_rng(3)
        lo, hi = np.tile(self.case.u_min, 6), np.tile(self.case.u_max, 6)
        self.u = lo + (hi - lo) * rng.random(lo.size)

    def test_single_shooting_equals_the_scoring_functions(self):
        import casadi as ca
        u, p, f, c = ocp.casadi_single_shooting(self.case)
        fun = ca.Function("f", [u, p], [f, c])
        for step in (0, 1):
            fv, cv = fun(self.u, self.case.parameters(step))
            self.assertAlmostEqual(float(fv), ocp.cost(self.case, step, self.u), delta=1e-9)
            np.testing.assert_allclose(np.array(cv).ravel(), ocp.constraints(self.case, step, self.u),
                                       rtol=1e-12, atol=1e-12)

    def test_multiple_shooting_at_the_rollout_has_no_defects_and_the_same_cost(self):
        import casadi as ca
        w, p, f, g, lbg, ubg = ocp.casadi_multiple_shooting(self.case)
        fun = ca.Function("f", [w, p], [f, g])
        xs = ocp.rollout(self.case, self.case.states[1], self.u)
        fv, gv = fun(np.concatenate([self.u, xs[1:].ravel()]), self.case.parameters(1))
        gv = np.array(gv).ravel()
        nd = ocp.NX * self.case.N
        np.testing.assert_allclose(gv[:nd], 0.0, atol=1e-12)
        np.testing.assert_allclose(gv[nd:], ocp.constraints(self.case, 1, self.u), rtol=1e-12, atol=1e-12)
        self.assertAlmostEqual(float(fv), ocp.cost(self.case, 1, self.u), delta=1e-9)
        self.assertEqual(len(lbg), nd + self.case.num_constraints)


if __name__ == "__main__":
    unittest.main()
