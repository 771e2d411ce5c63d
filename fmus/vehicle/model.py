"""The Vehicle core: exact zero-order-hold integration of the linear model (no FMI here).

Between communication points the torques are constant, so one step of length ``h`` is

    x(t + h) = Ad(h) x(t) + Bd(h) (T_D + T_A),   [[Ad, Bd], [0, 1]] = expm([[A, B], [0, 0]] h)

The pair ``(Ad, Bd)`` is computed once per distinct step size and cached.
"""
from __future__ import annotations

import math

import numpy as np

from fmus.common.errors import ParameterError
from fmus.common.sampled import zoh_matrices
from fmus.common.vehicle_data import N_STATES, STATE_NAMES, VehicleParams


class VehicleModel:
    """State and exact ZOH stepping of the single-track + steering-wheel model."""

    def __init__(self, params: VehicleParams, x0=None):
        self.params = params.validate()
        self.A, self.B = params.matrices()
        # a_y = v (beta_dot + psi_dot) = v (A[0] + e_psi_dot) x: one dot product per read
        self._a_y_row = params.v * (self.A[0] + np.eye(N_STATES)[1])
        self._discrete: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        x0 = np.zeros(N_STATES) if x0 is None else np.asarray(x0, dtype=float)
        if x0.shape != (N_STATES,):
            raise ValueError(f"initial state must have {N_STATES} entries, got shape {x0.shape}")
        for name, value in zip(STATE_NAMES, x0):
            if not math.isfinite(value):
                raise ParameterError(f"{name}0", float(value), "initial state must be finite")
        self.x = x0.copy()

    def discrete(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad, Bd)`` for step size ``h``; computed on first use, then cached."""
        try:
            return self._discrete[h]
        except KeyError:
            if not (math.isfinite(h) and h > 0.0):
                raise ParameterError("step_size", h, "must be a finite number > 0 s", kind="argument")
            pair = self._discrete[h] = zoh_matrices(self.A, self.B, h)
            return pair

    def step(self, h: float, T_D: float, T_A: float) -> np.ndarray:
        """Advance the state over ``h`` with the torques held; the state is unchanged on error."""
        for name, value in (("T_D", T_D), ("T_A", T_A)):
            if not math.isfinite(value):
                raise ParameterError(name, value, "input torque must be finite", kind="input")
        Ad, Bd = self.discrete(h)
        x_new = Ad @ self.x + Bd * (T_D + T_A)
        if not np.isfinite(x_new).all():
            raise ParameterError("T_D + T_A", T_D + T_A, "drives the state to non-finite values", kind="input")
        self.x = x_new
        return x_new

    def lateral_acceleration(self) -> float:
        """``a_y = v (beta_dot + psi_dot)`` [m/s^2]; depends on the state only (not the torque)."""
        # ndarray.dot: the same BLAS dot as the @ operator (the same bits), half its dispatch cost
        return float(self._a_y_row.dot(self.x))
