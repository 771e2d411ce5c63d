"""The steering loop as the co-simulation samples it (fmus/common/sampled.py), against
independent references: solve_ivp for the hold, the analytic first-order loop, and runs of the
model itself (in process and through the FMUs) at steps on both sides of the step the check
gives."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from fmus.common.player import PlayerCore, PlayerParams
from fmus.common.sampled import EXTRA_RATE, check_loop, zoh_matrices

#: a driver who damps the steering wheel's rate hard with a strong arm (the paper's vehicle
#: and ADAS): the continuous loop is stable, its fastest mode 323 1/s; sampled at 10 ms it is not
STIFF = {"Q_D_delta_dot": 50.0, "R_D": 0.3}


def test_zoh_of_two_inputs_is_the_held_inputs_integrated():
    """(Ad, Bd) of a random 4-state, 2-input system over h = 0.07 s against solve_ivp of
    xdot = A x + B u with u held (measured 3e-13)."""
    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(4, 4)), rng.normal(size=(4, 2))
    x0, u, h = rng.normal(size=4), rng.normal(size=2), 0.07
    Ad, Bd = zoh_matrices(A, B, h)
    ref = solve_ivp(lambda t, x: A @ x + B @ u, (0.0, h), x0, rtol=1e-13, atol=1e-15).y[:, -1]
    assert Bd.shape == (4, 2)
    assert np.abs(Ad @ x0 + Bd @ u - ref).max() < 1e-11 * np.abs(ref).max()


def test_a_first_order_loop_is_flagged_from_its_analytic_step_on():
    """xdot = -x + u, u = -k x: sampled every h the pole is z = e^-h (1 + k) - k; the loop is
    flagged where |z| exceeds e^(EXTRA_RATE h) (its continuous loop decays), from the root of
    e^-h (1 + k) - k = -e^(EXTRA_RATE h) on (brentq, no matrices). k = 400: that step is
    5.0 ms; check_loop's bisection finds it to 0.1 %."""
    A, B, k = np.array([[-1.0]]), np.array([[1.0]]), 400.0
    h_star = brentq(lambda h: math.exp(-h) * (1 + k) - k + math.exp(EXTRA_RATE * h), 1e-6, 0.1, xtol=1e-15)
    assert abs(h_star - math.log((k + 1) / (k - 1))) < 1.5e-6  # the margin moves it by 1.25 us
    loop = check_loop(A, B, [("k", np.array([[k]]))], 0.01)
    assert not loop.stable and loop.where == "k"
    assert abs(loop.radius - abs(math.exp(-0.01) * (1 + k) - k)) < 1e-9 * loop.radius
    assert abs(loop.rate - (1 + k)) < 1e-9 * k and abs(loop.growth - math.exp(-0.01 * (1 + k))) < 1e-15
    assert 0.999 * h_star <= loop.h_stable <= h_star
    assert check_loop(A, B, [("k", np.array([[k]]))], 0.999 * h_star).stable
    assert not check_loop(A, B, [("k", np.array([[k]]))], 1.001 * h_star).stable
    # the least stable of several is the one reported
    loops = [("slow", np.array([[10.0]])), ("fast", np.array([[k]])), ("none", np.array([[0.0]]))]
    assert check_loop(A, B, loops, 0.01).where == "fast"
    with pytest.raises(ValueError, match="h = 0"):
        check_loop(A, B, loops, 0.0)


def test_the_least_stable_of_many_first_order_loops_is_the_one_reported():
    """Random first-order loops xdot = a x + u, u = -k x (a in [-2, 1], k in [-300, 500]),
    shuffled: check_loop reports the one with the largest |z| / max(1, e^((a - k) h)), z =
    e^(a h) - k (e^(a h) - 1) / a, written out here; of equal ones the first; its flag is
    |z| > max(1, e^((a - k) h)) e^(EXTRA_RATE h). Among them loops that grow faster sampled than
    0 but slower than continuous (k < a), which are not flagged."""
    rng = np.random.default_rng(8)
    h = 0.01
    for trial in range(40):
        a = float(rng.uniform(-2.0, 1.0))
        ks = rng.uniform(-300.0, 500.0, 6)
        z = np.abs(np.exp(a * h) - ks * (np.exp(a * h) - 1.0) / a)
        growth = np.exp((a - ks) * h)
        ratio = z / np.maximum(1.0, growth)
        loop = check_loop(np.array([[a]]), np.array([[1.0]]), [(f"k{i}", np.array([[k]])) for i, k in enumerate(ks)], h)
        i = int(np.argmax(ratio))
        assert loop.where == f"k{i}", (trial, a, ks, ratio)
        assert abs(loop.radius - z[i]) < 1e-9 * z[i] and abs(loop.growth - growth[i]) < 1e-9 * growth[i]
        assert loop.stable == (z[i] <= max(1.0, growth[i]) * math.exp(EXTRA_RATE * h)), (trial, a, ks[i])
    twice = [("first", np.array([[400.0]])), ("second", np.array([[400.0]]))]
    assert check_loop(np.array([[-1.0]]), np.array([[1.0]]), twice, h).where == "first"
    for bad in (0.0, -0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="must be a finite number > 0 s"):
            check_loop(np.array([[-1.0]]), np.array([[1.0]]), twice, bad)


def test_a_slowly_growing_continuous_loop_is_not_flagged():
    """A finite-horizon loop may grow by itself (here xdot = 0.5 x + u, u = -0.2 x: e^(0.3 t));
    sampled, it grows as fast to first order: not the sampling's doing, not flagged. The
    unweighted integrator (A = 0, K = 0) keeps its eigenvalue 1: not flagged either."""
    loop = check_loop(np.array([[0.5]]), np.array([[1.0]]), [("k", np.array([[0.2]]))], 0.01)
    assert loop.stable and loop.radius > 1.0 and loop.h_stable == 0.01
    assert check_loop(np.zeros((1, 1)), np.ones((1, 1)), [("0", np.zeros((1, 1)))], 0.01).stable


def _runs(system, overrides, steps):
    """Algorithm 1 in process for ``overrides``, and its 10 s runs at each step of ``steps``."""
    from takeover.engine.reference import Algorithm1, component_values

    alg = Algorithm1(component_values(system, overrides))
    return alg, _simulate(alg, steps)


def _simulate(alg, steps):
    return {h: alg.simulate(int(round(10.0 / h)), h) for h in steps}


def test_the_check_is_the_run_on_both_sides_of_its_step(system_descriptions):
    """The stiff driver (STIFF) on the paper's system: the check finds the loop unstable at
    10 ms where the driver has full authority (alpha = 1), stable from 6.34 ms down. The
    model's own runs (Algorithm 1 in process) agree on both sides: 10 % above that step the
    driver's torque is at its saturation T_max (1000 N m) after t_E; 10 % below it, the run is
    the one of a 1 ms step (torque peak 10.4 against 10.2 N m; 2.6 N m from 0.1 s after t_E).
    The default driver's loop is stable at 10 ms, its torque small."""
    alg, _ = _runs(system_descriptions, STIFF, [])
    loop = alg.driver.sampled_loop(0.01)
    assert not loop.stable and loop.where == "alpha = 1" and 300 < loop.rate < 350
    assert loop == alg.adas.sampled_loop(0.01)  # both players play the same game
    h = loop.h_stable
    assert 0.006 < h < 0.007
    runs = _simulate(alg, [1.1 * h, 0.9 * h, 0.001])
    t_max, t_E = alg.human.T_max, alg.transition.t_E
    above, below, fine = (np.abs(runs[k]["DriverPlayer.T_D"]) for k in (1.1 * h, 0.9 * h, 0.001))
    after = [runs[k]["time"] > t_E + 0.1 for k in (1.1 * h, 0.9 * h, 0.001)]
    assert above[after[0]].max() == t_max  # from t_E on, the torque at its saturation
    # below the step the run is the 1 ms step's: its torque peak (10.2 N m, in the lane
    # change) to 2 %; from 0.1 s after t_E (where both ring as the driver takes full
    # authority, 9.0 and 7.3 N m) the largest torque to 0.2 N m (2.6 N m)
    assert below.max() < 0.02 * t_max and abs(below.max() - fine.max()) < 0.02 * fine.max()
    assert below[after[1]].max() < 3.0 and abs(below[after[1]].max() - fine[after[2]].max()) < 0.2
    default, runs = _runs(system_descriptions, {}, [0.01])
    assert default.driver.sampled_loop(0.01).stable
    assert np.abs(runs[0.01]["DriverPlayer.T_D"]).max() < 0.02 * t_max


def test_the_players_warn_in_our_master_and_in_fmpy_with_logging_on(runner, built_fmus):
    """Through the FMUs: the run completes (a warning, not an error) and its result carries
    both players' one-line warning, which names the step, the step that would do and R_D; a
    default run has none. In fmpy, the DriverPlayer alone logs it with status fmi2Warning when
    logging is on (a warning is a message of the log: with logging off the host gets none, as
    the FMI SDK's templates do)."""
    from fmpy import simulate_fmu

    result = runner.run(STIFF, stop_time=0.5)
    assert result.ok, result.failure
    assert [w.split(":")[0] for w in result.warnings] == ["AdasPlayer", "DriverPlayer"]
    for w in result.warnings:
        assert "sampled every 10 ms" in w and "6.34 ms or less" in w and "R_D = 0.3" in w and "\n" not in w
    assert result.summary()["warnings"] == list(result.warnings)
    plain = runner.run({}, stop_time=0.5)
    assert plain.ok and plain.warnings == () and "warnings" not in plain.summary()
    for logging_on in (False, True):
        messages = []
        simulate_fmu(str(built_fmus["DriverPlayer"]), start_values=dict(STIFF), stop_time=0.05,
                     output_interval=0.01, debug_logging=logging_on,
                     logger=lambda env, inst, status, cat, msg: messages.append((status, msg.decode())))
        warned = [m for s, m in messages if s == 1 and "is unstable" in m]
        assert len(warned) == (1 if logging_on else 0), messages


def test_the_panel_the_defaults_and_a_mild_driver_are_not_flagged(system_descriptions):
    """The study's ten panel drivers on the system (radius 0.985-0.988), the default game and a
    light-handed driver (R_D = 20): stable sampled at 10 ms over all of the authority."""
    from takeover.engine.reference import Algorithm1, component_values
    from takeover.study.sweep import Sweep

    system, seen = system_descriptions, set()
    for spec in Sweep(strategies=("step",), maneuvers=("LC",)).runs():
        if spec.driver not in seen:
            seen.add(spec.driver)
            loop = Algorithm1(component_values(system, spec.overrides)).driver.sampled_loop(0.01)
            assert loop.stable and loop.radius < 0.99, (spec.driver, loop)
    assert len(seen) == 10
    for params in (PlayerParams(), PlayerParams(R_D=20.0)):
        assert PlayerCore("D", params).sampled_loop(0.01).stable


def test_the_check_is_made_once_per_game_and_step():
    """Both players of a run, and every run of a driver, play the same game: the second core
    reuses the first's check (the same object); another step is checked anew."""
    first = PlayerCore("A", PlayerParams(R_D=7.0)).sampled_loop(0.01)
    other = PlayerCore("D", PlayerParams(R_D=7.0))
    assert other.sampled_loop(0.01) is first
    assert other.sampled_loop(0.005) is not first and other.sampled_loop(0.005).h == 0.005


def test_a_host_that_varies_its_step_is_warned_at_each_step_10_percent_longer(built_fmus):
    """The DriverPlayer in a host that changes its step (fmpy's FMU2Slave, logging on): warned at
    its first step (10 ms), not at a step up to 10 % longer (10.5 ms) nor at shorter ones, again
    at 20 ms (its own step and radius named); each step fmi2OK. At 4 ms and below, the loop is
    stable and there is no warning."""
    from harness import open_fmu

    def warnings_for(steps):
        fmu = open_fmu(built_fmus["DriverPlayer"], "DriverPlayer")
        try:
            fmu.initialize(**STIFF)
            t = 0.0
            for h in steps:
                fmu.slave.doStep(t, h)  # raises on a status other than fmi2OK / fmi2Warning
                t += h
            return [m for s, m in fmu.log if s == "warning"]
        finally:
            fmu.close()

    warned = warnings_for([0.01, 0.0105, 0.005, 0.01, 0.02, 0.02])
    assert [w.split("sampled every ")[1].split(" ms")[0] for w in warned] == ["10", "20"], warned
    assert warnings_for([0.004, 0.002, 0.004]) == []
