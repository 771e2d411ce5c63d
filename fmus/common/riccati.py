"""The coupled Riccati equations of a two-player linear-quadratic differential game, and
their solutions: the one place where the game's equations are written down.

Player ``i`` in ``{A, D}`` minimises ``J_i = 1/2 x~(T)' S_i x~(T) + 1/2 int x~' Q_i x~ + u_i' R_i u_i``
subject to ``xdot = A x + B_A u_A + B_D u_D``. With ``F_i = B_i R_i^-1 B_i'`` the feedback Nash
strategies are ``u_i = -K_i x~``, ``K_i = R_i^-1 B_i' P_i``, where the coupled Riccati
differential equations run backward from ``P_i(T) = S_i``::

    -dP_i/dt = A' P_i + P_i A - P_i F_i P_i - P_i F_j P_j - P_j F_j P_i + Q_i      (j != i)

and the infinite-horizon solution solves the same right-hand side set to zero (coupled
algebraic Riccati equations) with ``A - F_A P_A - F_D P_D`` Hurwitz (docs/model.md).

* :func:`solve_finite` - reference-accurate finite horizon (DOP853, rtol 1e-12), gains at
  the start of the horizon; :func:`solve_finite_batch` - the same for many weight sets in
  one vectorised integration (:mod:`fmus.common.dop853`, max-norm error control).
* :func:`solve_infinite` - the stabilising feedback Nash solution of the coupled AREs
  (Newton's method on both equations), :class:`GameSolverError` when there is none.
* :func:`solve_scheduled` - a horizon whose weights follow a known schedule ``alpha(s)``;
  :func:`solve_scheduled_batch` - many horizon starts at once, integrated by the compiled
  kernel where it is there (:mod:`fmus.common.kernel`: the same integration in C), else here.

The takeover's game (authority scaling) is :class:`fmus.common.game.Game`; the fast
interpolated gains are :mod:`fmus.common.gainmap`.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np
from scipy.linalg import solve_continuous_are

from . import kernel
from .dop853 import IntegrationError, dop853
from .errors import GameSolverError

__all__ = [
    "GameSolverError", "REFERENCE_RTOL", "riccati_rhs", "solve_finite",
    "solve_finite_batch", "solve_scheduled", "solve_scheduled_batch", "vectorised_schedule",
    "solve_infinite", "are_residuals", "full_authority", "FullAuthority",
]

#: DOP853 tolerance of the reference integration
REFERENCE_RTOL = 1e-12

#: each row of each P_i is integrated to the tolerance of its own size (a gain is made of rows),
#: down to this fraction of the matrix's largest entry (:func:`fmus.common.dop853.dop853`)
ROW_FLOOR = 1e-6
#: a scheduled solve's steps are kept below this over the rate of the equations' fastest mode
#: (``h |lambda| <= 4``, inside DOP853's stability region, which ends near 6 on the real axis:
#: at its edge the error estimate no longer bounds the error, :func:`fmus.common.dop853.dop853`)
STIFF_LIMIT = 4.0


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
    return A, B_A, B_D, G_A, G_D, _sym(B_A @ G_A), _sym(B_D @ G_D)  # F_i, symmetric to the last bit


# -------------------------------------------------------------------- right-hand side
def riccati_rhs(P_A, P_D, A, F_A, F_D, Q_A, Q_D, w_A=1.0, w_D=1.0):
    """``-dP_i/dt`` of the coupled Riccati equations (batched over leading axes).

    ``w_i`` multiply ``F_i`` (the authority scaling of the module docstring); they may be
    arrays over the batch axis. Written with the closed loop ``A_cl = A - F_A P_A - F_D P_D``:
    ``-dP_i/dt = A_cl' P_i + P_i A_cl + P_i F_i P_i + Q_i``, the module docstring's equation
    regrouped (fewer products, and symmetric to the last bit), for symmetric ``P_i`` and ``F_i``
    (:func:`_rhs_pair`).
    """
    P = np.stack(np.broadcast_arrays(np.asarray(P_A, float), np.asarray(P_D, float)))
    lead = P.ndim - 3  # batch axes

    def pair(X_A, X_D, core):  # both players stacked, broadcastable to P
        X = np.stack(np.broadcast_arrays(np.asarray(X_A, float), np.asarray(X_D, float)))
        if X.ndim - 1 == core:  # one value for the whole batch
            X = X.reshape(2, *([1] * lead), *X.shape[1:])
        return X

    w = pair(w_A, w_D, 0)[..., None, None]
    F, Q = pair(F_A, F_D, 2), pair(Q_A, Q_D, 2)
    d = _rhs_pair(P, A, F, Q, w)
    return d[0], d[1]


def _rhs_pair(P, A, F, Q, w, c=None):
    """:func:`riccati_rhs` on both players stacked on the first axis (``P``: (2, ..., n, n),
    ``F`` and ``w`` broadcastable to it; ``Q`` times ``c[..., None, None]`` if ``c`` is given):
    one numpy operation per product for both, in place where it can.

    With ``P_i`` and ``F_i`` symmetric (as everywhere here), ``F_i P_i = (P_i F_i)'``, so the
    right-hand side ``P_i Acl + Acl' P_i + P_i F_i P_i + Q_i`` is ``N_i + N_i' + Q_i`` with the one
    product ``N_i = (Acl' + P_i F_i / 2) P_i`` per player: two products where the closed loop
    written out needs three, and the sum exactly symmetric."""
    n = P.shape[-1]
    if F.ndim == 4 and F.shape[1] == 1 and P.ndim == 4 and P.flags.c_contiguous:  # one F_i for the batch:
        G = np.matmul(P.reshape(2, -1, n), F.reshape(2, n, n)).reshape(P.shape)  # one product per player
    else:
        G = np.matmul(P, F)  # P_i F_i (times w_i)
    if w is not None:
        G *= w
    C = np.swapaxes(A, -1, -2) - G[0]  # Acl'
    C -= G[1]
    G *= 0.5
    G += C
    N = np.matmul(G, P)
    N += np.swapaxes(N, -1, -2)
    if c is None:
        N += Q
    elif Q.ndim == 4 and Q.shape[1] == 1 and N.ndim == 4:  # one Q_i for the batch, c_i per member:
        N.reshape(2, -1, n * n)[...] += c[:, :, None] * Q.reshape(2, 1, n * n)  # over whole rows
    else:
        N += Q * c[..., None, None]
    return N


def _sym(P):
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def _integrate(A, F_A, F_D, Q, q_of, P_A0, P_D0, span, w_A, w_D, rtol, atol, breaks=(), own_steps=False,
               h_max=None):
    """Integrate the batched coupled equations in backward time over ``span`` (segments
    between ``breaks``, restarting the integrator at each). ``Q``: both players' weights
    stacked, broadcastable to (2, N, n, n); ``q_of``: None (``Q`` constant) or
    ``q_of(tau, seg, idx) -> (c, scale)``, the weights' factors ``c`` (2, len(idx)) of the members
    ``idx`` at their times ``tau`` in their segments ``seg`` and their time-warp factors
    ``scale``: the segment is passed, not found from ``tau``, since a step's last stage lies on
    the segment's end (where a lookup by ``tau`` would give the next segment's values: a jump
    that made the step control crawl). The full matrices are integrated with :func:`dop853`
    (the right-hand side keeps them exactly symmetric). ``own_steps``: each member with step
    sizes of its own, restarting at the breaks on its own (``members`` of :func:`dop853`;
    ``h_max``: None or the largest step per segment and member), else one step size for the
    batch and a :func:`dop853` call per segment."""
    N = P_A0.shape[0]
    n = A.shape[0]
    F = np.stack((F_A, F_D))[:, None]
    w = np.stack(np.broadcast_arrays(np.asarray(w_A, float), np.asarray(w_D, float)))
    w = None if np.all(w == 1.0) else w.reshape(2, -1, 1, 1)
    Q = np.asarray(Q)
    every = np.arange(N)

    def subset(X, idx):  # the members idx of a stacked array (one for all: itself)
        return X if X is None or X.shape[1] == 1 or len(idx) == N else X[:, idx]

    def fun(tau, y, idx, seg):
        c, scale = (None, None) if q_of is None else q_of(tau, seg, idx)
        d = _rhs_pair(y.reshape(2, len(idx), n, n), A, F, subset(Q, idx), subset(w, idx), c)
        if scale is not None:
            d *= scale[:, None, None]
        return d.reshape(-1)

    y = np.concatenate((_sym(P_A0).reshape(-1), _sym(P_D0).reshape(-1)))
    inner = [b for b in breaks if span[0] < b < span[1]]
    try:
        if own_steps:
            y = dop853(fun, span[0], span[1], y, rtol, atol, groups=2 * N, rows=n, row_floor=ROW_FLOOR,
                       members=N, breaks=inner, h_max=h_max)
        else:
            knots = [span[0], *inner, span[1]]
            for k, (a, b) in enumerate(zip(knots[:-1], knots[1:])):
                seg = np.full(N, k)
                y = dop853(lambda tau, y, seg=seg: fun(tau, y, every, seg), a, b, y, rtol, atol,
                           groups=2 * N, rows=n, row_floor=ROW_FLOOR)
    except IntegrationError as e:
        raise _failed(e) from None
    P = y.reshape(2, N, n, n)
    return P[0], P[1]


def _failed(e: IntegrationError) -> GameSolverError:
    """An integration's failure as the solvers report it."""
    return GameSolverError(f"the coupled Riccati integration {e}")


def _compiled(*args):
    """``(P_A, P_D)`` of :func:`fmus.common.kernel.scheduled` (its arguments), its failure the
    Python integration's GameSolverError."""
    try:
        P, _ = kernel.scheduled(*args)
    except IntegrationError as e:
        raise _failed(e) from None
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


def _batch_weights(Q, n, name):
    """A batch of weights (N, n, n) from a scalar (every entry), a diagonal (n,), an (n, n)
    matrix (a batch of one each) or an (N, n, n) batch; None is zero."""
    Q = np.asarray(0.0 if Q is None else Q, dtype=float)
    if Q.ndim == 0:
        Q = np.zeros((n, n)) + Q
    if Q.ndim in (1, 2):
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
    # a scale so small that its inverse overflows (a weight of 5e-324) is not normalised
    c_A = np.where((c_A > 0) & (c_A < 1e-150), 1.0, c_A)
    c_D = np.where((c_D > 0) & (c_D < 1e-150), 1.0, c_D)
    inv_A = np.where(c_A > 0, 1.0 / np.where(c_A > 0, c_A, 1.0), 0.0)
    inv_D = np.where(c_D > 0, 1.0 / np.where(c_D > 0, c_D, 1.0), 0.0)
    Qn_A, Qn_D = Q_A * inv_A[:, None, None], Q_D * inv_D[:, None, None]
    Sn_A, Sn_D = S_A * inv_A[:, None, None], S_D * inv_D[:, None, None]
    wn_A, wn_D = w_A * c_A, w_D * c_D
    atol = rtol * 1e-3  # the normalised P~ are O(T) at most
    Qn = np.stack((Qn_A, Qn_D))
    P_A, P_D = _integrate(A, F_A, F_D, Qn, None, Sn_A.copy(), Sn_D.copy(),
                          (0.0, float(T)), wn_A, wn_D, rtol, atol)
    return P_A * c_A[:, None, None], P_D * c_D[:, None, None]


# --------------------------------------------------------------------- scheduled horizon
class FullAuthority(NamedTuple):
    """Each player alone with full authority over the horizon (:func:`full_authority`)."""

    sizes: tuple  #: the largest entry of its ``P_i``
    gains: tuple  #: the largest entry of its gain ``R_i^-1 B_i' P_i``
    rate: float  #: the rate [1/s] of the coupled equations' fastest mode
    alone: tuple = (math.inf, math.inf)  #: the same rate where each player is alone (the other's ``P`` 0)


def full_authority(A, B_A, B_D, Q_A_max, Q_D_max, R_A, R_D, T, S_A_max=None, S_D_max=None) -> FullAuthority:
    """Each player's size with full authority over a horizon ``T``: the largest entry of its
    ``P_i`` and of its gain when it plays alone with its full weights (two frozen solves, a
    scale only, rtol 1e-6), and the rate of the coupled equations' fastest mode: twice the
    largest ``|eigenvalue|`` of ``A - F_A P_A - F_D P_D`` with both players' full-authority
    ``P_i`` at once (the modes of the equations for ``P_i`` move at sums of two of the closed
    loop's; both full gains at once make a faster loop than a split of the authority), and the
    same with each player's alone (where the other's ``P`` is exactly 0)."""
    A, B_A, B_D, G_A, G_D, F_A, F_D = _prepare(A, B_A, B_D, R_A, R_D)
    n = A.shape[0]
    QA, QD = _mat_Q(Q_A_max, n, "Q_A_max"), _mat_Q(Q_D_max, n, "Q_D_max")
    SA, SD = _mat_Q(S_A_max, n, "S_A_max"), _mat_Q(S_D_max, n, "S_D_max")
    zero = np.zeros((n, n))
    atol = 1e-9 * max(np.abs(QA).max(), np.abs(QD).max(), 1e-300)
    if kernel.available() and n <= kernel.MAX_N:
        # compiled, two members of one call: the ADAS alone over [0, T] of a schedule that is 0
        # there, the driver alone over [2 T, 3 T], where it is 1
        T = float(T)
        ends = np.array([T, 3.0 * T])
        segments = np.stack((ends, [T, T], ends - T + 8 * np.spacing(3 * T), ends - 8 * np.spacing(3 * T)))[:, None]
        table = kernel.ScheduleTable([0.0, T, 3.0 * T], [0, 1, 2], [0.0, 1.0])
        P_A, P_D = _compiled(A, np.stack((F_A, F_D)), np.stack((QA, QD)), segments, np.full((1, 2), np.inf),
                             np.full((2, 2), atol), 1e-6, ROW_FLOOR, table,
                             np.stack((np.stack((SA, zero)), np.stack((zero, SD)))))
    else:  # in one batch of both
        P_A, P_D = _integrate(A, F_A, F_D, np.array([[QA, zero], [zero, QD]]), None, np.array([SA, zero]),
                              np.array([zero, SD]), (0.0, float(T)), 1.0, 1.0, 1e-6, atol)

    def rate(M):
        return 2.0 * float(np.abs(np.linalg.eigvals(M)).max())

    return FullAuthority((float(np.abs(P_A[0]).max()), float(np.abs(P_D[1]).max())),
                         (float(np.abs(G_A @ P_A[0]).max()), float(np.abs(G_D @ P_D[1]).max())),
                         rate(A - F_A @ P_A[0] - F_D @ P_D[1]), (rate(A - F_A @ P_A[0]), rate(A - F_D @ P_D[1])))


def vectorised_schedule(schedule: Callable) -> Callable[[np.ndarray], np.ndarray]:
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
    P_A, P_D = solve_scheduled_batch(A, B_A, B_D, Q_A_max, Q_D_max, R_A, R_D, np.array([float(t)]),
                                      T, vectorised_schedule(schedule), breakpoints, S_A_max, S_D_max, rtol=rtol)
    return P_A[0], P_D[0]


def solve_scheduled_batch(A, B_A, B_D, Q_A_max, Q_D_max, R_A, R_D, ts, T, alpha, breakpoints,
                           S_A_max=None, S_D_max=None, *, rtol=REFERENCE_RTOL, floor=0.0,
                           full=None, after=None):
    """Many horizon starts ``ts`` at once. Each member's segments between the schedule's
    breakpoints inside its horizon are mapped onto common unit segments (a per-member time
    warp), so the batch restarts at the breakpoints together; a member with fewer breakpoints
    than others gets segments of length zero at the horizon's start (which change nothing).

    ``floor`` > 0: each member's ``P_i`` is integrated to ``rtol`` relative to the larger of its
    own size and ``floor`` times player ``i``'s size with full authority over the whole horizon
    (a frozen solve at alpha = 0 for the ADAS, 1 for the driver), the accuracy a gain needs when
    its error is measured against ``floor`` times its largest value (the scheduled gain map's
    measure), instead of to ``rtol * 1e-3`` absolute; 0 (default): the reference accuracy.

    Each member is integrated with step sizes of its own (``members`` of
    :func:`fmus.common.dop853.dop853`, or the same in the compiled kernel, :mod:`fmus.common.kernel`,
    where it is loaded and the schedule fits its table), kept below :data:`STIFF_LIMIT` over the rate of the
    equations' fastest mode. ``full``: those players' sizes and that rate (:func:`full_authority`)
    if known, else solved here. ``after``: alpha after the last breakpoint if the schedule is
    constant there (the caller's promise; None: not known). Where it is 1 (0) the ADAS's
    (driver's) weights, terminal weight and so ``P`` are exactly 0 over the members' last
    stretch of horizon, and there the bound is the driver's (ADAS's) own rate alone, not the
    pair's: a strong ADAS handing over to a weak driver no longer steps the driver's stretch at
    the ADAS's pace."""
    A, B_A, B_D, G_A, G_D, F_A, F_D = _prepare(A, B_A, B_D, R_A, R_D)
    n = A.shape[0]
    ts = np.asarray(ts, dtype=float)
    N = len(ts)
    QA, QD = _mat_Q(Q_A_max, n, "Q_A_max"), _mat_Q(Q_D_max, n, "Q_D_max")
    SA, SD = _mat_Q(S_A_max, n, "S_A_max"), _mat_Q(S_D_max, n, "S_D_max")
    c_A = max(np.abs(QA).max(), np.abs(SA).max()) or 1.0
    c_D = max(np.abs(QD).max(), np.abs(SD).max()) or 1.0
    QA, QD, SA, SD = QA / c_A, QD / c_D, SA / c_A, SD / c_D
    bps = sorted(set(float(b) for b in breakpoints))
    inners = [[b for b in reversed(bps) if t < b < t + T] for t in ts]
    m = 1 + max((len(i) for i in inners), default=0)
    # boundaries per member, from the horizon's end backward: b_0 = t + T > ... > b_m = t
    bounds = np.array([[t + T, *inner] + [t] * (m - len(inner)) for t, inner in zip(ts, inners)]).T
    lengths = bounds[:-1] - bounds[1:]  # (m, N), zero for the padding
    eps = 8 * np.spacing(max(1.0, float(np.abs(bounds).max())))

    Q = np.stack((QA, QD))[:, None]
    c = np.empty((2, N))
    # per segment and member: its end, length and the range of times strictly inside it
    segments = np.stack((bounds[:-1], lengths, bounds[1:] + eps, bounds[:-1] - eps))

    def q_of(sigma, seg, idx):
        end, length, lo, hi = segments[:, seg, idx]
        s = end - (sigma - seg) * length
        np.minimum(np.maximum(s, lo, out=s), hi, out=s)  # inside the segment
        cs = c[:, :len(idx)]
        np.minimum(np.maximum(alpha(s), 0.0, out=cs[1]), 1.0, out=cs[1])
        np.subtract(1.0, cs[1], out=cs[0])
        return cs, length

    a_end = np.clip(alpha(np.nextafter(ts + T, -np.inf)), 0.0, 1.0)
    P_A0 = (1.0 - a_end)[:, None, None] * SA
    P_D0 = a_end[:, None, None] * SD
    if full is None:
        full = full_authority(A, B_A, B_D, Q_A_max, Q_D_max, R_A, R_D, T, S_A_max, S_D_max)
    sizes, rate = full.sizes, full.rate
    atol = rtol * 1e-3
    if floor > 0:
        normalised_sizes = np.array([sizes[0] / c_A, sizes[1] / c_D])
        atol = np.maximum(rtol * floor * np.repeat(normalised_sizes, N), atol)
    rates = np.full(lengths.shape, rate)
    if after in (0.0, 1.0) and bps:  # each member's segment 0 past the last breakpoint: one player alone
        rates[0, bounds[1] >= bps[-1]] = min(rate, full.alone[int(after)])
    with np.errstate(divide="ignore"):  # the step in warped time: each member's segment has its length
        h_max = STIFF_LIMIT / (rates * lengths)
    if kernel.available() and n <= kernel.MAX_N:  # the same integration compiled (fmus/common/kernel.py)
        table = kernel.schedule_table(alpha, float(ts.min()), float(ts.max() + T), bps)
        if table is not None:
            P_A, P_D = _compiled(A, np.stack((F_A * c_A, F_D * c_D)), Q[:, 0], segments, h_max,
                                 np.broadcast_to(atol, (2 * N,)).reshape(2, N), rtol, ROW_FLOOR, table,
                                 np.stack((_sym(P_A0), _sym(P_D0))))
            return P_A * c_A, P_D * c_D
    P_A, P_D = _integrate(A, F_A * c_A, F_D * c_D, Q, q_of, P_A0, P_D0, (0.0, float(m)), 1.0, 1.0,
                          rtol, atol, breaks=range(1, m), own_steps=True, h_max=h_max)
    return P_A * c_A, P_D * c_D


# ---------------------------------------------------------------------- infinite horizon
def are_residuals(A, B_A, B_D, Q_A, Q_D, R_A, R_D, P_A, P_D):
    """Residuals of the coupled algebraic Riccati equations at ``(P_A, P_D)``."""
    A, B_A, B_D, G_A, G_D, F_A, F_D = _prepare(A, B_A, B_D, R_A, R_D)
    n = A.shape[0]
    return riccati_rhs(np.asarray(P_A, float), np.asarray(P_D, float), A, F_A, F_D,
                       _mat_Q(Q_A, n, "Q_A"), _mat_Q(Q_D, n, "Q_D"))


def _newton_are(A, F_A, F_D, Q_A, Q_D, P_A, P_D, max_iter=40):
    """Newton's method on both coupled AREs (full-matrix unknowns, Kronecker Jacobian):
    ``(residual, P_A, P_D)`` of the best iterate (:func:`_newton_are_batch` for one member)."""
    res, P_A, P_D = _newton_are_batch(A, F_A, F_D, Q_A, Q_D, np.asarray(P_A, float)[None],
                                      np.asarray(P_D, float)[None], max_iter)
    return float(res[0]), P_A[0], P_D[0]


def _newton_are_batch(A, F_A, F_D, Q_A, Q_D, P_A, P_D, max_iter=40):
    """Newton's method on the coupled AREs for ``N`` members at once (``P_i`` of shape
    (N, n, n), ``F_i`` (n, n) or (N, n, n)): one batched solve of the (N, 2n^2, 2n^2)
    Kronecker Jacobians per iteration. Returns the best iterate of each member,
    ``(residual (N,), P_A, P_D)`` (residual: max-norm of both equations)."""
    n = A.shape[0]
    N = P_A.shape[0]
    I = np.eye(n)
    F_A = np.broadcast_to(F_A, (N, n, n))
    F_D = np.broadcast_to(F_D, (N, n, n))
    scale = max(np.abs(Q_A).max(), np.abs(Q_D).max(), 1e-300)
    tr = lambda X: np.swapaxes(X, -1, -2)
    kron_I_X = lambda X: np.einsum("ab,nij->naibj", I, X).reshape(N, n * n, n * n)  # kron(I, X)
    kron_X_I = lambda X: np.einsum("nab,ij->naibj", X, I).reshape(N, n * n, n * n)  # kron(X, I)
    vec = lambda X: tr(X).reshape(N, -1)  # column-major
    unvec = lambda v: tr(v.reshape(N, n, n))
    best_res = np.full(N, np.inf)
    best_A, best_D = P_A.copy(), P_D.copy()
    active = np.ones(N, bool)
    for _ in range(max_iter):
        rA, rD = riccati_rhs(P_A, P_D, A, F_A, F_D, Q_A, Q_D)
        res = np.maximum(np.abs(rA).max(axis=(1, 2)), np.abs(rD).max(axis=(1, 2)))
        res = np.where(np.isfinite(res), res, np.inf)
        better = active & (res < best_res)
        best_res[better], best_A[better], best_D[better] = res[better], P_A[better], P_D[better]
        size = np.maximum(1.0, np.maximum(np.abs(P_A).max(axis=(1, 2)), np.abs(P_D).max(axis=(1, 2))))
        active &= np.isfinite(res) & ~(res <= 1e-15 * scale * size)
        if not active.any():
            break
        Acl = A - F_A @ P_A - F_D @ P_D
        L = kron_I_X(tr(Acl)) + kron_X_I(tr(Acl))
        J = np.block([[L, -(kron_I_X(P_A @ F_D) + kron_X_I(tr(F_D @ P_A)))],
                      [-(kron_I_X(P_D @ F_A) + kron_X_I(tr(F_A @ P_D))), L]])
        rhs = -np.concatenate((vec(rA), vec(rD)), axis=1)
        d = np.zeros_like(rhs)
        idx = np.flatnonzero(active)
        try:
            d[idx] = np.linalg.solve(J[idx], rhs[idx][..., None])[..., 0]
        except np.linalg.LinAlgError:
            for k in idx:
                d[k] = np.linalg.lstsq(J[k], rhs[k], rcond=None)[0]
        P_A = _sym(P_A + unvec(d[:, : n * n]))
        P_D = _sym(P_D + unvec(d[:, n * n:]))
    return best_res, best_A, best_D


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
        # an undetectable integrator keeps its eigenvalue 0 up to rounding: not Hurwitz
        margin = 1e-9 * max(1.0, np.abs(eig).max())
        return rel, eig.real.max() + margin, P_A, P_D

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
            rel, re_max, P_A, P_D = accept(_newton_are(A, F_A, F_D, Q_A, Q_D, _sym(P_A), _sym(P_D)))
            if rel < tol and re_max < 0:
                return P_A, P_D
            reasons.append(f"relative residual {rel:.2g}, closed-loop max real eigenvalue {re_max:.3g}")
    raise GameSolverError("no stabilising feedback Nash solution of the coupled algebraic Riccati "
                          "equations was found (" + "; ".join(reasons[-3:] or ["no candidate"]) +
                          "); are the weighted states detectable and the horizon meant to be finite?")
