"""Chebyshev interpolation on [-1, 1] through the points of the first kind: the gain maps'
pieces (:mod:`fmus.common.gainmap`) and the compiled kernel's schedule table
(:mod:`fmus.common.kernel`) are both made of it."""
from __future__ import annotations

import numpy as np

__all__ = ["points", "coefficients", "evaluate"]


def points(m: int) -> np.ndarray:
    """Chebyshev points of the first kind on [-1, 1], ascending (interior: no endpoint)."""
    return -np.cos(np.pi * (np.arange(m) + 0.5) / m)


def coefficients(values: np.ndarray) -> np.ndarray:
    """Coefficients ``c_k`` (k < m) of the interpolant through the first-kind points."""
    m = len(values)
    theta = np.pi * (np.arange(m) + 0.5) / m  # x_j = -cos(theta_j) = cos(pi - theta_j)
    k = np.arange(m)[:, None]
    T = np.cos(k * (np.pi - theta[None, :]))  # T_k(x_j)
    c = (2.0 / m) * T @ values
    c[0] *= 0.5
    return c


def evaluate(c: np.ndarray, x) -> np.ndarray:
    """The interpolant with coefficients ``c`` at ``x`` (clipped to [-1, 1])."""
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    k = np.arange(len(c))
    return np.cos(np.multiply.outer(np.arccos(x), k)) @ c
