"""The takeover game: the vehicle's matrices, both players' maximal weights and the horizon,
with the driver's authority ``alpha`` scaling the weights (``Q_A = (1 - alpha) Q_A_max``,
``Q_D = alpha Q_D_max``; docs/model.md). The equations and their solvers are
:mod:`fmus.common.riccati`; the fast path, ``alpha -> (K_A, K_D)``, is
:class:`fmus.common.gainmap.GainMap`. Both game players (ADAS and driver) use it through
:class:`fmus.common.player.PlayerCore`.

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
import math
from typing import Optional

import numpy as np
from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov

from .errors import GameSolverError
from .riccati import (REFERENCE_RTOL, _mat_Q, _mat_R, _newton_are, _newton_are_batch, _prepare, _solve_infinite, _sym,
                      solve_finite, solve_finite_batch, solve_infinite, solve_scheduled)

__all__ = ["Game", "GameSolverError"]


class Game:
    """The takeover game: ``(A, B_A, B_D)``, the players' maximal weights, horizon ``T``.

    ``Q_A = (1 - alpha) Q_A_max``, ``Q_D = alpha Q_D_max`` (docs/model.md); the terminal
    weights follow the same authority, ``S_A = (1 - alpha) S_A_max``, ``S_D = alpha S_D_max``.
    """

    def __init__(self, A, B_A, B_D, Q_A_max, Q_D_max, R_A=1.0, R_D=1.0, T: float = 1.5,
                 S_A_max=None, S_D_max=None):
        self.A, self.B_A, self.B_D, self.G_A, self.G_D, self.F_A, self.F_D = _prepare(A, B_A, B_D, R_A, R_D)
        n = self.n = self.A.shape[0]
        self.R_A = _mat_R(R_A, self.B_A.shape[1])
        self.R_D = _mat_R(R_D, self.B_D.shape[1])
        self.Q_A_max, self.Q_D_max = _negligible_to_zero(_mat_Q(Q_A_max, n, "Q_A_max"), _mat_Q(Q_D_max, n, "Q_D_max"))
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
    def normalised_finite(self, alphas, w_A=None, rtol: float = REFERENCE_RTOL):
        """``(g_A, g_D)``, each ``(N, m_i * n)``, of the frozen horizon for many alphas.

        ``w_A``: the ADAS's authorities ``1 - alpha`` if known more accurately than from alpha
        (near alpha = 1, where ``1 - alpha`` loses its digits)."""
        a = np.asarray(alphas, dtype=float)
        w_A = 1.0 - a if w_A is None else np.asarray(w_A, dtype=float)
        P_A, P_D = solve_finite_batch(self.A, self.B_A, self.B_D, self.Q_A_max, self.Q_D_max,
                                      self.R_A, self.R_D, self.T, self.S_A_max, self.S_D_max,
                                      w_A=w_A, w_D=a, rtol=rtol)
        return ((self.G_A @ P_A).reshape(len(a), -1), (self.G_D @ P_D).reshape(len(a), -1))

    def normalised_infinite(self, alphas, known: Optional["Continuation"] = None, w_A=None):
        """``(g_A, g_D)`` of the coupled AREs for many alphas. Points near authorities already
        solved (``known``, a :class:`Continuation`, updated) start a batched Newton iteration
        from them, all at once; the others (and any that does not converge) are solved one by
        one along alpha, each from its nearest solved neighbour. ``w_A`` as in
        :meth:`normalised_finite`."""
        w_D = np.asarray(alphas, dtype=float)
        w_A = 1.0 - w_D if w_A is None else np.asarray(w_A, dtype=float)
        known = Continuation() if known is None else known
        out_A = [None] * len(w_D)
        out_D = [None] * len(w_D)
        todo = list(np.lexsort((-w_A, w_D)))  # along alpha, towards alpha = 1 last
        if len(known):
            starts = [known.nearest(float(w_A[i]), float(w_D[i])) for i in todo]
            idx = np.array(todo)
            wa, wd = w_A[idx], w_D[idx]
            F_A = wa[:, None, None] * self.F_A
            F_D = wd[:, None, None] * self.F_D
            res, P_A, P_D = _newton_are_batch(self.A, F_A, F_D, self.Q_A_max, self.Q_D_max,
                                              np.array([p[0] for p in starts]),
                                              np.array([p[1] for p in starts]))
            scale = max(np.abs(self.Q_A_max).max(), np.abs(self.Q_D_max).max(), 1e-300)
            size = np.maximum(1.0, np.maximum(np.abs(P_A).max(axis=(1, 2)), np.abs(P_D).max(axis=(1, 2))))
            ok = res / (scale * size) < 1e-11
            # the silent player's F is 0 exactly at an end: its P~ is the Lyapunov one, fine
            eig = np.linalg.eigvals(self.A - F_A @ P_A - F_D @ P_D).real.max(axis=1)
            ok &= eig < 0
            rest = []
            for k, i in enumerate(todo):
                if ok[k]:
                    known.add(float(w_A[i]), float(w_D[i]), (P_A[k], P_D[k]))
                    out_A[i] = (self.G_A @ P_A[k]).ravel()
                    out_D[i] = (self.G_D @ P_D[k]).ravel()
                else:
                    rest.append(i)
            todo = rest
        for idx in todo:
            wa, wd = float(w_A[idx]), float(w_D[idx])
            # normalised game: Q_i_max with F_i scaled by the authority
            P = _solve_infinite_normalised(self, wa * self.F_A, wd * self.F_D, known.nearest(wa, wd))
            known.add(wa, wd, P)
            out_A[idx] = (self.G_A @ P[0]).ravel()
            out_D[idx] = (self.G_D @ P[1]).ravel()
        return np.array(out_A), np.array(out_D)


#: a weight entry below this fraction of the game's largest weight is taken as zero
NEGLIGIBLE_WEIGHT = 1e-15


def _negligible_to_zero(Q_A, Q_D):
    """Both players' weights with the entries below :data:`NEGLIGIBLE_WEIGHT` of the largest
    set to zero. Their effect on any gain is below double-precision rounding, but a positive
    one, however small (a drawn 1e-261), makes a state detectable on paper and so changes
    which infinite-horizon games have a solution at an end of the authority interval: taken
    as zero, the end is treated as the one it is numerically (docs/model.md)."""
    scale = max(np.abs(Q_A).max(), np.abs(Q_D).max())
    cut = NEGLIGIBLE_WEIGHT * scale
    return (np.where(np.abs(Q_A) < cut, 0.0, Q_A), np.where(np.abs(Q_D) < cut, 0.0, Q_D))


class Continuation:
    """Solved normalised infinite-horizon games ``(w_A, w_D) -> (P~_A, P~_D)``, and the nearest
    one to a new authority pair (distance ``|log w_A - log w_A'| + |log w_D - log w_D'|``)."""

    def __init__(self):
        self._coord: list = []  # log w_D - log w_A, increasing along alpha
        self._items: list = []

    def __len__(self) -> int:
        return len(self._items)

    @staticmethod
    def _logs(w_A, w_D):
        return math.log(max(w_A, 1e-300)), math.log(max(w_D, 1e-300))

    def add(self, w_A: float, w_D: float, P) -> None:
        la, ld = self._logs(w_A, w_D)
        k = bisect.bisect_left(self._coord, ld - la)
        self._coord.insert(k, ld - la)
        self._items.insert(k, (la, ld, P))

    def nearest(self, w_A: float, w_D: float):
        """The solution at the nearest solved pair, or None."""
        if not self._items:
            return None
        la, ld = self._logs(w_A, w_D)
        k = bisect.bisect_left(self._coord, ld - la)
        near = self._items[max(0, k - 3): k + 3]  # on the line w_A + w_D = 1 the coordinate orders them
        return min(near, key=lambda it: abs(it[0] - la) + abs(it[1] - ld))[2]


def _solve_infinite_normalised(game: Game, F_A, F_D, initial):
    """Coupled AREs of the normalised game (``Q_i_max``, ``F_i`` scaled by the authority)."""
    A, Q_A, Q_D = game.A, game.Q_A_max, game.Q_D_max
    if initial is not None:
        res, P_A, P_D = _newton_are(A, F_A, F_D, Q_A, Q_D, *initial)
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
