"""Human factors of the DriverPlayer: the core (fmus/driver_player/human.py) and the FMU
through fmpy, against analytic responses and statistics written out here.

* lag: first-order step response ``1 - exp(-t/T_nm)`` at the grid points;
* delay: the response to a step in the error ``tau_delay`` later (on and off the grid);
* reaction time and readiness ramp: zero torque, then a linear ramp of the Nash torque;
* noise: mean, sd and correlation time of the Ornstein-Uhlenbeck process against its
  parameters over a long run, the normal draws against scipy's normal distribution;
* saturation; defaults bit-identical to the Nash torque; FMU state rollback bit for bit.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy import stats

from fmus.driver_player.human import HumanDriver, HumanParams, normal
from harness import HUMAN_FACTORS as HUMAN, driver_run as noisy_run, open_fmu

H = 0.01
K = np.array([0.0, 0.0, 10.0, 2.0, 0.0, 0.0])  # a gain [N m per state unit]
E = np.array([0.0, 0.0, 0.01, 0.5, 0.0, 0.0])  # an error: -K E = -1.1 N m
U = -float(K @ E)
X = dict(beta=0.0, psi_dot=0.0, psi=0.02, y=0.6, delta=0.0, delta_dot=0.0, y_ref=0.1, psi_ref=0.01,
         psi_dot_ref=0.0)


def run_core(params: HumanParams, errors, gains=None, t0=0.0):
    """T_D at t_k = t0 + k H for errors[k] (gain K unless given per step)."""
    core = HumanDriver(params)
    out = []
    for k, e in enumerate(errors):
        t = t0 + k * H
        g = K if gains is None else gains[k]
        out.append(core.torque(t, e, g))
        core.advance(t, H, e, g)
    return np.array(out)


# ---------------------------------------------------------------------- the core
def test_defaults_are_the_ideal_driver():
    p = HumanParams()
    core = HumanDriver(p)
    assert core.ideal and core.stateless and p.in_the_loop
    rng = np.random.default_rng(3)
    for k in range(50):
        e, g = rng.normal(size=6), rng.normal(size=6)
        assert core.torque(k * H, e, g) == -float(g @ e)  # bit for bit


def test_lag_is_the_exact_first_order_step_response():
    T_nm = 0.12
    out = run_core(HumanParams(T_nm=T_nm), [E] * 201)
    t = np.arange(201) * H
    np.testing.assert_allclose(out, U * (1.0 - np.exp(-t / T_nm)), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("tau", [0.2, 0.05, 0.3])
def test_delay_on_the_grid_shifts_a_step_exactly(tau):
    n, k_step = 120, 40
    errors = [np.zeros(6)] * k_step + [E] * (n - k_step)
    out = run_core(HumanParams(tau_delay=tau), errors)
    d = int(round(tau / H))
    expected = np.where(np.arange(n) >= k_step + d, U, 0.0)
    np.testing.assert_array_equal(out, expected)


def test_delay_between_grid_points_interpolates_linearly():
    # a ramp e(t) = t E: delayed by 0.015 s (1.5 steps) it is (t - 0.015) E, exactly linear
    n = 60
    errors = [k * H * E for k in range(n)]
    out = run_core(HumanParams(tau_delay=0.015), errors)
    t = np.arange(n) * H
    expected = -float(K @ E) * np.maximum(t - 0.015, 0.0)
    np.testing.assert_allclose(out[2:], expected[2:], rtol=1e-12)
    assert out[0] == 0.0  # before the first record: the first error (here 0)


def test_reaction_time_then_readiness_ramp():
    t_S, t_react, T_ready = 1.0, 0.5, 0.8
    n = 300
    out = run_core(HumanParams(t_S=t_S, t_react=t_react, T_ready=T_ready), [E] * n)
    t = np.arange(n) * H
    m = np.clip((t - t_S - t_react) / T_ready, 0.0, 1.0)
    np.testing.assert_allclose(out, m * U, rtol=1e-12, atol=0.0)
    assert np.all(out[t < t_S + t_react] == 0.0)
    # without the ramp: a step at t_S + t_react
    out = run_core(HumanParams(t_S=t_S, t_react=t_react), [E] * n)
    np.testing.assert_array_equal(out, np.where(t >= t_S + t_react - 1e-12, U, 0.0))


def test_saturation():
    big = 50 * E
    out = run_core(HumanParams(T_max=2.0), [big, -big, E])
    np.testing.assert_array_equal(out, [-2.0, 2.0, U])


def test_normal_draws_are_standard_normal():
    w = np.array([normal(7, k) for k in range(100_000)])
    assert abs(w.mean()) < 4 / math.sqrt(len(w))
    assert w.std() == pytest.approx(1.0, abs=0.01)
    assert stats.kstest(w, "norm").pvalue > 1e-3  # scipy's normal distribution
    assert abs(np.corrcoef(w[:-1], w[1:])[0, 1]) < 4 / math.sqrt(len(w))  # independent draws
    assert normal(7, 12) == normal(7, 12) and normal(7, 12) != normal(8, 12)


@pytest.mark.parametrize("sd, tc", [(0.3, 0.1), (1.0, 0.5), (0.5, 0.0)])
def test_noise_statistics_match_the_parameters(sd, tc):
    n = 200_000  # 2000 s
    core = HumanDriver(HumanParams(noise_sd=sd, noise_tc=tc, noise_seed=11))
    zero = np.zeros(6)
    x = np.empty(n)
    for k in range(n):
        x[k] = core.torque(k * H, zero, zero)
        core.advance(k * H, H, zero, zero)
    # standard error of the mean of an OU process: sd sqrt(2 tc / T) (white: sd / sqrt(n))
    se = sd * math.sqrt(2 * tc / (n * H)) if tc else sd / math.sqrt(n)
    assert abs(x.mean()) < 4 * se
    assert x.std() == pytest.approx(sd, rel=0.03)
    rho = np.corrcoef(x[:-1], x[1:])[0, 1]  # lag-one autocorrelation: exp(-h / tc)
    if tc:
        assert -H / math.log(rho) == pytest.approx(tc, rel=0.05)
        # and the autocorrelation at tc is 1/e
        lag = int(round(tc / H))
        assert np.corrcoef(x[:-lag], x[lag:])[0, 1] == pytest.approx(math.exp(-1), abs=0.03)
    else:
        assert abs(rho) < 4 / math.sqrt(n)


def test_noise_is_reproducible_from_the_seed_and_its_state():
    p = HumanParams(noise_sd=0.4, noise_tc=0.2, noise_seed=5, T_nm=0.1, tau_delay=0.1)
    errors = [E * math.sin(k / 10) for k in range(200)]
    a, b = run_core(p, errors), run_core(p, errors)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run_core(attr_replace(p, noise_seed=6), errors))
    core = HumanDriver(p)
    for k in range(100):
        core.advance(k * H, H, errors[k], K)
    saved = core.state()
    rest = [core.torque(k * H, errors[k], K) for k in range(100, 100 + 1)]
    other = HumanDriver(p)
    other.set_state(saved)
    assert other.torque(100 * H, errors[100], K) == rest[0]


def attr_replace(p, **changes):
    import attrs
    return attrs.evolve(p, **changes)


@pytest.mark.parametrize("name, value", [("t_react", -1.0), ("T_nm", math.nan), ("noise_sd", -0.1),
                                         ("tau_delay", 5.0), ("T_max", 0.0), ("noise_seed", -3)])
def test_bad_parameters_are_named(name, value):
    with pytest.raises(ValueError, match=rf"parameter {name} = .* is invalid"):
        HumanParams(**{name: value}).validate()


# ---------------------------------------------------------------------- the FMU
@pytest.fixture
def driver(built_fmus):
    fmu = open_fmu(built_fmus["DriverPlayer"], "driver")
    yield fmu
    fmu.close()


def test_fmu_declares_the_human_factors(driver):
    for name, unit in (("t_react", "s"), ("T_ready", "s"), ("tau_delay", "s"), ("T_nm", "s"),
                       ("noise_sd", "N.m"), ("noise_tc", "s"), ("T_max", "N.m")):
        v = driver.var[name]
        assert v.causality == "parameter" and v.unit == unit and v.description and v.min is not None
    assert driver.var["noise_seed"].type == "Integer"
    assert driver.var["T_D_nash"].causality == "output"


def test_fmu_defaults_give_T_D_equal_to_T_D_nash(driver):
    driver.initialize()
    rng = np.random.default_rng(1)
    for k in range(30):
        driver.set(alpha=float(rng.uniform()), **{n: float(v) for n, v in zip(X, rng.normal(size=9))})
        T_D, T_N = driver.get("T_D", "T_D_nash")
        assert T_D == T_N
        driver.slave.doStep(k * H, H)
    assert not driver.errors()


def test_fmu_lag_and_reaction(driver):
    driver.initialize(T_nm=0.1, t_S=0.5, t_react=0.3)
    driver.set(alpha=1.0, **X)
    (T_N,) = driver.get("T_D_nash")
    out = []
    for k in range(150):
        out.append(driver.get("T_D")[0])
        driver.slave.doStep(k * H, H)
    t = np.arange(150) * H
    on = 80  # t_S + t_react = 0.8 s
    expected = np.where(t > 0.8 + 1e-9, T_N * (1 - np.exp(-(t - 0.8) / 0.1)), 0.0)
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-15)
    assert out[on] == 0.0 and out[on + 1] != 0.0


def test_fmu_state_rollback_of_a_noisy_run_is_bit_identical(built_fmus, driver):
    driver.initialize(**HUMAN)
    first = noisy_run(driver, 150)
    state = driver.slave.getFMUstate()
    blob = driver.slave.serializeFMUstate(state)
    tail = noisy_run(driver, 150, k0=150)
    assert len({round(a - b, 12) for a, b in tail}) > 100  # the noise and lag are at work
    driver.slave.setFMUstate(state)  # roll back
    assert noisy_run(driver, 150, k0=150) == tail
    driver.slave.setFMUstate(driver.slave.deSerializeFMUstate(blob))  # and from the bytes
    assert noisy_run(driver, 150, k0=150) == tail
    fresh = open_fmu(built_fmus["DriverPlayer"], "fresh")  # in another instance
    try:
        fresh.initialize(**HUMAN)
        fresh.slave.setFMUstate(fresh.slave.deSerializeFMUstate(blob))
        assert noisy_run(fresh, 150, k0=150) == tail
        fresh.slave.reset()  # and the whole run again from the seed
        fresh.initialize(**HUMAN)
        assert noisy_run(fresh, 300) == first + tail
    finally:
        fresh.close()
    driver.slave.freeFMUstate(state)
    assert not driver.errors()


def test_fmu_refuses_bad_human_factors(driver):
    driver.slave.setupExperiment(startTime=0.0)
    driver.slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        driver.set(noise_sd=-1.0)
    assert any("noise_sd = -1.0 is invalid" in m for m in driver.errors())
