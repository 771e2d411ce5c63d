"""The game solver (fmus/common/game.py) and the player core against independent references.

References, none of them this project's code:
* scipy.linalg.solve_continuous_are (one player silent, infinite horizon);
* scipy.integrate.solve_ivp, DOP853, rtol 1e-12, of the Riccati equations written out
  again below as plainly as possible (single and coupled, finite horizon, scheduled);
* the public PyDiffGame package (PyPI ``pydiffgame``) on the paper's vehicle game;
* the algebraic equations themselves (residual) and the closed-loop eigenvalues.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from fmus.common.errors import ParameterError
from fmus.common.game import (Game, GainMap, GameSolverError, ScheduleGainMap, solve_finite,
                              solve_infinite, solve_scheduled)
from fmus.common.player import PlayerCore, PlayerParams
from fmus.common.vehicle_data import VehicleParams

A, B = VehicleParams().matrices()
Bc = B[:, None]
Q_A_MAX = np.diag([0, 0, 0, 5.0, 0, 0])  # SPEC section 4
Q_D_MAX = np.diag([0, 0, 20.0, 4.0, 0, 0])  # the default driver (README)
T = 1.5


# ------------------------------------------------------------------ references
def ref_coupled(Q_A, Q_D, R_A=1.0, R_D=1.0, T=T, S_A=None, S_D=None, alpha_of=None, t0=0.0,
                breaks=()):
    """Feedback Nash Riccati ODEs, integrated backward in absolute time with solve_ivp.

    -dP_A/dt = A'P_A + P_A A - P_A F_A P_A - P_A F_D P_D - P_D F_D P_A + Q_A (and A <-> D);
    with ``alpha_of``, Q_A = (1 - alpha(s)) Q_A, Q_D = alpha(s) Q_D.
    """
    F_A, F_D = Bc @ Bc.T / R_A, Bc @ Bc.T / R_D

    def f(s, y):
        P_A, P_D = y[:36].reshape(6, 6), y[36:].reshape(6, 6)
        a = None if alpha_of is None else alpha_of(s)
        qa = Q_A if a is None else (1 - a) * Q_A
        qd = Q_D if a is None else a * Q_D
        dA = A.T @ P_A + P_A @ A - P_A @ F_A @ P_A - P_A @ F_D @ P_D - P_D @ F_D @ P_A + qa
        dD = A.T @ P_D + P_D @ A - P_D @ F_D @ P_D - P_D @ F_A @ P_A - P_A @ F_A @ P_D + qd
        return -np.concatenate((dA.ravel(), dD.ravel()))

    y = np.concatenate(((np.zeros((6, 6)) if S_A is None else S_A).ravel(),
                        (np.zeros((6, 6)) if S_D is None else S_D).ravel()))
    knots = [t0 + T] + sorted((b for b in breaks if t0 < b < t0 + T), reverse=True) + [t0]
    for a, b in zip(knots[:-1], knots[1:]):
        sol = solve_ivp(f, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-14)
        y = sol.y[:, -1]
    return y[:36].reshape(6, 6), y[36:].reshape(6, 6)


def ref_single(Q, R=1.0, T=T):
    """Single-player Riccati ODE -dP/dt = A'P + PA - P B R^-1 B' P + Q, P(T) = 0."""
    F = Bc @ Bc.T / R

    def f(t, y):
        P = y.reshape(6, 6)
        return -(A.T @ P + P @ A - P @ F @ P + Q).ravel()

    return solve_ivp(f, (T, 0.0), np.zeros(36), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1].reshape(6, 6)


def gain(P, R=1.0):
    return (Bc.T @ P)[0] / R


def rel(x, ref):
    return np.abs(np.asarray(x) - ref).max() / np.abs(ref).max()


def random_weights(seed):
    rng = np.random.default_rng(seed)
    qa = rng.uniform(0, 10, 6) * (rng.random(6) < 0.7)
    qd = rng.uniform(0, 30, 6) * (rng.random(6) < 0.7)
    qa[3] = max(qa[3], 0.5)
    qd[3] = max(qd[3], 0.5)  # lateral position weighted: the infinite game is stabilisable
    return np.diag(qa), np.diag(qd), float(rng.uniform(0.2, 5)), float(rng.uniform(0.2, 5))


# ------------------------------------------------------------- one player silent
def test_silent_driver_infinite_equals_care():
    P_A, P_D = solve_infinite(A, B, B, Q_A_MAX, np.zeros((6, 6)), 1.0, 1.0)
    ref = solve_continuous_are(A, Bc, Q_A_MAX, np.eye(1))
    assert np.abs(P_A - ref).max() / np.abs(ref).max() < 1e-10
    assert not np.any(P_D)  # exactly zero


def test_silent_adas_infinite_equals_care_with_user_weights():
    Q = np.diag([1.0, 0.5, 7.0, 2.0, 0.1, 0.0])
    P_A, P_D = solve_infinite(A, B, B, np.zeros(6), Q, 2.0, 0.7)
    ref = solve_continuous_are(A, Bc, Q, 0.7 * np.eye(1))
    assert np.abs(P_D - ref).max() / np.abs(ref).max() < 1e-10
    assert not np.any(P_A)


@pytest.mark.parametrize("Q, R", [(Q_A_MAX, 1.0), (np.diag([3.0, 1.0, 10.0, 2.0, 0.5, 0.1]), 0.3)])
def test_silent_player_finite_equals_single_riccati_ode(Q, R):
    P_A, P_D = solve_finite(A, B, B, Q, np.zeros(6), R, 1.0, T)
    assert rel(P_A, ref_single(Q, R)) < 1e-9
    assert not np.any(P_D)


# ----------------------------------------------------------------- coupled game
@pytest.mark.parametrize("alpha", [0.0, 0.2, 0.5, 0.85, 1.0])
def test_coupled_finite_matches_tight_reference(alpha):
    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    P_A, P_D = game.solve_finite(alpha)
    r_A, r_D = ref_coupled((1 - alpha) * Q_A_MAX, alpha * Q_D_MAX)
    if alpha < 1:
        assert rel(gain(P_A), gain(r_A)) < 1e-9
    else:
        assert not np.any(P_A)
    if alpha > 0:
        assert rel(gain(P_D), gain(r_D)) < 1e-9
    else:
        assert not np.any(P_D)


def test_terminal_weights_match_reference():
    S_A, S_D = np.diag([0, 0, 1.0, 3.0, 0, 0]), np.diag([0, 0, 2.0, 1.0, 0.1, 0])
    P_A, P_D = solve_finite(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, T, S_A, S_D)
    r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, 1.0, 2.0, S_A=S_A, S_D=S_D)
    assert rel(P_A, r_A) < 1e-9 and rel(P_D, r_D) < 1e-9


@pytest.mark.parametrize("alpha", [0.1, 0.5, 0.9])
def test_coupled_finite_matches_pydiffgame(alpha):
    """PyDiffGame's finite-horizon solver (LSODA, rtol 1e-8) on the paper's vehicle game."""
    PyDiffGame = pytest.importorskip("PyDiffGame")
    Q_A, Q_D = (1 - alpha) * Q_A_MAX, alpha * Q_D_MAX
    g = PyDiffGame.ContinuousPyDiffGame(
        A, [PyDiffGame.Objective(Q=Q_A, R=1.0), PyDiffGame.Objective(Q=Q_D, R=1.0)],
        Bs=[Bc, Bc], T_f=T, P_f=[np.zeros((6, 6)), np.zeros((6, 6))], L=50).solve()
    K_A, K_D = (np.asarray(k)[0] for k in g.K[0])  # gains at t = 0
    mine = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T).gains(alpha)
    assert rel(mine[0], K_A) < 1e-5 and rel(mine[1], K_D) < 1e-5


@pytest.mark.parametrize("alpha", [0.25, 0.6])
def test_coupled_infinite_matches_pydiffgame(alpha):
    PyDiffGame = pytest.importorskip("PyDiffGame")
    Q_A, Q_D = (1 - alpha) * Q_A_MAX, alpha * Q_D_MAX
    g = PyDiffGame.ContinuousPyDiffGame(
        A, [PyDiffGame.Objective(Q=Q_A, R=1.0), PyDiffGame.Objective(Q=Q_D, R=1.0)],
        Bs=[Bc, Bc], epsilon_P=1e-10).solve()
    K_A, K_D = (np.asarray(k)[0] for k in g.K)
    P_A, P_D = solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0)
    assert rel(gain(P_A), K_A) < 1e-5 and rel(gain(P_D), K_D) < 1e-5


@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_infinite_satisfies_both_ares_and_is_stable(seed):
    Q_Am, Q_Dm, R_A, R_D = (Q_A_MAX, Q_D_MAX, 1.0, 1.0) if seed is None else random_weights(seed)
    for alpha in (0.0, 0.3, 0.7, 1.0):
        Q_A, Q_D = (1 - alpha) * Q_Am, alpha * Q_Dm
        P_A, P_D = solve_infinite(A, B, B, Q_A, Q_D, R_A, R_D)
        F_A, F_D = Bc @ Bc.T / R_A, Bc @ Bc.T / R_D
        res_A = A.T @ P_A + P_A @ A - P_A @ F_A @ P_A - P_A @ F_D @ P_D - P_D @ F_D @ P_A + Q_A
        res_D = A.T @ P_D + P_D @ A - P_D @ F_D @ P_D - P_D @ F_A @ P_A - P_A @ F_A @ P_D + Q_D
        assert np.abs(res_A).max() < 1e-9 and np.abs(res_D).max() < 1e-9, alpha
        assert np.linalg.eigvals(A - F_A @ P_A - F_D @ P_D).real.max() < 0, alpha
        assert np.allclose(P_A, P_A.T) and np.allclose(P_D, P_D.T)


def test_infinite_without_stabilising_solution_raises_clear_error():
    with pytest.raises(GameSolverError, match="no stabilising"):
        solve_infinite(A, B, B, np.zeros(6), np.zeros(6), 1.0, 1.0)
    # only the side-slip weighted: yaw and lateral position (integrators) are undetectable
    with pytest.raises(GameSolverError, match="no stabilising"):
        solve_infinite(A, B, B, np.diag([1.0, 0, 0, 0, 0, 0]), np.diag([2.0, 0, 0, 0, 0, 0]), 1.0, 1.0)


def test_full_weight_matrices_accepted():
    rng = np.random.default_rng(5)
    M = rng.normal(size=(6, 6))
    Q_D = M @ M.T * 0.1 + Q_D_MAX
    P_A, P_D = solve_finite(A, B, B, Q_A_MAX, Q_D, 1.0, 1.0, T)
    r_A, r_D = ref_coupled(Q_A_MAX, Q_D)
    assert rel(P_A, r_A) < 1e-9 and rel(P_D, r_D) < 1e-9


# --------------------------------------------------------------------- fast path
ALPHAS = np.concatenate(([0.0, 1e-9, 1e-4, 0.5, 1 - 1e-6, 1.0], np.random.default_rng(0).random(8)))


def _check_map(gm, Q_Am, Q_Dm, R_A, R_D, alphas, tol=1e-7):
    for alpha in alphas:
        K_A, K_D = gm(alpha)
        r_A, r_D = ref_coupled((1 - alpha) * Q_Am, alpha * Q_Dm, R_A, R_D)
        for K, r, silent, R in ((K_A, r_A, alpha == 1.0, R_A), (K_D, r_D, alpha == 0.0, R_D)):
            if silent:
                assert not np.any(K)  # an exactly zero gain
            else:
                assert rel(K, gain(r, R)) < tol, alpha


def test_gain_map_default_weights_within_1e7_of_reference():
    gm = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T))
    assert gm.max_error < 1e-9
    _check_map(gm, Q_A_MAX, Q_D_MAX, 1.0, 1.0, ALPHAS)


def test_gain_map_cache_is_shared_and_keyed_by_the_game():
    """A second map of the same game comes from the process cache, identical to the first;
    any change of the game's data builds a new one."""
    import sys
    from fmus.common import game as game_module
    game_module._GAIN_MAPS.clear()
    first = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T))
    again = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T))
    assert (first.from_cache, again.from_cache) == (False, True)
    assert sys._takeover_gain_maps is game_module._GAIN_MAPS  # shared by every copy in the process
    for alpha in np.linspace(0.0, 1.0, 37):
        for k1, k2 in zip(first(alpha), again(alpha)):
            assert np.array_equal(k1, k2)
    other = GainMap(Game(A, B, B, Q_A_MAX, np.asarray(Q_D_MAX) * 1.01, 1.0, 1.0, T))
    assert not other.from_cache
    assert not np.allclose(other(0.5)[1], first(0.5)[1])
    assert not GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, 1.2 * T)).from_cache


@pytest.mark.parametrize("seed", [11, 12])
def test_gain_map_random_user_weights(seed):
    Q_Am, Q_Dm, R_A, R_D = random_weights(seed)
    gm = GainMap(Game(A, B, B, Q_Am, Q_Dm, R_A, R_D, 2.3))
    for alpha in np.random.default_rng(seed).random(4):
        K_A, K_D = gm(alpha)
        r_A, r_D = ref_coupled((1 - alpha) * Q_Am, alpha * Q_Dm, R_A, R_D, T=2.3)
        assert rel(K_A, gain(r_A, R_A)) < 1e-7 and rel(K_D, gain(r_D, R_D)) < 1e-7


def test_gain_map_stiff_weights_still_exact():
    """Heavy weights (a fast closed loop, the gain bends sharply near alpha = 0: the map
    splits [0, 1] into pieces) and a longer horizon."""
    Q_Am, Q_Dm = np.diag([0, 0, 0, 50.0, 0, 0]), np.diag([0, 0, 200.0, 30.0, 0, 0])
    gm = GainMap(Game(A, B, B, Q_Am, Q_Dm, 0.2, 0.1, 3.0))
    assert gm.pieces > 1
    for alpha in (0.003, 0.03, 0.5, 0.97):
        K_A, K_D = gm(alpha)
        r_A, r_D = ref_coupled((1 - alpha) * Q_Am, alpha * Q_Dm, 0.2, 0.1, T=3.0)
        assert rel(K_A, gain(r_A, 0.2)) < 1e-7 and rel(K_D, gain(r_D, 0.1)) < 1e-7


def test_gain_map_infinite_matches_care_at_endpoints_and_residual_inside():
    gm = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T), mode="infinite")
    K_A, K_D = gm(0.0)
    assert rel(K_A, gain(solve_continuous_are(A, Bc, Q_A_MAX, np.eye(1)))) < 1e-9 and not np.any(K_D)
    K_A, K_D = gm(1.0)
    assert rel(K_D, gain(solve_continuous_are(A, Bc, Q_D_MAX, np.eye(1)))) < 1e-9 and not np.any(K_A)
    for alpha in (0.123, 0.5, 0.91):
        K_A, K_D = gm(alpha)
        P_A, P_D = solve_infinite(A, B, B, (1 - alpha) * Q_A_MAX, alpha * Q_D_MAX, 1.0, 1.0)
        assert rel(K_A, gain(P_A)) < 1e-8 and rel(K_D, gain(P_D)) < 1e-8


# ------------------------------------------------------------- scheduled horizon
def linear_schedule(s, t_S=3.0, t_E=8.0):
    return float(np.clip((s - t_S) / (t_E - t_S), 0.0, 1.0))


def test_scheduled_with_constant_schedule_equals_frozen():
    P = solve_scheduled(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, 2.0, T, lambda s: 0.4)
    r_A, r_D = ref_coupled(0.6 * Q_A_MAX, 0.4 * Q_D_MAX)
    assert rel(P[0], r_A) < 1e-9 and rel(P[1], r_D) < 1e-9


@pytest.mark.parametrize("t", [2.0, 2.9, 5.0, 7.2])
def test_scheduled_matches_reference(t):
    P_A, P_D = solve_scheduled(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, t, T, linear_schedule, (3.0, 8.0))
    r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=linear_schedule, t0=t, breaks=(3.0, 8.0))
    assert rel(P_A, r_A) < 1e-9 and rel(P_D, r_D) < 1e-9


def step_schedule(s):
    return 1.0 if 3.0 <= s else 0.0


def test_schedule_gain_map_step_transition():
    """A jump of alpha inside the horizon: the gains anticipate the takeover."""
    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    sm = ScheduleGainMap(game, step_schedule, (3.0,))
    for t in (0.5, 1.8, 2.5, 2.99, 3.0, 4.0):
        K_A, K_D = sm(t)
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=step_schedule, t0=t, breaks=(3.0,))
        scale_A, scale_D = 1e-2 * 45.0, 1e-2 * 59.0  # the measure's floor: 1 % of the largest gain
        assert np.abs(K_A - gain(r_A)).max() <= 1e-7 * max(np.abs(gain(r_A)).max(), scale_A)
        assert np.abs(K_D - gain(r_D)).max() <= 1e-7 * max(np.abs(gain(r_D)).max(), scale_D)
    assert np.any(sm(2.5)[1])  # the driver acts before t_S: the horizon sees its authority
    assert not np.any(sm(1.4)[1])  # ... but not before t_S - T


# ------------------------------------------------------------------ player core
def test_player_torque_is_minus_gain_times_tracking_error():
    x = np.array([0.01, 0.02, -0.03, 0.4, 0.05, -0.1])
    x_ref = np.array([0.0, 0.005, 0.02, 1.0, 0.0, 0.0])
    ada, drv = PlayerCore("A"), PlayerCore("D")
    for alpha in (0.0, 0.37, 1.0):
        r_A, r_D = ref_coupled((1 - alpha) * Q_A_MAX, alpha * Q_D_MAX)
        u_A, u_D = -gain(r_A) @ (x - x_ref), -gain(r_D) @ (x - x_ref)
        assert ada.torque(1.0, x, x_ref, alpha) == pytest.approx(u_A, rel=1e-7, abs=1e-12)
        assert drv.torque(1.0, x, x_ref, alpha) == pytest.approx(u_D, rel=1e-7, abs=1e-12)


def test_player_rejects_bad_parameters_and_alpha():
    with pytest.raises(ParameterError, match="R_A"):
        PlayerCore("A", PlayerParams(R_A=0.0))
    with pytest.raises(ParameterError, match="T_horizon"):
        PlayerCore("A", PlayerParams(T_horizon=-1.0))
    with pytest.raises(ParameterError, match=r"Q_D_max\[psi\]"):
        PlayerCore("A", PlayerParams(Q_D_max=(0, 0, -1.0, 0, 0, 0)))
    with pytest.raises(ParameterError, match="alpha"):
        PlayerCore("D").torque(0.0, np.zeros(6), np.zeros(6), 1.5)
    with pytest.raises(ParameterError, match="schedule"):
        PlayerCore("D", PlayerParams(solver=2))


def test_player_scheduled_rejects_adaptive_transition():
    from fmus.common.transition import TransitionParams
    with pytest.raises(ParameterError, match="adaptive"):
        PlayerCore("D", PlayerParams(solver=2), transition=TransitionParams(strategy=5))
