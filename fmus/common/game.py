"""The two-player linear-quadratic differential game of the takeover (SPEC.md section 4).

Plain numpy/scipy, no FMI: the one place where the game's math is written down. Both game
players (ADAS and driver) use it through :class:`fmus.common.player.PlayerCore`.

Player ``i`` in ``{A, D}`` minimises ``J_i = 1/2 x~(T)' S_i x~(T) + 1/2 int x~' Q_i x~ + u_i' R_i u_i``
subject to ``xdot = A x + B_A u_A + B_D u_D``. With ``F_i = B_i R_i^-1 B_i'`` the feedback Nash
strategies are ``u_i = -K_i x~``, ``K_i = R_i^-1 B_i' P_i``, where the coupled Riccati
differential equations run backward from ``P_i(T) = S_i``::

    -dP_i/dt = A' P_i + P_i A - P_i F_i P_i - P_i F_j P_j - P_j F_j P_i + Q_i      (j != i)

and the infinite-horizon solution solves the same right-hand side set to zero (coupled
algebraic Riccati equations) with ``A - F_A P_A - F_D P_D`` Hurwitz.

What is here
------------
* :func:`solve_finite` - reference-accurate finite horizon (DOP853, rtol 1e-12), gains at
  the start of the horizon; :func:`solve_finite_batch` - the same for many weight sets in
  one vectorised integration.
* :func:`solve_infinite` - the stabilising feedback Nash solution of the coupled AREs
  (Newton's method on both equations), :class:`GameSolverError` when there is none.
* :func:`solve_scheduled` - a horizon whose weights follow a known schedule ``alpha(s)``.
* :class:`Game` - the takeover game: vehicle matrices, both players' maximal weights,
  horizon; ``Q_A = (1 - alpha) Q_A_max``, ``Q_D = alpha Q_D_max`` (SPEC section 2).
* :class:`GainMap` - the fast path: ``alpha -> (K_A, K_D)`` for any alpha in [0, 1], a
  piecewise Chebyshev interpolant whose error against the exact solve is measured at build
  time on fresh points and refined until below ``tol`` (1e-9 relative by default).
* :class:`ScheduleGainMap` - the same in time ``t`` for a scheduled horizon.

Authority as a cost scale
-------------------------
Scaling a player's whole cost by a constant does not change the Nash equilibrium. With
``w_A = 1 - alpha`` and ``w_D = alpha`` scaling ``Q_i`` and the terminal weight ``S_i``
(this module's convention: the terminal weight follows the authority like ``Q_i``), the
game with ``(w_i Q_i_max, w_i S_i_max, R_i)`` has the same strategies as the game with
``(Q_i_max, S_i_max, R_i / w_i)``, i.e. ``F_i -> w_i F_i``, and ``P_i = w_i P~_i``. The
normalised ``P~_i`` is analytic in alpha on the *closed* interval [0, 1] (at ``w_i = 0`` the
player simply does not act) and the gain is ``K_i = w_i R_i^-1 B_i' P~_i``: a player
without authority gets an exactly zero gain, and the relative accuracy of ``K_i`` equals
that of ``P~_i`` even for alpha -> 0 or 1. The fast path interpolates ``g_i = R_i^-1 B_i' P~_i``.
"""
from __future__ import annotations

import bisect
import collections
import hashlib
import math
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
from scipy.linalg import solve_continuous_are

__all__ = [
    "GameSolverError", "riccati_rhs", "solve_finite", "solve_finite_batch", "solve_scheduled",
    "solve_infinite", "are_residuals", "feedback_gains", "Game", "GainMap", "ScheduleGainMap",
]

#: DOP853 tolerance of the reference integration (SPEC section 4)
REFERENCE_RTOL = 1e-12


class GameSolverError(RuntimeError):
    """The game has no solution of the requested kind (e.g. no stabilising Nash solution)."""


# --------------------------------------------------------------------------- inputs
def _mat_B(B: np.ndarray, n: int) -> np.ndarray:
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    if B.shape[0] != n:
        raise ValueError(f"input matrix must have {n} rows, got shape {B.shape}")
    return B


def _mat_R(R, m: int) -> np.ndarray:
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if R.shape != (m, m):
        raise ValueError(f"R must be {m}x{m}, got shape {R.shape}")
    if not np.all(np.isfinite(R)) or np.any(np.linalg.eigvalsh(0.5 * (R + R.T)) <= 0):
        raise ValueError(f"R must be symmetric positive definite, got {R.tolist()}")
    return 0.5 * (R + R.T)


def _mat_Q(Q, n: int, name: str) -> np.ndarray:
    """A weight: a diagonal (n entries), a full (n, n) matrix or None (zero)."""
    if Q is None:
        return np.zeros((n, n))
    Q = np.asarray(Q, dtype=float)
    if Q.ndim == 1:
        Q = np.diag(Q)
    if Q.shape != (n, n):
        raise ValueError(f"{name} must have {n} diagonal entries or shape ({n}, {n}), got {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise ValueError(f"{name} must be finite")
    return 0.5 * (Q + Q.T)


def _prepare(A, B_A, B_D, R_A, R_D):
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got shape {A.shape}")
    B_A, B_D = _mat_B(B_A, n), _mat_B(B_D, n)
    R_A, R_D = _mat_R(R_A, B_A.shape[1]), _mat_R(R_D, B_D.shape[1])
    G_A = np.linalg.solve(R_A, B_A.T)  # R^-1 B'   (m_i, n):  K_i = G_i P_i
    G_D = np.linalg.solve(R_D, B_D.T)
    return A, B_A, B_D, G_A, G_D, B_A @ G_A, B_D @ G_D


def feedback_gains(P_A, P_D, B_A, B_D, R_A, R_D):
    """``K_i = R_i^-1 B_i' P_i``; shape ``(n,)`` for a single-input player, else ``(m_i, n)``."""
    out = []
    for P, B, R in ((P_A, B_A, R_A), (P_D, B_D, R_D)):
        B = np.asarray(B, dtype=float)
        Bm = B[:, None] if B.ndim == 1 else B
        K = np.linalg.solve(np.atleast_2d(R), Bm.T) @ P
        out.append(K[0] if B.ndim == 1 or Bm.shape[1] == 1 else K)
    return tuple(out)


# -------------------------------------------------------------------- right-hand side
def riccati_rhs(P_A, P_D, A, F_A, F_D, Q_A, Q_D, w_A=1.0, w_D=1.0):
    """``-dP_i/dt`` of the coupled Riccati equations (batched over leading axes).

    ``w_i`` multiply ``F_i`` (the authority scaling of the module docstring); they may be
    arrays over the batch axis.
    """
    FP_A = F_A @ P_A
    FP_D = F_D @ P_D
    if not np.isscalar(w_A):
        FP_A = w_A[..., None, None] * FP_A
        FP_D = w_D[..., None, None] * FP_D
    else:
        FP_A, FP_D = w_A * FP_A, w_D * FP_D
    AtP_A = A.T @ P_A
    AtP_D = A.T @ P_D
    FP = FP_A + FP_D  # P_i F_i P_i + P_i F_j P_j = P_i (F_i P_i + F_j P_j)
    dA = AtP_A + np.swapaxes(AtP_A, -1, -2) - P_A @ FP - np.swapaxes(FP_D, -1, -2) @ P_A + Q_A
    dD = AtP_D + np.swapaxes(AtP_D, -1, -2) - P_D @ FP - np.swapaxes(FP_A, -1, -2) @ P_D + Q_D
    return dA, dD


def _sym(P):
    return 0.5 * (P + np.swapaxes(P, -1, -2))


# DOP853's tableau (Hairer's coefficients, as shipped with scipy)
from scipy.integrate._ivp import dop853_coefficients as _dop  # noqa: E402

_S = _dop.N_STAGES
_A_RK, _B_RK, _C_RK = _dop.A[:_S, :_S], _dop.B, _dop.C[:_S]
_E3, _E5 = _dop.E3, _dop.E5


def dop853(fun, t0: float, t1: float, y0: np.ndarray, rtol: float, atol: float, max_steps: int = 100_000):
    """Integrate ``y' = fun(t, y)`` from ``t0`` to ``t1`` with DOP853 (scipy's tableau and
    step-size control), the error measured in the **max** norm over all components (scipy's
    ``solve_ivp`` uses an RMS norm, which over a large batch would let single members drift):
    every component meets ``rtol`` on its own, so a batch is as accurate as separate solves."""
    y = np.array(y0, dtype=float)
    span = t1 - t0
    if span == 0:
        return y
    direction = 1.0 if span > 0 else -1.0
    t = t0
    f = fun(t, y)
    scale = atol + np.abs(y) * rtol
    d0, d1 = np.abs(y / scale).max(), np.abs(f / scale).max()
    h = abs(span) * 1e-3 if d0 < 1e-5 or d1 < 1e-5 else min(abs(span), 0.01 * d0 / d1)
    K = np.empty((_S + 1, y.size))
    for _ in range(max_steps):
        h = min(h, abs(t1 - t))
        hs = h * direction
        K[0] = f
        for i in range(1, _S):
            K[i] = fun(t + _C_RK[i] * hs, y + hs * (_A_RK[i, :i] @ K[:i]))
        y_new = y + hs * (_B_RK @ K[:_S])
        f_new = fun(t + hs, y_new)
        K[_S] = f_new
        scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
        e5 = (_E5 @ K) / scale
        e3 = (_E3 @ K) / scale
        denom = np.sqrt(e5 * e5 + 0.01 * e3 * e3)
        with np.errstate(invalid="ignore", divide="ignore"):
            err = h * np.nanmax(np.where(denom > 0, e5 * e5 / denom, 0.0))
        if not np.isfinite(err):
            raise GameSolverError("the coupled Riccati integration diverged (non-finite values): "
                                  "the solution escapes to infinity within the horizon?")
        if err <= 1.0:
            t = t + hs
            y, f = y_new, f_new
            if (t1 - t) * direction <= 0 or abs(t1 - t) <= 4 * np.spacing(max(abs(t), abs(t1))):
                return y
            h *= min(10.0, 0.9 * err ** (-1 / 8)) if err > 0 else 10.0
        else:
            h *= max(0.2, 0.9 * err ** (-1 / 8))
            if h < 1e-14 * abs(span):
                raise GameSolverError("the coupled Riccati integration failed: step size too small")
    raise GameSolverError(f"the coupled Riccati integration needed more than {max_steps} steps")


def _packing(n: int):
    iu = np.triu_indices(n)
    full = np.zeros((n, n), dtype=int)
    full[iu] = np.arange(len(iu[0]))
    full[iu[1], iu[0]] = np.arange(len(iu[0]))
    return iu, full


def _integrate(A, F_A, F_D, q_of, P_A0, P_D0, span, w_A, w_D, rtol, atol, breaks=()):
    """Integrate the batched coupled equations in backward time over ``span`` (segments
    between ``breaks``, restarting the integrator at each); ``q_of(tau) -> (Q_A, Q_D, scale)``
    (``scale``: time-warp factor per member or 1). The symmetric unknowns are packed (upper
    triangles) and integrated with :func:`dop853`."""
    N = P_A0.shape[0]
    n = A.shape[0]
    iu, full = _packing(n)
    n_packed = len(iu[0])

    def fun(tau, y):
        P = y.reshape(2, N, n_packed)[:, :, full]
        Q_A, Q_D, scale = q_of(tau)
        dA, dD = riccati_rhs(P[0], P[1], A, F_A, F_D, Q_A, Q_D, w_A, w_D)
        d = np.stack((dA[:, iu[0], iu[1]], dD[:, iu[0], iu[1]]))
        if not np.isscalar(scale):
            d = d * scale[None, :, None]
        return d.reshape(-1)

    y = np.concatenate((P_A0[:, iu[0], iu[1]].reshape(-1), P_D0[:, iu[0], iu[1]].reshape(-1)))
    knots = [span[0], *[b for b in breaks if span[0] < b < span[1]], span[1]]
    for a, b in zip(knots[:-1], knots[1:]):
        y = dop853(fun, a, b, y, rtol, atol)
    P = y.reshape(2, N, n_packed)[:, :, full]
    return P[0], P[1]


# ------------------------------------------------------------------------ finite horizon
def solve_finite(A, B_A, B_D, Q_A, Q_D, R_A, R_D, T, S_A=None, S_D=None, *,
                 rtol: float = REFERENCE_RTOL):
    """Reference-accurate finite-horizon feedback Nash solution, frozen weights.

    Integrates the coupled Riccati equations backward over ``[0, T]`` from
    ``P_i(T) = S_i`` with DOP853 (``rtol`` 1e-12) and returns ``(P_A, P_D)`` at the start of
    the horizon. A player with ``Q_i = S_i = 0`` gets ``P_i = 0`` exactly. ``Q_i``, ``S_i``:
    diagonals (n,) or full matrices; ``B_i``: (n,) or (n, m_i); ``R_i``: scalar or (m_i, m_i).
    """
    P_A, P_D = solve_finite_batch(A, B_A, B_D, Q_A, Q_D, R_A, R_D, T, S_A, S_D, rtol=rtol)
    return P_A[0], P_D[0]


def _batch_weights(Q, n, name, N=None):
    Q = np.asarray(0.0 if Q is None else Q, dtype=float)
    if Q.ndim == 0:
        Q = np.zeros((n, n)) + Q
    if Q.ndim == 1 or (Q.ndim == 2 and Q.shape == (N, n) and N is not None and N != n):
        Q = Q[None] if Q.ndim == 1 else Q
        Q = np.einsum("ij,jk->ijk", Q, np.eye(n))
    if Q.ndim == 2:
        Q = _mat_Q(Q, n, name)[None]
    if Q.shape[-2:] != (n, n) or not np.all(np.isfinite(Q)):
        raise ValueError(f"{name} must be finite with shape (n,), (n, n) or (N, n, n), got {Q.shape}")
    return _sym(Q)


def solve_finite_batch(A, B_A, B_D, Q_A, Q_D, R_A, R_D, T, S_A=None, S_D=None, *,
                       w_A=None, w_D=None, rtol: float = REFERENCE_RTOL):
    """:func:`solve_finite` for ``N`` weight sets at once (``Q_i``, ``S_i`` of shape
    ``(N, n, n)`` or broadcastable), in one vectorised DOP853 integration.

    Each player's problem is normalised internally (cost divided by its weight scale) so
    that the integration's tolerance is relative for every member; ``w_i`` (shape (N,))
    optionally multiply ``F_i`` (the authority scaling of the module docstring, with
    ``P_i`` then the normalised ``P~_i``). Returns ``(P_A, P_D)`` of shape ``(N, n, n)``.
    """
    A, B_A, B_D, G_A, G_D, F_A, F_D = _prepare(A, B_A, B_D, R_A, R_D)
    n = A.shape[0]
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"horizon T = {T!r} must be a finite number > 0 s")
    Q_A, Q_D = _batch_weights(Q_A, n, "Q_A"), _batch_weights(Q_D, n, "Q_D")
    S_A, S_D = _batch_weights(S_A, n, "S_A"), _batch_weights(S_D, n, "S_D")
    N = max(len(Q_A), len(Q_D), len(S_A), len(S_D), 1 if w_A is None else len(np.atleast_1d(w_A)))
    Q_A, Q_D, S_A, S_D = (np.broadcast_to(X, (N, n, n)) for X in (Q_A, Q_D, S_A, S_D))
    w_A = np.ones(N) if w_A is None else np.broadcast_to(np.asarray(w_A, float), (N,))
    w_D = np.ones(N) if w_D is None else np.broadcast_to(np.asarray(w_D, float), (N,))
    # normalise each player's cost by its scale: P_i = c_i P~_i, F_i -> c_i F_i
    c_A = np.maximum(np.abs(Q_A).max(axis=(1, 2)), np.abs(S_A).max(axis=(1, 2)))
    c_D = np.maximum(np.abs(Q_D).max(axis=(1, 2)), np.abs(S_D).max(axis=(1, 2)))
    inv_A = np.where(c_A > 0, 1.0 / np.where(c_A > 0, c_A, 1.0), 0.0)
    inv_D = np.where(c_D > 0, 1.0 / np.where(c_D > 0, c_D, 1.0), 0.0)
    Qn_A, Qn_D = Q_A * inv_A[:, None, None], Q_D * inv_D[:, None, None]
    Sn_A, Sn_D = S_A * inv_A[:, None, None], S_D * inv_D[:, None, None]
    wn_A, wn_D = w_A * c_A, w_D * c_D
    atol = rtol * 1e-3  # the normalised P~ are O(T) at most
    P_A, P_D = _integrate(A, F_A, F_D, lambda tau: (Qn_A, Qn_D, 1.0), Sn_A.copy(), Sn_D.copy(),
                          (0.0, float(T)), wn_A, wn_D, rtol, atol)
    return P_A * c_A[:, None, None], P_D * c_D[:, None, None]


# --------------------------------------------------------------------- scheduled horizon
def _vectorised(schedule: Callable) -> Callable[[np.ndarray], np.ndarray]:
    """``schedule`` applied to an array (it may accept arrays or only scalars)."""
    def f(s):
        s = np.asarray(s, dtype=float)
        try:
            a = np.asarray(schedule(s), dtype=float)
            if a.shape == s.shape:
                return a
        except Exception:
            pass
        return np.array([float(schedule(float(v))) for v in s.ravel()]).reshape(s.shape)
    return f


def solve_scheduled(A, B_A, B_D, Q_A_max, Q_D_max, R_A, R_D, t, T, schedule, breakpoints=(),
                    S_A_max=None, S_D_max=None, *, rtol: float = REFERENCE_RTOL):
    """Reference solution for a horizon ``[t, t + T]`` whose weights follow a known schedule:
    ``Q_A(s) = (1 - alpha(s)) Q_A_max``, ``Q_D(s) = alpha(s) Q_D_max``, terminal weights
    ``S_A = (1 - alpha(t+T)) S_A_max``, ``S_D = alpha(t+T) S_D_max``.

    ``schedule(s)`` is alpha at absolute time ``s``, smooth between ``breakpoints`` (the
    integration restarts at each, so jumps are exact). Returns ``(P_A, P_D)`` at time ``t``.
    """
    P_A, P_D = _solve_scheduled_batch(A, B_A, B_D, Q_A_max, Q_D_max, R_A, R_D, np.array([float(t)]),
                                      T, _vectorised(schedule), breakpoints, S_A_max, S_D_max, rtol=rtol,
                                      normalised=False)
    return P_A[0], P_D[0]


def _solve_scheduled_batch(A, B_A, B_D, Q_A_max, Q_D_max, R_A, R_D, ts, T, alpha, breakpoints,
                           S_A_max=None, S_D_max=None, *, rtol=REFERENCE_RTOL, normalised=False):
    """Many horizon starts ``ts`` at once. The schedule's breakpoints that fall inside the
    horizons must be the same (and in the same order) for every member; each member's
    segments are mapped onto common unit segments (a per-member time warp) so the batch
    restarts at the breakpoints together."""
    A, B_A, B_D, G_A, G_D, F_A, F_D = _prepare(A, B_A, B_D, R_A, R_D)
    n = A.shape[0]
    ts = np.asarray(ts, dtype=float)
    N = len(ts)
    QA, QD = _mat_Q(Q_A_max, n, "Q_A_max"), _mat_Q(Q_D_max, n, "Q_D_max")
    SA, SD = _mat_Q(S_A_max, n, "S_A_max"), _mat_Q(S_D_max, n, "S_D_max")
    c_A = max(np.abs(QA).max(), np.abs(SA).max()) or 1.0
    c_D = max(np.abs(QD).max(), np.abs(SD).max()) or 1.0
    QA, QD, SA, SD = QA / c_A, QD / c_D, SA / c_A, SD / c_D
    inner = sorted(b for b in breakpoints if ts[0] < b < ts[0] + T)
    for t in ts[1:]:
        if sorted(b for b in breakpoints if t < b < t + T) != inner:
            raise ValueError("_solve_scheduled_batch: members see different breakpoints")
    # boundaries per member, from the horizon's end backward: b_0 = t + T > ... > b_m = t
    bounds = np.array([ts + T, *[np.full(N, b) for b in reversed(inner)], ts])  # (m+1, N)
    lengths = bounds[:-1] - bounds[1:]  # (m, N)
    m = len(lengths)
    eps = 8 * np.spacing(max(1.0, float(np.abs(bounds).max())))

    def q_of(sigma):
        k = min(int(sigma), m - 1)
        s = bounds[k] - (sigma - k) * lengths[k]
        s = np.clip(s, bounds[k + 1] + eps, bounds[k] - eps)  # stay inside the segment
        a = np.clip(alpha(s), 0.0, 1.0)
        return (1.0 - a)[:, None, None] * QA, a[:, None, None] * QD, lengths[k]

    a_end = np.clip(alpha(np.nextafter(ts + T, -np.inf)), 0.0, 1.0)
    P_A0 = (1.0 - a_end)[:, None, None] * SA
    P_D0 = a_end[:, None, None] * SD
    P_A, P_D = _integrate(A, F_A * c_A, F_D * c_D, q_of, P_A0, P_D0, (0.0, float(m)), 1.0, 1.0,
                          rtol, rtol * 1e-3, breaks=range(1, m))
    return P_A * c_A, P_D * c_D


# ---------------------------------------------------------------------- infinite horizon
def are_residuals(A, B_A, B_D, Q_A, Q_D, R_A, R_D, P_A, P_D):
    """Residuals of the coupled algebraic Riccati equations at ``(P_A, P_D)``."""
    A, B_A, B_D, G_A, G_D, F_A, F_D = _prepare(A, B_A, B_D, R_A, R_D)
    n = A.shape[0]
    return riccati_rhs(np.asarray(P_A, float), np.asarray(P_D, float), A, F_A, F_D,
                       _mat_Q(Q_A, n, "Q_A"), _mat_Q(Q_D, n, "Q_D"))


def _newton_are(A, F_A, F_D, Q_A, Q_D, P_A, P_D, max_iter=40):
    """Newton's method on both coupled AREs (full-matrix unknowns, Kronecker Jacobian)."""
    n = A.shape[0]
    I = np.eye(n)
    scale = max(np.abs(Q_A).max(), np.abs(Q_D).max(), 1e-300)
    best = None
    for _ in range(max_iter):
        rA, rD = riccati_rhs(P_A, P_D, A, F_A, F_D, Q_A, Q_D)
        res = max(np.abs(rA).max(), np.abs(rD).max())
        if best is None or res < best[0]:
            best = (res, P_A, P_D)
        if res <= 1e-15 * scale * max(1.0, np.abs(P_A).max(), np.abs(P_D).max()):
            break
        Acl = A - F_A @ P_A - F_D @ P_D
        # vec(X Y Z) = (Z' kron X) vec(Y), column-major vec
        L = np.kron(I, Acl.T) + np.kron(Acl.T, I)
        J = np.block([[L, -(np.kron(I, P_A @ F_D) + np.kron((F_D @ P_A).T, I))],
                      [-(np.kron(I, P_D @ F_A) + np.kron((F_A @ P_D).T, I)), L]])
        rhs = -np.concatenate((rA.ravel(order="F"), rD.ravel(order="F")))
        try:
            d = np.linalg.solve(J, rhs)
        except np.linalg.LinAlgError:
            d = np.linalg.lstsq(J, rhs, rcond=None)[0]
        dA = d[: n * n].reshape(n, n, order="F")
        dD = d[n * n:].reshape(n, n, order="F")
        P_A, P_D = _sym(P_A + dA), _sym(P_D + dD)
        if not (np.all(np.isfinite(P_A)) and np.all(np.isfinite(P_D))):
            break
    return best


def _initial_guess(A, B_A, B_D, F_A, F_D, G_A, G_D, Q_A, Q_D, R_A, R_D):
    """Gauss-Seidel on the players' AREs, each against the other's closed loop."""
    guesses = []
    try:
        P_A = np.zeros_like(A)
        P_D = np.zeros_like(A)
        for _ in range(40):
            old = P_A, P_D
            if np.any(Q_A):
                P_A = solve_continuous_are(A - F_D @ P_D, B_A, Q_A, R_A)
            if np.any(Q_D):
                P_D = solve_continuous_are(A - F_A @ P_A, B_D, Q_D, R_D)
            change = max(np.abs(P_A - old[0]).max(), np.abs(P_D - old[1]).max())
            if change <= 1e-6 * max(np.abs(P_A).max(), np.abs(P_D).max(), 1e-300):
                break  # close enough for Newton
        guesses.append((P_A, P_D))
    except (np.linalg.LinAlgError, ValueError):
        pass
    return guesses


def solve_infinite(A, B_A, B_D, Q_A, Q_D, R_A, R_D, *, initial=None, tol: float = 1e-11):
    """The stabilising feedback Nash solution ``(P_A, P_D)`` of the coupled AREs.

    Newton's method on both equations from ``initial`` (if given), a Gauss-Seidel sequence
    of single-player AREs and, failing those, a long finite-horizon integration. A solution
    is accepted when the relative residual of both equations is below ``tol`` and
    ``A - F_A P_A - F_D P_D`` is Hurwitz; otherwise :class:`GameSolverError` says why.
    A player with ``Q_i = 0`` gets ``P_i = 0`` (it then does not act).
    """
    A, B_A, B_D, G_A, G_D, F_A, F_D = _prepare(A, B_A, B_D, R_A, R_D)
    n = A.shape[0]
    Q_A, Q_D = _mat_Q(Q_A, n, "Q_A"), _mat_Q(Q_D, n, "Q_D")
    R_Am, R_Dm = _mat_R(R_A, B_A.shape[1]), _mat_R(R_D, B_D.shape[1])
    return _solve_infinite(A, B_A, B_D, G_A, G_D, F_A, F_D, Q_A, Q_D, R_Am, R_Dm, initial, tol)


def _solve_infinite(A, B_A, B_D, G_A, G_D, F_A, F_D, Q_A, Q_D, R_A, R_D, initial, tol):
    n = A.shape[0]
    zero_A, zero_D = not np.any(Q_A), not np.any(Q_D)
    if zero_A and zero_D:
        eig = np.linalg.eigvals(A)
        if eig.real.max() < 0:
            return np.zeros((n, n)), np.zeros((n, n))
        raise GameSolverError("no stabilising feedback Nash solution: both players' weights are zero, "
                              f"nobody acts and A has eigenvalues with real part >= 0 "
                              f"(max {eig.real.max():.3g})")
    scale = max(np.abs(Q_A).max(), np.abs(Q_D).max())

    def accept(cand):
        res, P_A, P_D = cand
        if zero_A:
            P_A = np.zeros((n, n))
        if zero_D:
            P_D = np.zeros((n, n))
        rA, rD = riccati_rhs(P_A, P_D, A, F_A, F_D, Q_A, Q_D)
        rel = max(np.abs(rA).max(), np.abs(rD).max()) / (scale * max(1.0, np.abs(P_A).max(), np.abs(P_D).max()))
        eig = np.linalg.eigvals(A - F_A @ P_A - F_D @ P_D)
        return rel, eig.real.max(), P_A, P_D

    candidates = []
    if initial is not None:
        candidates.append(tuple(np.asarray(P, float) for P in initial))
    reasons = []
    for attempt in range(3):
        if attempt == 1:
            candidates = _initial_guess(A, B_A, B_D, F_A, F_D, G_A, G_D, Q_A, Q_D, R_A, R_D)
        elif attempt == 2:
            # the finite-horizon solution tends to the stabilising one as T grows, if it exists
            T_long = 50.0 / max(1e-3, min(1e3, np.abs(np.linalg.eigvals(A)).max()))
            T_long = min(max(T_long, 30.0), 300.0)
            try:
                P0 = solve_finite(A, B_A, B_D, Q_A, Q_D, R_A, R_D, T_long, rtol=1e-8)
                candidates = [P0]
            except GameSolverError as e:
                reasons.append(str(e))
                candidates = []
        for P_A, P_D in candidates:
            best = _newton_are(A, F_A, F_D, Q_A, Q_D, _sym(P_A), _sym(P_D))
            if best is None:
                continue
            rel, re_max, P_A, P_D = accept(best)
            if rel < tol and re_max < 0:
                return P_A, P_D
            reasons.append(f"relative residual {rel:.2g}, closed-loop max real eigenvalue {re_max:.3g}")
    raise GameSolverError("no stabilising feedback Nash solution of the coupled algebraic Riccati "
                          "equations was found (" + "; ".join(reasons[-3:] or ["no candidate"]) +
                          "); are the weighted states detectable and the horizon meant to be finite?")


# -------------------------------------------------------------------------- the game
class Game:
    """The takeover game: ``(A, B_A, B_D)``, the players' maximal weights, horizon ``T``.

    ``Q_A = (1 - alpha) Q_A_max``, ``Q_D = alpha Q_D_max`` (SPEC section 2); the terminal
    weights follow the same authority, ``S_A = (1 - alpha) S_A_max``, ``S_D = alpha S_D_max``.
    """

    def __init__(self, A, B_A, B_D, Q_A_max, Q_D_max, R_A=1.0, R_D=1.0, T: float = 1.5,
                 S_A_max=None, S_D_max=None):
        self.A, self.B_A, self.B_D, self.G_A, self.G_D, self.F_A, self.F_D = _prepare(A, B_A, B_D, R_A, R_D)
        n = self.n = self.A.shape[0]
        self.R_A = _mat_R(R_A, self.B_A.shape[1])
        self.R_D = _mat_R(R_D, self.B_D.shape[1])
        self.Q_A_max, self.Q_D_max = _mat_Q(Q_A_max, n, "Q_A_max"), _mat_Q(Q_D_max, n, "Q_D_max")
        self.S_A_max, self.S_D_max = _mat_Q(S_A_max, n, "S_A_max"), _mat_Q(S_D_max, n, "S_D_max")
        if not (math.isfinite(T) and T > 0):
            raise ValueError(f"horizon T = {T!r} must be a finite number > 0 s")
        self.T = float(T)
        self.single_input = self.B_A.shape[1] == 1 and self.B_D.shape[1] == 1

    def weights(self, alpha: float):
        """``(Q_A, Q_D, S_A, S_D)`` at authority ``alpha``."""
        a = float(alpha)
        return ((1 - a) * self.Q_A_max, a * self.Q_D_max, (1 - a) * self.S_A_max, a * self.S_D_max)

    def _gain_shape(self, K):
        return K[0] if self.single_input else K

    def gains_from_P(self, P_A, P_D):
        return self._gain_shape(self.G_A @ P_A), self._gain_shape(self.G_D @ P_D)

    # exact solves ----------------------------------------------------------------
    def solve_finite(self, alpha: float, rtol: float = REFERENCE_RTOL):
        """Exact ``(P_A, P_D)`` for the frozen-weight horizon at ``alpha``."""
        Q_A, Q_D, S_A, S_D = self.weights(alpha)
        return solve_finite(self.A, self.B_A, self.B_D, Q_A, Q_D, self.R_A, self.R_D, self.T, S_A, S_D,
                            rtol=rtol)

    def solve_infinite(self, alpha: float, initial=None):
        Q_A, Q_D, _, _ = self.weights(alpha)
        return solve_infinite(self.A, self.B_A, self.B_D, Q_A, Q_D, self.R_A, self.R_D, initial=initial)

    def solve_scheduled(self, t: float, schedule, breakpoints=(), rtol: float = REFERENCE_RTOL):
        return solve_scheduled(self.A, self.B_A, self.B_D, self.Q_A_max, self.Q_D_max, self.R_A,
                               self.R_D, t, self.T, schedule, breakpoints, self.S_A_max, self.S_D_max,
                               rtol=rtol)

    def gains(self, alpha: float, mode: str = "finite"):
        """Exact ``(K_A, K_D)`` at ``alpha`` (``mode`` 'finite' or 'infinite')."""
        P = self.solve_finite(alpha) if mode == "finite" else self.solve_infinite(alpha)
        return self.gains_from_P(*P)

    # normalised solves for the fast path: g_i = R_i^-1 B_i' P~_i (see module docstring) --
    def normalised_finite(self, alphas):
        """``(g_A, g_D)``, each ``(N, m_i * n)``, of the frozen horizon for many alphas."""
        a = np.asarray(alphas, dtype=float)
        P_A, P_D = solve_finite_batch(self.A, self.B_A, self.B_D, self.Q_A_max, self.Q_D_max,
                                      self.R_A, self.R_D, self.T, self.S_A_max, self.S_D_max,
                                      w_A=1.0 - a, w_D=a)
        return ((self.G_A @ P_A).reshape(len(a), -1), (self.G_D @ P_D).reshape(len(a), -1))

    def normalised_infinite(self, alphas, known: Optional[dict] = None):
        """``(g_A, g_D)`` of the coupled AREs for many alphas (Newton continuation from the
        nearest alpha already solved; ``known``: alpha -> (P~_A, P~_D), updated)."""
        known = {} if known is None else known
        order = np.argsort(alphas)
        out_A = [None] * len(alphas)
        out_D = [None] * len(alphas)
        for idx in order:
            a = float(alphas[idx])
            P = known[min(known, key=lambda b: abs(b - a))] if known else None
            # normalised game: Q_i_max with F_i scaled by the authority
            F_A, F_D = (1 - a) * self.F_A, a * self.F_D
            P = _solve_infinite_normalised(self, F_A, F_D, P)
            known[a] = P
            out_A[idx] = (self.G_A @ P[0]).ravel()
            out_D[idx] = (self.G_D @ P[1]).ravel()
        return np.array(out_A), np.array(out_D)


def _solve_infinite_normalised(game: Game, F_A, F_D, initial):
    """Coupled AREs of the normalised game (``Q_i_max``, ``F_i`` scaled by the authority)."""
    A, Q_A, Q_D = game.A, game.Q_A_max, game.Q_D_max
    if initial is not None:
        best = _newton_are(A, F_A, F_D, Q_A, Q_D, *initial)
        if best is not None:
            res, P_A, P_D = best
            scale = max(np.abs(Q_A).max(), np.abs(Q_D).max(), 1e-300)
            rel = res / (scale * max(1.0, np.abs(P_A).max(), np.abs(P_D).max()))
            if rel < 1e-11 and np.linalg.eigvals(A - F_A @ P_A - F_D @ P_D).real.max() < 0:
                return P_A, P_D
    # a fresh solve; F_i = B_i R~_i^-1 B_i' with R~_i = R_i / w_i (w_i = 0: the player is silent)
    B_A, B_D = game.B_A, game.B_D
    wA = _weight_of(F_A, game.F_A)
    wD = _weight_of(F_D, game.F_D)
    if wA == 0.0 or wD == 0.0:
        # the silent player's P~ solves a Lyapunov equation against the other's closed loop
        act, Q_act, Q_sil, F_act, B_act, R_act = ((game.F_D, Q_D, Q_A, F_D, B_D, game.R_D / wD) if wA == 0.0
                                                  else (game.F_A, Q_A, Q_D, F_A, B_A, game.R_A / wA))
        if not np.any(Q_act):
            raise GameSolverError("no stabilising feedback Nash solution: the acting player's weight is zero")
        try:
            P_act = solve_continuous_are(A, B_act, Q_act, R_act)
        except (np.linalg.LinAlgError, ValueError) as e:
            raise GameSolverError(f"no stabilising solution of the acting player's ARE: {e}") from e
        from scipy.linalg import solve_continuous_lyapunov
        Acl = A - F_act @ P_act
        if np.linalg.eigvals(Acl).real.max() >= 0:
            raise GameSolverError("no stabilising feedback Nash solution: the acting player's closed loop "
                                  "is not stable (are its weighted states detectable?)")
        P_sil = _sym(solve_continuous_lyapunov(Acl.T, -Q_sil))
        P = (P_sil, P_act) if wA == 0.0 else (P_act, P_sil)
        best = _newton_are(A, F_A, F_D, Q_A, Q_D, *P)
        return best[1], best[2]
    R_A, R_D = game.R_A / wA, game.R_D / wD
    G_A, G_D = np.linalg.solve(R_A, B_A.T), np.linalg.solve(R_D, B_D.T)
    return _solve_infinite(A, B_A, B_D, G_A, G_D, F_A, F_D, Q_A, Q_D, R_A, R_D, initial, 1e-11)


def _weight_of(F_scaled, F):
    i = np.unravel_index(np.abs(F).argmax(), F.shape)
    return float(F_scaled[i] / F[i]) if F[i] != 0 else 0.0


# ----------------------------------------------------------------- Chebyshev machinery
def _cheb_points(m: int) -> np.ndarray:
    """Chebyshev points of the first kind on [-1, 1], ascending (interior: no endpoint)."""
    return -np.cos(np.pi * (np.arange(m) + 0.5) / m)


def _cheb_coeffs(values: np.ndarray) -> np.ndarray:
    """Coefficients ``c_k`` (k < m) of the interpolant through the first-kind points."""
    m = len(values)
    theta = np.pi * (np.arange(m) + 0.5) / m  # x_j = -cos(theta_j) = cos(pi - theta_j)
    k = np.arange(m)[:, None]
    T = np.cos(k * (np.pi - theta[None, :]))  # T_k(x_j)
    c = (2.0 / m) * T @ values
    c[0] *= 0.5
    return c


def _cheb_eval(c: np.ndarray, x) -> np.ndarray:
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    k = np.arange(len(c))
    return np.cos(np.multiply.outer(np.arccos(x), k)) @ c


class _Piecewise:
    """A verified piecewise-Chebyshev interpolant of a vector function on ``[lo, hi]``.

    ``f(xs) -> (N, d)`` is the exact (batch) function. Each piece starts with ``m0`` first-
    kind points; its interpolant is checked on the ``2m`` fresh points of the next nested
    level (m -> 3m) with ``err(approx, exact) -> (N,)``; accepted when below ``tol``, else
    the level is refined, or the piece is bisected once ``m`` would exceed ``m_max``.
    """

    def __init__(self, f, lo, hi, err, tol, m0=9, m_max=81, max_pieces=64, min_width=None):
        self.breaks, self.coeffs, self.max_error, self.n_solves = [lo], [], 0.0, 0
        self._tol, self._err, self._f, self._m0, self._m_max = tol, err, f, m0, m_max
        self._min_width = (hi - lo) * 1e-6 if min_width is None else min_width
        stack = [(lo, hi)]
        pieces = []
        while stack:
            a, b = stack.pop()
            c, e = self._fit(a, b)
            if c is None:
                if len(pieces) + len(stack) + 2 > max_pieces or b - a < 2 * self._min_width:
                    raise GameSolverError(f"the gain is not resolved to {tol:g} on [{a:.6g}, {b:.6g}] "
                                          f"(error {e:.2g} with {max_pieces} pieces)")
                mid = 0.5 * (a + b)
                stack.extend([(mid, b), (a, mid)])
                continue
            pieces.append((a, b, c))
            self.max_error = max(self.max_error, e)
        pieces.sort(key=lambda p: p[0])
        self._set_pieces([p[0] for p in pieces] + [pieces[-1][1]], [p[2] for p in pieces])
        del self._f, self._err

    def _set_pieces(self, breaks, coeffs) -> None:
        """The interpolant's pieces and what evaluating them needs."""
        self.breaks, self.coeffs = list(breaks), list(coeffs)
        self.lo, self.hi = self.breaks[0], self.breaks[-1]
        self._inner = self.breaks[1:-1]
        self._ks = [np.arange(len(c)) for c in self.coeffs]
        self.degree = max(len(c) for c in self.coeffs) - 1

    def _fit(self, a, b):
        """Fit one piece; ``(coeffs, error)`` or ``(None, error)`` when it must be split.

        A level is refined (m -> 3m) only when the measured errors predict success at the
        next level (geometric convergence ``err(3m) ~ err(m) (err(m) / err(m/3))^3``, or
        ``err(9) < 1e-3`` at the first level); otherwise the piece is split at once, so an
        unresolvable piece costs 27 solves, not the whole ladder.
        """
        to_x = lambda x: a + (b - a) * 0.5 * (x + 1.0)
        m = self._m0
        xs = _cheb_points(m)
        vals = self._f(to_x(xs))
        self.n_solves += m
        previous = None
        while True:
            c = _cheb_coeffs(vals)
            fine = _cheb_points(3 * m)
            new = np.ones(3 * m, bool)
            new[1::3] = False  # the old points sit at indices 3j + 1
            check_vals = self._f(to_x(fine[new]))
            self.n_solves += int(new.sum())
            e = float(np.max(self._err(_cheb_eval(c, fine[new]), check_vals)))
            if e < self._tol:
                return c, e
            if 3 * m > self._m_max:
                return None, e
            if previous is None:
                promising = e < 1e-3
            else:
                promising = e * min(1.0, e / previous) ** 3 < 0.1 * self._tol
            if not promising:
                return None, e
            previous = e
            all_vals = np.empty((3 * m,) + vals.shape[1:])
            all_vals[1::3] = vals
            all_vals[new] = check_vals
            vals, m = all_vals, 3 * m

    def data(self) -> dict:
        """The interpolant as plain data (lists and arrays), to rebuild it with :meth:`from_data`."""
        return {"breaks": list(self.breaks), "coeffs": [np.array(c) for c in self.coeffs],
                "max_error": self.max_error, "n_solves": self.n_solves}

    @classmethod
    def from_data(cls, data: dict) -> "_Piecewise":
        self = cls.__new__(cls)
        self._set_pieces(data["breaks"], [np.array(c) for c in data["coeffs"]])
        self.max_error, self.n_solves = data["max_error"], data["n_solves"]
        return self

    def __call__(self, x: float) -> np.ndarray:
        i = bisect.bisect_right(self._inner, x)
        a, b = self.breaks[i], self.breaks[i + 1]
        u = (2.0 * x - a - b) / (b - a)
        u = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
        return np.cos(self._ks[i] * math.acos(u)) @ self.coeffs[i]


def _normwise_error(d_A: int, floor: float = 0.0):
    """Per point: the larger of both players' ``||approx - exact||_inf / ||exact||_inf``."""
    def err(approx, exact):
        out = np.zeros(len(exact))
        for sl in (slice(0, d_A), slice(d_A, None)):
            scale = np.abs(exact[:, sl]).max(axis=1)
            scale = np.maximum(scale, floor * scale.max()) if floor else scale
            diff = np.abs(approx[:, sl] - exact[:, sl]).max(axis=1)
            out = np.maximum(out, np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0), diff))
        return out
    return err


# -------------------------------------------------------------------------- fast paths
#: The verified gain maps built in this process, as plain data, keyed by the game's data.
#: Building one takes a fraction of a second to seconds; every run of a sweep with the same
#: driver plays the same game, and both players of a run play it too. The dict lives on the
#: ``sys`` module so that the two player FMUs, which ship (and import) their own private
#: copies of this module, share it; the key includes a digest of this file, so copies built
#: from other versions of the solver never share. Least recently used entries go first.
_GAIN_MAPS: "collections.OrderedDict[bytes, dict]" = sys.__dict__.setdefault(
    "_takeover_gain_maps", collections.OrderedDict())
_GAIN_MAPS_MAX = 128
_SOLVER_DIGEST = hashlib.sha256(Path(__file__).read_bytes()).digest()


def _gain_map_key(game: "Game", mode: str, tol: float) -> bytes:
    h = hashlib.sha256(_SOLVER_DIGEST)
    h.update(f"{mode}|{tol!r}|{game.T!r}".encode())
    for M in (game.A, game.B_A, game.B_D, game.R_A, game.R_D, game.Q_A_max, game.Q_D_max,
              game.S_A_max, game.S_D_max):
        a = np.ascontiguousarray(M, dtype=float)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


class GainMap:
    """``alpha -> (K_A, K_D)`` for any alpha in [0, 1], exact to ``tol`` (relative).

    Built once: the normalised gains ``g_i(alpha)`` (module docstring) are computed by the
    exact solver in vectorised batches at Chebyshev points and interpolated piecewise; the
    interpolant's error against the exact solve is measured on fresh points and refined
    until below ``tol`` (relative, per player: ``||K - K_exact||_inf / ||K_exact||_inf``).
    ``K_A = (1 - alpha) g_A(alpha)``, ``K_D = alpha g_D(alpha)``: exactly zero for the player
    without authority. ``mode``: ``"finite"`` (frozen weights over the horizon ``game.T``)
    or ``"infinite"`` (coupled AREs).
    """

    def __init__(self, game: Game, mode: str = "finite", tol: float = 1e-9):
        if mode not in ("finite", "infinite"):
            raise ValueError(f"mode must be 'finite' or 'infinite', got {mode!r}")
        self.game, self.mode, self.tol = game, mode, tol
        self._shape_A = (game.n,) if game.single_input else (game.B_A.shape[1], game.n)
        self._shape_D = (game.n,) if game.single_input else (game.B_D.shape[1], game.n)
        d_A = int(np.prod(self._shape_A))
        self._d_A = d_A
        known: dict = {}

        def f(alphas):
            if mode == "finite":
                gA, gD = game.normalised_finite(alphas)
            else:
                gA, gD = game.normalised_infinite(alphas, known)
            return np.hstack((gA, gD))

        key = _gain_map_key(game, mode, tol)
        cached = _GAIN_MAPS.get(key)
        if cached is None:
            self._interp = _Piecewise(f, 0.0, 1.0, _normwise_error(d_A), tol)
            _GAIN_MAPS[key] = self._interp.data()
            while len(_GAIN_MAPS) > _GAIN_MAPS_MAX:
                _GAIN_MAPS.popitem(last=False)
        else:
            _GAIN_MAPS.move_to_end(key)
            self._interp = _Piecewise.from_data(cached)
        self.from_cache = cached is not None  #: built by an earlier instance in this process
        self.max_error = self._interp.max_error  #: largest measured relative error at build
        self.n_solves = self._interp.n_solves  #: exact solves used to build and check
        self.pieces = len(self._interp.coeffs)
        self.degree = self._interp.degree
        # per-player coefficient blocks, so a player evaluates only its own gain
        self._coef_A = [c[:, :d_A] for c in self._interp.coeffs]
        self._coef_D = [c[:, d_A:] for c in self._interp.coeffs]

    def _basis(self, alpha: float):
        it = self._interp
        i = bisect.bisect_right(it._inner, alpha) if it._inner else 0
        a, b = it.breaks[i], it.breaks[i + 1]
        u = (2.0 * alpha - a - b) / (b - a)
        u = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
        return i, np.cos(it._ks[i] * math.acos(u))

    def __call__(self, alpha: float):
        """``(K_A, K_D)`` at ``alpha`` (each shape (n,) for single-input players)."""
        alpha = float(alpha)
        i, T = self._basis(alpha)
        K_A = ((1.0 - alpha) * (T @ self._coef_A[i])).reshape(self._shape_A)
        K_D = (alpha * (T @ self._coef_D[i])).reshape(self._shape_D)
        return K_A, K_D

    def gain_A(self, alpha: float) -> np.ndarray:
        i, T = self._basis(alpha)
        return ((1.0 - alpha) * (T @ self._coef_A[i])).reshape(self._shape_A)

    def gain_D(self, alpha: float) -> np.ndarray:
        i, T = self._basis(alpha)
        return (alpha * (T @ self._coef_D[i])).reshape(self._shape_D)


class ScheduleGainMap:
    """``t -> (K_A, K_D)`` for a horizon whose weights follow a known schedule ``alpha(s)``.

    ``schedule`` is smooth between ``breakpoints`` and constant before the first and after
    the last of them (true of every schedulable transition: 0 before ``t_S``, 1 from
    ``t_E``). The gain at ``t`` is then constant for ``t <= b_first - T`` and for
    ``t >= b_last``, and smooth between the points ``b`` and ``b - T``; it is interpolated
    there piecewise (Chebyshev in t), verified against the exact scheduled solve to ``tol``
    relative to ``max(||K(t)||, floor * max_t ||K||)`` (the floor, 1e-3, keeps the measure
    meaningful where a gain rises from exactly zero when the transition enters the horizon).
    """

    def __init__(self, game: Game, schedule: Callable, breakpoints: Sequence[float],
                 tol: float = 1e-9, floor: float = 1e-2, frozen: Optional[GainMap] = None):
        if not breakpoints:
            raise ValueError("a scheduled horizon needs the schedule's breakpoints (e.g. t_S, t_E)")
        self.game, self.tol = game, tol
        self.alpha = _vectorised(schedule)
        bps = sorted(set(float(b) for b in breakpoints))
        self.breakpoints = bps
        T = game.T
        knots = sorted(set([b - T for b in bps] + bps))
        self.t_lo, self.t_hi = knots[0], knots[-1]
        self._shape = (game.n,) if game.single_input else None
        d_A = game.G_A.shape[0] * game.n
        self._d_A = d_A

        def exact(ts):
            P_A, P_D = _solve_scheduled_batch(game.A, game.B_A, game.B_D, game.Q_A_max, game.Q_D_max,
                                              game.R_A, game.R_D, ts, T, self.alpha, bps,
                                              game.S_A_max, game.S_D_max)
            return np.hstack(((game.G_A @ P_A).reshape(len(ts), -1), (game.G_D @ P_D).reshape(len(ts), -1)))

        self._exact = exact
        # the constant ends: every member of the horizon sees one constant alpha
        a_before = float(self.alpha(np.array([bps[0] - 1.0]))[0])
        a_after = float(self.alpha(np.array([bps[-1]]))[0])
        self.K_before = np.hstack(game.gains(a_before)) if frozen is None else np.hstack(frozen(a_before))
        self.K_after = np.hstack(game.gains(a_after)) if frozen is None else np.hstack(frozen(a_after))
        # a common scale per player (the floor of the relative measure)
        self.pieces = []
        self.max_error, self.n_solves = 0.0, 0
        err = _normwise_error(d_A, floor)
        for a, b in zip(knots[:-1], knots[1:]):
            if b - a <= 1e-12 * max(1.0, abs(b)):
                continue
            p = _Piecewise(exact, a, b, err, tol, m0=9, m_max=81, min_width=1e-6 * (b - a))
            self.pieces.append(p)
            self.max_error = max(self.max_error, p.max_error)
            self.n_solves += p.n_solves
        self._starts = [p.lo for p in self.pieces]

    def __call__(self, t: float):
        """``(K_A, K_D)`` at time ``t`` [s] (the horizon ``[t, t + T]``)."""
        t = float(t)
        if t <= self.t_lo:
            K = self.K_before
        elif t >= self.t_hi:
            K = self.K_after
        else:
            i = max(0, bisect.bisect_right(self._starts, t) - 1)
            K = self.pieces[i](t)
        d = self._d_A
        if self.game.single_input:
            return K[:d], K[d:]
        return (K[:d].reshape(self.game.B_A.shape[1], -1), K[d:].reshape(self.game.B_D.shape[1], -1))
