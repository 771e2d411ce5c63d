"""The fast path of the game: ``alpha -> (K_A, K_D)`` (:class:`GainMap`) and, for a scheduled
horizon, ``t -> (K_A, K_D)`` (:class:`ScheduleGainMap`), as verified piecewise Chebyshev
interpolants of the exact solves of :mod:`fmus.common.riccati`.

A map interpolates the normalised gains ``g_i = R_i^-1 B_i' P~_i`` of
:class:`fmus.common.game.Game` (analytic on the closed interval [0, 1]); its error against
the exact solve is measured at build time on fresh points and refined until below ``tol``
(:data:`MAP_TOL`, 1e-8 relative by default, against solves at the integration tolerance
:data:`BUILD_RTOL`, 1e-10: together a tenth of the model's 1e-7 against the rtol-1e-12 exact
solve, which the tests check). Verified maps are cached per process (``_GAIN_MAPS``).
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

from .chebyshev import coefficients as _cheb_coeffs, evaluate as _cheb_eval, points as _cheb_points
from .errors import GameSolverError
from .game import Continuation, Game
from .riccati import FullAuthority, full_authority, solve_scheduled_batch, vectorised_schedule

__all__ = ["GainMap", "ScheduleGainMap", "MAP_TOL", "BUILD_RTOL", "SCHEDULE_RTOL"]

#: the maps' verified interpolation tolerance (relative, per player)
MAP_TOL = 1e-8
#: a piece whose error is below this times the tolerance is a near miss: it gets the few more
#: nodes its convergence predicts, not three times as many (:class:`_Piecewise`)
NEAR_MISS = 100.0
#: the scheduled map's pieces to be cut whose largest error lies near an end (``|u| > CHASE_EDGE``)
#: are cut at ``CHASE`` of their width from that end, not halved: a layer at the end (where the
#: transition enters a horizon whose open loop amplifies it, or a stiff mode's) is reached in
#: fewer rounds of refinement, each a full pass of the batched integration (the alpha maps halve:
#: their ends have their own variables, :func:`_end_alternatives`)
CHASE, CHASE_EDGE = 0.2, 0.8
#: the DOP853 tolerance of the solves a map is built and verified on (the reference for
#: exact gains stays :data:`fmus.common.riccati.REFERENCE_RTOL`, 1e-12)
BUILD_RTOL = 1e-10
#: the same for the scheduled map's solves, whose steps over a transition are held to the
#: accuracy of each gain row (a small row of ``P_i``): 1e-9 takes about a third fewer steps there.
#: A solve's error of 1e-9 moves an interpolant through it by at most its Lebesgue constant
#: times that (< 4 for up to 81 first-kind nodes), so a map verified to :data:`MAP_TOL` on such
#: solves is within about 1.4e-8 of the exact gain, inside the model's 1e-7 (docs/testing.md)
SCHEDULE_RTOL = 1e-9


def _level_points(m: int, n_check: int, count: Optional[int] = None):
    """Masks over the ``3 m`` first-kind grid: the ``m`` nodes of level ``m`` (every third
    point, ``j = 1 mod 3``) and the fresh points it is checked at (module docstring of
    :class:`_Piecewise`): ``max(n_check, m // 2)`` of the others (``count`` if given), spread,
    both end ones included."""
    j = np.arange(3 * m)
    nodes = j % 3 == 1
    others = np.flatnonzero(~nodes)
    n = min(len(others), max(n_check, m // 2) if count is None else count)
    check = np.zeros(3 * m, bool)
    check[others[np.unique(np.round(np.linspace(0, len(others) - 1, n)).astype(int))]] = True
    return nodes, check


class _Piecewise:
    """A verified piecewise-Chebyshev interpolant of a vector function on ``[lo, hi]``.

    ``f(requests) -> list of (N_k, d) arrays`` evaluates the exact function for a batch of
    requests ``(kind, a, b, u)``: the points ``u`` in [-1, 1] of a piece ``[a, b]`` of the given
    kind (``"plain"``: ``x = a + (b - a)(u + 1) / 2``; other kinds are the caller's changes of
    variable, e.g. a singular end). All pieces of one refinement round are asked for in one
    call, so the caller can solve them in one vectorised integration.

    A piece at level ``m`` (``m0``, ``3 m0``, ...) interpolates its ``m`` first-kind points and is
    checked with ``err(approx, exact, kind) -> (N,)`` at fresh points: those of the ``3 m``
    first-kind grid (which holds the ``m`` nodes as every third point) that lie next to the
    extrema of the leading error term ``T_m`` (``|T_m| = cos(pi/6)`` at every one of them), a
    spread subset of ``max(n_check, m / 2)`` of the ``2 m`` including the two nearest the ends.
    Accepted when below ``tol``; a plain piece that misses it by less than :data:`NEAR_MISS`
    at its first level gets, once, the level that geometric convergence predicts for a hundredth
    of ``tol`` (from its error and that of the interpolant through every third of its nodes) on
    fresh nodes, checked at the solves it has, where that is cheaper than the nested level; else
    refined (m -> 3m: the fresh points solved so far are
    nodes of the finer level) while the measured errors predict success (geometric convergence
    ``err(3m) ~ err(m) (err(m) / err(m/3))^3``, or ``err(m0) < 1e-3`` at the first level), else
    replaced by an ``alternatives(a, b, kind)`` kind not yet tried on it, else cut in two: halved,
    or (``chase`` < 1/2) at ``chase`` of its width from an end where its largest error lies. A piece
    that still cannot be resolved (``max_pieces`` or ``min_width`` reached) is kept as an
    *exact* piece (no coefficients): the caller solves exactly there. A plain piece's plain
    halves are checked at its exact solves inside them (at least ``n_check`` of them, spread over
    the half by its own points) and at the two fresh points nearest their ends, instead of a
    fresh subset: the solves are paid for already. ``last_checks``: the
    number of fresh points at the last level (``m_max``) if not the same rule as at the others
    (the fresh points of the last level are never nodes of a finer one: they serve the check
    alone).
    """

    def __init__(self, f, lo, hi, err, tol, m0=9, m_max=81, max_pieces=64, min_width=None,
                 breaks=(), alternatives=None, n_check=5, last_checks=None, chase=0.5):
        self._tol, self._err, self._m_max = tol, err, m_max
        min_width = (hi - lo) * 1e-6 if min_width is None else min_width
        alternatives = alternatives or (lambda a, b, kind: ())
        knots = [lo, *sorted(x for x in breaks if lo < x < hi), hi]

        def fresh(a, b, kind, tried, inherited=None, m=m0, near=False):
            return {"a": a, "b": b, "kind": kind, "m": m, "vals": None, "known": np.zeros(3 * m, bool),
                    "tried": tried, "previous": None, "inherited": inherited, "near": near}

        def solved(p):  # a plain piece's exact values so far: (x, values), its inherited ones included
            x = p["a"] + (p["b"] - p["a"]) * 0.5 * (_cheb_points(3 * p["m"])[p["known"]] + 1.0)
            v = p["vals"][p["known"]]
            if p["inherited"] is not None:
                x, v = np.concatenate((x, p["inherited"][0])), np.concatenate((v, p["inherited"][1]))
            return x, v

        def inside(points, a, b):  # those strictly inside [a, b], enough of them to check a piece
            x, v = points
            keep = (x > a) & (x < b)
            return (x[keep], v[keep]) if keep.sum() >= n_check else None

        work = [fresh(a, b, "plain", ("plain",)) for a, b in zip(knots[:-1], knots[1:]) if b > a]
        done = []
        self.max_error, self.n_solves = 0.0, 0
        while work:
            requests, needs = [], []
            for p in work:
                m = p["m"]
                count = last_checks if m == m_max else None
                if p["inherited"] is not None:  # checked at the solves inside it, and at both ends
                    count = 2
                nodes, check = _level_points(m, n_check, count)
                need = (nodes | check) & ~p["known"]
                needs.append((nodes, check, need))
                requests.append((p["kind"], p["a"], p["b"], _cheb_points(3 * m)[need]))
            outs = f(requests)
            self.n_solves += sum(len(r[3]) for r in requests)
            nxt = []
            for p, (nodes, check, need), out in zip(work, needs, outs):
                a, b, kind, m = p["a"], p["b"], p["kind"], p["m"]
                out = np.asarray(out)
                if p["vals"] is None:
                    p["vals"] = np.zeros((3 * m,) + out.shape[1:])
                p["vals"][need] = out
                p["known"] |= need
                vals = p["vals"]

                def check_errors(c):  # the interpolant's errors at the piece's check points: (u, error)
                    u = _cheb_points(3 * m)[check]
                    e = err(_cheb_eval(c, u), vals[check], kind)
                    if p["inherited"] is not None:
                        x, v = p["inherited"]
                        x = (2.0 * x - a - b) / (b - a)
                        u, e = np.concatenate((u, x)), np.concatenate((e, err(_cheb_eval(c, x), v, kind)))
                    return u, e

                def check_error(c):
                    return float(np.max(check_errors(c)[1]))

                c = _cheb_coeffs(vals[nodes])
                u_checked, errors = check_errors(c)
                e = float(np.max(errors))
                if e < tol:
                    done.append((a, b, kind, c))
                    self.max_error = max(self.max_error, e)
                    continue
                previous = p["previous"]
                if (kind == "plain" and previous is None and not p["near"] and e < NEAR_MISS * tol
                        and m % 3 == 0 and m < m_max):
                    # a near miss: the level that geometric convergence predicts for a hundredth of tol,
                    # from this level's error and that of the interpolant through every third of its
                    # nodes (the level below, at the same points), on fresh nodes and checked at this
                    # level's solves, where that is cheaper than the nested level (2m new nodes and
                    # its own fresh checks): a few nodes more, not 3m
                    e_low = check_error(_cheb_coeffs(vals[np.arange(3 * m) % 9 == 4]))
                    if e_low > e:
                        level = m + max(2, math.ceil(math.log(e / (0.01 * tol)) * (m - m // 3) / math.log(e_low / e)))
                        nested = 2 * m + int(_level_points(3 * m, n_check, last_checks if 3 * m == m_max else None)[1].sum())
                        if level + 2 < nested:
                            nxt.append(fresh(a, b, kind, p["tried"], solved(p), level, near=True))
                            continue
                promising = e < 1e-3 if previous is None else e * min(1.0, e / previous) ** 3 < 0.1 * tol
                if 3 * m <= m_max and promising:  # the 3m grid's points are every third of the 9m grid
                    known = np.zeros(9 * m, bool)
                    known[1::3] = p["known"]
                    grown = np.zeros((9 * m,) + vals.shape[1:])
                    grown[1::3] = vals
                    nxt.append({**p, "m": 3 * m, "vals": grown, "known": known, "previous": e})
                    continue
                other = [k for k in alternatives(a, b, kind) if k not in p["tried"]]
                if other:
                    nxt.append(fresh(a, b, other[0], p["tried"] + (other[0],)))
                elif len(done) + len(nxt) + len(work) + 2 > max_pieces or b - a < 2 * min_width:
                    done.append((a, b, kind, None))  # the exact solve, at each call
                else:
                    mid = 0.5 * (a + b)
                    if kind != "plain":  # a singular end: its child at the end keeps 1/16
                        mid = a + (b - a) / 16 if a == lo else b - (b - a) / 16
                    elif chase < 0.5:  # the error at an end: a layer there, cut close to it
                        worst = float(u_checked[np.argmax(errors)])
                        if abs(worst) > CHASE_EDGE and chase * (b - a) >= min_width:
                            mid = a + chase * (b - a) if worst < 0 else b - chase * (b - a)
                    points = solved(p) if kind == "plain" else None
                    for lo_, hi_ in ((a, mid), (mid, b)):
                        k = kind if kind in alternatives(lo_, hi_, kind) else "plain"
                        inherited = inside(points, lo_, hi_) if points is not None and k == "plain" else None
                        nxt.append(fresh(lo_, hi_, k, tuple(dict.fromkeys(("plain", k))), inherited))
            work = nxt
        done.sort(key=lambda p: p[0])
        self._set_pieces([p[0] for p in done] + [done[-1][1]], [p[2] for p in done],
                         [p[3] for p in done])

    def _set_pieces(self, breaks, kinds, coeffs) -> None:
        """The interpolant's pieces and what evaluating them needs."""
        self.breaks, self.kinds, self.coeffs = list(breaks), list(kinds), list(coeffs)
        self.lo, self.hi = self.breaks[0], self.breaks[-1]
        self._inner = self.breaks[1:-1]
        self._ks = [None if c is None else np.arange(len(c)) for c in self.coeffs]
        fitted = [len(c) for c in self.coeffs if c is not None]
        self.degree = max(fitted) - 1 if fitted else 0
        self.n_exact = sum(c is None for c in self.coeffs)  #: pieces solved exactly at each call

    def data(self) -> dict:
        """The interpolant as plain data (lists and arrays), to rebuild it with :meth:`from_data`."""
        return {"breaks": list(self.breaks), "kinds": list(self.kinds),
                "coeffs": [None if c is None else np.array(c) for c in self.coeffs],
                "max_error": self.max_error, "n_solves": self.n_solves}

    @classmethod
    def from_data(cls, data: dict) -> "_Piecewise":
        self = cls.__new__(cls)
        self._set_pieces(data["breaks"], data["kinds"],
                         [None if c is None else np.array(c) for c in data["coeffs"]])
        self.max_error, self.n_solves = data["max_error"], data["n_solves"]
        return self

    def piece(self, x: float) -> int:
        return bisect.bisect_right(self._inner, x)

    def basis(self, i: int, u: float) -> np.ndarray:
        """``T_k(u)`` of piece ``i`` (``u`` clipped to [-1, 1])."""
        u = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
        return np.cos(self._ks[i] * math.acos(u))

    def plain_u(self, i: int, x: float) -> float:
        a, b = self.breaks[i], self.breaks[i + 1]
        return (2.0 * x - a - b) / (b - a)


def _normwise_error(d_A: int, floor: float = 0.0, sizes=None):
    """Per point: the larger of both players' ``||approx - exact||_inf / ||exact||_inf``, the
    denominator at least ``floor`` times the player's size: ``sizes[i]`` if given (one for
    the whole map), else its largest gain among the points measured (one piece's)."""
    def err(approx, exact, kind="plain"):
        out = np.zeros(len(exact))
        for i, sl in enumerate((slice(0, d_A), slice(d_A, None))):
            scale = np.abs(exact[:, sl]).max(axis=1)
            if floor:
                size = sizes[i] if sizes is not None and sizes[i] > 0 else scale.max()
                scale = np.maximum(scale, floor * size)
            diff = np.abs(approx[:, sl] - exact[:, sl]).max(axis=1)
            out = np.maximum(out, np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0), diff))
        return out
    return err


# -------------------------------------------------------------------------- fast paths
#: The verified gain maps built in this process, as plain data, keyed by the game's data.
#: Building one takes a fraction of a second to seconds; every run of a sweep with the same
#: driver plays the same game, and both players of a run play it too. The dict lives on the
#: ``sys`` module so that the two player FMUs, which ship (and import) their own private
#: copies of this module, share it; the key includes a digest of the solver's files, so copies built
#: from other versions of the solver never share. Least recently used entries go first.
_GAIN_MAPS: "collections.OrderedDict[bytes, dict]" = sys.__dict__.setdefault(
    "_takeover_gain_maps", collections.OrderedDict())
_GAIN_MAPS_MAX = 128


def cache_get(cache: "collections.OrderedDict", key):
    """A process-wide cache's entry for ``key`` (None if absent), made the most recently used."""
    value = cache.get(key)
    if value is not None:
        cache.move_to_end(key)
    return value


def cache_put(cache: "collections.OrderedDict", key, value, size: int = _GAIN_MAPS_MAX) -> None:
    """Store ``value`` under ``key`` in a process-wide cache, the least recently used entries
    leaving beyond ``size``."""
    cache[key] = value
    while len(cache) > size:
        cache.popitem(last=False)


def source_digest(*names: str) -> bytes:
    """A digest of the source of these modules of this package (``"riccati"`` ...; a name with a
    suffix is that file, e.g. ``"riccati_kernel.c"``): part of a process cache's key, so that
    what another version of that code made is never reused."""
    here = Path(__file__).parent
    return hashlib.sha256(b"".join((here / (name if "." in name else f"{name}.py")).read_bytes()
                                   for name in names)).digest()


#: the solver's own code: a map built by another version of it is never reused
_SOLVER_DIGEST = source_digest("dop853", "riccati", "game", "gainmap", "chebyshev", "kernel", "riccati_kernel.c")


def _gain_map_key(game: "Game", mode: str, tol: float, rtol: float) -> bytes:
    h = hashlib.sha256(_SOLVER_DIGEST)
    h.update(f"{mode}|{tol!r}|{rtol!r}|{game.T!r}".encode())
    for M in (game.A, game.B_A, game.B_D, game.R_A, game.R_D, game.Q_A_max, game.Q_D_max,
              game.S_A_max, game.S_D_max):
        a = np.ascontiguousarray(M, dtype=float)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


#: The first and the last level (``m0``, ``m_max`` of :class:`_Piecewise`) of each kind of map: the
#: finite-horizon gains (frozen or scheduled) mostly need 27 nodes a piece, so they start there
#: (a level saved: a quarter fewer solves over random games); the infinite horizon's end pieces
#: resolve at lower levels in their own variable, so its pieces start at 9.
_LEVELS = {"finite": {"m0": 27, "m_max": 81}, "infinite": {"m0": 9, "m_max": 81}}


#: Where the player with authority alone cannot stabilise the infinite-horizon game (its
#: weights leave a marginal mode of the vehicle, e.g. the lateral position, undetectable), the
#: other player's normalised gain grows like ``w^-1/2`` (one marginal mode) or ``w^-3/4`` (a
#: chain of two, heading and position) as its authority ``w`` goes to 0: its gain ``K = w g``
#: behaves like ``w^p`` times a series in ``w^p`` (p = 1/2 or 1/4), not a polynomial in alpha.
#: An end piece of width ``W`` may then interpolate ``q = K / w^p`` of the fading player and
#: ``g`` of the other in ``v = (w / W)^p`` (kinds "end<e>:<1/p>", e the end alpha = 0 or 1).
_END_WIDTH = 0.25
_END_FLOOR = 1e-3  #: the fading player's error is measured against 1e-3 of its largest gain


def _end_alternatives(a: float, b: float, kind: str):
    out = []
    if b - a <= _END_WIDTH:
        for end, touches in (("0", a == 0.0), ("1", b == 1.0)):
            if touches:
                out += [f"end{end}:2", f"end{end}:4"]
    return out


def _end_kind(kind: str):
    """``(end, p)`` of an end piece's kind."""
    return int(kind[3]), 1.0 / int(kind[5])


class GainMap:
    """``alpha -> (K_A, K_D)`` for any alpha in [0, 1], exact to ``tol`` (relative).

    Built once: the normalised gains ``g_i(alpha)`` (module docstring) are computed by the
    exact solver in vectorised batches at Chebyshev points and interpolated piecewise; the
    interpolant's error against the exact solve is measured on fresh points and refined
    until below ``tol`` (relative, per player: ``||K - K_exact||_inf / ||K_exact||_inf``).
    ``K_A = (1 - alpha) g_A(alpha)``, ``K_D = alpha g_D(alpha)``: exactly zero for the player
    without authority. ``mode``: ``"finite"`` (frozen weights over the horizon ``game.T``)
    or ``"infinite"`` (coupled AREs). An infinite-horizon end where one player alone cannot
    stabilise is interpolated in its own variable (``_end_alternatives``); there the gain at
    the end itself is the limit of the stabilising ones. A piece that no interpolant resolves
    is solved exactly at each call (:attr:`n_exact` such pieces; none for the games tried).
    """

    def __init__(self, game: Game, mode: str = "finite", tol: float = MAP_TOL, rtol: float = BUILD_RTOL):
        if mode not in ("finite", "infinite"):
            raise ValueError(f"mode must be 'finite' or 'infinite', got {mode!r}")
        self.game, self.mode, self.tol, self.rtol = game, mode, tol, rtol
        self._shape_A = (game.n,) if game.single_input else (game.B_A.shape[1], game.n)
        self._shape_D = (game.n,) if game.single_input else (game.B_D.shape[1], game.n)
        d_A = int(np.prod(self._shape_A))
        self._d_A = d_A
        self._known = Continuation()
        self._exact_cache: "collections.OrderedDict[float, tuple]" = collections.OrderedDict()

        key = self.key = _gain_map_key(game, mode, tol, rtol)  #: the cache key: the game and the map's settings
        cached = cache_get(_GAIN_MAPS, key)
        if cached is None:
            plain_err, end_err = _normwise_error(d_A), _normwise_error(d_A, _END_FLOOR)

            def err(approx, exact, kind):  # an end piece's fading gain -> 0: the floored measure
                return (plain_err if kind == "plain" else end_err)(approx, exact, kind)

            self._interp = _Piecewise(self._solve_requests, 0.0, 1.0, err, tol, **_LEVELS[mode], alternatives=_end_alternatives if mode == "infinite" else None)
            cache_put(_GAIN_MAPS, key, self._interp.data())
        else:
            self._interp = _Piecewise.from_data(cached)
        self.from_cache = cached is not None  #: built by an earlier instance in this process
        it = self._interp
        self.max_error = it.max_error  #: largest measured relative error at build
        self.n_solves = it.n_solves  #: exact solves used to build and check
        self.pieces = len(it.coeffs)
        self.degree = it.degree
        self.n_exact = it.n_exact
        # per-player coefficient blocks, so a player evaluates only its own gain
        self._coef_A = [None if c is None else c[:, :d_A] for c in it.coeffs]
        self._coef_D = [None if c is None else c[:, d_A:] for c in it.coeffs]

    @property
    def exact_at_ends(self) -> tuple[bool, bool]:
        """Whether the pieces at alpha = 0 and at alpha = 1 are solved exactly at each call
        (no interpolant resolved them)."""
        coeffs = self._interp.coeffs
        return coeffs[0] is None, coeffs[-1] is None

    # building -------------------------------------------------------------------
    def _solve_requests(self, requests):
        """Exact values for the pieces' points: one batch for all plain pieces of a round."""
        game = self.game
        w_A, w_D, conv = [], [], []
        for kind, a, b, u in requests:
            if kind == "plain":
                alpha = a + (b - a) * 0.5 * (u + 1.0)
                w_A.append(1.0 - alpha)
                w_D.append(alpha)
            else:  # v = (u + 1) / 2, the fading player's authority w = width * v^(1/p)
                end, p = _end_kind(kind)
                w = (b - a) * (0.5 * (u + 1.0)) ** (1.0 / p)
                w_A.append(w if end == 1 else 1.0 - w)
                w_D.append(w if end == 0 else 1.0 - w)
        w_A, w_D = np.concatenate(w_A), np.concatenate(w_D)
        if self.mode == "finite":
            gA, gD = game.normalised_finite(w_D, w_A=w_A, rtol=self.rtol)
        else:
            gA, gD = self._infinite_or_nan(w_A, w_D, [len(r[3]) for r in requests])
        out, k = [], 0
        for kind, a, b, u in requests:
            sl = slice(k, k + len(u))
            qA, qD = gA[sl], gD[sl]
            if kind != "plain":  # q = K / w^p = w^(1 - p) g of the fading player
                end, p = _end_kind(kind)
                if end == 1:
                    qA = qA * (w_A[sl] ** (1.0 - p))[:, None]
                else:
                    qD = qD * (w_D[sl] ** (1.0 - p))[:, None]
            out.append(np.hstack((qA, qD)))
            k += len(u)
        return out

    def _infinite_or_nan(self, w_A, w_D, sizes):
        """The infinite-horizon solves of a round; if one fails (a point whose authority is so
        small, e.g. 1e-25 at a refined end piece's first node, that Newton's method cannot meet
        its tolerance), each request's points are solved alone and a request that still fails
        gets NaN values: its piece then counts as unresolved and is split or given another
        variable, instead of the whole map failing."""
        game = self.game
        try:
            return game.normalised_infinite(w_D, self._known, w_A=w_A)
        except GameSolverError:
            pass
        parts_A, parts_D, k = [], [], 0
        for size in sizes:
            sl = slice(k, k + size)
            k += size
            try:
                gA, gD = game.normalised_infinite(w_D[sl], self._known, w_A=w_A[sl])
            except GameSolverError:
                d_A, d_D = self._d_A, game.G_D.shape[0] * game.n
                gA, gD = np.full((size, d_A), np.nan), np.full((size, d_D), np.nan)
            parts_A.append(gA)
            parts_D.append(gD)
        return np.vstack(parts_A), np.vstack(parts_D)

    # evaluating -----------------------------------------------------------------
    def _locate(self, alpha: float):
        """``(piece, T_k(u), factor_A, factor_D)``: ``K_i = factor_i * (T @ coef_i)``."""
        it = self._interp
        i = it.piece(alpha) if it._inner else 0
        kind = it.kinds[i]
        if it.coeffs[i] is None:
            return i, None, 1.0, 1.0
        a, b = it.breaks[i], it.breaks[i + 1]
        if kind == "plain":
            return i, it.basis(i, (2.0 * alpha - a - b) / (b - a)), 1.0 - alpha, alpha
        end, p = _end_kind(kind)
        w = max((1.0 - alpha) if end == 1 else alpha, 0.0)
        T = it.basis(i, 2.0 * (w / (b - a)) ** p - 1.0)
        return (i, T, w ** p, alpha) if end == 1 else (i, T, 1.0 - alpha, w ** p)

    def _exact(self, alpha: float):
        K = cache_get(self._exact_cache, alpha)
        if K is None:
            K = tuple(np.asarray(k, float).reshape(s) for k, s in
                      zip(self.game.gains(alpha, self.mode), (self._shape_A, self._shape_D)))
            cache_put(self._exact_cache, alpha, K, 256)
        return K

    def __call__(self, alpha: float):
        """``(K_A, K_D)`` at ``alpha`` (each shape (n,) for single-input players)."""
        alpha = float(alpha)
        i, T, f_A, f_D = self._locate(alpha)
        if T is None:
            return self._exact(alpha)
        K_A = (f_A * (T @ self._coef_A[i])).reshape(self._shape_A)
        K_D = (f_D * (T @ self._coef_D[i])).reshape(self._shape_D)
        return K_A, K_D

    def gain_A(self, alpha: float) -> np.ndarray:
        i, T, f_A, _ = self._locate(alpha)
        if T is None:
            return self._exact(alpha)[0]
        return (f_A * (T @ self._coef_A[i])).reshape(self._shape_A)

    def gain_D(self, alpha: float) -> np.ndarray:
        i, T, _, f_D = self._locate(alpha)
        if T is None:
            return self._exact(alpha)[1]
        return (f_D * (T @ self._coef_D[i])).reshape(self._shape_D)


def _covered(t_lo: float, t_hi: float, span: Optional[tuple]) -> Optional[tuple]:
    """The part of ``[t_lo, t_hi]`` that a run over ``span = (start, stop)`` can ask for (padded
    by 1e-9 s per second of time against the rounding of a host's clock), None if none."""
    if span is None:
        return (t_lo, t_hi)
    start, stop = span
    lo = max(t_lo, float(start) - 1e-9 * max(1.0, abs(float(start))))
    hi = t_hi if stop is None else min(t_hi, float(stop) + 1e-9 * max(1.0, abs(float(stop))))
    return (lo, hi) if hi - lo > 1e-9 * max(1.0, abs(lo), abs(hi)) else None


class ScheduleGainMap:
    """``t -> (K_A, K_D)`` for a horizon whose weights follow a known schedule ``alpha(s)``.

    ``schedule`` is smooth between ``breakpoints`` and constant before the first and after
    the last of them (true of every schedulable transition: 0 before ``t_S``, 1 from
    ``t_E``). The gain at ``t`` is then constant for ``t <= b_first - T`` and for
    ``t >= b_last``, and smooth between the points ``b`` and ``b - T``; it is interpolated
    there piecewise (Chebyshev in t), verified against the exact scheduled solve to ``tol``
    relative to ``max(||K(t)||, floor * ||K_full||)`` per player, ``K_full`` its gain with full
    authority (alone with its full weights, :func:`fmus.common.riccati.full_authority`; the
    floor, 1e-2, keeps the measure meaningful where a gain rises from exactly zero when the
    transition enters the horizon, and matches the tolerance the build's solves are integrated
    to). The constant ends are solved with the pieces' first batch, to the build's tolerance.

    ``span``: ``(start, stop)`` of the run that will ask for the gains (``stop`` None: open),
    or None (any time). The interpolant then covers ``[t_lo, t_hi]`` only where the run can
    ask (:attr:`covered`): a horizon ``T`` longer than ``t_S`` starts the map before the run,
    and a run may stop before ``t_E``. A time outside the covered range and inside
    ``(t_lo, t_hi)`` (a host that goes back before its start) is solved exactly at each call.
    """

    def __init__(self, game: Game, schedule: Callable, breakpoints: Sequence[float],
                 tol: float = MAP_TOL, floor: float = 1e-2, frozen: Optional["GainMap"] = None,
                 rtol: float = SCHEDULE_RTOL, schedule_id: Optional[str] = None,
                 span: Optional[tuple] = None):
        if not breakpoints:
            raise ValueError("a scheduled horizon needs the schedule's breakpoints (e.g. t_S, t_E)")
        self.game, self.tol = game, tol
        self._rtol, self._floor = rtol, floor
        self.alpha = vectorised_schedule(schedule)
        bps = sorted(set(float(b) for b in breakpoints))
        self.breakpoints = bps
        self._after = float(self.alpha(np.array([bps[-1]]))[0])  # constant from the last breakpoint on
        T = game.T
        knots = sorted(set([b - T for b in bps] + bps))
        self.t_lo, self.t_hi = knots[0], knots[-1]
        covered = _covered(self.t_lo, self.t_hi, span)
        d_A = game.G_A.shape[0] * game.n
        self._d_A = d_A
        # ``schedule_id``: a text that names the schedule (e.g. its transition's parameters); with it
        # the verified map is cached per process like GainMap's (both players of a run, and every
        # run of that driver, play the same game), else (any callable) it is built every time
        self.key = None if schedule_id is None or frozen is not None else _gain_map_key(
            game, f"scheduled|{schedule_id}|{bps!r}|{floor!r}|{covered!r}", tol, rtol)
        cached = None if self.key is None else cache_get(_GAIN_MAPS, self.key)
        self.from_cache = cached is not None  #: built by an earlier instance in this process
        if cached is not None:
            self.K_before, self.K_after = np.array(cached["K_before"]), np.array(cached["K_after"])
            self._full = cached["full"]
            self._interp = None if cached["interp"] is None else _Piecewise.from_data(cached["interp"])
            self._set_counts()
            return

        # each player's size with full authority and the equations' rates, as plain numbers kept in
        # the cache too: a map built and one from the cache have the same attributes (an FMU state
        # holds the map, and one holding a function where the other holds None could not be read)
        full = full_authority(game.A, game.B_A, game.B_D, game.Q_A_max, game.Q_D_max, game.R_A,
                              game.R_D, T, game.S_A_max, game.S_D_max)
        self._full = tuple(full)

        # the constant ends: every member of the horizon sees one constant alpha; without a frozen
        # map they are solved as two more members of the first round's batch
        a_before = float(self.alpha(np.array([bps[0] - 1.0]))[0])
        if frozen is not None:
            self.K_before, self.K_after = np.hstack(frozen(a_before)), np.hstack(frozen(self._after))
        ends = [] if frozen is not None else [np.array([bps[0] - 1.0 - T, bps[-1]])]

        def solve_requests(requests):
            """All pieces of a round in one batch (and the ends, in the first)."""
            ts = [a + (b - a) * 0.5 * (u + 1.0) for _, a, b, u in requests]
            values = self._exact(np.concatenate(ends + ts))
            if ends:
                (self.K_before, self.K_after), values = values[:2], values[2:]
                ends.clear()
            return np.split(values, np.cumsum([len(t) for t in ts])[:-1])

        # the knots that bound smooth stretches of K(t) inside the covered range; each player's size
        # over the whole map (the floor's reference): its gain with full authority
        self._interp = None
        if covered is None:  # the run asks for the constant ends alone
            if ends:
                solve_requests([])
        else:
            lo, hi = covered
            # (a knot within the covered range's padding of its end would cut a sliver of a piece)
            inner = [k for k in knots[1:-1] if lo + 4e-9 * max(1.0, abs(k)) < k < hi - 4e-9 * max(1.0, abs(k))]
            sizes = list(full.gains)
            levels = _LEVELS["finite"]
            self._interp = _Piecewise(solve_requests, lo, hi, _normwise_error(d_A, floor, sizes), tol,
                                      min_width=1e-6 * (self.t_hi - self.t_lo), breaks=inner, **levels,
                                      last_checks=levels["m_max"] // 6, chase=CHASE)  # as many as the level below
        if self.key is not None:
            cache_put(_GAIN_MAPS, self.key, {"interp": None if self._interp is None else self._interp.data(),
                                             "full": self._full, "K_before": np.array(self.K_before),
                                             "K_after": np.array(self.K_after)})
        self._set_counts()

    def _exact(self, ts) -> np.ndarray:
        """The exact scheduled solve ``ts -> gains`` the map is built and checked on."""
        game, T, bps = self.game, self.game.T, self.breakpoints
        P_A, P_D = solve_scheduled_batch(game.A, game.B_A, game.B_D, game.Q_A_max, game.Q_D_max, game.R_A,
                                         game.R_D, ts, T, self.alpha, bps, game.S_A_max, game.S_D_max,
                                         rtol=self._rtol, floor=self._floor / 10,  # a tenth: the solves stay
                                         full=FullAuthority(*self._full), after=self._after)  # well inside the measure
        return np.hstack(((game.G_A @ P_A).reshape(len(ts), -1), (game.G_D @ P_D).reshape(len(ts), -1)))

    @property
    def covered(self) -> Optional[tuple]:
        """``(lo, hi)``: the times the interpolant covers (all of ``[t_lo, t_hi]`` without a
        ``span``), or None (the run asks for the constant ends alone)."""
        return None if self._interp is None else (self._interp.lo, self._interp.hi)

    def _set_counts(self) -> None:
        it = self._interp
        self.max_error, self.n_solves = (0.0, 2) if it is None else (it.max_error, it.n_solves)
        self.pieces = [] if it is None else it.coeffs
        self.n_exact = 0 if it is None else it.n_exact

    def __call__(self, t: float):
        """``(K_A, K_D)`` at time ``t`` [s] (the horizon ``[t, t + T]``)."""
        t = float(t)
        if t <= self.t_lo:
            K = self.K_before
        elif t >= self.t_hi:
            K = self.K_after
        else:
            it = self._interp
            i = None if it is None or not it.lo <= t <= it.hi else it.piece(t)
            if i is None or it.coeffs[i] is None:  # outside the run's times, or an exact piece
                K = self._exact(np.array([t]))[0]
            else:
                K = it.basis(i, it.plain_u(i, t)) @ it.coeffs[i]
        d = self._d_A
        if self.game.single_input:
            return K[:d], K[d:]
        return (K[:d].reshape(self.game.B_A.shape[1], -1), K[d:].reshape(self.game.B_D.shape[1], -1))
