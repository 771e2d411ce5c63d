"""The DOP853 integrator of the game solver (fmus/common/dop853.py): its tableau against the
order conditions and scipy's copy of Hairer's coefficients, and its solutions against
analytic ones."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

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


# ------------------------------------------------------- the error measure and the step control
def test_max_last_is_numpys_max_along_the_last_axis():
    """``_max_last`` is documented as ``a.max(axis=-1)`` by columns: the same numbers as numpy's
    reduction for arrays of 1, 2 and 6 columns, the largest entry in any of them."""
    rng = np.random.default_rng(3)
    for shape in ((4, 1), (5, 2), (2, 3, 6), (7, 6)):
        a = rng.normal(size=shape)
        assert np.array_equal(d._max_last(a), a.max(axis=-1)), shape
        for j in range(shape[-1]):  # the largest entry in each column in turn
            b = a.copy()
            b[..., j] = 10.0
            assert np.array_equal(d._max_last(b), b.max(axis=-1)), (shape, j)


def _linear_blocks(t1=1.0):
    """Two 3 x 3 matrix blocks Y_k' = M_k Y_k (expm for the solution), each block's largest
    entry in another column (0 and 1), its other rows about 1e-6 and 1e-7 times as large and
    faster (rates 4 ... 5 against 0.1 ... 0.2)."""
    M = np.array([[[-0.1, 0.05, 0.0], [0.0, -5.0, 2.0], [0.0, 1.0, -4.0]],
                  [[-4.0, 0.0, 1.0], [0.1, -0.2, 0.0], [2.0, 0.0, -5.0]]])  # the small rows stay small, and fast
    Y0 = np.array([[[5.0, 1.0, 0.5], [1e-6, 2e-6, 1e-6], [1e-7, 3e-7, 2e-7]],
                   [[1e-6, 2e-6, 1e-6], [2.0, 7.0, 1.0], [1e-7, 3e-7, 2e-7]]])

    def fun(t, y):
        return np.einsum("kij,kjl->kil", M, y.reshape(2, 3, 3)).reshape(-1)

    exact = np.stack([scipy.linalg.expm(M[k] * t1) @ Y0[k] for k in range(2)])
    return fun, Y0, exact


def test_blocks_of_many_components_each_meet_the_tolerance_of_their_own_size():
    """``groups`` with blocks of 9 components: each block's entries are within rtol of the
    block's largest (against expm), both with the row measure whose floor is the whole block
    (``rows``, ``row_floor`` = 1), which must then be the block measure itself: the very same
    steps, the same numbers to the bit."""
    fun, Y0, exact = _linear_blocks()
    blocks = d.dop853(fun, 0.0, 1.0, Y0.reshape(-1), rtol=1e-10, atol=1e-12, groups=2).reshape(2, 3, 3)
    for k in range(2):
        assert np.abs(blocks[k] - exact[k]).max() <= 1e-9 * np.abs(exact[k]).max(), k
    rows = d.dop853(fun, 0.0, 1.0, Y0.reshape(-1), rtol=1e-10, atol=1e-12, groups=2, rows=3, row_floor=1.0)
    assert np.array_equal(rows, blocks.reshape(-1))


def test_rows_measured_against_their_own_size():
    """``rows`` without a floor: every row of every block within rtol of its own largest entry
    (against expm), the rows of 1e-6 and 1e-7 times the block's size included (measured 0.04 rtol;
    measured against the block's size they are 6.6e4 rtol off)."""
    fun, Y0, exact = _linear_blocks()
    y = d.dop853(fun, 0.0, 1.0, Y0.reshape(-1), rtol=1e-10, atol=1e-30, groups=2, rows=3).reshape(2, 3, 3)
    err = np.abs(y - exact).max(axis=2) / np.abs(exact).max(axis=2)
    assert err.max() <= 1e-9, err


@pytest.mark.parametrize("measure", [{}, {"groups": 1}, {"groups": 1, "rows": 1}])
def test_absolute_and_relative_tolerance_add_up(measure):
    """The scale of each component is atol + rtol |y| (scipy's), with each measure (per
    component, per block, per row): a decay that passes |y| = atol / rtol = 1 on its way is as
    accurate as scipy's DOP853 at the same tolerances."""
    y = d.dop853(lambda t, y: -y, 0.0, 3.0, np.array([2.0]), rtol=1e-9, atol=1e-9, **measure)
    ref = scipy.integrate.solve_ivp(lambda t, y: -y, (0.0, 3.0), [2.0], method="DOP853", rtol=1e-9, atol=1e-9)
    exact = 2.0 * math.exp(-3.0)
    assert abs(y[0] - exact) <= max(10 * abs(ref.y[0, -1] - exact), 1e-9 * exact)


@pytest.mark.parametrize("t0", [1.0, 0.5])
def test_backward_over_one_unit_and_less(t0):
    """y' = y from t0 back to 0 (spans of exactly -1 and of -0.5): y(0) = y(t0) / e^t0."""
    y = d.dop853(lambda t, y: y, t0, 0.0, np.array([math.exp(t0)]), rtol=1e-12, atol=1e-15)
    assert abs(y[0] - 1.0) < 1e-11


@pytest.mark.parametrize("groups, members", [(0, 2), (-2, 2), (3, 2)])
def test_members_need_a_multiple_of_them_in_groups(groups, members):
    with pytest.raises(ValueError, match="multiple"):
        d.dop853(lambda t, y, idx, seg: -y, 0.0, 1.0, np.ones(6), rtol=1e-8, atol=1e-12, groups=groups,
                 members=members)


def test_a_restart_at_a_break_is_a_fresh_integration():
    """A member restarts at a break as a new integration from there: the same numbers (to
    rounding) and the same evaluations as two integrations, one per segment, of y' = cos t
    (y = sin t, about 0 at the break pi, where the first step is 1e-3 of its own segment)."""
    count = [0]

    def fun(t, y):
        count[0] += 1
        return np.cos(t) + 0.0 * y

    y = d.dop853(lambda t, y, idx, seg: fun(t, y), 0.0, 4.0, np.zeros(1), rtol=1e-10, atol=1e-12, groups=1,
                 members=1, breaks=(math.pi,))
    batch, count[0] = count[0], 0
    first = d.dop853(fun, 0.0, math.pi, np.zeros(1), rtol=1e-10, atol=1e-12)
    two = d.dop853(fun, math.pi, 4.0, first, rtol=1e-10, atol=1e-12)
    assert abs(y[0] - math.sin(4.0)) < 1e-9
    np.testing.assert_allclose(y, two, rtol=1e-14, atol=1e-16)
    assert batch == count[0]


def test_one_largest_step_for_all():
    """``h_max`` as one value bounds every step (plain, without members): 1/100 of the span
    takes at least 100 steps of 11 new evaluations each."""
    evals = [0]

    def fun(t, y):
        evals[0] += 1
        return -y

    y = d.dop853(fun, 0.0, 1.0, np.ones(1), rtol=1e-8, atol=1e-30, h_max=0.01)
    assert abs(y[0] - math.exp(-1.0)) < 1e-8 and evals[0] >= 100 * 11


def test_a_break_a_few_ulps_after_the_start_is_integrated_through():
    """A segment far shorter than 1e-14 of the span (a schedule's breakpoint on the horizon's
    start, to rounding) is one accepted step of its own width, not a step size too small."""
    rates = np.array([[1.0], [2.0]])  # (segment, member)
    y = d.dop853(lambda t, y, idx, seg: -rates[seg, idx] * y, 0.0, 1.0, np.ones(1), rtol=1e-10, atol=1e-30,
                 groups=1, members=1, breaks=(1e-16,))
    assert abs(y[0] - math.exp(-2.0 * (1.0 - 1e-16) - 1e-16)) < 1e-9


@pytest.mark.parametrize("span", [1e-3, 1.0, 1e3])
def test_a_jump_that_needs_a_step_below_rounding_is_refused(span):
    """A right-hand side that jumps at the middle of the span: a jump of 1e4 / span is integrated
    through (y = 1 + 5e3 at the end), one of 1e8 / span needs a step below 1e-14 of the span,
    which is refused as too small (not integrated through, nor left to run out of steps); the
    same for any span (the problem stretched in time)."""
    def jump(size):
        return lambda t, y: np.where(t < 0.5 * span, 0.0, size / span) + 0.0 * y

    y = d.dop853(jump(1e4), 0.0, span, np.ones(1), rtol=1e-10, atol=1e-12)
    assert abs(y[0] - 5001.0) < 1e-6 * 5001.0
    with pytest.raises(d.IntegrationError, match="step size too small"):
        d.dop853(jump(1e8), 0.0, span, np.ones(1), rtol=1e-10, atol=1e-12)


#: scalar problems (where scipy's RMS norm is the max norm): rate, y0, span, solution at its end
SCALAR_PROBLEMS = [
    (lambda t, y: np.cos(t) * (1 + y), 0.0, 6.0, math.exp(math.sin(6.0)) - 1.0),
    (lambda t, y: -t * y, 1.0, 3.0, math.exp(-4.5)),
    (lambda t, y: np.cos(t) * y, 1.0, 2.0, math.exp(math.sin(2.0))),
    (lambda t, y: y * y, 1.0, 0.9, 10.0),
]


def test_work_and_accuracy_are_scipys_dop853():
    """The same method, error estimate (Hairer's |e5|^2 / sqrt(|e5|^2 + 0.01 |e3|^2)) and step
    control (0.9 err^(-1/8), within [0.2, 10]) as scipy's DOP853: over scalar problems and
    tolerances 1e-6 ... 1e-12 the evaluations are within 15 % of scipy's in all (measured 3 %
    fewer; the first step and the step after a rejection differ) and every error within 10x of
    scipy's (or of the tolerance)."""
    ours = theirs = 0
    for fun, y0, t1, exact in SCALAR_PROBLEMS:
        for rtol in (1e-6, 1e-9, 1e-12):
            count = [0]

            def counted(t, y, fun=fun):
                count[0] += 1
                return fun(t, y)

            y = d.dop853(counted, 0.0, t1, np.array([y0]), rtol=rtol, atol=1e-3 * rtol)
            ref = scipy.integrate.solve_ivp(fun, (0.0, t1), [y0], method="DOP853", rtol=rtol, atol=1e-3 * rtol)
            ours, theirs = ours + count[0], theirs + ref.nfev
            err, err_ref = abs(y[0] - exact) / abs(exact), abs(ref.y[0, -1] - exact) / abs(exact)
            assert err <= 10 * max(err_ref, rtol), (t1, rtol, err, err_ref)
    assert 0.85 * theirs <= ours <= 1.15 * theirs, (ours, theirs)


@pytest.mark.parametrize("t0, y0, rate, first, steps", [
    (0.0, 0.0, lambda t, y: np.ones_like(y), 1e-3, 4),  # |y0| below 1e-5 of its scale: 1e-3 of the span
    (10.0, 0.0, lambda t, y: np.ones_like(y), 1e-3, 4),  # ... of the span, wherever it starts
    (0.0, 1.0, lambda t, y: np.ones_like(y), 1e-2, 3),  # 0.01 |y0| / |y0'|
    (0.0, 1e-4, lambda t, y: np.ones_like(y), 1e-6, 7),  # the same, |y0| below its scale
    (0.0, 1.0, lambda t, y: np.full_like(y, 1e-4), 1.0, 1),  # the same, at most the span
    (0.0, 1.0, lambda t, y: np.full_like(y, t), 1e-3, 4),  # |y0'| = 0: 1e-3 of the span
])
def test_the_steps_of_a_polynomial_are_scipys_without_the_last_evaluation(t0, y0, rate, first, steps):
    """A solution of degree at most 2 is exact in every step, so every step is accepted (its
    error estimate is rounding, far below the tolerance 1e-3: the step grows tenfold) from
    the first step of Hairer, Norsett and Wanner (section II.4: 0.01 |y0| / |y0'| in units of
    the tolerance's scale, unless either is below 1e-5, where we take 1e-3 of the span for
    their 1e-6): the steps scipy's DOP853 takes from that first step, 12 evaluations each with
    the first-same-as-last stage, less the one after the last step, which nothing needs."""
    count = [0]

    def fun(t, y):
        count[0] += 1
        return rate(t, y)

    y = d.dop853(fun, t0, t0 + 1.0, np.array([y0]), rtol=1e-3, atol=1e-3)
    ref = scipy.integrate.solve_ivp(rate, (t0, t0 + 1.0), [y0], method="DOP853", rtol=1e-3, atol=1e-3,
                                    first_step=first)
    assert len(ref.t) - 1 == steps and ref.nfev == 1 + 12 * steps
    assert abs(y[0] - ref.y[0, -1]) < 1e-15 and count[0] == ref.nfev - 1


def _scipys_steps_to_its_first_rejection(fun, y0, t1, rtol, first):
    """The ends of the steps scipy's DOP853 accepts from ``first``, up to and with the step
    it accepts after its first rejection (seen in its count of evaluations: a rejected attempt
    costs 11 more than the 12 of an accepted step), and whether it rejected one."""
    solver = scipy.integrate.DOP853(fun, 0.0, [y0], t1, rtol=rtol, atol=1e-3 * rtol, first_step=first)
    ends, nfev = [], solver.nfev
    while solver.status == "running":
        solver.step()
        ends.append(solver.t)
        if solver.nfev - nfev > 12:
            return ends, True
        nfev = solver.nfev
    return ends, False


def test_the_steps_accepted_and_rejected_are_scipys_up_to_the_first_rejection():
    """The step control decides as scipy's does: from the same first step, every step scipy's
    DOP853 accepts is accepted here and the first it rejects is rejected here too (its retry,
    0.9 err^(-1/8) times shorter, then accepted by both), over the scalar problems at four
    tolerances. After a rejection the two differ on purpose (scipy caps the next step's growth
    at 1). Our accepted steps are read off the calls: a step's last stage and the next step's
    first-same-as-last evaluation are two calls at the same time; a rejected step has none."""
    rejections = 0
    for fun, y0, t1, _ in SCALAR_PROBLEMS:
        for rtol in (1e-5, 1e-7, 1e-9, 1e-11):
            times = []

            def logged(t, y, fun=fun):
                times.append(t)
                return fun(t, y)

            d.dop853(logged, 0.0, t1, np.array([y0]), rtol=rtol, atol=1e-3 * rtol)
            first = (times[1] - times[0]) / d.C[1]
            ours = [b for a, b in zip(times[:-1], times[1:]) if a == b]
            theirs, rejected = _scipys_steps_to_its_first_rejection(fun, y0, t1, rtol, first)
            rejections += rejected
            n = len(theirs) if rejected else len(theirs) - 1  # our last step ends at t1 with no call there
            assert len(ours) >= n, (t1, rtol)
            # (an error estimate is a small sum of stages of size 1: its rounding moves the next
            # step by up to 1e-7 here; a decision taken otherwise moves a step's end by its size)
            np.testing.assert_allclose(ours[:n], theirs[:n], rtol=1e-5, atol=0, err_msg=f"{t1} {rtol}")
    assert rejections >= 12  # measured: 14 of the 16 reject a step (accepting up to err 1.1 is caught)
