"""The Arbiter FMU alone, through fmpy, against docs/model.md section 5 as the independent
reference (tests/independent_reference.py) writes it."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from harness import open_fmu
from independent_reference import alpha_of

ROOT = Path(__file__).resolve().parents[2]
STRATEGIES = ["step", "linear", "cooperative", "sigmoid", "exponential", "adaptive"]  # index = Integer value
H = 0.01


def expected(strategy, t, t_S=3.0, t_E=8.0, k=10.0, lam=3.0, k1=0.5, k2=2.0, e_y=0.0, e_psi=0.0):
    """The driver's authority of docs/model.md section 5 (with the corrected sigmoid), from the
    tests' independent reference, which shares no code with the product."""
    return float(alpha_of(strategy, t, e_y, e_psi, t_S, t_E, k, lam, k1, k2))


@pytest.fixture(scope="module")
def arbiter_fmu(built_fmus) -> Path:
    return built_fmus["Arbiter"]


@pytest.fixture
def arbiter(arbiter_fmu):
    fmu = open_fmu(arbiter_fmu, "arbiter")
    yield fmu
    fmu.close()


def alpha(fmu) -> float:
    return fmu.get("alpha")[0]


def test_fmpy_validate_reports_no_problem(arbiter_fmu):
    assert validate_fmu(str(arbiter_fmu)) == []


def test_interface(arbiter):
    var = arbiter.var
    assert var["strategy"].type == "Integer" and var["strategy"].start == "5"
    assert "0 step, 1 linear, 2 cooperative, 3 sigmoid, 4 exponential, 5 adaptive" in var["strategy"].description
    units = {"t_S": "s", "t_E": "s", "k": "1", "lambda": "1", "k1": "1/m", "k2": "1/rad", "y": "m",
             "psi": "rad", "y_ref": "m", "psi_ref": "rad", "alpha": "1"}
    for name, unit in units.items():
        assert var[name].unit == unit, name
        assert var[name].description, name
    starts = {"t_S": 3.0, "t_E": 8.0, "k": 10.0, "lambda": 3.0, "k1": 0.5, "k2": 2.0}
    for name, start in starts.items():
        assert float(var[name].start) == start, name
    # alpha depends directly on the four inputs (the adaptive strategy)
    (alpha_out,) = [o for o in arbiter.md.outputs if o.variable.name == "alpha"]
    assert sorted(d.name for d in alpha_out.dependencies) == sorted(["y", "psi", "y_ref", "psi_ref"])


@pytest.mark.parametrize("index, name", list(enumerate(STRATEGIES)))
def test_alpha_on_the_10ms_grid_matches_the_formula(arbiter, index, name):
    """alpha read at t_k (before doStep) is alpha(t_k); t_S and t_E lie on the grid."""
    arbiter.initialize(strategy=index)
    for k in range(1001):
        t = k * H
        assert alpha(arbiter) == pytest.approx(expected(name, t), abs=1e-13), (name, t)
        arbiter.slave.doStep(t, H)
    assert arbiter.errors() == []


@pytest.mark.parametrize("index, name", list(enumerate(STRATEGIES)))
def test_boundaries_right_after_initialization(arbiter_fmu, index, name):
    """The FMU's time after init is the start time: alpha at t_S, t_E and just before them."""
    t_S, t_E = 2.345, 7.655
    for t0 in (t_S - 1e-9, t_S, 0.5 * (t_S + t_E), t_E - 1e-9, t_E):
        fmu = open_fmu(arbiter_fmu, "arbiter")
        try:
            fmu.initialize(start_time=t0, strategy=index, t_S=t_S, t_E=t_E, k=7.0, **{"lambda": 2.5})
            assert alpha(fmu) == pytest.approx(expected(name, t0, t_S, t_E, k=7.0, lam=2.5), abs=1e-12), t0
        finally:
            fmu.close()


def test_alpha_is_an_initial_unknown(arbiter):
    """In initialization mode alpha already follows the parameters and inputs at the start time."""
    arbiter.slave.setupExperiment(startTime=4.0)
    arbiter.slave.enterInitializationMode()
    arbiter.set(strategy=5, y=0.2)
    assert alpha(arbiter) == pytest.approx(0.4, abs=1e-14)
    arbiter.set(strategy=1)
    assert alpha(arbiter) == pytest.approx(0.2, abs=1e-14)
    arbiter.slave.exitInitializationMode()
    assert alpha(arbiter) == pytest.approx(0.2, abs=1e-14)


def test_variable_steps_use_the_time_the_master_reports(arbiter):
    arbiter.initialize(strategy=STRATEGIES.index("sigmoid"), k=12.0)
    rng = np.random.default_rng(4)
    t = 0.0
    for h in rng.uniform(0.001, 0.3, 60):
        arbiter.slave.doStep(t, h)
        t += h
        assert alpha(arbiter) == pytest.approx(expected("sigmoid", t, k=12.0), abs=1e-12)


def test_adaptive_responds_to_the_errors_it_is_fed(arbiter):
    arbiter.initialize(strategy=STRATEGIES.index("adaptive"), k1=0.8, k2=3.0)
    for k in range(1001):
        t = k * H
        # a synthetic driver deviation, changing every step
        y, y_ref = 0.3 * math.sin(1.7 * t), 0.1 * t
        psi, psi_ref = 0.02 * math.cos(2.3 * t), -0.01
        arbiter.set(y=y, y_ref=y_ref, psi=psi, psi_ref=psi_ref)
        want = expected("adaptive", t, k1=0.8, k2=3.0, e_y=y - y_ref, e_psi=psi - psi_ref)
        assert alpha(arbiter) == pytest.approx(want, abs=1e-13), t
        assert arbiter.get("e_y", "e_psi") == pytest.approx([y - y_ref, psi - psi_ref], abs=1e-15)
        arbiter.slave.doStep(t, H)
    # the FMU is now at 10.01 s, past t_E: alpha = 1 whatever the errors
    assert alpha(arbiter) == 1.0


def test_adaptive_feedthrough_within_one_instant(arbiter_fmu):
    fmu = open_fmu(arbiter_fmu, "arbiter")
    try:
        fmu.initialize(start_time=5.0, strategy=5)
        readings = []
        for e_y in (0.0, 0.1, 0.4, 1.0, 2.0, -0.4):
            fmu.set(y=1.0 + e_y, y_ref=1.0)
            readings.append(alpha(fmu))
        assert readings == pytest.approx([0.5, 0.45, 0.3, 0.0, 0.0, 0.3], abs=1e-14)
        fmu.set(y=1.0, psi=0.05, psi_ref=0.0)  # 0.5 + 2 * 0.05
        assert alpha(fmu) == pytest.approx(0.4, abs=1e-14)
    finally:
        fmu.close()


def test_fmu_state_round_trip(arbiter):
    arbiter.initialize(strategy=1)
    for k in range(450):
        arbiter.slave.doStep(k * H, H)
    state = arbiter.slave.getFMUstate()
    at_4_5 = alpha(arbiter)
    for k in range(450, 700):
        arbiter.slave.doStep(k * H, H)
    assert alpha(arbiter) == pytest.approx(expected("linear", 7.0))
    arbiter.slave.setFMUstate(state)
    assert alpha(arbiter) == at_4_5 == pytest.approx(expected("linear", 4.5))
    arbiter.slave.freeFMUstate(state)


def _init_fails(fmu, *needles):
    """Initialization failed: an error naming the parameter and value, and doStep is refused."""
    with pytest.raises(Exception):
        fmu.slave.doStep(0.0, H)
    failed = [m for m in fmu.errors() if "initialization failed" in m]
    assert failed, fmu.log
    for needle in needles:
        assert needle in failed[0], (needle, failed[0])


@pytest.mark.parametrize("params, needles", [
    (dict(strategy=8), ["strategy = 8", "5 adaptive", "7 readiness"]),
    (dict(strategy=6, rate=0.1), ["rate = 0.1", "t_E - t_S"]),
    (dict(band=-0.1), ["band = -0.1"]),
    (dict(T_g=0.0), ["T_g = 0.0"]),
    (dict(strategy=-1), ["strategy = -1"]),
    (dict(t_E=3.0), ["t_E = 3.0", "t_S = 3.0"]),
    (dict(t_S=9.0), ["t_E = 8.0", "t_S = 9.0"]),
    (dict(strategy=4, **{"lambda": 1.0}), ["lambda = 1.0", "> 1"]),
    (dict(strategy=3, k=-2.0), ["k = -2.0"]),
    (dict(k1=math.nan), ["k1 = nan"]),
])
def test_bad_parameters_fail_initialization_with_a_message_naming_them(arbiter, params, needles):
    arbiter.slave.setupExperiment(startTime=0.0)
    arbiter.slave.enterInitializationMode()
    arbiter.exit_initialization_despite_refusals(**params)
    _init_fails(arbiter, *needles)


def test_non_finite_input_is_reported(arbiter):
    arbiter.initialize(strategy=5)
    arbiter.set(y=math.nan)
    try:
        assert math.isnan(alpha(arbiter))
    except AssertionError:
        raise
    except Exception:  # fmi2GetReal reported the logged error as fmi2Error
        pass
    assert any("input y = nan" in m for m in arbiter.errors())
    with pytest.raises(Exception):
        arbiter.slave.doStep(0.0, H)


# ------------------------------------------- hysteretic (6) and readiness (7), beyond the paper
def test_driver_torques_are_inputs_without_direct_feedthrough(arbiter):
    for name in ("T_D", "T_D_nash"):
        v = arbiter.var[name]
        assert v.causality == "input" and v.unit == "N.m" and v.description
    (out,) = [u for u in arbiter.md.outputs if u.variable.name == "alpha"]
    assert sorted(d.name for d in out.dependencies) == ["psi", "psi_ref", "y", "y_ref"]
    for name in ("rate", "band", "alpha_0", "T_g", "T_eps"):
        assert arbiter.var[name].causality == "parameter" and arbiter.var[name].unit


def run_readiness(fmu, share, n=1001):
    """alpha of a driver whose torque is share x the engaged one's (1.3 N m from t_S)."""
    out = []
    for k in range(n):
        t = k * H
        T_N = 1.3 if t >= 3.0 else 0.0
        fmu.set(T_D=share * T_N, T_D_nash=T_N)
        out.append(alpha(fmu))
        fmu.slave.doStep(t, H)
    return np.array(out)


def test_readiness_through_fmpy(arbiter):
    arbiter.initialize(strategy=7, rate=0.5, alpha_0=0.2)
    late = run_readiness(arbiter, 0.0)
    t = np.arange(len(late)) * H
    floor = np.clip(1.0 - 0.5 * (8.0 - t), 0.0, 1.0)
    expected = np.where(t < 3.0, 0.0, np.maximum(np.minimum(0.2, 0.5 * (t - 3.0 + H)), floor))
    np.testing.assert_allclose(late, np.where(t >= 8.0 - 1e-12, 1.0, expected), atol=1e-12)
    arbiter.slave.reset()
    arbiter.initialize(strategy=7, rate=0.5, alpha_0=0.2)
    engaged = run_readiness(arbiter, 1.0)
    assert np.all(engaged >= late - 1e-15) and engaged[int(5.5 / H)] > 0.99 > late[int(5.5 / H)]
    assert np.all(np.abs(np.diff(engaged)) <= 0.5 * H * (1 + 1e-12)) and engaged[-1] == 1.0
    assert not arbiter.errors()


def test_readiness_state_round_trip_and_bad_torque(arbiter):
    arbiter.initialize(strategy=7)
    run_readiness(arbiter, 0.7, n=400)
    state = arbiter.slave.getFMUstate()
    blob = arbiter.slave.serializeFMUstate(state)
    tail = run_readiness(arbiter, 0.7, n=200)
    arbiter.slave.setFMUstate(arbiter.slave.deSerializeFMUstate(blob))
    np.testing.assert_array_equal(run_readiness(arbiter, 0.7, n=200), tail)
    arbiter.slave.freeFMUstate(state)
    arbiter.set(T_D=math.nan)
    with pytest.raises(Exception):
        arbiter.slave.doStep(6.0, H)
    assert any("input T_D = nan" in m for m in arbiter.errors())


def test_a_bad_torque_does_not_concern_the_paper_strategies(arbiter):
    arbiter.initialize(strategy=5)
    arbiter.set(T_D=math.nan)  # not used by the adaptive strategy
    arbiter.slave.doStep(0.0, H)
    assert not arbiter.errors()


def test_huge_finite_inputs_are_not_mistaken_for_non_finite_ones(arbiter):
    # The Arbiter checks its four inputs by their sum, which overflows here (4e308 > max
    # double) although every input is finite: the errors are 0, so alpha is the formula's
    # value without error, not NaN, and no error is logged; doStep accepts them.
    arbiter.initialize(start_time=5.0, strategy=STRATEGIES.index("adaptive"))
    arbiter.set(y=1e308, y_ref=1e308, psi=1e308, psi_ref=1e308)
    assert alpha(arbiter) == expected("adaptive", 5.0) == 0.5
    assert arbiter.get("e_y", "e_psi") == [0.0, 0.0]
    assert not arbiter.errors(), arbiter.log
    arbiter.slave.doStep(5.0, H)
    # ... and an infinite one among them is still named
    arbiter.set(psi_ref=math.inf)
    with pytest.raises(Exception):
        alpha(arbiter)
    assert any("input psi_ref = inf" in m for m in arbiter.errors()), arbiter.log
