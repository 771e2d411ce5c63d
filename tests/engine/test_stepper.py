"""The master's native tick (takeover/engine/stepper.c) against its Python loop: the FMUs get
the same FMI calls with the same values, so the records agree bit for bit, and a failing call
stops both at the same tick with the same Failure. The Python loop itself is checked against
the in-process reference and an independent one elsewhere (test_master.py,
test_independent_reference.py); here it is the reference of the native tick."""
from __future__ import annotations

import numpy as np
import pytest

from takeover.engine import stepper
from takeover.engine.master import GaussSeidel, Jacobi

TYPICAL = {"DriverPlayer.t_react": 1.5, "DriverPlayer.T_ready": 1.0, "DriverPlayer.tau_delay": 0.2,
           "DriverPlayer.T_nm": 0.11, "DriverPlayer.noise_sd": 0.1, "DriverPlayer.noise_tc": 0.2,
           "DriverPlayer.T_max": 15.0}
CASES = {
    "DLC adaptive, GS": ({"Track.maneuver": 1, "strategy": 5}, "gauss-seidel", None),
    "LC sigmoid, typical driver, GS": ({"Track.maneuver": 0, "strategy": 3, **TYPICAL}, "gauss-seidel", 6.0),
    "DLC readiness, typical driver, Jacobi": ({"Track.maneuver": 1, "strategy": 7, **TYPICAL}, "jacobi", None),
    "DLC scheduled horizon, Jacobi": ({"Track.maneuver": 1, "strategy": 1, "AdasPlayer.solver": 2,
                                       "DriverPlayer.solver": 2}, "jacobi", 5.0),
}


def python_loop(monkeypatch):
    monkeypatch.setenv("TAKEOVER_STEPPER", "python")
    assert stepper.runners() is None and "TAKEOVER_STEPPER=python" in stepper.status()


def test_the_native_tick_is_built_and_used(runner):
    assert stepper.status().startswith("native"), stepper.status()
    gs = GaussSeidel(runner.master)
    exchange, step = gs.native_tick()
    # the plans, not the Python loop's methods (a bound method equals another of the same)
    assert exchange != gs.exchange and step != gs.step_all


@pytest.mark.parametrize("overrides,ordering,stop", CASES.values(), ids=CASES.keys())
def test_native_tick_and_python_loop_agree_bit_for_bit(runner, monkeypatch, overrides, ordering, stop):
    native = runner.run(overrides, ordering=ordering, stop_time=stop)
    python_loop(monkeypatch)
    python = runner.run(overrides, ordering=ordering, stop_time=stop)
    assert native.ok and python.ok, (native.failure, python.failure)
    assert native.record.columns == python.record.columns and native.record.n == python.record.n > 100
    np.testing.assert_array_equal(native.record.data, python.record.data)
    assert np.ptp(native.record["Vehicle.y"]) > 0.5  # a run that did something


FAULTS = [(comp, fault, t, ordering) for comp in ("DriverPlayer", "AdasPlayer")
          for fault, t in (("fail_at", 0.5), ("nan_at", 0.0), ("raise_at", 0.27))
          for ordering in ("gauss-seidel", "jacobi")]


@pytest.mark.parametrize("comp,fault,t_fault,ordering", FAULTS)
def test_a_failing_call_stops_both_the_same_way(mock_runner, monkeypatch, comp, fault, t_fault, ordering):
    """A refused doStep, a NaN output and a getter that raises (fmi2GetReal's error), inside a
    mock player (pythonfmu's own export library: called with the GIL released)."""
    overrides = {f"{comp}.{fault}": t_fault, "Track.maneuver": 1}
    assert GaussSeidel(mock_runner.master).plan([]) is not None  # the native tick runs the mocks too
    native = mock_runner.run(overrides, ordering=ordering)
    python_loop(monkeypatch)
    python = mock_runner.run(overrides, ordering=ordering)
    assert native.failure is not None and str(native.failure) == str(python.failure)
    assert native.failure.component == comp and abs(native.failure.time - t_fault) < 0.011
    assert native.record.n == python.record.n
    np.testing.assert_array_equal(native.record.data, python.record.data)


def test_python_loop_where_the_native_tick_cannot_run(runner, monkeypatch, tmp_path):
    m = runner.master
    for algorithm in (GaussSeidel(m), Jacobi(m)):
        assert algorithm.plan([]) is not None
    # a manipulator acts between the calls of an exchange
    monkeypatch.setattr(m, "manipulator", object())
    assert GaussSeidel(m).plan([]) is None
    monkeypatch.undo()
    # a call wrapped in Python (a test's injected fault, a profiler) must be called
    vehicle = m.index["Vehicle"]
    monkeypatch.setattr(vehicle, "doStep", lambda *a: vehicle.raw_calls[0](*a))
    gs = GaussSeidel(m)
    assert gs.native_tick() == (gs.exchange, gs.step_all)
    monkeypatch.undo()
    # no library built: the Python loop, and the status says why
    monkeypatch.setattr(stepper, "NATIVE_OUT", tmp_path)
    monkeypatch.setattr(stepper, "_loaded", {})
    assert stepper.runners() is None and "is not built" in stepper.status()
    assert runner.run({"Track.maneuver": 1}, stop_time=0.2).ok
