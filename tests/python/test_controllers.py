"""Nmpc, LinearMpc and Ekf one step at a time: the simulator's own blocks."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import sidestep
from conftest import SCENARIOS


def true_states(result, attitude=True):
    tr = result.trajectory
    names = ["px", "py", "pz", "vx", "vy", "vz"] + (["roll", "pitch"] if attitude else [])
    return np.column_stack([tr[n] for n in names])


def test_nmpc_replays_the_simulators_controller_bit_for_bit(static_scenario):
    # Without an estimator or guidance the simulator hands the NMPC the true state, the
    # scenario's spheres and the target: a Python loop over the logged states must reproduce
    # every logged input, status and iteration count exactly (same warm starts).
    scenario = static_scenario.replace(
        {"name": "replay", "duration": 3.0, "estimator": {"type": "none"}, "guidance": {"type": "none"}}
    )
    result = sidestep.simulate(scenario)
    tr = result.trajectory
    d = scenario.to_dict()
    nmpc = sidestep.Nmpc(scenario)
    assert (nmpc.nx, nmpc.nu, nmpc.horizon, nmpc.max_obstacles) == (8, 3, 14, 1)
    target = np.array(d["target"]["position"])
    for k, x in enumerate(true_states(result)):
        step = nmpc.step(x, tr["t"][k], target, d["obstacles"])
        np.testing.assert_array_equal(step.u, [tr["u1"][k], tr["u2"][k], tr["u3"][k]], err_msg=f"step {k}")
        assert step.status == tr["status"][k] and step.iterations == tr["iterations"][k]
        np.testing.assert_array_equal(step.predicted_positions, result.predictions[k])


def test_nmpc_plan_keeps_every_stage_out_of_the_inflated_moving_sphere(static_scenario):
    scenario = static_scenario.replace({"name": "single", "estimator": {"type": "none"}})
    nmpc = sidestep.Nmpc(scenario, max_obstacles=2)
    ts, r_s = scenario.dt, scenario.to_dict()["safety_margin"]
    # Flying at 2 m/s toward a sphere 2.2 m ahead that moves toward the drone.
    x = np.array([0.0, 0.0, 2.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    sphere = np.array([[0.0, 3.6, 2.0, 1.0, 0.0, -0.5, 0.0]])
    t = 0.4  # the centre at t = 0.4 is [0, 3.4, 2]
    step = nmpc.step(x, t, [0.0, 10.0, 2.0], sphere)
    for _ in range(5):  # let the warm start settle, as in a loop
        step = nmpc.step(x, t, [0.0, 10.0, 2.0], sphere)
    assert step.u.shape == (3,) and step.u.dtype == np.float64
    assert step.predicted_positions.shape == (15, 3) and step.predicted_positions.dtype == np.float64
    bounds = scenario.to_dict()["controller"]["input_bounds"]
    assert np.all(step.u >= bounds["min"]) and np.all(step.u <= bounds["max"])
    stages = np.arange(1, nmpc.horizon + 1)
    centres = sphere[0, :3] + (t + stages * ts)[:, None] * sphere[0, 4:]
    distance = np.linalg.norm(step.predicted_positions[1:] - centres, axis=1)
    keep_out = 1.0 + r_s
    # The constraint holds to its tolerance, 1e-3 m^2 on ||p - c||^2: 0.2 mm on 2.5 m.
    assert np.all(distance**2 >= keep_out**2 - 1e-3 - 1e-9), distance.min()
    assert step.constraint_violation <= 1e-3
    np.testing.assert_array_equal(step.predicted_positions[0], x[:3])
    # The same step without the sphere flies straight through where it was.
    free = sidestep.Nmpc(scenario).step(x, t, [0.0, 10.0, 2.0])
    assert np.min(np.linalg.norm(free.predicted_positions[1:] - centres, axis=1)) < keep_out


def test_obstacle_forms_agree_and_bad_arguments_raise(static_scenario):
    scenario = static_scenario.replace({"name": "forms", "estimator": {"type": "none"}})
    x = np.array([0.0, -2.0, 1.0, 0.2, 0.2, 0.1, 0.0, 0.0])
    as_dicts = sidestep.Nmpc(scenario).step(x, 0.0, [2, 10, 5], [{"center": [0, 8, 2], "radius": 2.0}])
    as_rows4 = sidestep.Nmpc(scenario).step(x, 0.0, [2, 10, 5], np.array([[0, 8, 2, 2.0]]))
    np.testing.assert_array_equal(as_dicts.u, as_rows4.u)
    nmpc = sidestep.Nmpc(scenario)
    with pytest.raises(ValueError, match="x must have shape"):
        nmpc.step(x[:6], 0.0, [2, 10, 5])
    with pytest.raises(ValueError, match="at most 1"):
        nmpc.step(x, 0.0, [2, 10, 5], np.zeros((2, 7)) + [0, 8, 2, 1, 0, 0, 0])
    with pytest.raises(ValueError, match=r"\(N\+1, 3\)"):
        nmpc.step(x, 0.0, np.zeros((4, 3)))
    per_stage = nmpc.step(x, 0.0, np.tile([2.0, 10.0, 5.0], (nmpc.horizon + 1, 1)))
    assert per_stage.predicted_positions.shape == (nmpc.horizon + 1, 3)
    with pytest.raises(ValueError, match="needs linear_mpc"):
        sidestep.LinearMpc(scenario)
    with pytest.raises(ValueError, match="needs nmpc"):
        sidestep.Nmpc(SCENARIOS / "linear-free.yaml")


def test_bad_values_and_sphere_mappings_raise_with_what_is_wrong(static_scenario):
    scenario = static_scenario.replace({"name": "values", "estimator": {"type": "none"}})
    x = np.array([0.0, -2.0, 1.0, 0.2, 0.2, 0.1, 0.0, 0.0])
    nmpc = sidestep.Nmpc(scenario, max_obstacles=2)
    cases = [
        # A negative radius used to fly as a sphere of |r + margin|; NaN gave a silent fallback.
        (dict(obstacles=[[0, 0.5, 1, -5, 0, 0, 0]]), r"obstacles\[0\]: radius must be > 0, got -5"),
        (dict(obstacles=[[0, 8, 2, 2], [0, 8, np.nan, 2]]), r"obstacles\[1\] is not finite"),
        (dict(x=np.where(np.arange(8) == 3, np.nan, x)), r"x\[3\] is not finite"),
        (dict(t=np.inf), "t is not finite"),
        (dict(target=[2, np.nan, 5]), "target is not finite"),
        (dict(target=np.zeros((4, 3))), r"got shape \(4, 3\)"),
        (dict(target="abc"), "target must be"),
        # A misspelt key used to leave the sphere static.
        (dict(obstacles=[{"center": [0, 6, 1], "radius": 2, "velocty": [0, -10, 0]}]),
         r"obstacles\[0\]: unknown key 'velocty'"),
        (dict(obstacles=[{"center": [0, 6, 1]}]), r"obstacles\[0\]: radius is missing"),
        (dict(obstacles=[{"center": [0, 6], "radius": 1}]), r"obstacles\[0\].center must have shape \(3,\)"),
        (dict(obstacles=[{"center": [0, 6, 1], "radius": "2"}]), r"obstacles\[0\].radius must be a number"),
        (dict(obstacles=[{"center": [0, 6, 1], "radius": 1}, [0, 6, 1, 1]]), r"obstacles\[1\] must be a mapping"),
    ]
    for change, message in cases:
        arguments = dict(x=x, t=0.0, target=[2, 10, 5], obstacles=None) | change
        with pytest.raises(ValueError, match=message):
            nmpc.step(**arguments)
    # After the refusals the controller still plans, and rows from a generator are read once.
    rows = [[0, 8, 2, 2.0], [4, 4, 4, 0.5]]
    from_list = sidestep.Nmpc(scenario, max_obstacles=2).step(x, 0.0, [2, 10, 5], rows)
    from_generator = sidestep.Nmpc(scenario, max_obstacles=2).step(x, 0.0, [2, 10, 5], (r for r in rows))
    np.testing.assert_array_equal(from_list.u, from_generator.u)
    assert np.all(np.isfinite(nmpc.step(x, 0.0, [2, 10, 5], rows).u))
    for bad in (2.7, True, "3", -1, 10**7):
        with pytest.raises(ValueError, match="max_obstacles must be an integer in"):
            sidestep.Nmpc(scenario, max_obstacles=bad)


def test_one_controller_shared_by_threads_takes_turns(tmp_path):
    # Two threads stepping one Nmpc used to corrupt the heap (its solve runs without the GIL):
    # run in a child process, so that a crash fails this test instead of ending pytest.
    script = f"""
import threading, numpy as np, sidestep
s = sidestep.load_scenario({str(SCENARIOS / "static-obstacle.yaml")!r})
m = sidestep.Nmpc(s)
x0 = np.array([0, -2, 1, 0.2, 0.2, 0.1, 1.0, 0.5])
bad = []
def work(k):
    for i in range(150):
        step = m.step(x0, 0.05 * i, [2, 10, 5], [[0, 8, 2, 2, 0, 0, 0]] if (i + k) % 2 else None)
        if not np.all(np.isfinite(step.u)) or step.predicted_positions.shape != (m.horizon + 1, 3):
            bad.append(i)
        if i % 50 == 0:
            m.reset()
threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
[t.start() for t in threads]
[t.join() for t in threads]
print("bad", len(bad))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["bad", "0"]


def test_linear_mpc_replays_the_simulator_and_honours_its_bounds():
    result = sidestep.simulate(SCENARIOS / "linear-free.yaml")
    tr = result.trajectory
    mpc = sidestep.LinearMpc(SCENARIOS / "linear-free.yaml")
    assert (mpc.nx, mpc.horizon) == (6, 8)
    bounds = result.scenario.to_dict()["controller"]["input_bounds"]
    target = result.scenario.to_dict()["target"]["position"]
    saturated = 0
    for k, x in enumerate(true_states(result, attitude=False)):
        step = mpc.step(x, target)
        np.testing.assert_array_equal(step.u, [tr["u1"][k], tr["u2"][k], tr["u3"][k]], err_msg=f"step {k}")
        assert step.status == tr["status"][k] == "converged"
        assert np.all(step.u >= np.array(bounds["min"]) - 1e-15) and np.all(step.u <= np.array(bounds["max"]) + 1e-15)
        saturated += int(np.any(np.isclose(np.abs(step.u), bounds["max"])))
        np.testing.assert_array_equal(step.predicted_positions[0], x[:3])
    assert saturated > 0  # the bounds were active: the check above is not vacuous


def test_ekf_on_the_double_integrator_is_the_textbook_kalman_filter():
    # GIVEN a linear model, no gate, no wind: the EKF must equal a Kalman filter written here.
    dt, q, sigma = 0.1, 0.3, 0.2
    ekf = sidestep.Ekf("double_integrator", dt, process_noise=q, gnss_sigma=sigma,
                       initial_std_position=0.5, initial_std_velocity=0.4)
    assert ekf.integrator == "exact"
    eye = np.eye(3)
    a = np.block([[eye, dt * eye], [np.zeros((3, 3)), eye]])
    b = np.vstack([dt**2 / 2 * eye, dt * eye])
    big_q = q**2 * b @ b.T
    h = np.hstack([eye, np.zeros((3, 3))])
    r = sigma**2 * eye
    x = np.array([1.0, 2.0, 3.0, 0.1, 0.0, -0.1])
    p = np.diag([0.25] * 3 + [0.16] * 3)
    ekf.reset(x)
    rng = np.random.default_rng(4)
    for k in range(60):
        u = rng.normal(size=3)
        fix = rng.normal(size=3) + x[:3] if k % 3 else None  # every third step without a fix
        step = ekf.step(u, fix)
        x, p = a @ x + b @ u, a @ p @ a.T + big_q
        if fix is not None:
            s = h @ p @ h.T + r
            gain = p @ h.T @ np.linalg.inv(s)
            innovation = fix - h @ x
            assert step.nis == pytest.approx(innovation @ np.linalg.solve(s, innovation), rel=1e-9)
            x, p = x + gain @ innovation, (np.eye(6) - gain @ h) @ p
            assert step.status == "accepted"
        else:
            assert step.status == "no_fix" and np.isnan(step.nis)
        np.testing.assert_allclose(step.x, x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(step.covariance, p, rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(step.position_std, np.sqrt(np.diag(p)[:3]), rtol=1e-8)
    assert step.x.shape == (6,) and step.covariance.shape == (6, 6) and step.x.dtype == np.float64


def test_ekf_from_scenario_tracks_the_simulators_filter(static_scenario):
    # The simulator's filter starts from a perturbed state drawn inside the simulator; fed the
    # same inputs and fixes, a filter with the same settings forgets its different start and
    # converges onto the logged estimate. One with other settings does not.
    result = sidestep.simulate(static_scenario, seed=5)
    tr = result.trajectory
    states = true_states(result)
    u = np.column_stack([tr["u1"], tr["u2"], tr["u3"]])
    fixes = np.column_stack([tr["gnss_px"], tr["gnss_py"], tr["gnss_pz"]])
    logged = np.column_stack([tr["est_px"], tr["est_py"], tr["est_pz"], tr["est_vx"], tr["est_vy"], tr["est_vz"]])

    def replay(ekf):
        ekf.reset(states[0])
        out = []
        for k in range(len(states)):
            fix = None if np.isnan(fixes[k, 0]) else fixes[k]
            step = ekf.step(u[k - 1] if k else None, fix)
            out.append(step.x[:6])
        return np.abs(np.array(out) - logged)

    same = replay(sidestep.Ekf.from_scenario(static_scenario))
    late = tr["t"] >= 15.0
    assert same[late].max() < 2e-4, same[late].max()
    other = replay(sidestep.Ekf("thrust_attitude", static_scenario.dt, process_noise=0.3))
    assert other[late].max() > 10 * same[late].max()


def test_ekf_rejects_a_glitch_then_resets_to_gnss_after_five_seconds(static_scenario):
    # GIVEN the simulator's filter hovering at the origin, converged on 3 s of exact fixes
    ekf = sidestep.Ekf.from_scenario(static_scenario)
    hover = np.array([9.81, 0.0, 0.0])
    ekf.reset(np.zeros(8))
    assert ekf.step(None, np.zeros(3)).status == "accepted"
    for _ in range(1, 60):  # t = 0.05 .. 2.95 s
        assert ekf.step(hover, np.zeros(3)).status == "accepted"
    # WHEN every fix from t = 3 s on is 20 m off
    statuses = [ekf.step(hover, np.array([20.0, 0.0, 0.0])).status for _ in range(120)]
    # THEN they are rejected until 5 s have passed since the last accepted fix (t = 2.95 s):
    # the fix at t = 7.95 s resets the position to GNSS, and the next ones are accepted.
    assert statuses[:99] == ["rejected"] * 99
    assert statuses[99] == "reset" and ekf.reset_count == 1
    assert statuses[100:] == ["accepted"] * 20
    assert ekf.x[0] == pytest.approx(20.0, abs=0.5)
    with pytest.raises(ValueError):
        ekf.step(np.zeros(2))
    with pytest.raises(ValueError):
        sidestep.Ekf("thrust_attitude", integrator="exact")


def test_ekf_refuses_bad_arguments_instead_of_dropping_fixes_or_storing_them():
    ekf = sidestep.Ekf("double_integrator", 0.1)
    ekf.reset(np.zeros(6))
    for sigma in (0.0, -1.0, np.nan, np.inf):  # a sigma of 0 used to drop the fix as "invalid"
        with pytest.raises(ValueError, match="sigma must be finite and > 0"):
            ekf.update(np.zeros(3), sigma=sigma)
    with pytest.raises(ValueError, match="position must have shape"):
        ekf.update([0.0, 0.0])
    assert ekf.update([np.nan, 0.0, 0.0]).status == "invalid"  # a bad fix is data, not an error
    asymmetric = np.eye(6)
    asymmetric[0, 1] = 1.0
    for covariance, message in ((-np.eye(6), "positive definite"), (np.full((6, 6), np.nan), "not finite"),
                                (asymmetric, "symmetric")):
        with pytest.raises(ValueError, match=message):
            ekf.reset(np.zeros(6), covariance=covariance)
    with pytest.raises(ValueError, match="x0 is not finite"):
        ekf.reset(np.full(6, np.nan))
    with pytest.raises(ValueError, match="u is not finite"):
        ekf.predict([np.nan, 0.0, 0.0])
    for keyword in ({"process_noise": "0.1"}, {"dt": "0.05"}, {"nis_gate": None}, {"estimate_wind": 1}):
        with pytest.raises(ValueError, match="must be"):
            sidestep.Ekf("double_integrator", **({"dt": 0.1} | keyword))
    # The refusals left the filter as it was: it still fuses a good fix.
    ekf.reset(np.zeros(6), covariance=np.eye(6))
    assert ekf.update([0.1, 0.0, 0.0]).status == "accepted"
