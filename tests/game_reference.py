"""Independent references of the game solver's tests: the Riccati equations written out again
as plainly as possible and integrated with scipy.integrate.solve_ivp (DOP853, rtol 1e-12),
and the paper's vehicle game (none of it the project's solver code)."""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from fmus.common.vehicle_data import VehicleParams

A, B = VehicleParams().matrices()
Bc = B[:, None]
Q_A_MAX = np.diag([0, 0, 0, 5.0, 0, 0])  # docs/model.md section 4
Q_D_MAX = np.diag([0, 0, 20.0, 4.0, 0, 0])  # the default driver (README)
T = 1.5


# ------------------------------------------------------------------ references
def ref_coupled(Q_A, Q_D, R_A=1.0, R_D=1.0, T=T, S_A=None, S_D=None, alpha_of=None, t0=0.0,
                breaks=(), system=None, rtol=1e-12, atol=1e-14):
    """Feedback Nash Riccati ODEs, integrated backward in absolute time with solve_ivp.

    -dP_A/dt = A'P_A + P_A A - P_A F_A P_A - P_A F_D P_D - P_D F_D P_A + Q_A (and A <-> D);
    with ``alpha_of``, Q_A = (1 - alpha(s)) Q_A, Q_D = alpha(s) Q_D. ``system``: ``(A, B)`` of
    another vehicle (B of shape (6,) or (6, 1)); the paper's by default.
    """
    A, Bc = (globals()["A"], globals()["Bc"]) if system is None else \
        (np.asarray(system[0], float), np.asarray(system[1], float).reshape(6, 1))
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
        # alpha of each segment from inside it: at a knot where alpha jumps, its value on the other
        # side is not this segment's (solve_ivp's first evaluation is at the knot itself)
        inside = (b + 1e-12 * (a - b), a - 1e-12 * (a - b))

        def g(s, y, lo=min(inside), hi=max(inside)):
            return f(min(max(s, lo), hi), y)

        sol = solve_ivp(g, (a, b), y, method="DOP853", rtol=rtol, atol=atol)
        if not sol.success:  # never a silent reference: solve_ivp keeps the last point it reached
            raise RuntimeError(f"reference solve_ivp from {a} to {b} failed: {sol.message}")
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
