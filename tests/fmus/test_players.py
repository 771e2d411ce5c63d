"""The AdasPlayer and DriverPlayer FMUs, each alone through fmpy (FMU2Slave).

The torques are checked against an independent reference: the coupled Riccati equations
integrated here with scipy's solve_ivp (DOP853, rtol 1e-12), or scipy's
solve_continuous_are where one player is silent.
"""
from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from fmus.common.vehicle_data import VehicleParams
from harness import open_fmu

ROOT = Path(__file__).resolve().parents[2]
INPUTS = ("beta", "psi_dot", "psi", "y", "delta", "delta_dot", "y_ref", "psi_ref", "psi_dot_ref", "alpha")
PLAYERS = {"AdasPlayer": "T_A", "DriverPlayer": "T_D"}


@pytest.fixture(scope="session")
def player_fmus(built_fmus) -> dict[str, Path]:
    return {name: built_fmus[name] for name in ("AdasPlayer", "DriverPlayer")}


@pytest.fixture(params=sorted(PLAYERS))
def player(request, player_fmus):
    fmu = open_fmu(player_fmus[request.param], request.param)
    fmu.name, fmu.output = request.param, PLAYERS[request.param]
    yield fmu
    fmu.close()


def reference_gains(Q_A, Q_D, R_A=1.0, R_D=1.0, T=1.5, vehicle=VehicleParams(), alpha_of=None, t0=0.0,
                    breaks=()):
    """K_A, K_D of the feedback Nash game by solve_ivp (written out here, not the project's)."""
    A, B = vehicle.matrices()
    b = B[:, None]
    F_A, F_D = b @ b.T / R_A, b @ b.T / R_D

    def f(s, y):
        P_A, P_D = y[:36].reshape(6, 6), y[36:].reshape(6, 6)
        a = None if alpha_of is None else alpha_of(s)
        qa, qd = (Q_A, Q_D) if a is None else ((1 - a) * Q_A, a * Q_D)
        dA = A.T @ P_A + P_A @ A - P_A @ F_A @ P_A - P_A @ F_D @ P_D - P_D @ F_D @ P_A + qa
        dD = A.T @ P_D + P_D @ A - P_D @ F_D @ P_D - P_D @ F_A @ P_A - P_A @ F_A @ P_D + qd
        return -np.concatenate((dA.ravel(), dD.ravel()))

    y = np.zeros(72)
    knots = [t0 + T] + sorted((x for x in breaks if t0 < x < t0 + T), reverse=True) + [t0]
    for a, c in zip(knots[:-1], knots[1:]):
        y = solve_ivp(f, (a, c), y, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    return (b.T @ y[:36].reshape(6, 6))[0] / R_A, (b.T @ y[36:].reshape(6, 6))[0] / R_D


Q_A = np.diag([0, 0, 0, 5.0, 0, 0])
Q_D = np.diag([0, 0, 20.0, 4.0, 0, 0])
X = dict(beta=0.01, psi_dot=-0.02, psi=0.03, y=0.4, delta=0.05, delta_dot=-0.1,
         y_ref=1.2, psi_ref=0.02, psi_dot_ref=0.004)


def tracking_error():
    x = np.array([X[n] for n in INPUTS[:6]])
    x_ref = np.array([0.0, X["psi_dot_ref"], X["psi_ref"], X["y_ref"], 0.0, 0.0])
    return x - x_ref


def expected(fmu, K_A, K_D):
    return -float((K_A if fmu.output == "T_A" else K_D) @ tracking_error())


def test_fmpy_validate_reports_no_problem(player_fmus):
    for path in player_fmus.values():
        assert validate_fmu(str(path)) == []


def test_interface(player):
    names = {v.name: v for v in player.md.modelVariables}
    for name in INPUTS:
        assert names[name].causality == "input" and names[name].type == "Real"
    out = names[player.output]
    assert out.causality == "output" and out.unit == "N.m"
    outputs = player.md.outputs
    expected_outputs = [player.output] + (["T_D_nash"] if player.output == "T_D" else [])
    assert [u.variable.name for u in outputs] == expected_outputs
    for u in outputs:
        assert sorted(v.name for v in u.dependencies) == sorted(INPUTS)
    for v in player.md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name
    for name in VehicleParams.FIELDS:
        assert names[name].causality == "parameter"
    for name in ("Q_A_y", "Q_D_psi", "R_A", "R_D", "S_A_y", "T_horizon"):
        assert names[name].causality == "parameter" and names[name].type == "Real"
    assert names["solver"].type == "Integer"


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.75, 1.0])
def test_constant_inputs_give_the_solver_torque_before_and_after_steps(player, alpha):
    player.initialize()
    player.set(alpha=alpha, **X)
    K_A, K_D = reference_gains((1 - alpha) * Q_A, alpha * Q_D)
    u = expected(player, K_A, K_D)
    (first,) = player.get(player.output)  # direct feedthrough: before any doStep
    assert first == pytest.approx(u, rel=1e-7, abs=1e-12)
    for k in range(3):
        player.slave.doStep(0.01 * k, 0.01)
        assert player.get(player.output)[0] == pytest.approx(u, rel=1e-7, abs=1e-12)
    if (alpha == 0.0 and player.output == "T_D") or (alpha == 1.0 and player.output == "T_A"):
        assert first == 0.0  # a player without authority applies nothing
    assert not player.errors()


def test_user_parameters_are_used(player):
    params = dict(Q_A_y=2.0, Q_A_psi=1.0, R_A=0.5, Q_D_y=1.0, Q_D_psi=8.0, Q_D_beta=3.0, R_D=2.0,
                  T_horizon=2.5, v=25.0, Jz=2000.0)
    player.initialize(**params)
    alpha = 0.4
    player.set(alpha=alpha, **X)
    qa, qd = np.diag([0, 0, 1.0, 2.0, 0, 0]), np.diag([3.0, 0, 8.0, 1.0, 0, 0])
    K_A, K_D = reference_gains((1 - alpha) * qa, alpha * qd, 0.5, 2.0, 2.5, VehicleParams(v=25.0, Jz=2000.0))
    assert player.get(player.output)[0] == pytest.approx(expected(player, K_A, K_D), rel=1e-7)


def test_infinite_horizon_with_one_player_silent_equals_care(player):
    player.initialize(solver=1)
    A, B = VehicleParams().matrices()
    for alpha, Q, active in ((0.0, Q_A, "T_A"), (1.0, Q_D, "T_D")):
        player.set(alpha=alpha, **X)
        K = (B[None, :] @ solve_continuous_are(A, B[:, None], Q, np.eye(1)))[0]
        u = player.get(player.output)[0]
        if player.output == active:
            assert u == pytest.approx(-float(K @ tracking_error()), rel=1e-8)
        else:
            assert u == 0.0


@pytest.mark.parametrize("stop", [None, 2.52])
def test_scheduled_horizon_anticipates_the_transition(player_fmus, stop):
    """solver = 2, linear transition 3 s -> 8 s: at t = 2.5 s the horizon already sees the
    driver's authority; the torque equals the reference with the schedule over the horizon,
    whether the experiment's stop time is open or 2.52 s (its map then covers 2.5-2.52 s)."""
    fmu = open_fmu(player_fmus["DriverPlayer"], "sched")
    try:
        fmu.initialize(start_time=2.5, stop_time=stop, solver=2, strategy=1, t_S=3.0, t_E=8.0)
        assert not fmu.errors(), fmu.log
        fmu.set(alpha=0.0, **X)  # alpha input not used: the schedule is

        def linear(s):
            return min(max((s - 3.0) / 5.0, 0.0), 1.0)

        for t in (2.5, 2.51, 2.52):
            K_A, K_D = reference_gains(Q_A, Q_D, alpha_of=linear, t0=t, breaks=(3.0, 8.0))
            u = fmu.get("T_D")[0]
            assert u != 0.0
            assert u == pytest.approx(-float(K_D @ tracking_error()), rel=1e-7)
            fmu.slave.doStep(t, 0.01)
    finally:
        fmu.close()


def _scheduled_facade(start, stop):
    from fmus.driver_player.driver_player_fmu import DriverPlayer

    fmu = DriverPlayer(instance_name="d", resources=str(ROOT / "fmus" / "driver_player"), visible=False)
    fmu.setup_experiment(start, stop)
    fmu.enter_initialization_mode()
    fmu.solver, fmu.strategy, fmu.t_S, fmu.t_E = 2, 1, 3.0, 8.0
    fmu.exit_initialization_mode()
    assert fmu.failed is None
    return fmu


def test_the_scheduled_map_covers_the_experiment_and_a_state_brings_its_own():
    """The player builds its scheduled map for the times of its experiment (fmi2SetupExperiment's
    start and stop). A state taken in one run restores into an instance set up for other times
    with the map of the run it was taken in (before, a state of a scheduled player that had built
    its map could not be read back where the map came from the process cache: "a function where
    this FMU has NoneType"). A forged span in the bytes builds no other map: the restored core
    is the state's; a text where the state holds a number is refused. Every instance's torque
    is the solve_ivp reference's."""
    from fmus.common import state_codec
    from fmus.common.fmi import Slave

    def linear(s):
        return min(max((s - 3.0) / 5.0, 0.0), 1.0)

    K_D = reference_gains(Q_A, Q_D, alpha_of=linear, t0=1.6, breaks=(3.0, 8.0))[1]
    e = tracking_error()
    first = _scheduled_facade(1.6, 3.0)
    assert first.core.schedule_map.covered == pytest.approx((1.6, 3.0), abs=1e-8)
    data = Slave._fmu_state_to_bytes(first._get_fmu_state())
    assert first._fmu_state_from_bytes(data) is not None  # its own state, its map from the cache now
    other = _scheduled_facade(5.0, None)
    assert other.core.schedule_map.covered == pytest.approx((5.0, 8.0), abs=1e-8)
    _, _, n = struct.unpack_from("<16sII", data)
    head, arrays = json.loads(data[24:24 + n]), data[24 + n:]

    def forged(**values):  # the state's bytes with these attributes' values
        h = json.loads(json.dumps(head))
        h["state"].update(values)
        text = json.dumps(h).encode()
        return struct.pack("<16sII", state_codec.MAGIC, state_codec.FORMAT, len(text)) + text + arrays

    for start in (1.6, 1e308, None, math.nan):  # the state's own, then forged ones
        other._set_fmu_state(other._fmu_state_from_bytes(forged(_span_start=start)))
        assert not [m for m in other.log_queue if m.status.name == "error"], start
        assert other.core.schedule_map.covered == pytest.approx((1.6, 3.0), abs=1e-8), start
        assert other.compute(e, 0.0)[0] == pytest.approx(-float(K_D @ e), rel=1e-7), start
    assert other._fmu_state_from_bytes(forged(_span_start="1.6")) is None  # a text where the state has a number
    assert "_span_start: a str where this FMU has a float" in other.log_queue[-1].msg
    fresh = _scheduled_facade(5.0, None)  # it has checked no step yet: None where the state has a number
    for name, value in (("_loop_h", "0.01"), ("_cached", 1.0), ("_point", "x"), ("failed", 3.0)):
        assert fresh._fmu_state_from_bytes(forged(**{name: value})) is None, name
        assert f"{name}: a {type(value).__name__} where this FMU holds" in fresh.log_queue[-1].msg, name
    assert fresh._fmu_state_from_bytes(data) is not None  # the state's own still sets
    assert first.compute(e, 0.0)[0] == pytest.approx(-float(K_D @ e), rel=1e-7)


def test_non_finite_input_fails_step_and_read_naming_the_input(player):
    player.initialize()
    player.set(alpha=0.5, **X)
    player.set(psi_ref=math.nan)
    with pytest.raises(FMICallException):
        player.slave.doStep(0.0, 0.01)
    assert any("psi_ref" in m and "nan" in m for m in player.errors()), player.log
    n = len(player.errors())
    with pytest.raises(FMICallException):
        player.get(player.output)
    assert any("psi_ref" in m for m in player.errors()[n:])
    player.set(psi_ref=X["psi_ref"])  # recovers once the input is valid again
    player.slave.doStep(0.0, 0.01)
    assert math.isfinite(player.get(player.output)[0])


def test_the_first_non_finite_input_is_named(player):
    player.initialize()
    player.set(alpha=0.5, **X)
    player.set(psi=math.inf, y_ref=-math.inf)  # the sum is NaN; psi comes first in the inputs
    with pytest.raises(FMICallException):
        player.get(player.output)
    assert any("input psi = inf" in m for m in player.errors()), player.log
    assert not any("y_ref" in m for m in player.errors()), player.log


def test_huge_finite_inputs_give_the_torque_of_their_tracking_error(player):
    # The inputs are checked by their sum, which overflows here although every input is
    # finite (y = y_ref = psi = psi_ref = 1e308): the tracking error is that of X with those
    # four errors 0, and the torque is the reference's for it, without any error logged.
    player.initialize()
    huge = dict(X, y=1e308, y_ref=1e308, psi=1e308, psi_ref=1e308)
    player.set(alpha=0.4, **huge)
    e = tracking_error()
    e[2] = e[3] = 0.0
    K_A, K_D = reference_gains(0.6 * Q_A, 0.4 * Q_D)
    want = -float((K_A if player.output == "T_A" else K_D) @ e)
    assert want != 0.0
    assert player.get(player.output)[0] == pytest.approx(want, rel=1e-7)
    assert not player.errors(), player.log
    player.slave.doStep(0.0, 0.01)


def test_alpha_out_of_range_is_an_error(player):
    player.initialize()
    player.set(alpha=1.5, **X)
    with pytest.raises(FMICallException):
        player.slave.doStep(0.0, 0.01)
    assert any("alpha" in m for m in player.errors())


@pytest.mark.parametrize("name, value", [("R_A", 0.0), ("Q_D_y", -1.0), ("T_horizon", 0.0), ("Js", -0.1)])
def test_invalid_parameters_are_refused(player, name, value):
    player.slave.setupExperiment(startTime=0.0)
    player.slave.enterInitializationMode()
    try:
        player.set(**{name: value})
    except FMICallException:
        pass
    assert any(name in m for m in player.errors()), player.log
    try:
        player.slave.exitInitializationMode()
    except FMICallException:
        pass
    with pytest.raises(FMICallException):
        player.slave.doStep(0.0, 0.01)


def test_adaptive_transition_is_not_schedulable(player_fmus):
    fmu = open_fmu(player_fmus["AdasPlayer"], "adaptive")
    try:
        try:
            fmu.initialize(solver=2, strategy=5)
        except FMICallException:
            pass
        assert any("adaptive" in m for m in fmu.errors()), fmu.log
    finally:
        fmu.close()


def test_an_exception_computing_the_outputs_is_an_error_naming_them_and_they_are_nan(monkeypatch):
    # the facade's one refresh call for all its computed outputs (Slave.computed_outputs): a
    # bug in it (not a bad input) is logged as an error naming both outputs, which read NaN,
    # and the instance goes on once the cause is gone
    from fmus.driver_player.driver_player_fmu import DriverPlayer
    from pythonfmu.enums import Fmi2Status

    fmu = DriverPlayer(instance_name="d", resources=str(ROOT / "fmus" / "driver_player"), visible=False)
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    fmu._fmi_bridge()
    vr = {v.name: ref for ref, v in fmu.vars.items()}
    for name, value in dict(alpha=0.5, **X).items():
        fmu._fmi_values[vr[name]] = value
    monkeypatch.setattr(fmu, "compute", lambda e, alpha: 1 / 0)
    fmu._fmi_refresh()
    assert math.isnan(fmu._fmi_values[vr["T_D"]]) and math.isnan(fmu._fmi_values[vr["T_D_nash"]])
    errors = [m.msg for m in fmu.log_queue if m.status == Fmi2Status.error]
    assert errors == ["d: outputs T_D, T_D_nash are undefined: ZeroDivisionError: division by zero"]
    monkeypatch.undo()
    fmu._fmi_refresh()
    K_A, K_D = reference_gains(0.5 * Q_A, 0.5 * Q_D)
    assert fmu._fmi_values[vr["T_D"]] == pytest.approx(-float(K_D @ tracking_error()), rel=1e-7)
