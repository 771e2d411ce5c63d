"""Driver-weight fitting (the paper's regression, docs/model.md section 8).

From a recorded run (states, references, the driver's torque: the CSV ``takeover run``
writes) estimate the driver's diagonal, positive semi-definite ``Q_D_max`` with ``R_D``
fixed (1 by default, as in the paper).

Data model
----------
The driver plays the feedback Nash strategy of the game, ``T_D_k = -K_D(alpha_k; Q_D) x~_k``
with ``x~ = x - x_ref`` and ``K_D`` from the game solver (:class:`fmus.common.game.Game`, the
one place for the math). The identifiable part of a run is where the driver is in **full
control** (``alpha = 1``: the ADAS's weights are scaled to 0, its gain is exactly 0 and the
game degenerates to the driver's single-player finite-horizon LQ problem), so the fit uses
the samples with ``alpha = 1`` (the longest such stretch of each run). The best data are a
run with the driver in control throughout (``--set t_S=0 --set t_E=0.01 --strategy step``).

Two estimators, both through the solver's finite-horizon gain:

* ``equation-error`` (the paper's regression): (1) least squares gain ``K^`` from
  ``(x~_k, T_D_k)``; (2) the diagonal ``Q_D >= 0`` whose gain matches ``K^`` in the metric of
  the data (``|| X (K(Q) - K^) ||``, i.e. the torque residual), by bounded nonlinear least
  squares (:func:`scipy.optimize.least_squares`, ``Q >= 0`` as bounds). Exact on clean data;
  with noise on the *states* it is biased (errors in variables: the closed-loop states are
  nearly collinear, condition number ~1e4, and 1 % noise makes ``K^`` useless).
* ``output-error`` (default): simulate the closed loop ``x_{k+1} = Ad x_k + Bd (T_D_k + T_A_k)``,
  ``T_D_k = -K(Q) (x_k - x_ref_k)`` (exact ZOH of the vehicle, the measured references and
  ADAS torque as inputs) and fit ``Q`` and the segment's initial state so the simulated
  states and torque match the measured ones, each signal scaled by its RMS. Consistent
  under white measurement noise on states and torque; started from the equation-error
  estimate (and from a generic guess if that fit does not converge).

Ordering and delay: the torque of a run recorded in the paper's ordering answers the state
of the same tick; in a Jacobi-ordered master (libcosim, ``--ordering jacobi``) it answers the
state of the tick before, and a person at the wheel answers later still. The fit finds that
lag from the data (:func:`torque_lag`: the least-squares residual of ``T_D_k`` on
``x~_(k-lag)`` is smallest at the true lag) and fits ``T_D_k = -K_D x~_(k-lag)``; without it,
a Jacobi recording gives wrong weights (``Q_psi`` 0 for a true 20).

Identifiability: the torque is most sensitive to the weights on ``y`` and the steering
states; the weights on heading and side-slip move the gain little (a 5 % change of them
changes the torque by about 1e-4 of its RMS), so they are the first to suffer from noise
and short records. See docs/study.md for the recovery figures.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Optional, Sequence

import attrs
import numpy as np
from scipy.optimize import least_squares

from fmus.common.game import Game
from fmus.common.riccati import solve_finite_batch
from fmus.common.vehicle_data import VehicleParams
from fmus.common.sampled import zoh_matrices

from .drivers import STATES, Driver, write_panel

Q_A_DEFAULT = (0.0, 0.0, 0.0, 5.0, 0.0, 0.0)
#: generic starting point of the nonlinear fits (state order)
Q_START = (1.0, 1.0, 10.0, 5.0, 0.1, 0.01)


class FitError(ValueError):
    """The data cannot be fitted (missing columns, no full-control samples, ...): one line."""


@attrs.define
class RunData:
    """The signals of a recorded run needed for the fit (arrays over ticks)."""

    time: np.ndarray
    x: np.ndarray  #: (N, 6) states, order STATES
    x_ref: np.ndarray  #: (N, 6) reference states [0, psi_dot_ref, psi_ref, y_ref, 0, 0]
    T_D: np.ndarray
    alpha: np.ndarray
    T_A: np.ndarray
    source: str = ""

    @property
    def h(self) -> float:
        return float(np.median(np.diff(self.time)))

    def segment(self, tol: float = 1e-12) -> slice:
        """The longest stretch of consecutive samples with the driver in full control."""
        full = self.alpha >= 1.0 - tol
        best, start = (0, 0), None
        for k, f in enumerate(np.append(full, False)):
            if f and start is None:
                start = k
            elif not f and start is not None:
                if k - start > best[1] - best[0]:
                    best = (start, k)
                start = None
        return slice(*best)

    def with_noise(self, rel: float, rng: np.random.Generator) -> "RunData":
        """A copy with Gaussian noise of ``rel`` times each signal's RMS on the six states and
        the driver's torque (the references are the track's, exact)."""
        def noisy(a):
            rms = np.sqrt(np.mean(np.square(a), axis=0))
            return a + rng.normal(size=a.shape) * rel * rms
        return attrs.evolve(self, x=noisy(self.x), T_D=noisy(self.T_D))


def _column(signals, name):
    if name in signals:
        return np.asarray(signals[name], float)
    hits = [k for k in signals if k.split(".")[-1] == name]
    if len(hits) != 1:
        raise KeyError(name)
    return np.asarray(signals[hits[0]], float)


def run_data(signals, source: str = "") -> RunData:
    """:class:`RunData` from a record (``Recorder.as_dict()`` or a CSV read back)."""
    try:
        t = _column(signals, "time")
        x = np.column_stack([_column(signals, s) for s in STATES])
        x_ref = np.zeros_like(x)
        x_ref[:, 1] = _column(signals, "psi_dot_ref")
        x_ref[:, 2] = _column(signals, "psi_ref")
        x_ref[:, 3] = _column(signals, "y_ref")
        T_D = _column(signals, "T_D")
        alpha = _column(signals, "alpha")
        try:
            T_A = _column(signals, "T_A")
        except KeyError:
            T_A = np.zeros_like(T_D)
    except KeyError as e:
        raise FitError(f"{source or 'the record'}: no (unique) column {e.args[0]!r}; a run CSV as "
                       "'takeover run' writes it is needed (time, the six Vehicle states, Track "
                       "references, Arbiter.alpha, DriverPlayer.T_D)") from None
    return RunData(t, x, x_ref, T_D, alpha, T_A, source)


def read_run(path) -> RunData:
    """:class:`RunData` from a run CSV (the format of :func:`takeover.engine.recorder.write_csv`)."""
    from ..engine.recorder import read_csv
    path = Path(path)
    try:
        signals = read_csv(path)
    except OSError as e:
        raise FitError(f"{path}: cannot read ({e.strerror or e})") from None
    except ValueError as e:
        raise FitError(f"{path}: not a run CSV ({e})") from None
    return run_data(signals, str(path))


@attrs.define
class GameData:
    """What the fit assumes known: the vehicle, the ADAS's weights, R_D, the horizon."""

    vehicle: VehicleParams = attrs.field(factory=VehicleParams)
    Q_A_max: tuple = Q_A_DEFAULT
    R_A: float = 1.0
    R_D: float = 1.0
    T_horizon: float = 1.5

    def gain(self, Q_D, alpha: float = 1.0, rtol: float = 1e-12) -> np.ndarray:
        """The driver's gain ``K_D(alpha; diag(Q_D))`` from the game solver (finite horizon)."""
        A, B = self.vehicle.matrices()
        game = Game(A, B, B, np.diag(np.asarray(self.Q_A_max, float)), np.diag(np.asarray(Q_D, float)),
                    self.R_A, self.R_D, self.T_horizon)
        return np.asarray(game.gains_from_P(*game.solve_finite(alpha, rtol=rtol))[1], float)


@attrs.define
class FitResult:
    Q: np.ndarray  #: fitted diagonal of Q_D_max (state order STATES)
    R: float
    K: np.ndarray  #: the fitted driver's gain (alpha = 1)
    K_ls: np.ndarray  #: the least-squares gain of the data (equation error, step 1)
    method: str
    cost: float  #: final objective (half sum of squared scaled residuals)
    rms_torque_residual: float  #: RMS of T_D - model torque over the fitted samples, N m
    n_samples: int
    nfev: int
    lag: int = 0  #: ticks by which the torque answers the tracking error (0: the paper's ordering)

    def driver(self, name: str, note: str = "") -> Driver:
        return Driver(name, tuple(float(q) for q in self.Q), float(self.R), note)


def _segments(data: Sequence[RunData], min_samples: int):
    out = []
    for d in data:
        seg = d.segment()
        if seg.stop - seg.start < min_samples:
            raise FitError(f"{d.source or 'the record'}: only {seg.stop - seg.start} samples with the "
                           f"driver in full control (alpha = 1); at least {min_samples} are needed "
                           "(record a run with the driver in control, e.g. --strategy step --set t_S=0 "
                           "--set t_E=0.01)")
        out.append((d, seg))
    return out


#: the longest torque lag searched for [ticks]: 0.5 s at 10 ms
MAX_LAG = 50


def torque_lag(runs, max_lag: int = MAX_LAG) -> int:
    """The delay, in ticks, with which the recorded torque answers the tracking error: 0 for
    the paper's ordering (Gauss-Seidel: ``T_D_k`` from ``x~_k``), 1 for a Jacobi-ordered
    master (libcosim, or ours with ``--ordering jacobi``: ``T_D_k`` from ``x~_(k-1)``), more
    for a person at the wheel. The lag whose least-squares linear fit of ``T_D_k`` on
    ``x~_(k-lag)`` leaves the smallest residual over all runs."""
    best = (math.inf, 0)
    n_min = min(s.stop - s.start for _, s in runs)
    for lag in range(0, min(max_lag, n_min // 4) + 1):
        E = np.vstack([(d.x - d.x_ref)[s][: s.stop - s.start - lag] for d, s in runs])
        T = np.concatenate([d.T_D[s][lag:] for d, s in runs])
        r = T + E @ np.linalg.lstsq(-E, T, rcond=None)[0]
        rms = float(np.sqrt(np.mean(r * r)))
        if rms < best[0] * (1 - 1e-9):
            best = (rms, lag)
    return best[1]


def _param_bounds():
    return np.zeros(6), np.full(6, np.inf)


def fit_driver(data: RunData | Sequence[RunData], game: Optional[GameData] = None, *,
               method: str = "output-error", min_samples: int = 50, lag: Optional[int] = None) -> FitResult:
    """Fit the driver's diagonal ``Q_D_max`` (``R_D`` fixed, ``game.R_D``) to recorded runs.

    ``lag``: the ticks by which the torque answers the tracking error (:func:`torque_lag`,
    found from the data when None); the model is then ``T_D_k = -K_D x~_(k-lag)``."""
    if method not in ("output-error", "equation-error"):
        raise FitError(f"unknown method {method!r}: output-error or equation-error")
    game = GameData() if game is None else game
    runs = _segments([data] if isinstance(data, RunData) else list(data), min_samples)
    lag = torque_lag(runs) if lag is None else int(lag)
    # step 1: the least-squares gain from (x~_(k-lag), T_D_k)
    E = np.vstack([(d.x - d.x_ref)[s][: s.stop - s.start - lag] for d, s in runs])
    T = np.concatenate([d.T_D[s][lag:] for d, s in runs])
    K_ls = np.linalg.lstsq(-E, T, rcond=None)[0]

    def gains(qs, rtol=1e-11):
        """Driver gains (alpha = 1: the ADAS's weights are scaled to 0) for a batch of
        diagonals, one vectorised solve of the game (fmus.common.game.solve_finite_batch)."""
        A, B = game.vehicle.matrices()
        qs = np.asarray(qs, float)
        _, P_D = solve_finite_batch(A, B, B, np.zeros(6), qs[:, :, None] * np.eye(6), game.R_A, game.R_D,
                                    game.T_horizon, rtol=rtol)
        return (B @ P_D) / game.R_D  # K_D = R_D^-1 B' P_D, rows per member

    def q_steps(q):
        return 1e-6 * np.maximum(np.abs(q), 1e-2)

    def batch_q(q):
        """Gains at q and at q + h_i e_i (for forward differences)."""
        h = q_steps(q)
        return gains(np.vstack([q, q + np.diag(h)])), h

    # step 2 (equation error): Q whose gain matches K_ls in the data's metric
    L = np.linalg.cholesky(E.T @ E + 1e-300 * np.eye(6)).T / math.sqrt(len(T))
    lo, hi = _param_bounds()
    opts = dict(x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    memo: dict = {}

    def eq_fun(q):
        Ks, h = batch_q(q)
        memo["eq"] = (q.copy(), Ks, h)
        return L @ (Ks[0] - K_ls)

    def eq_jac(q):
        q0, Ks, h = memo["eq"]
        if not np.array_equal(q0, q):
            Ks, h = batch_q(q)
        return L @ ((Ks[1:] - Ks[0]) / h[:, None]).T

    sol_eq = least_squares(eq_fun, Q_START, jac=eq_jac, bounds=(lo, hi), **opts)
    nfev = sol_eq.nfev
    q_best, cost = sol_eq.x, sol_eq.cost
    if method == "output-error":
        sims = []
        for d, s in runs:
            Ad, Bd = zoh_matrices(*game.vehicle.matrices(), d.h)
            meas = np.column_stack([d.x[s], d.T_D[s]])
            scale = np.sqrt(np.mean(np.square(meas), axis=0))
            w = 1.0 / np.where(scale > 0, scale, 1.0)
            sims.append((d.x_ref[s], d.T_A[s], Ad, Bd, meas * w, w, d.T_D[s]))
        n_res = sum(len(m[0]) * 7 for m in sims)

        def simulate(Ks, X0, i):
            """Scaled [states, T_D] of the closed loop for gains Ks (M, 6), starts X0 (M, 6)."""
            xr, TA, Ad, Bd, _, w, TD_meas = sims[i]
            n, M = len(xr), len(Ks)
            out = np.empty((n, M, 7))
            x = np.array(X0, float)
            for k in range(n):
                out[k, :, :6] = x
                if k < lag:  # before the lag has passed, the torque answers states before the record
                    TD = np.full(M, TD_meas[k])
                else:
                    TD = -np.einsum("mj,mj->m", Ks, out[k - lag, :, :6] - xr[k - lag])
                out[k, :, 6] = TD
                x = x @ Ad.T + np.outer(TD + TA[k], Bd)
            return out * w

        def split(p):
            return p[:6], [p[6 + 6 * i: 12 + 6 * i] for i in range(len(sims))]

        def oe_fun(p):
            q, x0 = split(p)
            Ks, h = batch_q(q)
            memo["oe"] = (p.copy(), Ks, h)
            res = [(simulate(Ks[:1], x0[i][None], i)[:, 0] - sims[i][4]).ravel() for i in range(len(sims))]
            return np.concatenate(res) / math.sqrt(n_res)

        def oe_jac(p):
            q, x0 = split(p)
            p0, Ks, h = memo["oe"]
            if not np.array_equal(p0, p):
                Ks, h = batch_q(q)
            J = np.zeros((n_res, len(p)))
            row = 0
            for i, (xr, *_rest) in enumerate(sims):
                n = len(xr) * 7
                # q: forward differences; x0: the response is affine in x0, a unit step is exact
                KK = np.vstack([Ks, np.repeat(Ks[:1], 6, axis=0)])
                XX = np.vstack([np.repeat(x0[i][None], 7, axis=0), x0[i] + np.eye(6)])
                Y = simulate(KK, XX, i)  # (len, 13, 7)
                base = Y[:, 0].ravel()
                for j in range(6):
                    J[row:row + n, j] = (Y[:, 1 + j].ravel() - base) / h[j]
                    J[row:row + n, 6 + 6 * i + j] = Y[:, 7 + j].ravel() - base
                row += n
            return J / math.sqrt(n_res)

        x0s = np.concatenate([d.x[s][0] for d, s in runs])
        lo_p = np.concatenate([lo, np.full(x0s.size, -np.inf)])
        hi_p = np.concatenate([hi, np.full(x0s.size, np.inf)])
        best = None
        for q0 in (sol_eq.x, np.array(Q_START)):  # the generic start only if the first fails
            q0 = np.clip(q0, 1e-6, None)
            sol = least_squares(oe_fun, np.concatenate([q0, x0s]), jac=oe_jac, bounds=(lo_p, hi_p), **opts)
            nfev += sol.nfev
            if best is None or sol.cost < best.cost:
                best = sol
            if sol.status > 0:
                break
        q_best, cost = best.x[:6], best.cost
    q_best = np.where(q_best < 1e-9 * max(q_best.max(), 1.0), 0.0, q_best)
    K = game.gain(q_best, 1.0, 1e-12)
    rms = float(np.sqrt(np.mean(np.square(T + E @ K))))
    return FitResult(q_best, float(game.R_D), K, K_ls, method, float(cost), rms, len(T), nfev, lag)


def write_fit(path, result: FitResult, name: str, note: str = "") -> Path:
    """Write (or add/replace the row ``name`` in) a panel-format CSV file."""
    from .drivers import PanelError, load_panel
    path = Path(path)
    rows = []
    if path.exists():
        try:
            rows = [d for n, d in load_panel(path).items() if n != name]
        except PanelError:
            rows = []
    rows.append(result.driver(name, note))
    return write_panel(path, rows)


__all__ = ["FitError", "FitResult", "GameData", "RunData", "fit_driver", "read_run", "run_data",
           "write_fit"]
