"""The Riccati solvers (fmus/common/riccati.py) against independent references:

* scipy.linalg.solve_continuous_are (one player silent, infinite horizon);
* scipy.integrate.solve_ivp, DOP853, rtol 1e-12, of the Riccati equations written out
  again in tests/game_reference.py (single and coupled, finite horizon, scheduled);
* the public PyDiffGame package (PyPI ``pydiffgame``) on the paper's vehicle game;
* the algebraic equations themselves (residual) and the closed-loop eigenvalues.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from fmus.common.errors import GameSolverError
from fmus.common.game import Game
from fmus.common.riccati import solve_finite, solve_infinite, solve_scheduled
from game_reference import A, B, Bc, Q_A_MAX, Q_D_MAX, T, gain, random_weights, ref_coupled, ref_single, rel


# ------------------------------------------------------------- one player silent
def test_silent_driver_infinite_equals_care():
    P_A, P_D = solve_infinite(A, B, B, Q_A_MAX, np.zeros((6, 6)), 1.0, 1.0)
    ref = solve_continuous_are(A, Bc, Q_A_MAX, np.eye(1))
    assert np.abs(P_A - ref).max() / np.abs(ref).max() < 5e-13  # measured 4.7e-14
    assert not np.any(P_D)  # exactly zero


def test_silent_adas_infinite_equals_care_with_user_weights():
    Q = np.diag([1.0, 0.5, 7.0, 2.0, 0.1, 0.0])
    P_A, P_D = solve_infinite(A, B, B, np.zeros(6), Q, 2.0, 0.7)
    ref = solve_continuous_are(A, Bc, Q, 0.7 * np.eye(1))
    assert np.abs(P_D - ref).max() / np.abs(ref).max() < 5e-13  # measured 1.6e-14
    assert not np.any(P_A)


@pytest.mark.parametrize("Q, R", [(Q_A_MAX, 1.0), (np.diag([3.0, 1.0, 10.0, 2.0, 0.5, 0.1]), 0.3)])
def test_silent_player_finite_equals_single_riccati_ode(Q, R):
    P_A, P_D = solve_finite(A, B, B, Q, np.zeros(6), R, 1.0, T)
    assert rel(P_A, ref_single(Q, R)) < 1e-12  # measured 6.7e-14
    assert not np.any(P_D)


# ----------------------------------------------------------------- coupled game
@pytest.mark.parametrize("alpha", [0.0, 0.2, 0.5, 0.85, 1.0])
def test_coupled_finite_matches_tight_reference(alpha):
    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    P_A, P_D = game.solve_finite(alpha)
    r_A, r_D = ref_coupled((1 - alpha) * Q_A_MAX, alpha * Q_D_MAX)
    if alpha < 1:  # measured at most 1.7e-13 (both players, these alphas)
        assert rel(gain(P_A), gain(r_A)) < 2e-12
    else:
        assert not np.any(P_A)
    if alpha > 0:
        assert rel(gain(P_D), gain(r_D)) < 2e-12
    else:
        assert not np.any(P_D)


def test_terminal_weights_match_reference():
    S_A, S_D = np.diag([0, 0, 1.0, 3.0, 0, 0]), np.diag([0, 0, 2.0, 1.0, 0.1, 0])
    P_A, P_D = solve_finite(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, T, S_A, S_D)
    r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, 1.0, 2.0, S_A=S_A, S_D=S_D)
    assert rel(P_A, r_A) < 2e-13 and rel(P_D, r_D) < 2e-13  # measured 1.5e-14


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
    assert rel(mine[0], K_A) < 5e-8 and rel(mine[1], K_D) < 5e-8  # measured 6.7e-9 (LSODA's)


@pytest.mark.parametrize("alpha", [0.25, 0.6])
def test_coupled_infinite_matches_pydiffgame(alpha):
    PyDiffGame = pytest.importorskip("PyDiffGame")
    Q_A, Q_D = (1 - alpha) * Q_A_MAX, alpha * Q_D_MAX
    g = PyDiffGame.ContinuousPyDiffGame(
        A, [PyDiffGame.Objective(Q=Q_A, R=1.0), PyDiffGame.Objective(Q=Q_D, R=1.0)],
        Bs=[Bc, Bc], epsilon_P=1e-10).solve()
    K_A, K_D = (np.asarray(k)[0] for k in g.K)
    P_A, P_D = solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0)
    assert rel(gain(P_A), K_A) < 1e-12 and rel(gain(P_D), K_D) < 1e-12  # measured 6.7e-14


# ------------------------------------------------------ random weight and R sets
#: random_weights(seed): diagonal Q_A_max in [0, 10], Q_D_max in [0, 30] (30 % of the entries
#: zero, the lateral position always weighted), R_A, R_D in [0.2, 5]
RANDOM_SETS = (1, 2, 3, 4, 5, 6)
RANDOM_ALPHAS = (0.2, 0.5, 0.8)


def _pydiffgame(PyDiffGame, Q_A, Q_D, R_A, R_D, finite):
    horizon = dict(T_f=T, P_f=[np.zeros((6, 6)), np.zeros((6, 6))], L=50) if finite else dict(epsilon_P=1e-10)
    g = PyDiffGame.ContinuousPyDiffGame(
        A, [PyDiffGame.Objective(Q=Q_A, R=R_A), PyDiffGame.Objective(Q=Q_D, R=R_D)], Bs=[Bc, Bc], **horizon).solve()
    return [np.asarray(k)[0] for k in (g.K[0] if finite else g.K)]  # finite: the gains at t = 0


@pytest.mark.parametrize("seed", RANDOM_SETS)
def test_coupled_finite_random_weights_match_solve_ivp(seed):
    """Measured at most 2.0e-9 (seed 5, alpha 0.5: the exact solve itself is 2e-9 off a
    rtol-1e-13 integration there, the reference 2e-11); tolerance 2e-8."""
    Q_Am, Q_Dm, R_A, R_D = random_weights(seed)
    for alpha in RANDOM_ALPHAS:
        Q_A, Q_D = (1 - alpha) * Q_Am, alpha * Q_Dm
        P_A, P_D = solve_finite(A, B, B, Q_A, Q_D, R_A, R_D, T)
        r_A, r_D = ref_coupled(Q_A, Q_D, R_A, R_D)
        assert rel(gain(P_A, R_A), gain(r_A, R_A)) < 2e-8, alpha
        assert rel(gain(P_D, R_D), gain(r_D, R_D)) < 2e-8, alpha


@pytest.mark.parametrize("seed", RANDOM_SETS)
def test_coupled_random_weights_match_pydiffgame(seed):
    """PyDiffGame (LSODA at rtol 1e-8 for the finite horizon; its own iteration for the
    infinite one) on random weight and R sets. Measured at most 3.1e-7 (finite) and 7.9e-13
    (infinite); tolerances 3e-6 and 1e-11."""
    PyDiffGame = pytest.importorskip("PyDiffGame")
    Q_Am, Q_Dm, R_A, R_D = random_weights(seed)
    for alpha in RANDOM_ALPHAS:
        Q_A, Q_D = (1 - alpha) * Q_Am, alpha * Q_Dm
        K_A, K_D = _pydiffgame(PyDiffGame, Q_A, Q_D, R_A, R_D, finite=True)
        P_A, P_D = solve_finite(A, B, B, Q_A, Q_D, R_A, R_D, T)
        assert rel(gain(P_A, R_A), K_A) < 3e-6 and rel(gain(P_D, R_D), K_D) < 3e-6, alpha
        K_A, K_D = _pydiffgame(PyDiffGame, Q_A, Q_D, R_A, R_D, finite=False)
        P_A, P_D = solve_infinite(A, B, B, Q_A, Q_D, R_A, R_D)
        assert rel(gain(P_A, R_A), K_A) < 1e-11 and rel(gain(P_D, R_D), K_D) < 1e-11, alpha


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
    assert rel(P_A, r_A) < 3e-12 and rel(P_D, r_D) < 3e-12  # measured 3.0e-13


# ------------------------------------------------------------- scheduled horizon
def linear_schedule(s, t_S=3.0, t_E=8.0):
    return float(np.clip((s - t_S) / (t_E - t_S), 0.0, 1.0))


def test_scheduled_with_constant_schedule_equals_frozen():
    P = solve_scheduled(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, 2.0, T, lambda s: 0.4)
    r_A, r_D = ref_coupled(0.6 * Q_A_MAX, 0.4 * Q_D_MAX)
    assert rel(P[0], r_A) < 5e-13 and rel(P[1], r_D) < 5e-13  # measured 4.9e-14


@pytest.mark.parametrize("t", [2.0, 2.9, 5.0, 7.2])
def test_scheduled_matches_reference(t):
    P_A, P_D = solve_scheduled(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, t, T, linear_schedule, (3.0, 8.0))
    r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=linear_schedule, t0=t, breaks=(3.0, 8.0))
    assert rel(P_A, r_A) < 1e-11 and rel(P_D, r_D) < 1e-11  # measured 9.1e-13


def test_scheduled_batch_steps_stay_inside_the_stability_region():
    """A drawn game (bench_game's scheduled set 12: T = 2.88 s, heavy steering weights) at
    horizons that straddle t_S, the ADAS alone over their first 1-2 s. Each member of a
    scheduled batch takes its own steps; where alpha is constant the fast modes decay and the
    steps grew to the edge of DOP853's stability region, where the error estimate no longer
    bounds the error: the ADAS's gain was 2.4e-9 off at rtol 1e-10 (1e-13 at t = 1.055, by
    luck). Held below STIFF_LIMIT over the fastest rate, every gain meets the tolerance.
    Reference: the plain equations with scipy's solve_ivp."""
    from fmus.common.riccati import solve_scheduled_batch
    from fmus.common.vehicle_data import VehicleParams, vehicle_matrices

    veh = VehicleParams(M=2960.8112831775456, Jz=2956.0647366528024, v=39.69756929973215, lf=1.349686453152104,
                        lr=2.008456748467962, Cf=33078.23023277197, Cr=52345.455682097585,
                        i_s=20.680470251837846, Js=0.04077232159875723, Cs=1.8772584368328373,
                        Ds=0.4853849346209546)
    Am, Bv = vehicle_matrices(veh)
    Bm = np.asarray(Bv, float).reshape(6, 1)
    Q_A = np.diag([0.0, 0.0, 32.91091710788462, 33.441357594567286, 0.0, 28.925306159174784])
    Q_D = np.diag([8.738433836344145, 0.0, 35.276359472868904, 0.0, 38.74710563295849, 47.7201329887081])
    R_A, R_D, T_h = 6.263847546025731, 13.016058431468592, 2.8794936328852043
    ts = np.array([1.055, 1.189, 2.257])
    P_A, P_D = solve_scheduled_batch(Am, Bm, Bm, Q_A, Q_D, R_A, R_D, ts, T_h, np.vectorize(linear_schedule),
                                     (3.0, 8.0), rtol=1e-10, floor=1e-3)
    for k, t in enumerate(ts):
        r_A, r_D = ref_coupled(Q_A, Q_D, R_A, R_D, T=T_h, alpha_of=linear_schedule, t0=t, breaks=(3.0, 8.0),
                               system=(Am, Bm), rtol=1e-13, atol=1e-18)
        assert rel(Bm.T @ P_A[k], Bm.T @ r_A) < 1e-10, t  # measured <= 3.7e-12 (2.4e-9 before)
        assert rel(Bm.T @ P_D[k], Bm.T @ r_D) < 1e-10, t  # measured <= 4.5e-13 (3.1e-9 before)


def test_finite_batch_with_a_denormal_weight_stays_finite():
    """A player whose only weight is 5e-324 (drawn by the property test): its scale's inverse
    overflows; the solve must stay finite and match the same game with that weight at 0 to
    rounding (the weight changes P by ~1e-324)."""
    from fmus.common.riccati import solve_finite_batch
    from game_reference import A, B, Q_A_MAX
    Q_D = np.diag([0, 0, 5e-324, 0, 0, 5e-324])
    P_A, P_D = solve_finite_batch(A, B, B, Q_A_MAX, Q_D, 1.7, 1.5, 1.4)
    R_A, R_D = solve_finite_batch(A, B, B, Q_A_MAX, np.zeros((6, 6)), 1.7, 1.5, 1.4)
    assert np.all(np.isfinite(P_A)) and np.all(np.isfinite(P_D))
    assert np.allclose(P_A, R_A, rtol=1e-10, atol=0) and np.abs(P_D).max() < 1e-300


def test_each_gain_accurate_to_the_tolerance_where_its_row_is_small():
    """A drawn game (heavy heading weight, R_D = 19: the driver's gain row of P_D, the steering
    rate's, is about 1e-4 of P_D's largest entry). Error control against each block's largest
    entry left that row, so the gain, 1e-5 off at rtol 1e-10; measured against each row's own
    size the gains meet the tolerance. Reference: the plain equations with scipy's solve_ivp."""
    from fmus.common.vehicle_data import VehicleParams, vehicle_matrices

    veh = VehicleParams(M=2540.994852684382, Jz=2109.6594792835485, lf=0.7203466310464074, lr=0.85,
                        Cf=22532.130600084503, Cr=84610.624189149, i_s=25.581670179733536, Js=0.02,
                        Cs=1.004509742518383, Ds=0.43798295209856136, v=49.07547273120015)
    Am, Bv = vehicle_matrices(veh)
    Bm = np.asarray(Bv, float).reshape(6, 1)
    Q_A = 0.7 * np.diag([0, 0, 0, 2.00001, 0, 26.57297312704004])
    Q_D = 0.3 * np.diag([0, 0, 41.620250779293656, 1.246206595182942, 0.8571428571428571, 21.830435151912482])
    R_A, R_D, T_h = 1 / 3, 19.01256949844743, 1.3
    P_ref = ref_coupled(Q_A, Q_D, R_A, R_D, T=T_h, system=(Am, Bm), rtol=1e-13, atol=1e-18)
    ref_A, ref_D = (Bm.T @ P_ref[0])[0] / R_A, (Bm.T @ P_ref[1])[0] / R_D
    for rtol in (1e-10, 1e-12):
        P_A, P_D = solve_finite(Am, Bm, Bm, Q_A, Q_D, R_A, R_D, T_h, rtol=rtol)
        K_A, K_D = (Bm.T @ P_A)[0] / R_A, (Bm.T @ P_D)[0] / R_D
        assert rel(K_A, ref_A) < 10 * rtol and rel(K_D, ref_D) < 10 * rtol, rtol  # measured <= 1e-11, 1e-13
