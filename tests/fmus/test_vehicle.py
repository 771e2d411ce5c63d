"""The Vehicle FMU alone, through fmpy, and its core, against independent references."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from scipy.linalg import expm

from fmus.common.errors import ParameterError
from fmus.common.vehicle_data import STATE_NAMES, VehicleParams
from fmus.vehicle.model import VehicleModel
from harness import open_fmu


@pytest.fixture
def vehicle(built_fmus):
    fmu = open_fmu(built_fmus["Vehicle"], "vehicle")
    yield fmu
    fmu.close()


def continuous_model(p: VehicleParams):
    """The appendix's matrices, written out again here (independently of the code)."""
    M, Jz, v, lf, lr, Cf, Cr, i_s, Js, Cs, Ds = (p.M, p.Jz, p.v, p.lf, p.lr, p.Cf, p.Cr, p.i_s,
                                                 p.Js, p.Cs, p.Ds)
    A = np.zeros((6, 6))
    A[0, :] = [-(Cf + Cr) / (M * v), (Cr * lr - Cf * lf) / (M * v * v) - 1.0, 0, 0, Cf / (M * v * i_s), 0]
    A[1, :] = [(Cr * lr - Cf * lf) / Jz, -(Cr * lr**2 + Cf * lf**2) / (Jz * v), 0, 0, Cf * lf / (Jz * i_s), 0]
    A[2, 1] = 1.0
    A[3, 0] = A[3, 2] = v
    A[4, 5] = 1.0
    A[5, 4], A[5, 5] = -Cs / Js, -Ds / Js
    B = np.zeros(6)
    B[5] = 1.0 / Js
    return A, B


def exact_step_response(A, B, u, times):
    """x(t) for x(0) = 0 and a constant input u, from one matrix exponential per instant."""
    aug = np.zeros((7, 7))
    aug[:6, :6], aug[:6, 6] = A, B
    return np.array([expm(aug * t)[:6, 6] * u for t in times])


def test_fmpy_validate_reports_no_problem(built_fmus):
    assert validate_fmu(str(built_fmus["Vehicle"])) == []


def test_every_variable_has_unit_and_description(vehicle):
    for v in vehicle.md.modelVariables:
        assert v.description, v.name
        assert v.unit, v.name


@pytest.mark.parametrize("h, n", [(0.01, 300), (0.0037, 500), (0.05, 80)])
def test_torque_step_matches_expm_at_every_communication_point(vehicle, h, n):
    """T_D + T_A = 0.8 N m from t = 0: the FMU equals expm of the continuous model to 1e-10."""
    vehicle.initialize()
    vehicle.set(T_D=0.5, T_A=0.3)
    out = []
    for k in range(n):
        vehicle.slave.doStep(k * h, h)
        out.append(vehicle.get(*STATE_NAMES))
    out = np.array(out)
    A, B = continuous_model(VehicleParams())
    ref = exact_step_response(A, B, 0.8, h * np.arange(1, n + 1))
    scale = np.abs(ref).max(axis=0)  # each state's own magnitude over the run
    rel = np.abs(out - ref).max(axis=0) / scale
    assert rel.max() < 1e-10, dict(zip(STATE_NAMES, rel))


def test_steady_state_yaw_rate_matches_single_track_gain(vehicle):
    """Constant steering-wheel angle: psi_dot = v / (l (1 + K v^2)) * delta / i_s (textbook)."""
    p = VehicleParams()
    T = 0.011  # N m; holds the wheel at delta = T / Cs = 0.01 rad in steady state
    vehicle.initialize()
    vehicle.set(T_D=T)
    h = 0.01
    for k in range(4000):  # 40 s: every mode has settled (slowest time constant < 2 s)
        vehicle.slave.doStep(k * h, h)
    psi_dot, delta = vehicle.get("psi_dot", "delta")
    l = p.lf + p.lr
    K = p.M / l**2 * (p.lr / p.Cf - p.lf / p.Cr)  # understeer gradient with axle stiffnesses
    gain = p.v / (l * (1.0 + K * p.v**2))
    assert delta == pytest.approx(T / p.Cs, rel=1e-9)
    assert psi_dot == pytest.approx(gain * (T / p.Cs) / p.i_s, rel=1e-9)


def test_outputs_valid_right_after_initialization(vehicle):
    x0 = dict(beta0=0.01, psi_dot0=-0.02, psi0=0.03, y0=0.5, delta0=0.2, delta_dot0=-0.1)
    vehicle.initialize(**x0)
    assert vehicle.get(*STATE_NAMES) == pytest.approx(list(x0.values()), abs=0)
    A, _ = continuous_model(VehicleParams())
    x = np.array(list(x0.values()))
    (a_y,) = vehicle.get("a_y")
    assert a_y == pytest.approx(VehicleParams().v * (A[0] @ x + x[1]), rel=1e-12)


def test_outputs_valid_before_initialization_ends(vehicle):
    # after instantiation the outputs already hold the defaults' values (the rest state)
    assert all(math.isfinite(v) for v in vehicle.get(*STATE_NAMES, "a_y", "s"))


@pytest.mark.parametrize("name, value", [("M", -1600.0), ("v", 0.0), ("Jz", 0.0), ("Cf", -1.0),
                                         ("Js", float("nan")), ("i_s", float("inf")), ("Ds", -0.3)])
def test_impossible_parameter_fails_initialization_naming_it(vehicle, name, value):
    vehicle.slave.setupExperiment(startTime=0.0)
    vehicle.slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        vehicle.set(**{name: value})
        vehicle.slave.exitInitializationMode()
    assert any(f"parameter {name} = " in m and repr(value) in m for m in vehicle.errors()), vehicle.log
    with pytest.raises(FMICallException):
        vehicle.slave.exitInitializationMode()
    assert any("initialization failed" in m and name in m for m in vehicle.errors()), vehicle.log


@pytest.mark.parametrize("torque", ["T_D", "T_A"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_torque_fails_do_step_and_keeps_the_state(vehicle, torque, value):
    vehicle.initialize()
    vehicle.set(T_D=0.2)
    for k in range(10):
        vehicle.slave.doStep(k * 0.01, 0.01)
    before = vehicle.get(*STATE_NAMES)
    vehicle.set(**{torque: value})
    with pytest.raises(FMICallException):
        vehicle.slave.doStep(0.1, 0.01)
    assert any(f"input {torque} = {value!r}" in m for m in vehicle.errors()), vehicle.log
    assert vehicle.get(*STATE_NAMES) == before
    # the host may go on once the input is valid again
    vehicle.set(**{torque: 0.0})
    vehicle.slave.doStep(0.1, 0.01)
    assert vehicle.get("delta") != before[4]


def test_core_caches_discrete_matrices_per_step_size():
    model = VehicleModel(VehicleParams())
    first = model.discrete(0.01)
    assert model.discrete(0.01) is first
    assert model.discrete(0.02) is not first
    for bad in (-0.01, 0.0, math.nan, math.inf):
        with pytest.raises(ParameterError, match="step_size"):
            model.discrete(bad)


def test_core_validates_every_vehicle_datum():
    for name in VehicleParams.FIELDS:
        with pytest.raises(ParameterError, match=f"parameter {name} = "):
            VehicleParams(**{name: -1.0}).validate()


@pytest.mark.parametrize("name", ["M", "Jz", "v", "lf", "lr", "Cf", "Cr", "i_s", "Js"])
@pytest.mark.parametrize("value", [0.0, -0.5, -2.0])
def test_data_that_must_be_positive_refuse_zero_and_negatives(name, value):
    with pytest.raises(ParameterError) as info:
        VehicleParams(**{name: value}).validate()
    assert info.value.name == name


def test_parameter_classes_are_keyword_only():
    """Positional data would be silently assigned in field order: refused."""
    from fmus.track.reference import ReferenceParams
    with pytest.raises(TypeError):
        VehicleParams(1600.0)
    with pytest.raises(TypeError):
        ReferenceParams(0)


def test_core_refuses_a_non_finite_initial_state():
    for i, name in enumerate(STATE_NAMES):
        x0 = np.zeros(6)
        x0[i] = math.nan if i % 2 else math.inf
        with pytest.raises(ParameterError) as info:
            VehicleModel(VehicleParams(), x0)
        assert info.value.name == f"{name}0"


# --- the core without FMU (the mutation run skips the FMU tests above) ----------------------
def test_core_lateral_acceleration_is_v_times_beta_dot_plus_psi_dot():
    """a_y = v (beta_dot + psi_dot), beta_dot from the appendix's matrices written out above."""
    p = VehicleParams()
    x = np.array([0.01, -0.02, 0.03, 0.5, 0.2, -0.1])
    A, _ = continuous_model(p)
    want = p.v * (A[0] @ x + x[1])
    assert abs(want) > 0.4 and VehicleModel(p, x).lateral_acceleration() == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("torque", ["T_D", "T_A"])
def test_core_non_finite_torque_is_named_and_keeps_the_state(torque):
    model = VehicleModel(VehicleParams())
    model.step(0.01, 0.2, 0.0)
    before = model.x.copy()
    with pytest.raises(ParameterError) as info:
        model.step(0.01, **{"T_D": 0.1, "T_A": 0.1, torque: math.inf})
    assert (info.value.name, info.value.kind) == (torque, "input")
    assert np.array_equal(model.x, before)


def test_core_torques_that_overflow_the_state_are_named_by_their_sum():
    """Each torque finite, their sum inf (1e308 + 1e308): refused as the input T_D + T_A = inf."""
    model = VehicleModel(VehicleParams())
    with pytest.raises(ParameterError) as info:
        model.step(0.01, 1e308, 1e308)
    assert (info.value.name, info.value.value) == ("T_D + T_A", math.inf)
    assert np.array_equal(model.x, np.zeros(6))


def test_field_bound_is_the_bound_validate_applies():
    """field_bound (the FMUs declare their parameters' min from it) is tight: its lower bound is
    refused where open, and the next number above it is accepted (Cs, Ds may be 0)."""
    from fmus.common.vehicle_data import field_bound
    for name in VehicleParams.FIELDS:
        lo, lo_open, words = field_bound(name)
        assert (lo, lo_open, words) == ((0.0, False, ">= 0") if name in ("Cs", "Ds") else (0.0, True, "> 0"))
        VehicleParams(**{name: math.nextafter(lo, math.inf)}).validate()
        if lo_open:
            with pytest.raises(ParameterError):
                VehicleParams(**{name: lo}).validate()
        else:
            VehicleParams(**{name: lo}).validate()
        with pytest.raises(ParameterError):
            VehicleParams(**{name: math.nextafter(lo, -math.inf)}).validate()


def test_core_refuses_an_initial_state_of_another_length():
    for n in (5, 7):
        with pytest.raises(ValueError, match=f"6 entries, got shape \\({n},\\)"):
            VehicleModel(VehicleParams(), np.zeros(n))
