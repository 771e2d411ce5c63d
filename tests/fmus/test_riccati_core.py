"""fmus/common/riccati.py function by function, fast (the mutation run's session, issue 19):
the inputs' validation and its messages, the batched solves (weight sets, authority factors,
scales), the scheduled batch, full_authority, the infinite horizon's Newton iteration and its
fallbacks. Every number is checked against an independent reference: analytic solutions of
scalar games, scipy's solve_continuous_are, solve_ivp of the equations written out again
(tests/game_reference.py) or the equations' residual written out here; tolerances about 10x
above the measured error (noted at each)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov

from fmus.common import riccati as ric
from fmus.common.errors import GameSolverError
from game_reference import A, B, Bc, Q_A_MAX, Q_D_MAX, T, ref_coupled, rel

F1 = Bc @ Bc.T  # B R^-1 B' for R = 1
ZERO = np.zeros((6, 6))


def residuals(P_A, P_D, Q_A, Q_D, F_A=F1, F_D=F1, A=A):
    """The coupled AREs written out (module docstring of riccati.py), both players."""
    r_A = A.T @ P_A + P_A @ A - P_A @ F_A @ P_A - P_A @ F_D @ P_D - P_D @ F_D @ P_A + Q_A
    r_D = A.T @ P_D + P_D @ A - P_D @ F_D @ P_D - P_D @ F_A @ P_A - P_A @ F_A @ P_D + Q_D
    return r_A, r_D


def scalar_game(a, q, f, tau):
    """dp/dtau = q + 2 a p - f p^2, p(0) = 0 (a scalar Riccati equation), exactly:
    p = q sinh(l tau) / (l cosh(l tau) - a sinh(l tau)), l = sqrt(a^2 + f q)."""
    lam = np.sqrt(a * a + f * q)
    return q * np.sinh(lam * tau) / (lam * np.cosh(lam * tau) - a * np.sinh(lam * tau))


# ------------------------------------------------------------------------ inputs
@pytest.mark.parametrize("kw, message", [
    (dict(B_A=np.ones(5)), r"input matrix must have 6 rows, got shape \(5, 1\)"),
    (dict(B_D=np.ones((7, 1))), r"input matrix must have 6 rows, got shape \(7, 1\)"),
    (dict(R_A=np.eye(2)), r"R must be 1x1, got shape \(2, 2\)"),
    (dict(R_D=np.ones((1, 2))), r"R must be 1x1, got shape \(1, 2\)"),
    (dict(R_A=0.0), r"R must be symmetric positive definite, got \[\[0.0\]\]"),
    (dict(R_D=-1e-3), r"R must be symmetric positive definite, got \[\[-0.001\]\]"),
    (dict(R_A=np.inf), r"R must be symmetric positive definite, got \[\[inf\]\]"),
    (dict(Q_A=np.ones(5)), r"Q_A must have 6 diagonal entries or shape \(6, 6\), got \(5, 5\)"),
    (dict(Q_D=np.ones((7, 7))), r"Q_D must have 6 diagonal entries or shape \(6, 6\), got \(7, 7\)"),
    (dict(Q_D=np.ones((5, 6))), r"Q_D must have 6 diagonal entries or shape \(6, 6\), got \(5, 6\)"),
    (dict(Q_A=np.diag([0, 0, 0, np.nan, 0, 0])), r"Q_A must be finite$"),
    (dict(Q_D=2.0), r"Q_D must have 6 diagonal entries or shape \(6, 6\), got \(\)"),
    (dict(B_A=np.ones((6, 2)), R_A=1.0), r"R must be 2x2, got shape \(1, 1\)"),
    (dict(A=np.ones((6, 5))), r"A must be square, got shape \(6, 5\)"),
    (dict(A=np.ones((5, 6))), r"A must be square, got shape \(5, 6\)"),
])
def test_infinite_inputs_refused_with_their_reason(kw, message):
    args = dict(A=A, B_A=B, B_D=B, Q_A=Q_A_MAX, Q_D=Q_D_MAX, R_A=1.0, R_D=1.0) | kw
    with pytest.raises(ValueError, match=message):
        ric.solve_infinite(**args)


@pytest.mark.parametrize("kw, message", [
    (dict(Q_A=np.ones((2, 5, 5))), r"Q_A must be finite with shape \(n,\), \(n, n\) or \(N, n, n\), got \(2, 5, 5\)"),
    (dict(S_D=np.ones((2, 7, 7))), r"S_D must be finite with shape .* got \(2, 7, 7\)"),
    (dict(S_A=np.full((1, 6, 6), np.inf)), r"S_A must be finite with shape .* got \(1, 6, 6\)"),
    (dict(Q_D=np.ones(7)), r"Q_D must have 6 diagonal entries or shape \(6, 6\), got \(7, 7\)"),
    (dict(T=0.0), r"horizon T = 0.0 must be a finite number > 0 s"),
    (dict(T=-1.0), r"horizon T = -1.0 must be a finite number > 0 s"),
    (dict(T=np.inf), r"horizon T = inf must be a finite number > 0 s"),
    (dict(T=np.nan), r"horizon T = nan must be a finite number > 0 s"),
])
def test_finite_batch_inputs_refused_with_their_reason(kw, message):
    args = dict(A=A, B_A=B, B_D=B, Q_A=Q_A_MAX, Q_D=Q_D_MAX, R_A=1.0, R_D=1.0, T=T) | kw
    with pytest.raises(ValueError, match=message):
        ric.solve_finite_batch(**args)


def test_two_input_players_with_full_R_and_their_symmetric_parts():
    """Players of two inputs each (B of shape (n, 2)), R given non-symmetric: its symmetric part
    is the weight; a terminal weight for the ADAS (the arguments by keyword). Against solve_ivp of the written-out equations (F_i = B_i R_i^-1 B_i') and,
    one player silent, scipy's CARE. Measured 3.9e-14 (finite), 3.4e-15 (CARE)."""
    n = 3
    A3 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -0.5]])
    B_A = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.0]])
    B_D = np.array([[0.0, 0.2], [1.0, 0.0], [0.0, 1.0]])
    R_A = np.array([[2.0, 1.0], [0.0, 1.0]])  # symmetric part [[2, .5], [.5, 1]]
    R_Ds = np.array([[1.0, -0.3], [-0.3, 0.5]])
    Q_A, Q_D = np.diag([1.0, 0.0, 2.0]), np.diag([0.5, 3.0, 0.0])
    R_As = 0.5 * (R_A + R_A.T)
    F_A, F_D = B_A @ np.linalg.solve(R_As, B_A.T), B_D @ np.linalg.solve(R_Ds, B_D.T)
    S_A = np.diag([0.0, 2.0, 0.5])
    P_A, P_D = ric.solve_finite(A3, B_A, B_D, Q_A, Q_D, R_A, R_Ds, 2.0, S_A=S_A, S_D=None, rtol=1e-12)

    from scipy.integrate import solve_ivp

    def f(t, y):
        pa, pd = y[:9].reshape(3, 3), y[9:].reshape(3, 3)
        ra, rd = residuals(pa, pd, Q_A, Q_D, F_A, F_D, A=A3)
        return -np.concatenate((ra.ravel(), rd.ravel()))

    y0 = np.concatenate((S_A.ravel(), np.zeros(9)))
    y = solve_ivp(f, (2.0, 0.0), y0, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    assert rel(P_A, y[:9].reshape(3, 3)) < 5e-13 and rel(P_D, y[9:].reshape(3, 3)) < 5e-13
    P_A, P_D = ric.solve_infinite(A3, B_A, B_D, Q_A + np.eye(n), None, R_A, R_Ds)
    ref = solve_continuous_are(A3, B_A, Q_A + np.eye(n), R_As)
    assert rel(P_A, ref) < 5e-14 and not np.any(P_D)


# ------------------------------------------------------------------ right-hand side
def test_rhs_batched_with_authority_factors_is_the_written_out_equation():
    """riccati_rhs over a batch of 3 (one F for all, w_i per member): the module docstring's
    -dP_i/dt with F_i -> w_i F_i. Exact to rounding (measured 3.4e-16 relative)."""
    rng = np.random.default_rng(3)
    M = rng.normal(size=(2, 3, 6, 6))
    P_A, P_D = M[0] @ np.swapaxes(M[0], 1, 2), M[1] @ np.swapaxes(M[1], 1, 2)
    F_D = 0.5 * F1 + np.diag([0, 0, 0, 0, 0, 1.0])
    w_A, w_D = np.array([1.0, 0.3, 2.0]), np.array([0.7, 1.0, 0.1])
    d_A, d_D = ric.riccati_rhs(P_A, P_D, A, F1, F_D, Q_A_MAX, Q_D_MAX, w_A, w_D)
    for k in range(3):
        r_A, r_D = residuals(P_A[k], P_D[k], Q_A_MAX, Q_D_MAX, w_A[k] * F1, w_D[k] * F_D)
        assert rel(d_A[k], r_A) < 5e-15 and rel(d_D[k], r_D) < 5e-15, k


# ------------------------------------------------------------------ finite horizon
def test_scalar_symmetric_game_finite_is_analytic():
    """A scalar game with equal players: P_A = P_D = p, dp/dtau = q + 2 a p - 3 p^2 (f = 3:
    own F once, the coupling twice); measured 2e-15."""
    for a, q, tau in ((1.0, 2.0, 1.5), (-0.5, 0.3, 4.0)):
        P_A, P_D = ric.solve_finite(np.array([[a]]), [1.0], [1.0], [q], [q], 1.0, 1.0, tau)
        p = scalar_game(a, q, 3.0, tau)
        assert abs(P_A[0, 0] / p - 1) < 1e-13 and abs(P_D[0, 0] / p - 1) < 1e-13, (a, q)


def test_finite_batch_members_each_their_own_game():
    """Three weight sets (N, n, n) in one integration, R_D = 2; each against solve_ivp.
    Measured at most 1.9e-13."""
    Q_A = np.array([Q_A_MAX, 2 * Q_A_MAX, np.diag([1.0, 0, 0, 3, 0, 0])])
    Q_D = np.array([Q_D_MAX, 0.5 * Q_D_MAX, np.diag([0, 0, 5.0, 1, 0.2, 0])])
    P_A, P_D = ric.solve_finite_batch(A, B, B, Q_A, Q_D, 1.0, 2.0, T)
    assert P_A.shape == P_D.shape == (3, 6, 6)
    for k in range(3):
        r_A, r_D = ref_coupled(Q_A[k], Q_D[k], 1.0, 2.0)
        assert rel(P_A[k], r_A) < 2e-12 and rel(P_D[k], r_D) < 2e-12, k


def test_finite_batch_terminal_weights_broadcast_against_a_batch_of_one():
    """Q given for a batch of 2, terminal weights as diagonals (a batch of one each, the same
    for both members), S_A not symmetric (its symmetric part counts). Measured 2.4e-13."""
    Q_A = np.array([Q_A_MAX, 3 * Q_A_MAX])
    S_A = np.diag([0, 0, 1.0, 2.0, 0, 0])
    S_A_ns = S_A + np.triu(np.ones((6, 6)), 1) * 0.2
    S_A_sym = 0.5 * (S_A_ns + S_A_ns.T)
    S_D = np.array([0, 0, 3.0, 0, 0.5, 0])
    P_A, P_D = ric.solve_finite_batch(A, B, B, Q_A, Q_D_MAX, 1.0, 1.0, T, S_A=S_A_ns[None], S_D=S_D)
    for k in range(2):
        r_A, r_D = ref_coupled(Q_A[k], Q_D_MAX, S_A=S_A_sym, S_D=np.diag(S_D))
        assert rel(P_A[k], r_A) < 3e-12 and rel(P_D[k], r_D) < 3e-12, k


def test_finite_batch_authority_factors_scale_the_players_inputs():
    """w_i (one per member) multiply F_i: the same as R_i / w_i; the batch's size is that of w
    when the weights are single. Measured 1.9e-14."""
    P_A, P_D = ric.solve_finite_batch(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T, w_A=[0.5, 2.0], w_D=[3.0, 0.25])
    assert P_A.shape == (2, 6, 6)
    for k, (w_A, w_D) in enumerate(((0.5, 3.0), (2.0, 0.25))):
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, 1 / w_A, 1 / w_D)
        assert rel(P_A[k], r_A) < 2e-13 and rel(P_D[k], r_D) < 2e-13, k


@pytest.mark.parametrize("q_A, q_D, w_A, w_D", [(0.1, 0.01, [0.5, 1.0], [2.0, 1.0]), (0.2, 0.05, 2.0, 2.0)])
def test_finite_batch_authority_factors_below_one_and_equal(q_A, q_D, w_A, w_D):
    """Weights of scale 0.5 and 0.2 (or both 1) with w_i of 0.5-2: the factors times the scales
    are all below 1 (or all 2). Against solve_ivp with R_i / w_i; measured 2e-14."""
    P_A, P_D = ric.solve_finite_batch(A, B, B, q_A * Q_A_MAX, q_D * Q_D_MAX, 1.0, 1.0, T, w_A=w_A, w_D=w_D)
    for k, (wa, wd) in enumerate(zip(np.broadcast_to(w_A, 2 if np.ndim(w_A) else 1), np.broadcast_to(w_D, 2 if np.ndim(w_D) else 1))):
        r_A, r_D = ref_coupled(q_A * Q_A_MAX, q_D * Q_D_MAX, 1 / wa, 1 / wd)
        assert rel(P_A[k], r_A) < 2e-13 and rel(P_D[k], r_D) < 2e-13, k


def test_finite_escape_is_a_solver_error():
    """A negative weight (q = -10, a = 1: dp/dtau = -10 + 2 p - p^2 = -9 - (p - 1)^2, so
    p = 1 + 3 tan(-atan(1/3) - 3 tau) reaches -inf at tau = (pi/2 - atan(1/3)) / 3 = 0.42 s),
    the driver silent: over 5 s the integration diverges and says so (it returned NaN before)."""
    with pytest.raises(GameSolverError, match="the coupled Riccati integration"):
        ric.solve_finite(np.array([[1.0]]), [1.0], [1.0], [-10.0], None, 1.0, 1.0, 5.0)


@pytest.mark.parametrize("scale", [1e-9, 1e9])
def test_finite_relative_accuracy_for_any_weight_scale(scale):
    """A player's weights 1e-9 or 1e9 times the paper's: its P is as accurate relative to its
    size (each player's cost normalised by its scale). Measured 1.5e-13 and 3.3e-13."""
    P_A, P_D = ric.solve_finite(A, B, B, scale * Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    r_A, r_D = ref_coupled(scale * Q_A_MAX, Q_D_MAX, atol=1e-14 * min(scale, 1.0))
    assert rel(P_A, r_A) < 3e-12 and rel(P_D, r_D) < 3e-12


def test_finite_scalar_and_none_weights():
    """A scalar weight is every entry of Q (here a rank-one Q = 2 * ones), None is zero; a
    short horizon of 0.5 s. Measured 1.3e-13; the silent player's P exactly 0."""
    P_A, P_D = ric.solve_finite_batch(A, B, B, 2.0, None, 1.0, 1.0, 0.5)
    r_A, _ = ref_coupled(2 * np.ones((6, 6)), ZERO, T=0.5)
    assert P_A.shape == P_D.shape == (1, 6, 6)
    assert rel(P_A[0], r_A) < 2e-12 and not np.any(P_D)


def test_finite_zero_and_tiny_weights_normalised_apart():
    """A player with weights of 1e-200 (below the scale's 1e-150 floor: not normalised) beside
    one of the paper's: the first one's P is 1e-200 times that of the unit game to first order
    (its own terms are below rounding), the second the game with the first silent. Measured
    1.5e-13 and 3.6e-14."""
    P_A, P_D = ric.solve_finite(A, B, B, 1e-200 * Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    r_A, r_D = ref_coupled(ZERO, Q_D_MAX)
    lin = ref_coupled(Q_A_MAX, Q_D_MAX, 1e200, 1.0)[0]  # A's own quadratic term scaled away
    assert rel(P_D, r_D) < 2e-12
    assert np.all(np.isfinite(P_A)) and rel(P_A * 1e200, lin) < 5e-13


def test_finite_denormal_adas_weight_is_silent():
    """The ADAS's only weights 5e-324 (its scale's inverse overflows, so it is not normalised):
    its P is 0 to rounding and the driver's that of the game with the ADAS silent, exactly
    (measured 0 and 0: the ADAS's 1e-324 terms vanish in the driver's sums)."""
    P_A, P_D = ric.solve_finite_batch(A, B, B, np.diag([0, 0, 5e-324, 0, 0, 5e-324]), Q_D_MAX, 1.7, 1.5, 1.4)
    r_A, r_D = ref_coupled(ZERO, Q_D_MAX, 1.7, 1.5, T=1.4)
    assert np.all(np.isfinite(P_A)) and np.abs(P_A).max() < 1e-300
    assert rel(P_D[0], r_D) < 2e-12


# --------------------------------------------------------------- scheduled horizon
def _schedule(s):
    """-0.2 (clipped to 0) before 3 s, (s - 3) / 2 (clipped to 1 from 5 s) up to 6 s, then 0.4:
    a clip at both ends and a jump."""
    s = np.asarray(s, float)
    return np.where(s < 3, -0.2, np.where(s < 6, (s - 3) / 2, 0.4))


def _schedule_ref(s):
    return float(np.clip(_schedule(s), 0.0, 1.0))


S_A_SCHED, S_D_SCHED = np.diag([0, 0, 1.0, 2.0, 0, 0]), np.diag([0, 0, 3.0, 0, 0.5, 0])
TS = np.array([1.0, 2.5, 4.0, 4.5, 5.5, 7.0])  # 4.5: the jump at 6 is the horizon's end


def test_scheduled_batch_members_with_clipped_schedule_jump_and_terminal_weights():
    """Six horizon starts (before, across and after the breakpoints 3 and 6, one across the
    jump at 6, one ending on it: alpha at its end is the value before the jump, 1), terminal
    weights scaled by alpha at the horizon's end; R_D = 2. Against
    solve_ivp of the written-out scheduled equations. Measured at most 3.3e-11 (next to the
    jump), elsewhere at most 1.9e-12."""
    P_A, P_D = ric.solve_scheduled_batch(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, TS, T, _schedule, (6.0, 3.0, 3.0),
                                         S_A_SCHED, S_D_SCHED)
    for k, t in enumerate(TS):
        a = _schedule_ref(t + T - 1e-12)
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, 1.0, 2.0, S_A=(1 - a) * S_A_SCHED, S_D=a * S_D_SCHED,
                               alpha_of=_schedule_ref, t0=t, breaks=(3.0, 6.0))
        tol = 3e-10 if t == 5.5 else 2e-11  # next to the jump; elsewhere measured <= 1.9e-12
        assert rel(P_A[k], r_A) < tol, t
        if t + T <= 3.0:  # alpha 0 over the whole horizon: the driver silent, exactly
            assert not np.any(P_D[k]), t
        else:
            assert rel(P_D[k], r_D) < tol, t


def test_scheduled_single_start_and_floor_accuracy():
    """solve_scheduled (one start, a scalar-only schedule) and the batch with a floor of 1e-2 at
    rtol 1e-8 and full_authority given: both against solve_ivp. Measured 3.3e-11 and 4.7e-10."""
    t = 5.5
    a = _schedule_ref(t + T - 1e-12)
    r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, 1.0, 2.0, S_A=(1 - a) * S_A_SCHED, S_D=a * S_D_SCHED,
                           alpha_of=_schedule_ref, t0=t, breaks=(3.0, 6.0))
    P_A, P_D = ric.solve_scheduled(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, t, T, _schedule_ref, breakpoints=(3.0, 6.0),
                                   S_A_max=S_A_SCHED, S_D_max=S_D_SCHED, rtol=1e-12)
    assert rel(P_A, r_A) < 3e-10 and rel(P_D, r_D) < 3e-10
    full = ric.full_authority(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, T, S_A_SCHED, S_D_SCHED)
    P_A, P_D = ric.solve_scheduled_batch(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, np.array([t, 2.5]), T, _schedule,
                                         (3.0, 6.0), S_A_max=S_A_SCHED, S_D_max=S_D_SCHED, rtol=1e-8, floor=1e-2,
                                         full=full)
    assert rel(P_A[0], r_A) < 5e-9 and rel(P_D[0], r_D) < 5e-9


def _linear(s):
    return float(np.clip((s - 3.0) / 5.0, 0.0, 1.0))


def test_scheduled_accuracy_for_weights_of_any_scale():
    """The ADAS's weights 1e3 times the paper's, the driver's 1e-3 times: each player's P as
    accurate relative to its size as with unit weights (normalised by its scale; measured
    1.0e-12), and with a floor of 1e-2 at rtol 1e-8 within rtol of the larger of its size and
    1e-2 of its full-authority size (measured 2.6e-9)."""
    Q_A, Q_D = 1e3 * Q_A_MAX, 1e-3 * Q_D_MAX
    ts = np.array([2.5, 4.0])
    refs = [ref_coupled(Q_A, Q_D, 1.0, 2.0, alpha_of=_linear, t0=t, breaks=(3.0, 8.0), atol=1e-17) for t in ts]
    P_A, P_D = ric.solve_scheduled_batch(A, B, B, Q_A, Q_D, 1.0, 2.0, ts, T, np.vectorize(_linear), (3.0, 8.0))
    for k, (r_A, r_D) in enumerate(refs):
        assert rel(P_A[k], r_A) < 1e-11 and rel(P_D[k], r_D) < 1e-11, ts[k]
    full = ric.full_authority(A, B, B, Q_A, Q_D, 1.0, 2.0, T)
    P_A, P_D = ric.solve_scheduled_batch(A, B, B, Q_A, Q_D, 1.0, 2.0, ts, T, np.vectorize(_linear), (3.0, 8.0),
                                         rtol=1e-8, floor=1e-2)
    for k, (r_A, r_D) in enumerate(refs):
        for P, r, size in ((P_A[k], r_A, full.sizes[0]), (P_D[k], r_D, full.sizes[1])):
            assert np.abs(P - r).max() / max(np.abs(r).max(), 1e-2 * size) < 3e-8, ts[k]


def test_full_authority_for_small_weights():
    """Weights 1e-9 times the paper's: the sizes as accurate relative to themselves (the
    absolute tolerance follows the weights' scale); measured 7.3e-9 (gain), 1.3e-15 (size)."""
    Q_A, Q_D = 1e-9 * Q_A_MAX, 1e-9 * Q_D_MAX
    full = ric.full_authority(A, B, B, Q_A, Q_D, 1.0, 2.0, T)
    p_A, _ = ref_coupled(Q_A, ZERO, 1.0, 2.0, atol=1e-24)
    _, p_D = ref_coupled(ZERO, Q_D, 1.0, 2.0, atol=1e-24)
    assert np.allclose(full.sizes, (np.abs(p_A).max(), np.abs(p_D).max()), rtol=2e-7, atol=0)
    assert np.allclose(full.gains, (np.abs(Bc.T @ p_A).max(), np.abs(Bc.T @ p_D).max() / 2), rtol=2e-7, atol=0)


@pytest.mark.parametrize("silent", ["A", "D"])
def test_scheduled_with_a_silent_player(silent):
    """One player's weights all zero: its P is exactly 0 and the other's that of the
    scheduled game alone (solve_ivp); measured 8.3e-14."""
    Q_A, Q_D = (None, Q_D_MAX) if silent == "A" else (Q_A_MAX, None)
    P_A, P_D = ric.solve_scheduled(A, B, B, Q_A, Q_D, 1.0, 2.0, 4.0, T, _linear, (3.0, 8.0))
    r_A, r_D = ref_coupled(ZERO if Q_A is None else Q_A, ZERO if Q_D is None else Q_D, 1.0, 2.0,
                           alpha_of=_linear, t0=4.0, breaks=(3.0, 8.0))
    P_silent, P_other, r_other = (P_A, P_D, r_D) if silent == "A" else (P_D, P_A, r_A)
    assert not np.any(P_silent) and rel(P_other, r_other) < 1e-12


def test_full_authority_each_player_alone_and_the_fastest_rate():
    """Sizes and gains of each player alone with its full weights (solve_ivp with the other
    silent) and twice the largest |eigenvalue| of A - F_A P_A - F_D P_D with both; rtol 1e-6
    there: measured 1.5e-8 at most, tolerance 2e-7."""
    full = ric.full_authority(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, T, S_A_SCHED, S_D_SCHED)
    p_A, _ = ref_coupled(Q_A_MAX, ZERO, 1.0, 2.0, S_A=S_A_SCHED)
    _, p_D = ref_coupled(ZERO, Q_D_MAX, 1.0, 2.0, S_D=S_D_SCHED)
    sizes = (np.abs(p_A).max(), np.abs(p_D).max())
    gains = (np.abs(Bc.T @ p_A).max(), np.abs(Bc.T @ p_D).max() / 2.0)
    rate = 2 * np.abs(np.linalg.eigvals(A - F1 @ p_A - F1 / 2 @ p_D)).max()
    assert np.allclose(full.sizes, sizes, rtol=2e-7, atol=0)
    assert np.allclose(full.gains, gains, rtol=2e-7, atol=0)
    assert abs(full.rate / rate - 1) < 2e-7


# ---------------------------------------------------------------- infinite horizon
def test_scalar_games_infinite_are_analytic():
    """Scalar games: equal players (p = (a + sqrt(a^2 + 3 q)) / 3, the stable root of
    2 a p - 3 p^2 + q = 0), one silent (p = a + sqrt(a^2 + q)); measured 1e-16."""
    a, q = 1.0, 2.0
    P_A, P_D = ric.solve_infinite(np.array([[a]]), [1.0], [1.0], [q], [q], 1.0, 1.0)
    p = (a + np.sqrt(a * a + 3 * q)) / 3
    assert abs(P_A[0, 0] / p - 1) < 1e-14 and abs(P_D[0, 0] / p - 1) < 1e-14
    P_A, P_D = ric.solve_infinite(np.array([[a]]), [1.0], [1.0], None, [q], 1.0, 1.0)
    assert abs(P_D[0, 0] / (a + np.sqrt(a * a + q)) - 1) < 1e-14 and not np.any(P_A)


@pytest.mark.parametrize("scale, tol", [(1e-4, 5e-10), (1e3, 2e-11)])
def test_infinite_for_weights_of_other_scales(scale, tol):
    """The paper's game with both weights 1e-4 or 1e3 times: the written-out AREs' residual
    relative to the weights' scale (measured 4.2e-11 and 2.1e-12) and a Hurwitz closed loop.
    (Below about 1e-6 times, i.e. R above 1e6, solve_infinite refuses the game: its residual's
    rounding, relative to the weights, exceeds tol 1e-11; docs/testing.md.)"""
    Q_A, Q_D = scale * 0.6 * Q_A_MAX, scale * 0.4 * Q_D_MAX
    P_A, P_D = ric.solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0)
    assert max(np.abs(r).max() for r in residuals(P_A, P_D, Q_A, Q_D)) < tol * scale
    assert np.linalg.eigvals(A - F1 @ (P_A + P_D)).real.max() < 0


def test_newton_step_converges_quadratically():
    """One Newton step from the solution perturbed by 1e-4 (relative): the residual of the
    written-out AREs falls from ~0.8 to ~6e-5, a factor 7e-5 (the exact Jacobian's quadratic
    convergence; a step with another Jacobian falls by a constant factor). Tolerance: a factor
    1e-3."""
    Q_A, Q_D = 0.6 * Q_A_MAX, 0.4 * Q_D_MAX
    P_A, P_D = ric.solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0)
    E = np.random.default_rng(0).normal(size=(6, 6))
    E = E + E.T
    P_A0, P_D0 = P_A * (1 + 1e-4 * E), P_D * (1 - 1e-4 * E)
    r0 = max(np.abs(r).max() for r in residuals(P_A0, P_D0, Q_A, Q_D))
    res, P_A1, P_D1 = ric._newton_are(A, F1, F1, Q_A, Q_D, P_A0, P_D0, max_iter=2)
    r1 = max(np.abs(r).max() for r in residuals(P_A1, P_D1, Q_A, Q_D))
    assert r1 < 1e-3 * r0 and abs(res - r1) <= 1e-6 * r1
    assert np.allclose(P_A1, P_A1.T, rtol=0, atol=0) and np.allclose(P_D1, P_D1.T, rtol=0, atol=0)


def test_newton_from_a_singular_jacobian_takes_least_squares_steps():
    """From P = 0 the Jacobian is singular (A's two integrators: A' (x) I + I (x) A' has zero
    eigenvalues); the step is the least-squares one and the iteration still ends on a solution
    of both written-out AREs (not the stabilising one: accept() is what refuses such an end).
    Residual measured 2.3e-13 (weights of scale 3)."""
    Q_A, Q_D = 0.6 * Q_A_MAX, 0.4 * Q_D_MAX
    res, P_A, P_D = ric._newton_are(A, F1, F1, Q_A, Q_D, ZERO, ZERO)
    r = max(np.abs(x).max() for x in residuals(P_A, P_D, Q_A, Q_D))
    assert r < 3e-12 and abs(res - r) <= 1e-12


def test_newton_least_squares_steps_on_an_exactly_singular_jacobian_reach_the_solution():
    """The ADAS steering alone (the driver's hands off: F_D = 0; the driver still weights the
    lane, Q_D_MAX) on the car with a seventh state that nobody steers, weights or feels
    (xdot_7 = 0, a decoupled integrator): its entry P_i[7, 7] enters neither equation (the
    Kronecker Jacobian's column for it is exactly zero for both players), so at every iterate
    the Jacobian is singular, the batched solve fails and every step of both members of the batch
    is the least-squares one. Two stabilising starts with the seventh row zero (the ADAS's LQR
    for Q = I, its gain doubled with the driver's P = I). Against independent references: the
    car's block of P_A is scipy's CARE (the ADAS alone), of P_D the Lyapunov equation of the
    ADAS's closed loop (the driver's cost of a loop it does not steer); the seventh row and
    column stay 0 (the minimum-norm step leaves the free entry at its start). Measured 4.8e-14
    (P_A) and 2.6e-13 (P_D), the references' own error (the game without the seventh state, whose
    Jacobian is regular, differs from them by as much and from this one by 2e-16); P_i[1:6, 7]
    at most 4e-21 of P's size (the equations fix them), the free P_A[7, 7] 1.3e-11 (the SVD's
    rounding of the first, large steps, which no equation pulls back: 1.5e-10 with the right-hand
    side's products grouped otherwise, so bounded at 1e-8); the residual 9.1e-13 (weights of
    scale 20). A step of the singular values (lstsq(...)[-1]) or none leaves the start the best
    iterate, 10 % off."""
    E = lambda X: np.pad(X, ((0, 1), (0, 1)))  # the car's 6x6 block in the 7-state game
    B7 = np.append(B, 0.0)[:, None]
    care_I = solve_continuous_are(A, Bc, np.eye(6), np.eye(1))
    P_A0, P_D0 = np.array([E(care_I), E(2 * care_I)]), np.array([np.zeros((7, 7)), E(np.eye(6))])
    res, P_A, P_D = ric._newton_are_batch(E(A), B7 @ B7.T, np.zeros((7, 7)), E(Q_A_MAX), E(Q_D_MAX), P_A0, P_D0)
    ref_A = solve_continuous_are(A, Bc, Q_A_MAX, np.eye(1))
    ref_D = solve_continuous_lyapunov((A - F1 @ ref_A).T, -Q_D_MAX)
    for k in range(2):
        assert rel(P_A[k, :6, :6], ref_A) < 5e-13 and rel(P_D[k, :6, :6], ref_D) < 3e-12, k
        for P, r in ((P_A[k], ref_A), (P_D[k], ref_D)):
            size = np.abs(r).max()
            assert np.abs(P[:6, 6]).max() < 1e-14 * size and abs(P[6, 6]) < 1e-8 * size, k
    assert np.all(res < 1e-11)


def test_infinite_from_a_given_start_and_from_a_bad_one():
    """initial = the solution 1 % off: Newton from there; initial = -10 times it (not
    stabilising): refused, then the Gauss-Seidel start. Both the stabilising solution: the
    written-out AREs' residual, the closed loop's eigenvalues; measured 5.7e-13."""
    Q_A, Q_D = 0.6 * Q_A_MAX, 0.4 * Q_D_MAX
    ref = ric.solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0)
    for initial in ((1.01 * ref[0], 0.99 * ref[1]), (-10 * ref[0], -10 * ref[1])):
        P_A, P_D = ric.solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0, initial=initial)
        assert max(np.abs(r).max() for r in residuals(P_A, P_D, Q_A, Q_D)) < 1e-11
        assert np.linalg.eigvals(A - F1 @ (P_A + P_D)).real.max() < -1e-3
        assert rel(P_A, ref[0]) < 1e-13 and rel(P_D, ref[1]) < 1e-13


def test_infinite_falls_back_on_a_long_horizon():
    """The ADAS weights only x2, which only the driver moves (A = diag(-1, 0.5), B_A = e1,
    B_D = e2): the ADAS's single-player ARE has no solution, so the Gauss-Seidel start fails and
    the long finite horizon is the start. Analytic: the driver's p_D = 1/2 + sqrt(5/4) (its
    scalar ARE p_D - p_D^2 + 1 = 0), the ADAS's p_A = 1 / (2 p_D - 1) (p_A - 2 p_A p_D + 1 = 0),
    both on x2 only; measured 1e-16."""
    A2 = np.diag([-1.0, 0.5])
    P_A, P_D = ric.solve_infinite(A2, [1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], 1.0, 1.0)
    p_D = 0.5 + np.sqrt(1.25)
    assert np.allclose(P_D, np.diag([0.0, p_D]), rtol=0, atol=1e-14)
    assert np.allclose(P_A, np.diag([0.0, 1 / (2 * p_D - 1)]), rtol=0, atol=1e-14)


def test_infinite_names_a_diverging_long_horizon():
    """A negative weight (the scalar game of test_finite_escape_is_a_solver_error): no
    single-player ARE start, and the long finite horizon escapes to infinity; the error says so
    among its reasons."""
    with pytest.raises(GameSolverError, match=r"no stabilising .* \(the coupled Riccati integration (failed|diverged)"):
        ric.solve_infinite(np.array([[1.0]]), [1.0], [1.0], [-10.0], None, 1.0, 1.0)


def test_infinite_with_nobody_acting():
    """Both weights zero: P = 0 if A is Hurwitz (here -0.5 I), else the error names the
    largest real part (0: an integrator)."""
    P_A, P_D = ric.solve_infinite(-0.5 * np.eye(2), [1.0, 0], [0, 1.0], None, None, 1.0, 1.0)
    assert not np.any(P_A) and not np.any(P_D) and P_A.shape == (2, 2)
    with pytest.raises(GameSolverError, match=r"nobody acts and A has eigenvalues with real part >= 0 \(max 0\)"):
        ric.solve_infinite(np.diag([-1.0, 0.0]), [1.0, 0], [0, 1.0], None, None, 1.0, 1.0)
    with pytest.raises(GameSolverError, match=r"\(max 0.3\)"):
        ric.solve_infinite(np.diag([-1.0, 0.3]), [1.0, 0], [0, 1.0], None, None, 1.0, 1.0)


def test_infinite_failure_names_each_candidates_reason():
    """Only the side slip weighted (yaw and lateral position undetectable): every candidate is
    refused and the error gives each one's residual and closed-loop eigenvalue: two (the
    Gauss-Seidel start, the long finite horizon), three with a given start."""
    Q_A, Q_D = np.diag([1.0, 0, 0, 0, 0, 0]), np.diag([2.0, 0, 0, 0, 0, 0])
    with pytest.raises(GameSolverError, match="no stabilising") as e:
        ric.solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0)
    assert str(e.value).count("relative residual") == 2, str(e.value)
    with pytest.raises(GameSolverError, match="no stabilising") as e:
        ric.solve_infinite(A, B, B, Q_A, Q_D, 1.0, 1.0, initial=(Q_A_MAX, Q_D_MAX))
    assert str(e.value).count("relative residual") == 3, str(e.value)


def test_scheduled_batch_steps_a_players_stretch_alone_at_its_own_rate(monkeypatch, python_integration):
    """A strong ADAS (R_A = 0.05, heavy on the steering rate: the pair's rate 1003 1/s) hands
    over to a weak driver (R_D = 10: its rate alone 15 1/s). After t_E = 8 only the driver acts:
    the ADAS's weights and terminal weight are 0 there, so its P is exactly 0 over each horizon's
    last stretch, and the equations' modes are the driver's closed loop's alone. With the
    schedule's value after its last breakpoint given (``after=1``, as the scheduled map does),
    that stretch is stepped at the driver's rate: each horizon with such a stretch takes fewer
    evaluations (counted per member: 6240 -> 6012 for the one ending 0.1 s after t_E, 4572 -> 465
    for the one after it), one inside the transition exactly as many, and P is within rtol (1e-10) of solve_ivp either
    way (measured at most 3.0e-12 and 4.7e-13). The mirror image (a strong driver handing back
    to a weak ADAS, ``after=0``) the same. The players' rates alone are twice the fastest mode
    of each one's closed loop with its full-authority gain (solve_ivp's single-player P). Counted
    in the Python integration; the compiled one takes the same steps (tests/fmus/test_kernel.py)."""
    from game_reference import ref_single

    counts = []

    def counted(fun, *args, **kwargs):
        def f(t, y, idx=None, seg=None):  # the scheduled batch's members (full_authority: one batch)
            if idx is None:
                return fun(t, y)
            np.add.at(counts[-1], idx, 1)
            return fun(t, y, idx, seg)
        return dop853(f, *args, **kwargs)

    dop853 = ric.dop853
    monkeypatch.setattr(ric, "dop853", counted)
    T_h = 1.5
    strong = np.diag([0, 0, 0, 5.0, 0, 20.0])
    def shared(s):  # the cooperative transition: alpha 0.5 from 3 to 8 s (and a breakpoint at 5)
        return 0.0 if s < 3.0 else 0.5 if s < 8.0 else 1.0

    cases = (  # (Q_A, Q_D, R_A, R_D, schedule, breakpoints, after, horizon starts, which have a stretch alone)
        (strong, Q_D_MAX, 0.05, 10.0, _linear, (3.0, 8.0), 1.0, [4.0, 6.6, 7.0, 7.5, 7.9, 8.5], [0, 1, 1, 1, 1, 1]),
        (Q_A_MAX, strong, 10.0, 0.05, lambda s: 1.0 - _linear(s), (3.0, 8.0), 0.0, [4.0, 7.5], [0, 1]),
        # where alpha is constant and both act (the plateau) the bound is the pair's: a horizon
        # inside it takes as many evaluations as without ``after``
        (strong, Q_D_MAX, 0.05, 10.0, shared, (3.0, 5.0, 8.0), 1.0, [5.5, 7.0], [0, 1]),
    )
    for Q_A, Q_D, R_A, R_D, schedule, bps, after, ts, alone in cases:
        full = ric.full_authority(A, B, B, Q_A, Q_D, R_A, R_D, T_h)
        for i, (Q, R) in enumerate(((Q_A, R_A), (Q_D, R_D))):
            mode = np.abs(np.linalg.eigvals(A - Bc @ Bc.T @ ref_single(Q, R, T_h) / R)).max()
            assert full.alone[i] == pytest.approx(2.0 * mode, rel=1e-4), i
        assert full.rate > 900 and min(full.alone) < 20 and max(full.alone) > 900
        out = {}
        for given in (None, after):
            counts.append(np.zeros(len(ts), int))
            out[given] = ric.solve_scheduled_batch(A, B, B, Q_A, Q_D, R_A, R_D, np.array(ts), T_h,
                                                   np.vectorize(schedule), bps, rtol=1e-10, full=full,
                                                   after=given)
        before, now = counts[-2], counts[-1]
        alone = np.array(alone, bool)
        assert np.all(now[alone] < before[alone]) and np.array_equal(now[~alone], before[~alone]), (before, now)
        assert now[alone].sum() < 0.8 * before[alone].sum(), (before, now)
        for k, t in enumerate(ts):
            refs = ref_coupled(Q_A, Q_D, R_A, R_D, T=T_h, alpha_of=schedule, t0=t, breaks=bps, atol=1e-17)
            for given in (None, after):
                for P, r in zip(out[given], refs):  # a player silent over the whole horizon: exactly 0
                    assert (not np.any(P[k])) if not np.any(r) else rel(P[k], r) < 1e-10, (t, given)
