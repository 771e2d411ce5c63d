"""DOP853, the explicit Runge-Kutta method of order 8(5, 3) of Dormand and Prince, as the
game's Riccati integrations need it: the error measured in the max norm over all components.

The tableau below is the one of E. Hairer's ``dop853.f`` (E. Hairer, S. P. Norsett, G. Wanner,
*Solving Ordinary Differential Equations I: Nonstiff Problems*, 2nd ed., Springer 1993,
section II.10; the method of P. J. Prince and J. R. Dormand, "High order embedded Runge-Kutta
formulae", J. Comp. Appl. Math. 7, 1981), written here as data so that no library's private
module is needed. ``tests/fmus/test_dop853.py`` checks it: the order conditions up to
order 8, and the same numbers as the coefficients of ``scipy.integrate.DOP853``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["IntegrationError", "dop853", "MAX_STEPS", "N_STAGES", "A", "B", "C", "E3", "E5"]


class IntegrationError(RuntimeError):
    """The integration diverged or could not meet its tolerance."""


#: the most steps (attempts) of an integration before it gives up
MAX_STEPS = 100_000
#: stages per step (a 13th evaluation, at the step's end, serves the error estimate and is
#: the first stage of the next step)
N_STAGES = 12
#: the nodes c_i (c_1 = 0)
C = np.array([
    0.0, 0.05260015195876773, 0.0789002279381516, 0.1183503419072274, 0.2816496580927726,
    0.3333333333333333, 0.25, 0.3076923076923077, 0.6512820512820513, 0.6, 0.8571428571428571,
    1.0
])
#: the stage matrix a_ij: row i holds a_i1 ... a_i,i-1
_A_ROWS = (
    (),
    (0.05260015195876773,),
    (0.0197250569845379, 0.0591751709536137),
    (0.02958758547680685, 0.0, 0.08876275643042054),
    (0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792),
    (0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242),
    (0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125),
    (0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328,
     -0.015319437748624402, 0.008273789163814023),
    (0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726, 27.59209969944671,
     20.154067550477894, -43.48988418106996),
    (0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843, 21.230051448181193,
     15.279233632882423, -33.28821096898486, -0.020331201708508627),
    (-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295, -8.149787010746927,
     -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196),
    (2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625, -17.9589318631188,
     27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303,
     0.6433927460157636),
)
A = np.zeros((N_STAGES, N_STAGES))
for _i, _row in enumerate(_A_ROWS):
    A[_i, :_i] = _row
del _i, _row
#: the weights b_i of the 8th-order solution
B = np.array([
    0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
    -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034,
    0.04471061572777259
])
#: the embedded 3rd- and 5th-order error estimators, over the 12 stages and the FSAL one
E3 = np.array([
    -0.18980075407240762, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
    -5.801203960010585, -0.4226823213237919, -0.1521609496625161, 0.20136540080403034,
    0.02265179219836082, 0.0
])
E5 = np.array([
    0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502,
    1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571,
    -0.022355307863886294, 0.0
])

#: the 8th-order solution's weights and both error estimators over the 12 stages, one matrix
_COMBINE = np.stack((B, E5[:N_STAGES], E3[:N_STAGES]))
assert E5[N_STAGES] == 0.0 and E3[N_STAGES] == 0.0


def _max_last(a: np.ndarray) -> np.ndarray:
    """The largest entry along the last (short) axis, as the elementwise maximum of its columns:
    the same numbers as ``a.max(axis=-1)``, without numpy's cost per row of a reduction along a
    short axis (a tenth of the time for 6 columns)."""
    m = a[..., 0].copy()
    for j in range(1, a.shape[-1]):
        np.maximum(m, a[..., j], out=m)
    return m


def dop853(fun, t0: float, t1: float, y0: np.ndarray, rtol: float, atol, max_steps: int = MAX_STEPS,
           groups: int = 0, rows: int = 0, row_floor: float = 0.0, members: int = 0, breaks=(),
           h_max=None):
    """Integrate ``y' = fun(t, y)`` from ``t0`` to ``t1`` with DOP853 (Hairer's tableau and
    step-size control), the error measured in the **max** norm over all components (scipy's
    ``solve_ivp`` uses an RMS norm, which over a large batch would let single members drift):
    every component meets ``rtol`` on its own, so a batch is as accurate as separate solves.

    ``groups`` > 0 splits ``y`` into that many equal blocks (e.g. one player's matrix of one
    batch member) and measures each component against ``rtol`` times its block's largest
    entry: each block is then accurate to ``rtol`` in its own max norm, which is what a gain
    needs, without driving entries far below the block's scale to ``rtol`` of themselves.
    ``atol``: one value, or one per block.

    ``rows`` > 0 (with ``groups``): each block is a ``rows`` x ``rows`` matrix and each entry is
    measured against ``rtol`` times the largest entry of its row (at least ``row_floor`` times
    the block's largest): every row, so every gain ``R^-1 B' P`` made of rows of a symmetric
    ``P``, is then accurate to ``rtol`` of its own size, however small against the block's.

    ``members`` > 0 (with ``groups``, a multiple of it): ``y`` holds that many independent
    problems, block ``g`` belonging to member ``g % members`` (``y`` of shape
    ``(groups / members, members, ...)``, e.g. both players' matrices of each member), and
    each member takes **its own steps**: its step size is controlled by its own error alone,
    as if it were integrated by itself, and it leaves the batch when it reaches ``t1``. A
    batch then costs the sum of its members' steps, not its size times the steps the hardest
    member needs at each moment. ``breaks`` (between ``t0`` and ``t1``, in order): each member
    restarts there on its own (a step ends on each break; the next starts afresh, with the
    right-hand side of the next segment), so a jump of ``fun`` at a break is integrated
    exactly. ``fun`` is then called as ``fun(t, y, idx, seg)``: the active members ``idx``,
    their times ``t``, their state ``y`` (in the layout of ``y0``) and the segments ``seg``
    they are in (0 before the first break). 0 (default): one step size for all of ``y``,
    ``fun(t, y)`` with a scalar ``t``, and no breaks.

    ``h_max``: None, or the largest step: one value, or with ``members`` one per member and
    segment (an array ``(len(breaks) + 1, members)``); e.g. where the fast modes have decayed,
    the steps would otherwise grow to the edge of the method's stability region (``h |lambda|``
    near 6 for the fastest mode), where the embedded error estimate no longer bounds the error
    (the fast components are no longer damped).
    """
    y = np.array(y0, dtype=float)
    span = t1 - t0
    if span == 0:
        return y
    if members and (groups <= 0 or groups % members):
        raise ValueError(f"members = {members} needs a number of groups that is a multiple of it, got {groups}")
    if len(breaks) and not members:
        raise ValueError("breaks need members (restart a batch at a break with one dop853 call per segment)")
    M = members or 1
    lead = groups // M if groups else 1  # blocks per member
    call = fun if members else (lambda t, y, idx, seg: fun(t[0], y))
    atol_g = None if np.ndim(atol) == 0 else np.asarray(atol, float).reshape(lead, M)
    knots = np.array([t0, *breaks, t1], dtype=float)
    last = len(knots) - 2  # the last segment
    direction = 1.0 if span > 0 else -1.0

    def shape_of(n):  # the blocks of n members
        g = lead * n
        return (g, rows, rows) if rows else ((g, -1) if groups else (-1,))

    def scale_of(u, v, idx):  # atol + rtol * the larger magnitude (per group or per component)
        a = atol if atol_g is None else atol_g[:, idx].reshape(-1)
        shape = shape_of(len(idx))
        if rows:
            m = _max_last(np.maximum(np.abs(u), np.abs(v)).reshape(shape))  # (groups, rows)
            if row_floor:
                m = np.maximum(m, row_floor * _max_last(m)[:, None])
            a = a if np.ndim(a) == 0 else a[:, None, None]
            return a + rtol * m[:, :, None]  # broadcasts over each row's entries
        if groups:
            m = np.maximum(np.abs(u).reshape(shape).max(axis=1), np.abs(v).reshape(shape).max(axis=1))
            return (a + rtol * m)[:, None]  # atol: one value, or one per group
        return a + rtol * np.maximum(np.abs(u), np.abs(v)).reshape(-1)

    def first_step(yv, f, idx, seg):  # Hairer's initial step from |y| / |y'| (per member)
        n = len(idx)
        shape = shape_of(n)
        scale = np.broadcast_to(scale_of(yv, yv, idx), np.shape(yv.reshape(shape)))
        d0 = (np.abs(yv.reshape(shape) / scale)).reshape(lead, n, -1).max(axis=(0, 2))
        d1 = (np.abs(f.reshape(shape) / scale)).reshape(lead, n, -1).max(axis=(0, 2))
        width = np.abs(knots[seg + 1] - knots[seg])
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where((d0 < 1e-5) | (d1 < 1e-5), width * 1e-3, np.minimum(width, 0.01 * d0 / d1))

    done_y = y.reshape(lead, M, -1)  # the members that reach t1 are written back into y
    idx = np.arange(M)  # the active members
    seg = np.zeros(M, dtype=int)  # and the segments they are in
    yv = done_y.copy()  # their state, (blocks, active members, components)
    t = np.full(M, float(t0))
    f = call(t, yv.reshape(-1), idx, seg)
    h = first_step(yv, f, idx, seg)
    K = np.empty((N_STAGES, yv.size))
    stage_rows = [A[i, :i] for i in range(N_STAGES)]
    for _ in range(max_steps):
        n = len(idx)
        end = knots[seg + 1]
        h = np.minimum(h, np.abs(end - t))
        if h_max is not None:
            h = np.minimum(h, h_max if np.ndim(h_max) == 0 else h_max[seg, idx])
        hs = h * direction
        hy = hs[None, :, None]  # each member's step, over its components
        K[0] = f
        for i in range(1, N_STAGES):
            K[i] = call(t + C[i] * hs, (yv + hy * (stage_rows[i] @ K[:i]).reshape(yv.shape)).reshape(-1), idx, seg)
        # the solution and both error estimates in one product (the FSAL stage does not enter
        # the estimates: E3[12] = E5[12] = 0), so a rejected step costs no 13th evaluation
        S = _COMBINE @ K
        y_new = yv + hy * S[0].reshape(yv.shape)
        shape = shape_of(n)
        scale = scale_of(yv, y_new, idx)
        e5 = S[1].reshape(shape) / scale
        e3 = S[2].reshape(shape) / scale
        e5 *= e5
        denom = np.sqrt(e5 + 0.01 * e3 * e3)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(denom > 0, e5 / denom, 0.0).reshape(lead, n, -1)
            err = h * np.nanmax(ratio, axis=(0, 2))
        # a non-finite entry's ratio is 0 above (NaN > 0 is false): its step would be accepted
        # whenever the other entries are finite, so the solution is checked as well
        if not (np.all(np.isfinite(err)) and np.all(np.isfinite(y_new))):
            raise IntegrationError("diverged (non-finite values): "
                                  "the solution escapes to infinity within the horizon?")
        accepted = err <= 1.0
        # Hairer's factor 0.9 err^(-1/8) by the scalar power (numpy's vectorised one may differ in
        # the last bit): a batch with one step size takes the very steps it always took
        factor = np.array([0.9 * e ** (-1 / 8) if e > 0 else np.inf for e in err.tolist()])
        h_next = np.where(accepted, np.minimum(10.0, factor), np.maximum(0.2, factor)) * h
        if np.any(~accepted & (h_next < 1e-14 * abs(span))):
            raise IntegrationError("failed: step size too small")
        if accepted.any():
            t = np.where(accepted, t + hs, t)
            if accepted.all():
                yv = y_new
            else:
                yv[:, accepted] = y_new[:, accepted]
            reached = accepted & (((end - t) * direction <= 0)
                                  | (np.abs(end - t) <= 4 * np.spacing(np.maximum(np.abs(t), np.abs(end)))))
            finished = reached & (seg == last)
            restart = reached & ~finished
            if restart.any():  # on to the next segment, from its start
                seg = seg + restart
                t = np.where(restart, knots[seg], t)
            moving = accepted & ~finished  # their new rates (the first of a restarted segment's)
            if moving.all():
                f = call(t, yv.reshape(-1), idx, seg)
            elif moving.any():
                fv = f.reshape(lead, n, -1)
                fv[:, moving] = call(t[moving], yv[:, moving].reshape(-1), idx[moving], seg[moving]).reshape(
                    lead, -1, fv.shape[2])
            if restart.any():
                h_next[restart] = first_step(yv[:, restart], f.reshape(lead, n, -1)[:, restart],
                                             idx[restart], seg[restart])
            if finished.any():
                done_y[:, idx[finished]] = yv[:, finished]
                if finished.all():
                    return y
                keep = ~finished
                idx, seg, yv, t, h_next = idx[keep], seg[keep], yv[:, keep], t[keep], h_next[keep]
                f = f.reshape(lead, n, -1)[:, keep].reshape(-1)
                K = np.empty((N_STAGES, yv.size))
        h = h_next
    raise IntegrationError(f"needed more than {max_steps} steps")
