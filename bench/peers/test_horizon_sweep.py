"""Tests of horizon_sweep.py. Run from bench/peers:
bench/.venv/bin/python -m unittest test_horizon_sweep (bench/peers/run --smoke runs it, with
SIDESTEP_PEER_CASES set to the peer_cases it built, which the end-to-end test needs)."""

import json
import os
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

import horizon_sweep
from test_ocp import make_case, write_inputs

HERE = Path(__file__).resolve().parent
PEER_CASES = os.environ.get("SIDESTEP_PEER_CASES", "")


def run_tool(*args):
    return subprocess.run([sys.executable, str(HERE / "horizon_sweep.py"), *args],
                          capture_output=True, text=True, cwd=HERE)


class SweepCases(unittest.TestCase):
    def test_every_horizon_gets_the_same_states_and_times_and_only_its_n_changes(self):
        case = make_case(N=5).data
        before = json.dumps(case, sort_keys=True)
        cases = horizon_sweep.sweep_cases(case, [3, 8], steps=None)
        self.assertEqual([c["name"] for c in cases], ["test-n3", "test-n8"])
        self.assertEqual([c["N"] for c in cases], [3, 8])
        for c in cases:
            rest = {k: v for k, v in c.items() if k not in ("name", "N")}
            self.assertEqual(rest, {k: v for k, v in case.items() if k not in ("name", "N")})
        self.assertEqual(json.dumps(case, sort_keys=True), before)  # not modified

    def test_steps_keeps_the_first_states(self):
        case = make_case(N=5).data
        cases = horizon_sweep.sweep_cases(case, [4], steps=1)
        self.assertEqual(cases[0]["states"], case["states"][:1])
        self.assertEqual(cases[0]["times"], case["times"][:1])


class CommandLine(unittest.TestCase):
    def test_bad_input_exits_2_with_a_message(self):
        with tempfile.TemporaryDirectory() as tmp:
            cases, not_json = write_inputs(tmp)

            def cases_file(name, content):
                path = Path(tmp) / name
                path.write_text(json.dumps(content))
                return str(path)

            not_a_list = cases_file("five.json", {"cases": 5})
            not_a_case = cases_file("one.json", {"cases": [1]})
            no_states = make_case().data
            no_states["states"], no_states["times"] = [], []
            no_states = cases_file("empty.json", {"cases": [no_states]})
            rk4 = dict(make_case().data, integrator="rk4")
            rk4 = cases_file("rk4.json", {"cases": [rk4]})
            tool = sys.executable  # an executable; the checks before the replay come first
            for args, message in [
                ([str(Path(tmp) / "missing.json"), tool], "not a peer_cases file"),
                ([str(not_json), tool], "not a peer_cases file"),
                ([not_a_list, tool], "not a peer_cases file"),
                ([not_a_case, tool], "not a peer_cases file"),
                ([no_states, tool], "need as many, at least one"),
                ([rk4, tool], "only thrust_attitude with euler"),
                ([str(cases), tool, "--case", "nope"], "no case named nope"),
                ([str(cases), tool, "--horizons", "10,x"], "must be integers"),
                ([str(cases), tool, "--horizons", "10,10"], "distinct integers >= 1"),
                ([str(cases), tool, "--horizons", "0,5"], "distinct integers >= 1"),
                ([str(cases), tool, "--repeats", "0"], "--repeats must be >= 1"),
                ([str(cases), tool, "--steps", "0"], "--steps must be >= 1"),
                ([str(cases), tool, "--steps", "3"], "has 2 states"),
                ([str(cases), str(Path(tmp) / "nothing")], "not an executable"),
                ([str(cases), tool, "--out", str(Path(tmp) / "no" / "such.json")], "no such folder"),
            ]:
                result = run_tool(*args, *([] if "--case" in args else ["--case", "test"]))
                self.assertEqual(result.returncode, 2, (args, result.stderr))
                self.assertIn(message, result.stderr, args)
                self.assertNotIn("Traceback", result.stderr, args)

    @unittest.skipUnless(PEER_CASES, "SIDESTEP_PEER_CASES (the peer_cases program) is not set")
    def test_two_horizons_solve_the_same_states_to_ipopts_cost(self):
        with tempfile.TemporaryDirectory() as tmp:
            cases = Path(tmp) / "cases.json"
            cases.write_text(json.dumps({"cases": [make_case(N=5).data]}))
            out = Path(tmp) / "sweep.json"
            result = run_tool(str(cases), PEER_CASES, "--case", "test", "--horizons", "4,8",
                              "--repeats", "1", "--out", str(out))
            self.assertEqual(result.returncode, 0, result.stderr)
            self.assertEqual(sorted(p.name for p in Path(tmp).iterdir()), ["cases.json", "sweep.json"])
            doc = json.loads(out.read_text())
            self.assertEqual(doc["ipopt_settings"]["form"], "multiple")
            self.assertTrue(doc["ipopt_settings"]["warm_duals"])
            rows = doc["rows"]
            self.assertEqual([r["N"] for r in rows], [4, 8])
            for r in rows:
                self.assertEqual(r["steps"], 2)
                for solver in ("sidestep", "ipopt"):
                    self.assertEqual(r[solver]["converged_fraction"], 1.0, (r["N"], solver))
                    self.assertGreater(r[solver]["median_ms"], 0.0)
                    self.assertGreaterEqual(r[solver]["mean_iterations"], 1.0)
                self.assertAlmostEqual(r["ipopt_over_sidestep"],
                                       r["ipopt"]["median_ms"] / r["sidestep"]["median_ms"])
                # Two independent solvers, one cost function: the same optimum.
                self.assertLess(abs(r["cost_gap_percent"]), 1e-3, r)
            for solver in ("sidestep", "ipopt"):
                self.assertIsNone(rows[0][solver]["growth"])
                self.assertAlmostEqual(rows[1][solver]["growth"],
                                       rows[1][solver]["median_ms"] / rows[0][solver]["median_ms"])
            # A longer horizon sums more stage costs of a flight that has not arrived.
            self.assertGreater(rows[1]["sidestep"]["mean_cost"], rows[0]["sidestep"]["mean_cost"])
            # The table's rows: N, then sidestep's median as written.
            table = {int(line.split()[0]): float(line.split()[1]) for line in result.stdout.splitlines()
                     if line.split() and line.split()[0] in ("4", "8")}
            self.assertEqual(sorted(table), [4, 8])
            for r in rows:
                self.assertAlmostEqual(table[r["N"]], r["sidestep"]["median_ms"], places=3)


if __name__ == "__main__":
    unittest.main()
