"""The DOP853 integrator of the game solver (fmus/common/dop853.py): its tableau against the
order conditions and scipy's copy of Hairer's coefficients, and its solutions against
analytic ones."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate

from fmus.common import dop853 as d


def test_tableau_satisfies_the_order_conditions():
    """Row sums give the nodes; the quadrature conditions b . c^(k-1) = 1/k and the linear
    (stability-function) conditions b . A^(k-1) 1 = 1/k! hold to order 8."""
    one = np.ones(d.N_STAGES)
    np.testing.assert_allclose(d.A @ one, d.C, atol=1e-15)
    assert np.all(np.triu(d.A) == 0)  # explicit
    for k in range(1, 9):
        assert abs(d.B @ d.C ** (k - 1) - 1.0 / k) < 1e-14, k
        assert abs(d.B @ np.linalg.matrix_power(d.A, k - 1) @ one - 1.0 / math.factorial(k)) < 1e-14, k
    # the error estimators vanish on the step's own solution: they weigh differences
    assert abs(d.E5.sum()) < 1e-14 and abs(d.E3.sum()) < 1e-14


def test_tableau_is_hairers_as_scipy_ships_it():
    ref = scipy.integrate.DOP853
    n = ref.n_stages
    assert n == d.N_STAGES
    assert np.array_equal(d.A, ref.A[:n, :n]) and np.array_equal(d.B, ref.B)
    assert np.array_equal(d.C, ref.C[:n]) and np.array_equal(d.E3, ref.E3) and np.array_equal(d.E5, ref.E5)


@pytest.mark.parametrize("t1", [0.5, 0.9])
def test_nonlinear_solution_against_analytic(t1):
    """y' = y^2, y(0) = 1: y = 1 / (1 - t), forward; and y' = -2 t y backward (Gaussian)."""
    y = d.dop853(lambda t, y: y * y, 0.0, t1, np.array([1.0]), rtol=1e-12, atol=1e-15)
    assert abs(y[0] - 1.0 / (1.0 - t1)) <= 2e-11 * (1.0 / (1.0 - t1))
    y = d.dop853(lambda t, y: -2.0 * t * y, 2.0, 0.0, np.array([math.exp(-4.0)]), rtol=1e-12, atol=1e-20)
    assert abs(y[0] - 1.0) < 2e-11


def test_max_norm_keeps_every_member_of_a_batch_accurate():
    """A batch of decays at very different rates: each member meets the tolerance alone."""
    rates = np.array([1e-3, 1.0, 30.0])
    y = d.dop853(lambda t, y: -rates * y, 0.0, 1.0, np.ones(3), rtol=1e-10, atol=1e-30)
    np.testing.assert_allclose(y, np.exp(-rates), rtol=1e-9, atol=0)


def test_divergence_is_an_integration_error():
    with pytest.raises(d.IntegrationError, match="diverged|step size"):
        d.dop853(lambda t, y: y * y, 0.0, 2.0, np.array([1.0]), rtol=1e-10, atol=1e-12)


def test_members_take_their_own_steps_and_restart_at_the_breaks():
    """Three decays whose rates jump at a break, as one batch of members: each meets the
    tolerance against the analytic solution, agrees with its integration alone (to rounding),
    and the batch evaluates the right-hand side for exactly as many member-steps as the three
    integrations alone: each member's steps are its own."""
    rates = np.array([[1e-3, 1.0, 30.0], [2.0, 0.5, 5.0]])  # (segment, member)
    evals = [0]

    def fun(t, y, idx, seg):
        evals[0] += len(idx)
        return -rates[seg, idx] * y

    y = d.dop853(fun, 0.0, 1.0, np.ones(3), rtol=1e-10, atol=1e-30, groups=3, members=3, breaks=(0.4,))
    batch = evals[0]
    np.testing.assert_allclose(y, np.exp(-(0.4 * rates[0] + 0.6 * rates[1])), rtol=1e-9, atol=0)
    evals[0] = 0
    alone = [d.dop853(lambda t, y, idx, seg, j=j: fun(t, y, np.full(len(idx), j), seg), 0.0, 1.0, np.ones(1),
                      rtol=1e-10, atol=1e-30, groups=1, members=1, breaks=(0.4,))[0] for j in range(3)]
    np.testing.assert_allclose(y, alone, rtol=1e-14, atol=0)
    assert batch == evals[0]


def test_largest_step_per_member_and_segment():
    """``h_max`` bounds each member's steps in each segment: a member held to 1/50 of a unit
    segment takes at least 50 steps there (12 evaluations each), one without a bound a few."""
    counts = np.zeros(2, int)

    def fun(t, y, idx, seg):
        np.add.at(counts, idx, 1)
        return -y

    h_max = np.array([[0.02, np.inf], [np.inf, np.inf]])  # (segment, member)
    y = d.dop853(fun, 0.0, 2.0, np.ones(2), rtol=1e-8, atol=1e-30, groups=2, members=2, breaks=(1.0,), h_max=h_max)
    np.testing.assert_allclose(y, np.exp(-2.0), rtol=1e-7)
    assert counts[0] >= 12 * 50 and counts[1] < 12 * 20
