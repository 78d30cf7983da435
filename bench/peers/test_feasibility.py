"""Tests of feasibility.py against answers known without it. Run from bench/peers:
bench/.venv/bin/python -m unittest test_feasibility (bench/peers/run --smoke runs it)."""

import unittest

import numpy as np

import feasibility
import ocp
from test_ocp import make_case

TS = 0.05


def case_with_sphere(center, radius, N=5):
    case = make_case(N=N, spheres=[{"center": list(center), "velocity": [0.0, 0.0, 0.0],
                                    "radius": radius}])
    return case


def least_violation(case, step=0, random_plans=1):
    solvers, bounds = feasibility.feasibility_solvers(case)
    return feasibility.least_violation(case, step, solvers, bounds, random_plans)


class LeastViolation(unittest.TestCase):
    def test_a_shell_around_the_first_predicted_position_cannot_be_left(self):
        # p_1 = p_0 + ts v_0 does not depend on the inputs. With the sphere centred there,
        # c_1 = (r + r_s)^2 for every plan, and no stage can be deeper than the centre, so the
        # least violation is exactly (r + r_s)^2 = 1.5^2.
        case = case_with_sphere([0.0, 0.0, 0.0], 1.0)
        x0 = case.states[0]
        case.centers0[0] = x0[0:3] + TS * x0[3:6]
        best = least_violation(case)
        self.assertAlmostEqual(best["s"], 1.5 ** 2, delta=1e-9)
        # The returned plan is in the box and scores what is reported.
        u = np.asarray(best["u"])
        self.assertTrue(np.all(u >= np.tile(case.u_min, case.N) - 1e-12))
        self.assertTrue(np.all(u <= np.tile(case.u_max, case.N) + 1e-12))
        self.assertAlmostEqual(float(ocp.constraints(case, 0, u).max()), best["s"], delta=1e-12)

    def test_a_distant_sphere_leaves_a_negative_violation_no_worse_than_any_start(self):
        case = case_with_sphere([0.0, 8.0, 1.0], 1.0)
        best = least_violation(case)
        hover = float(ocp.constraints(case, 0, case.hover()).max())
        self.assertLess(best["s"], 0.0)
        self.assertLessEqual(best["s"], hover)

    def test_a_shell_the_drone_can_steer_out_of_is_found_feasible(self):
        # The shell reaches 2 cm past the last stage of the hover plan (1 s, N = 20), whose
        # path runs towards the sphere (+y): climbing 0.25 m in that second clears it (full
        # thrust gives ~1 m), so the least violation must be <= 0.
        case = case_with_sphere([0.0, 0.0, 0.0], 1.0, N=20)
        case.states[0] = [0.0, -2.0, 1.0, 0.0, 0.5, 0.0, 0.0, 0.0]  # level, 0.5 m/s along +y
        hover_path = ocp.rollout(case, case.states[0], case.hover())
        case.centers0[0] = hover_path[-1, 0:3] + np.array([0.0, 1.48, 0.0])
        self.assertGreater(float(ocp.constraints(case, 0, case.hover()).max()), 0.0)
        best = least_violation(case)
        self.assertLessEqual(best["s"], 0.0)


if __name__ == "__main__":
    unittest.main()
