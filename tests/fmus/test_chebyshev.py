"""Chebyshev interpolation through the first-kind points (fmus/common/chebyshev.py), which the
gain maps and the kernel's schedule table are made of, against numpy.polynomial.chebyshev."""
from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import chebyshev as C

from fmus.common import chebyshev


@pytest.mark.parametrize("m", [1, 2, 9, 27, 81])
def test_points_coefficients_and_values_are_numpys(m):
    """The points are numpy's chebpts1 (ascending); the coefficients of exp(x) sin(3x) through
    them are numpy's chebinterpolate of the same degree (to 1e-14); the interpolant's values
    are chebval's."""
    f = lambda x: np.exp(x) * np.sin(3 * x)
    assert np.allclose(chebyshev.points(m), C.chebpts1(m), rtol=0, atol=1e-15)
    assert np.all(np.diff(chebyshev.points(m)) > 0)
    c = chebyshev.coefficients(f(chebyshev.points(m)))
    assert np.abs(c - C.chebinterpolate(f, m - 1)).max() < 1e-14
    x = np.linspace(-1.0, 1.0, 101)
    assert np.abs(chebyshev.evaluate(c, x) - C.chebval(x, c)).max() < 1e-13


def test_evaluate_holds_the_ends_beyond_them():
    """Just outside [-1, 1] (a time rounded past a piece's end) the ends' values, never NaN."""
    c = chebyshev.coefficients(np.cos(chebyshev.points(9)))
    for inside, outside in ((1.0, 1.0 + 1e-12), (-1.0, -1.0 - 1e-12), (1.0, 1.5), (-1.0, -1.5)):
        assert chebyshev.evaluate(c, outside) == chebyshev.evaluate(c, inside)
