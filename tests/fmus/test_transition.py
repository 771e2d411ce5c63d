"""The transition functions (fmus/common/transition.py) against formulas written out here."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.common.clock import TickClock
from fmus.common.errors import ParameterError
from fmus.common.transition import (PAPER_STRATEGIES, STRATEGIES, Transition, TransitionParams, alpha_array, alpha_of,
                                    is_schedulable, strategy_index)

T_S, T_E = 3.0, 8.0


def expected(name, t, t_S=T_S, t_E=T_E, k=10.0, lam=3.0, k1=0.5, k2=2.0, e_y=0.0, e_psi=0.0):
    """docs/model.md section 5, written independently of the code."""
    if t < t_S:
        return 0.0
    if t >= t_E:
        return 1.0
    tau = (t - t_S) / (t_E - t_S)
    return {
        "step": lambda: 1.0,
        "linear": lambda: tau,
        "cooperative": lambda: 0.5,
        "sigmoid": lambda: 1.0 / (1.0 + math.exp(-k * (tau - 0.5))),
        "exponential": lambda: 1.0 - math.exp(-lam * tau),
        "adaptive": lambda: 1.0 - min(0.5 + abs(k1 * e_y + k2 * e_psi), 1.0),
    }[name]()


def test_strategy_mapping_is_the_documented_one():
    assert STRATEGIES == ("step", "linear", "cooperative", "sigmoid", "exponential", "adaptive",
                          "hysteretic", "readiness")
    assert PAPER_STRATEGIES == STRATEGIES[:6]
    for i, name in enumerate(STRATEGIES):
        assert strategy_index(i) == strategy_index(name) == i


@pytest.mark.parametrize("name", PAPER_STRATEGIES)
def test_alpha_matches_formula_at_many_instants(name):
    p = TransitionParams(strategy=name).validate()
    times = np.concatenate([np.linspace(-1.0, 11.0, 1201), [T_S, T_E, np.nextafter(T_S, -1), np.nextafter(T_E, -1)]])
    for t in times:
        assert alpha_of(p, float(t)) == pytest.approx(expected(name, float(t)), abs=1e-15), t
    # the vectorised form agrees with the scalar one
    np.testing.assert_allclose(alpha_array(p, times), [alpha_of(p, float(t)) for t in times], atol=1e-15)


@pytest.mark.parametrize("name, at_t_S, before_t_E", [
    ("step", 1.0, 1.0),
    ("linear", 0.0, 1.0),
    ("cooperative", 0.5, 0.5),
    ("sigmoid", 1 / (1 + math.exp(5.0)), 1 / (1 + math.exp(-5.0))),  # 0.00669, 0.99331
    ("exponential", 0.0, 1 - math.exp(-3.0)),  # 0.95021: alpha jumps at t_E
    ("adaptive", 0.5, 0.5),
])
def test_boundaries(name, at_t_S, before_t_E):
    p = TransitionParams(strategy=name)
    assert alpha_of(p, np.nextafter(T_S, -np.inf)) == 0.0
    assert alpha_of(p, T_S) == pytest.approx(at_t_S, abs=1e-12)
    assert alpha_of(p, np.nextafter(T_E, -np.inf)) == pytest.approx(before_t_E, abs=1e-12)
    assert alpha_of(p, T_E) == 1.0
    assert alpha_of(p, 1e9) == 1.0 and alpha_of(p, -1e9) == 0.0


def test_sigmoid_is_rising_symmetric_and_half_at_mid_window():
    p = TransitionParams(strategy="sigmoid", k=10.0)
    mid = 0.5 * (T_S + T_E)
    assert alpha_of(p, mid) == 0.5
    for x in np.linspace(0.01, 2.4, 50):
        assert alpha_of(p, mid - x) + alpha_of(p, mid + x) == pytest.approx(1.0, abs=1e-14)
    values = alpha_array(p, np.linspace(T_S, T_E - 1e-9, 500))
    assert np.all(np.diff(values) > 0)
    # steep sigmoids do not overflow
    steep = TransitionParams(strategy="sigmoid", k=1e5)
    assert alpha_of(steep, T_S) == 0.0 and alpha_of(steep, T_E - 1e-9) == 1.0
    assert np.all(np.isfinite(alpha_array(steep, np.linspace(T_S, T_E, 11))))


def test_exponential_reaches_one_minus_one_over_e_at_tau_one_over_lambda():
    p = TransitionParams(strategy="exponential", lam=4.0)
    assert alpha_of(p, T_S + (T_E - T_S) / 4.0) == pytest.approx(1 - 1 / math.e, rel=1e-14)


@pytest.mark.parametrize("e_y, e_psi, k1, k2, alpha", [
    (0.0, 0.0, 0.5, 2.0, 0.5),  # no error: cooperative
    (0.2, 0.0, 0.5, 2.0, 0.4),  # 0.5 + 0.1
    (-0.2, 0.0, 0.5, 2.0, 0.4),  # the sign of the error does not matter
    (0.0, 0.05, 0.5, 2.0, 0.4),  # 0.5 + 0.1
    (0.2, -0.05, 0.5, 2.0, 0.5),  # the two terms cancel
    (1.0, 0.0, 0.5, 2.0, 0.0),  # saturates: ADAS in full control
    (5.0, 1.0, 0.5, 2.0, 0.0),
    (0.3, 0.1, 1.0, 1.0, 0.1),  # 0.5 + 0.4
])
def test_adaptive_responds_to_the_errors(e_y, e_psi, k1, k2, alpha):
    p = TransitionParams(strategy="adaptive", k1=k1, k2=k2)
    for t in (T_S, 5.0, T_E - 1e-6):
        assert alpha_of(p, t, e_y, e_psi) == pytest.approx(alpha, abs=1e-14)
        assert alpha_of(p, t, e_y, e_psi) == pytest.approx(expected("adaptive", t, k1=k1, k2=k2, e_y=e_y,
                                                                    e_psi=e_psi), abs=1e-15)
    assert alpha_of(p, T_S - 1e-6, e_y, e_psi) == 0.0 and alpha_of(p, T_E, e_y, e_psi) == 1.0
    e = np.linspace(-2, 2, 41)
    np.testing.assert_allclose(alpha_array(p, 5.0, e, e_psi), [alpha_of(p, 5.0, x, e_psi) for x in e], atol=1e-15)


@pytest.mark.parametrize("strategy", STRATEGIES[:6])
def test_alpha_array_broadcasts_the_time_and_both_errors(strategy):
    """``t``, ``e_y`` and ``e_psi`` broadcast against each other whichever of them is an
    array, for the strategies whose formula does not use the errors too (numpy's rules: a
    scalar time with two errors gives two alphas); each entry is the scalar alpha_of."""
    p = TransitionParams(strategy=strategy)
    e_y, e_psi, times = np.array([0.1, -0.3]), np.array([0.05, 0.2]), np.array([2.0, 5.0, 9.0])
    cases = [(5.0, e_y, 0.0, (2,)), (5.0, 0.0, e_psi, (2,)), (5.0, e_y, e_psi, (2,)),
             (times, 0.1, 0.05, (3,)), (times[:, None], e_y, 0.05, (3, 2)), (times[:, None], 0.1, e_psi, (3, 2))]
    for t, a, b, shape in cases:
        out = alpha_array(p, t, a, b)
        assert out.shape == shape, (t, a, b)
        tt, aa, bb = np.broadcast_arrays(np.asarray(t, float), np.asarray(a, float), np.asarray(b, float))
        want = [alpha_of(p, float(x), float(y), float(z)) for x, y, z in zip(tt.ravel(), aa.ravel(), bb.ravel())]
        np.testing.assert_allclose(out.ravel(), want, atol=1e-15)


def test_only_the_time_schedules_are_schedulable():
    assert [is_schedulable(s) for s in STRATEGIES] == [True] * 5 + [False] * 3
    assert is_schedulable(5) is False


@pytest.mark.parametrize("kwargs, name, value", [
    (dict(strategy=8), "strategy", "8"),
    (dict(strategy=-1), "strategy", "-1"),
    (dict(strategy="smooth"), "strategy", "'smooth'"),
    (dict(strategy=True), "strategy", "True"),
    (dict(strategy=1, t_E=3.0), "t_E", "3.0"),
    (dict(strategy=1, t_E=2.0), "t_E", "2.0"),
    (dict(strategy=1, t_S=math.inf), "t_S", "inf"),
    (dict(strategy=4, lam=1.0), "lambda", "1.0"),
    (dict(strategy=4, lam=0.5), "lambda", "0.5"),
    (dict(strategy=3, k=0.0), "k", "0.0"),
    (dict(strategy=5, k1=math.nan), "k1", "nan"),
    (dict(strategy=0, k2=math.inf), "k2", "inf"),
])
def test_invalid_parameters_are_named(kwargs, name, value):
    with pytest.raises(ParameterError) as info:
        TransitionParams(**kwargs).validate()
    assert info.value.name == name
    assert f"{name} = {value}" in str(info.value)
    if name == "strategy":
        assert "0 step, 1 linear, 2 cooperative, 3 sigmoid, 4 exponential, 5 adaptive" in str(info.value)


def test_strict_lower_bounds_admit_the_next_number_above():
    """k > 0 for the sigmoid, lambda > 1 for the exponential (docs/model.md section 5)."""
    TransitionParams(strategy="sigmoid", k=math.nextafter(0.0, 1.0)).validate()
    TransitionParams(strategy="exponential", lam=math.nextafter(1.0, 2.0)).validate()


def test_strategy_specific_limits_apply_only_to_their_strategy():
    TransitionParams(strategy="linear", lam=0.5, k=-1.0).validate()  # ignored by the linear one
    TransitionParams(strategy="exponential", k=-1.0).validate()  # k bounds the sigmoid only
    for later in ("adaptive", "hysteretic", "readiness"):  # lambda the exponential only
        TransitionParams(strategy=later, k=-1.0, lam=0.5).validate()
    TransitionParams(strategy="adaptive", k1=-0.5, k2=-2.0).validate()  # signs allowed


def test_tick_clock_does_not_drift():
    clock = TickClock(0.0)
    accumulated = 0.0
    for k in range(1000):
        t = clock.advance(k * 0.01, 0.01)
        accumulated += 0.01
        assert t == (k + 1) * 0.01
    assert clock.time == 10.0 and accumulated != 10.0
    clock.advance(10.0, 0.5)  # a new step size restarts the count at the reported time
    assert clock.time == 10.5
    clock.advance(20.0, 0.5)  # so does a jump
    assert clock.time == 20.5


# ------------------------------------------------- the strategies with a memory (beyond the paper)
H = 0.01


def drive(p, n=1001, errors=lambda t: (0.0, 0.0), torques=lambda t: (0.0, 0.0)):
    """alpha at t_k = k H through :class:`Transition`, fed errors(t) and torques(t)."""
    tr = Transition(p)
    out = np.empty(n)
    for k in range(n):
        t = k * H
        e_y, e_psi = errors(t)
        out[k] = tr.alpha(t, e_y, e_psi)
        tr.advance(t, H, e_y, e_psi, *torques(t))
    return out, tr


def check_properties(p, alpha):
    t = np.arange(len(alpha)) * H
    assert np.all((0.0 <= alpha) & (alpha <= 1.0))
    assert np.all(np.abs(np.diff(alpha)) <= p.rate * H * (1 + 1e-12))  # the rate bound, t_S and t_E included
    assert np.all(alpha[t < p.t_S] == 0.0) and np.all(alpha[t >= p.t_E - 1e-12] == 1.0)
    assert np.all(alpha >= np.clip(1.0 - p.rate * (p.t_E - t), 0.0, 1.0) - 1e-15)  # the floor


CHATTER = lambda t: (0.1 + 0.03 * math.sin(2 * math.pi * 5 * t), 0.0)  # noqa: E731  A(e) = 0.45 -+ 0.015


@pytest.mark.parametrize("rate, band", [(0.5, 0.05), (2.0, 0.0), (0.2, 0.2)])
def test_hysteretic_properties(rate, band):
    p = TransitionParams(strategy="hysteretic", rate=rate, band=band)
    for errors in (CHATTER, lambda t: (math.sin(t) * 0.6, 0.1 * math.cos(3 * t)), lambda t: (5.0, 0.0)):
        alpha, _ = drive(p, errors=errors)
        check_properties(p, alpha)


def test_hysteretic_does_not_chatter_where_the_adaptive_does():
    p = TransitionParams(strategy="hysteretic", rate=0.5, band=0.05)
    alpha, _ = drive(p, errors=CHATTER)
    t = np.arange(len(alpha)) * H
    settled = (t > 4.0) & (t < 6.9)  # alpha has reached its target, before the floor rises (6.97 s)
    adaptive = np.array([alpha_of(TransitionParams(strategy="adaptive"), x, *CHATTER(x)) for x in t])
    assert np.ptp(adaptive[settled]) == pytest.approx(0.03, rel=0.01)  # the adaptive one chatters at 5 Hz
    assert np.ptp(alpha[settled]) == 0.0  # the hysteretic one holds
    # the play operator: from 0.5 the held target comes down to the lowest A plus the band
    assert alpha[settled][0] == pytest.approx(0.45 - 0.015 + 0.05, abs=1e-12)


def test_hysteretic_follows_a_large_slow_change_within_the_band():
    p = TransitionParams(strategy="hysteretic", rate=1.0, band=0.05, k1=1.0)
    ramp = lambda t: (0.4 * max(0.0, t - 3.5) / 3.0, 0.0)  # noqa: E731  A falls from 0.5 to 0.1 over 3 s
    alpha, _ = drive(p, errors=ramp)
    t = np.arange(len(alpha)) * H
    inside = (t > 4.5) & (t < 6.4)
    A = np.array([0.5 - ramp(x)[0] for x in t[inside]])
    np.testing.assert_allclose(alpha[inside], A + 0.05, atol=1e-12)  # the held target lags by the band


def test_readiness_of_a_driver_who_never_engages_ends_by_the_floor():
    p = TransitionParams(strategy="readiness", rate=0.5, alpha_0=0.2)
    alpha, tr = drive(p, torques=lambda t: (0.0, 1.3 if t >= 3.0 else 0.0))
    t = np.arange(len(alpha)) * H
    expected = np.where(t < 3.0, 0.0, np.minimum(0.2, 0.5 * (t - 3.0 + H)))
    expected = np.where(t >= 8.0 - 1e-12, 1.0, np.maximum(expected, 1.0 - 0.5 * (8.0 - t)))
    np.testing.assert_allclose(alpha, expected, atol=1e-12)
    assert tr.engagement() == 0.0
    check_properties(p, alpha)


@pytest.mark.parametrize("share", [1.0, 0.5, -1.0, 2.0])  # 2: more than the engaged torque, g = 1
def test_readiness_engagement_is_the_filtered_least_squares_gain(share):
    c, T_g, eps = 1.3, 0.5, 0.1
    p = TransitionParams(strategy="readiness", T_g=T_g, T_eps=eps, rate=0.5)
    tr = Transition(p)
    for k in range(300):
        tr.advance(k * H, H, 0.0, 0.0, share * c, c)
        S = c * c * (1.0 - math.exp(-(k + 1) * H / T_g))  # the first-order filter's exact response
        assert tr.engagement() == pytest.approx(min(max(share * S / (S + eps * eps), 0.0), 1.0), rel=1e-12, abs=1e-15)
    alpha, _ = drive(p, torques=lambda t: (share * c, c))
    check_properties(p, alpha)
    if share == 1.0:  # an engaged driver gets the wheel at the bounded rate (0.995 2 s after t_S)
        assert alpha[int(round(5.0 / H))] > 0.99
        assert alpha[int(round(6.9 / H))] == pytest.approx(0.2 + 0.8 * c * c / (c * c + eps * eps), abs=1e-6)


def test_stateful_strategies_refuse_the_stateless_functions():
    with pytest.raises(ParameterError, match="has a memory"):
        alpha_of(TransitionParams(strategy="readiness"), 4.0)
    with pytest.raises(ParameterError, match="rate = 0.1"):
        TransitionParams(strategy="hysteretic", rate=0.1).validate()  # cannot reach 1 in 5 s
    with pytest.raises(ParameterError, match=r"must be >= 1/\(t_E - t_S\) = 0.25 1/s"):
        TransitionParams(strategy="readiness", rate=0.2, t_S=2.0, t_E=6.0).validate()


def test_strategy_index_refuses_one_past_the_last_and_negative():
    for bad in (len(STRATEGIES), -1, 100, True, "Step", 1.0):
        with pytest.raises(ParameterError):
            strategy_index(bad)
    assert [strategy_index(i) for i in range(len(STRATEGIES))] == list(range(len(STRATEGIES)))


def test_errors_default_to_zero():
    """The adaptive transition's errors default to 0 (e_y = e_psi = 0: alpha = 0.5)."""
    p = TransitionParams(strategy="adaptive")
    assert alpha_of(p, 4.0) == 0.5 and Transition(p).alpha(4.0) == 0.5 and p.alpha(4.0) == 0.5
    assert alpha_of(p, 4.0, 0.2) == pytest.approx(0.4) and Transition(p).alpha(4.0, 0.2) == pytest.approx(0.4)
    assert alpha_array(p, np.array([4.0]), 0.2)[0] == pytest.approx(0.4)


def test_transition_defaults_are_the_documented_ones():
    """docs/model.md section 5 and "Strategies beyond the paper"."""
    p = TransitionParams(strategy=3)
    assert (p.t_S, p.t_E, p.k, p.lam, p.k1, p.k2) == (3.0, 8.0, 10.0, 3.0, 0.5, 2.0)
    assert (p.rate, p.band, p.alpha_0, p.T_g, p.T_eps) == (0.5, 0.05, 0.2, 0.5, 0.1)
    assert (p.index, p.name) == (3, "sigmoid") and TransitionParams(strategy="readiness").index == 7


@pytest.mark.parametrize("kwargs, name", [
    (dict(strategy="sigmoid", k=-1.0), "k"), (dict(strategy="sigmoid", k=0.0), "k"),
    (dict(strategy="step", rate=0.0), "rate"), (dict(strategy="step", rate=-1.0), "rate"),
    (dict(strategy="step", band=-0.01), "band"), (dict(strategy="step", alpha_0=-0.1), "alpha_0"),
    (dict(strategy="step", T_g=0.0), "T_g"), (dict(strategy="step", T_eps=-1.0), "T_eps"),
])
def test_values_below_the_lower_bounds_are_refused(kwargs, name):
    with pytest.raises(ParameterError) as info:
        TransitionParams(**kwargs).validate()
    assert info.value.name == name


def test_hysteretic_ignores_the_torques_and_defaults_the_heading_error_to_zero():
    """The hysteretic memory holds the errors only: the driver's torques leave its state as it
    is, and advance's default e_psi is 0 like an explicit 0."""
    p = TransitionParams(strategy="hysteretic")
    a, b, c = Transition(p), Transition(p), Transition(p)
    for k in range(300, 500):
        t = k * 0.01
        e_y = 0.8 * math.sin(t)
        a.advance(t, 0.01, e_y, 0.0, T_D=2.0, T_D_nash=1.5)
        b.advance(t, 0.01, e_y, 0.0)
        c.advance(t, 0.01, e_y)
    assert a.state == b.state == c.state
    assert a.state[3:] == (0.0, 0.0)  # no torque filter for this strategy


def test_a_bool_is_not_a_time():
    with pytest.raises(ParameterError) as info:
        TransitionParams(strategy="step", t_S=True).validate()
    assert info.value.name == "t_S"


def test_hysteretic_play_operator_remembers_an_error_at_t_S():
    """A 1 m error at t_S only (A = 0): the play operator's output drops from its initial 0.5
    to A + band = 0.05 at t_S; with the error gone (A = 0.5) it rises only to A - band = 0.45
    and stays there, so alpha settles at 0.45, not 0.5 (docs/model.md, hysteretic).
    Without any error, or with one before t_S only (the memory starts at t_S), it settles at
    the initial 0.5. Default errors are zero."""
    p = TransitionParams(strategy="hysteretic")
    for first_error, at, settles in ((1.0, 300, 0.45), (0.0, 300, 0.5), (1.0, 200, 0.5)):  # 200: before t_S
        tr, quiet = Transition(p), Transition(p)
        for k in range(0, 551):  # to 5.5 s: alpha rises at rate 0.5/s from t_S, below the floor's rise
            t = k * 0.01
            e_y = first_error if k == at else 0.0
            a = tr.alpha(t, e_y, 0.0)
            tr.advance(t, 0.01, e_y, 0.0)
            if first_error == 0.0:
                assert quiet.alpha(t) == a
                quiet.advance(t, 0.01)
        assert a == pytest.approx(settles, abs=1e-12)


def test_the_limits_ends_are_the_documented_ones():
    """docs/model.md: rate in (0, 1000] 1/s, band in [0, 0.5], alpha_0 in [0, 1], T_g in (0, 60] s,
    T_eps in (0, 100] N m: each upper end is allowed and the next number above it refused; the
    closed lower ends (band, alpha_0 = 0) are allowed, the open ones (0) refused."""
    for name, lo, closed, hi in (("rate", 0.0, False, 1000.0), ("band", 0.0, True, 0.5), ("alpha_0", 0.0, True, 1.0),
                                 ("T_g", 0.0, False, 60.0), ("T_eps", 0.0, False, 100.0)):
        TransitionParams(strategy="step", **{name: hi}).validate()
        bad = [math.nextafter(hi, math.inf)] + ([] if closed else [lo])
        if closed:
            TransitionParams(strategy="step", **{name: lo}).validate()
        for value in bad:
            with pytest.raises(ParameterError) as info:
                TransitionParams(strategy="step", **{name: value}).validate()
            assert info.value.name == name
            assert info.value.reason.startswith(f"must be in {'[' if closed else '('}0, {hi:g}]")


@pytest.mark.parametrize("strategy, target", [("hysteretic", 0.5), ("readiness", 0.2)])
def test_a_stateful_transition_first_seen_inside_the_window_starts_at_its_target(strategy, target):
    """A run that starts inside the window (no point before t_S): no previous alpha bounds the
    first one, which is the target itself (hysteretic without error: the adaptive 0.5;
    readiness without torque: alpha_0 = 0.2), above the floor 1 - 0.5 (8 - 5) < 0; from there
    alpha moves at most rate h = 0.005 a step towards the next target (hysteretic: a 1 m error
    moves it to 0.05)."""
    tr = Transition(TransitionParams(strategy=strategy))
    assert tr.alpha(5.0) == target
    tr.advance(5.0, 0.01)
    assert tr.alpha(5.01, 1.0, 0.0) == pytest.approx(target - 0.005 if strategy == "hysteretic" else target, abs=1e-15)


def test_readiness_torques_default_to_zero():
    """advance's torques default to 0 like explicit zeros: a measured torque without the
    engaged driver's (T_D_nash = 0) measures no engagement, S_DN = S_NN = 0."""
    p = TransitionParams(strategy="readiness")
    a, b, c, d = Transition(p), Transition(p), Transition(p), Transition(p)
    for k in range(300, 400):
        a.advance(k * H, H, 0.0, 0.0, T_D=1.3)
        b.advance(k * H, H, 0.0, 0.0, 1.3, 0.0)
        c.advance(k * H, H, 0.0, 0.0, T_D_nash=1.3)  # a driver who does not steer
        d.advance(k * H, H, 0.0, 0.0, 0.0, 1.3)
    assert a.state == b.state and a.state[3:] == (0.0, 0.0) and a.engagement() == 0.0
    assert c.state == d.state and c.state[3] == 0.0 and c.state[4] > 1.0 and c.engagement() == 0.0


@pytest.mark.parametrize("e_y, e_psi, alpha", [(0.1, 0.05, 0.4), (2.0, 0.0, 0.05)])
def test_hysteretic_target_is_the_adaptive_value_through_the_play_operator(e_y, e_psi, alpha):
    """The first alpha of a run started at 5 s, from the play operator's 0.5 with band 0.05:
    e_y = 0.1 m, e_psi = 0.05 rad: A = 1 - (0.5 + |0.5 * 0.1 + 2 * 0.05|) = 0.35, so 0.4;
    e_y = 2 m: A = 1 - min(0.5 + 1, 1) = 0 (not negative), so 0.05."""
    assert Transition(TransitionParams(strategy="hysteretic")).alpha(5.0, e_y, e_psi) == pytest.approx(alpha, abs=1e-15)
