"""The steering loop as a co-simulation samples it (no FMI here).

The players compute their torques at the communication points and the vehicle holds them over
the step (zero-order hold, :mod:`fmus.vehicle.model`), so the loop a run simulates is the
discrete one

    x_{k+1} = (Ad(h) - Bd(h) K) x_k,   [[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] h),

with ``B K = B_A K_A + B_D K_D``, both players' gains together. The game's gains are those of the
continuous loop ``A - B K``. A gain whose closed loop is fast against ``1 / h`` (a strong player:
a small ``R``) can make the sampled loop unstable although the continuous one is stable: the
players' torques then grow from step to step (the driver's up to its saturation), and the run
is no longer the game's. :func:`check_loop` finds that, and the longest step that samples the loop stably.
"""
from __future__ import annotations

import math
from typing import Iterable, NamedTuple

import numpy as np
from scipy.linalg import expm

__all__ = ["zoh_matrices", "loop_radius", "check_loop", "SampledLoop", "EXTRA_RATE"]

#: the sampled loop counts as unstable where it grows faster than 0 and than the continuous
#: loop (a finite-horizon game's loop may grow slowly by itself, and the heading and position
#: integrators that no weight sees keep an eigenvalue of 1 in both) by more than this rate
#: [1/s]: e^1 over a 10 s run; the loops sampling destabilises grow at tens of 1/s
EXTRA_RATE = 0.1
#: the most halvings of the search for the longest stable step (it stops at 0.1 % of the step
#: found: 10 halvings where that step is about h, 17 where it is h / 100)
BISECTIONS = 60


def zoh_matrices(A, B, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of ``xdot = A x + B u`` over a step ``h``: ``(Ad, Bd)``, with
    ``Bd`` shaped like ``B`` ((n,) for one input, (n, m) for m)."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n = A.shape[0]
    Bm = B.reshape(n, -1)
    aug = np.zeros((n + Bm.shape[1], n + Bm.shape[1]))
    aug[:n, :n] = A
    aug[:n, n:] = Bm
    phi = expm(aug * h)
    return phi[:n, :n].copy(), phi[:n, n:].reshape(B.shape).copy()


def loop_radius(A, B, K, h: float, hold=None) -> tuple[float, float, float]:
    """``(radius, growth, rate)`` of the loop ``u = -K x`` (``B`` (n, m), ``K`` (m, n)): the
    spectral radius of the loop sampled every ``h``, the continuous loop's growth over one step
    ``exp(h max Re lambda)`` and its fastest mode ``max |lambda|`` [1/s]. ``hold``: the
    ``zoh_matrices(A, B, h)`` of the step if known (one for every gain at that step)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    K = np.asarray(K, dtype=float).reshape(B.shape[1], n)
    Ad, Bd = zoh_matrices(A, B, h) if hold is None else hold
    lam = np.linalg.eigvals(A - B @ K)
    radius = float(np.abs(np.linalg.eigvals(Ad - Bd @ K)).max())
    return radius, math.exp(min(h * float(lam.real.max()), 700.0)), float(np.abs(lam).max())


def _unstable(radius: float, growth: float, h: float) -> bool:
    """Sampled every ``h``, the loop grows faster than 0 and the continuous loop by EXTRA_RATE."""
    return radius > max(1.0, growth) * math.exp(EXTRA_RATE * h)


class SampledLoop(NamedTuple):
    """The least stable of the loops :func:`check_loop` was given, sampled every ``h``."""

    h: float  #: the communication step [s]
    radius: float  #: the sampled loop's spectral radius there
    growth: float  #: the continuous loop's growth over one step there, exp(h max Re lambda)
    rate: float  #: the continuous loop's fastest mode there, max |lambda| [1/s]
    where: str  #: which loop (the label it was given, e.g. "alpha = 1")
    h_stable: float  #: the longest step that samples that loop stably (h if it is)

    @property
    def stable(self) -> bool:
        """Sampled, the loop grows no faster than 0 and the continuous loop, to :data:`EXTRA_RATE`."""
        return not _unstable(self.radius, self.growth, self.h)


def check_loop(A, B, gains: Iterable[tuple[str, np.ndarray]], h: float) -> SampledLoop:
    """The loops ``u = -K x`` of ``gains`` (``(label, K)`` pairs, ``K`` (m, n) for ``B`` (n, m))
    sampled every ``h`` [s]: the least stable of them (the largest radius over ``max(1, growth)``)
    and, if it is unstable, the longest step that samples it stably (by bisection, to 0.1 %, at
    most :data:`BISECTIONS` halvings; the sampled loop tends to the continuous one as the step
    goes to 0)."""
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"the communication step h = {h!r} must be a finite number > 0 s")
    worst = None
    hold = zoh_matrices(A, np.asarray(B, dtype=float).reshape(np.shape(A)[0], -1), h)
    for label, K in gains:
        radius, growth, rate = loop_radius(A, B, K, h, hold)
        if worst is None or radius / max(1.0, growth) > worst[0] / max(1.0, worst[1]):
            worst = (radius, growth, rate, label, K)
    if worst is None:
        raise ValueError("check_loop needs at least one gain")
    radius, growth, rate, label, K = worst
    h_stable = h
    if _unstable(radius, growth, h):
        lo, hi = 0.0, h
        for _ in range(BISECTIONS):  # to 0.1 % of the step found, in a bounded number of halvings
            if hi - lo <= 1e-3 * hi:
                break
            mid = 0.5 * (lo + hi)
            if _unstable(*loop_radius(A, B, K, mid)[:2], mid):
                hi = mid
            else:
                lo = mid
        h_stable = lo
    return SampledLoop(float(h), radius, growth, rate, str(label), h_stable)
