"""The scheduled horizon's compiled Riccati integration (fmus/common/kernel.py,
riccati_kernel.c): against the Python integration it replaces (the same steps, the same P to
the tolerance), against solve_ivp of the equations written out again (game_reference), its
schedule table against the transitions' formulas, its failures, and the copy each FMU ships."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from fmus.common import kernel, riccati as ric
from fmus.common.errors import GameSolverError
from fmus.common.riccati import solve_scheduled_batch
from fmus.common.transition import STRATEGIES, TransitionParams, alpha_array, is_schedulable
from game_reference import A, B, Bc, Q_A_MAX, Q_D_MAX, ref_coupled, rel

@pytest.fixture(autouse=True)
def compiled():
    """Every test here needs the compiled kernel: `make fmus` builds it, so a missing one fails
    (not a silent slow path); skipped only where it is switched off on purpose
    (``TAKEOVER_KERNEL=python``, e.g. the mutation runs over the Python integration)."""
    if os.environ.get("TAKEOVER_KERNEL", "").strip().lower() == "python":
        pytest.skip("TAKEOVER_KERNEL=python: the compiled kernel is switched off")
    assert kernel.available(), kernel.status()


def test_the_repository_runs_the_compiled_kernel():
    """`make fmus` compiles it beside the FMUs, so the repository's own runs use it."""
    assert "compiled" in kernel.status() and kernel.library_name() in kernel.status()


def _sigmoid(s):
    return 1.0 / (1.0 + np.exp(-4.0 * (np.asarray(s, float) - 2.0)))


def _random_game(seed):
    rng = np.random.default_rng(seed)
    q_a = rng.uniform(0, 10, 6) * (rng.random(6) < 0.7)
    q_d = rng.uniform(0, 30, 6) * (rng.random(6) < 0.7)
    q_a[3], q_d[3] = max(q_a[3], 1.0), max(q_d[3], 1.0)  # both weigh y: the horizon is well posed
    return np.diag(q_a), np.diag(q_d), float(rng.uniform(0.05, 5)), float(rng.uniform(0.05, 20)), \
        float(rng.uniform(0.3, 3.0))


def _both(*args, **kwargs):
    """``solve_scheduled_batch`` compiled and in Python, with each one's evaluations per member."""
    out = []
    for compiled in (True, False):
        counted = {}
        if compiled:
            integrate = kernel.scheduled

            def spy(*a, **k):
                P, evals = integrate(*a, **k)
                counted["evals"] = evals
                return P, evals
            kernel.scheduled = spy
            try:
                out.append((solve_scheduled_batch(*args, **kwargs), counted["evals"]))
            finally:
                kernel.scheduled = integrate
        else:
            integrate = ric.dop853

            def counting(fun, *a, **k):
                counted["evals"] = np.zeros(k.get("members") or 1, int)

                def f(t, y, idx=None, seg=None):
                    if idx is None:
                        return fun(t, y)
                    np.add.at(counted["evals"], idx, 1)
                    return fun(t, y, idx, seg)
                return integrate(f, *a, **k)
            ric.dop853 = counting
            try:
                with kernel.python_only():
                    out.append((solve_scheduled_batch(*args, **kwargs), counted["evals"]))
            finally:
                ric.dop853 = integrate
    return out


@pytest.mark.parametrize("seed", range(4))
def test_compiled_and_python_integrations_take_the_same_steps(seed):
    """Random weights, R and horizons of the vehicle game, a sigmoid transition from 1 to 3 s
    with horizon starts before, across and after it (members with both breakpoints, one, none),
    at rtol 1e-10 and with the scheduled map's floored measure (floor 1e-2): each member's P
    within a tenth of rtol of the Python integration's (relative to its largest entry; measured
    at most 1.7e-12), and within 1 % as many evaluations of the right-hand side wherever the
    member's horizon holds every breakpoint (measured: the same number but for one member, 12
    fewer of 2470: one step), fewer elsewhere (the kernel skips the zero-length padding
    segments that the Python integration steps through: 48 evaluations)."""
    Q_A, Q_D, R_A, R_D, T_h = _random_game(seed)
    ts = np.array([0.0, 0.7, 1.0 - 0.5 * T_h, 1.5, 2.9, 3.5])
    (P_c, ev_c), (P_p, ev_p) = _both(A, B, B, Q_A, Q_D, R_A, R_D, ts, T_h, _sigmoid, (1.0, 3.0), rtol=1e-10,
                                     floor=1e-2)
    for Pc, Pp in zip(P_c, P_p):
        for k in range(len(ts)):
            assert np.abs(Pc[k] - Pp[k]).max() <= 1e-11 * max(np.abs(Pp[k]).max(), 1e-300), (seed, k)
    full = np.array([sum(1 for b in (1.0, 3.0) if t < b < t + T_h) == 2 for t in ts])
    assert np.all(ev_c <= ev_p), (ev_c, ev_p)
    assert np.all(np.abs(ev_c[full] - ev_p[full]) <= 0.01 * ev_p[full]), (ev_c, ev_p)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_other_state_sizes_against_solve_ivp(n):
    """The kernel's loops for any n (the vehicle's 6 has loops of its own): random stable
    systems with n states, a linear ramp from 0.2 to 0.9 s, horizons of 1 s, against solve_ivp of
    the coupled equations written out here (rtol 1e-12): within the solve's rtol, 1e-11
    (measured at most 3.8e-13)."""
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(n)
    A_n = rng.standard_normal((n, n)) - 2.0 * np.eye(n)
    B_n = rng.standard_normal(n)
    Q_A, Q_D = np.diag(rng.uniform(0.5, 5, n)), np.diag(rng.uniform(0.5, 5, n))
    S_A, S_D = np.diag(rng.uniform(0, 1, n)), np.diag(rng.uniform(0, 1, n))
    R_A, R_D = 0.5, 2.0

    def ramp(s):
        return np.clip((np.asarray(s, float) - 0.2) / 0.7, 0.0, 1.0)

    ts = np.array([0.0, 0.5])
    P_A, P_D = solve_scheduled_batch(A_n, B_n, B_n, Q_A, Q_D, R_A, R_D, ts, 1.0, ramp, (0.2, 0.9), S_A, S_D, rtol=1e-11)
    F_A, F_D = np.outer(B_n, B_n) / R_A, np.outer(B_n, B_n) / R_D

    def f(s, y):
        PA, PD = y[: n * n].reshape(n, n), y[n * n:].reshape(n, n)
        a = float(ramp(s))
        dA = A_n.T @ PA + PA @ A_n - PA @ F_A @ PA - PA @ F_D @ PD - PD @ F_D @ PA + (1 - a) * Q_A
        dD = A_n.T @ PD + PD @ A_n - PD @ F_D @ PD - PD @ F_A @ PA - PA @ F_A @ PD + a * Q_D
        return -np.concatenate((dA.ravel(), dD.ravel()))

    for k, t in enumerate(ts):
        a_end = float(ramp(t + 1.0))
        y = np.concatenate((((1 - a_end) * S_A).ravel(), (a_end * S_D).ravel()))
        for lo, hi in [(t + 1.0, 0.9), (0.9, max(t, 0.2)), (0.2, t)]:
            if hi < lo:
                y = solve_ivp(f, (lo, hi), y, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        assert rel(P_A[k], y[: n * n].reshape(n, n)) < 1e-11 and rel(P_D[k], y[n * n:].reshape(n, n)) < 1e-11, (n, t)


def test_vehicle_game_against_solve_ivp():
    """The paper's vehicle game with the default driver, a 1.5 s horizon over a sigmoid
    transition (breakpoints 1 and 3 s), terminal weights for both: each member against
    game_reference's solve_ivp of the written-out equations, within the solve's rtol, 1e-11
    (measured at most 1.7e-13)."""
    S_A, S_D = np.diag([0, 0, 0, 2.0, 0, 0]), np.diag([0, 0, 3.0, 1.0, 0, 0])
    ts = np.array([0.0, 1.2, 2.5])
    P_A, P_D = solve_scheduled_batch(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, ts, 1.5, _sigmoid, (1.0, 3.0),
                                     S_A, S_D, rtol=1e-11)
    for k, t in enumerate(ts):
        a_end = float(_sigmoid(t + 1.5)) if t + 1.5 < 3.0 else float(_sigmoid(np.nextafter(t + 1.5, 0)))
        ref = ref_coupled(Q_A_MAX, Q_D_MAX, T=1.5, t0=t, breaks=(1.0, 3.0), alpha_of=lambda s: float(_sigmoid(s)),
                          S_A=(1 - a_end) * S_A, S_D=a_end * S_D)
        assert rel(P_A[k], ref[0]) < 1e-11 and rel(P_D[k], ref[1]) < 1e-11, t


@pytest.mark.parametrize("strategy", [s for s in STRATEGIES if is_schedulable(s)])
def test_schedule_table_is_the_transition_to_its_tolerance(strategy):
    """Each schedulable transition (steep and gentle, short and long, the steepest of the
    documented ranges: k = 30 over 0.1 s, whose formulas round at 2e-14): the table within
    TABLE_TOL (1e-13) of ``alpha_array`` on 20 001 points, the breakpoints among its knots, and
    exactly 0 and 1 where alpha is (a player alone stays exactly alone: its P is exactly 0)."""
    for k, (t_S, t_E) in ((0.5, (1.0, 1.3)), (30.0, (0.0, 4.0)), (3.0, (2.0, 7.5)), (30.0, (1.0, 1.1))):
        tr = TransitionParams(strategy=strategy, t_S=t_S, t_E=t_E, k=k, lam=3.0)
        alpha = lambda s: alpha_array(tr, s)
        bps = (t_S, t_E)
        table = kernel.schedule_table(alpha, t_S - 2.0, t_E + 2.0, bps)
        assert table is not None
        assert t_S in table.knots and t_E in table.knots
        s = np.linspace(t_S - 2.0, t_E + 2.0, 20_001)
        s = s[(s != t_S) & (s != t_E)]  # at a knot the table holds the right-hand piece's value
        assert np.abs(table(s) - alpha(s)).max() <= kernel.TABLE_TOL, (strategy, k)
        exact = (alpha(s) == 0.0) | (alpha(s) == 1.0)
        flat = [(a, b) for a, b in zip(table.knots[:-1], table.knots[1:])
                if np.all(np.isin(alpha(np.linspace(a, b, 101)[1:-1]), (0.0, 1.0)))]
        for a, b in flat:
            inside = (s > a) & (s < b) & exact
            assert np.array_equal(table(s[inside]), alpha(s[inside])), (strategy, a, b)


def test_schedule_table_refuses_what_it_cannot_hold():
    """alpha not finite, an empty range, or a schedule with a kink it was not told of that
    needs more than TABLE_PIECES pieces: None (the Python integration then runs, see the next test)."""
    assert kernel.schedule_table(lambda s: np.full(np.shape(s), np.nan), 0.0, 1.0) is None
    assert kernel.schedule_table(_sigmoid, 1.0, 1.0) is None
    noisy = lambda s: np.abs(np.sin(1e4 * np.asarray(s, float)))  # 3000 kinks in [0, 1]
    assert kernel.schedule_table(noisy, 0.0, 1.0) is None


def test_an_untabled_schedule_is_integrated_in_python(monkeypatch):
    """Where the table cannot be built, solve_scheduled_batch integrates in Python: the same
    result as the kernel on a schedule it can hold."""
    ts = np.array([0.2, 1.6])
    args = (A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, ts, 1.5, _sigmoid, (1.0, 3.0))
    full = ric.full_authority(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, 1.5)  # (its frozen solves: the kernel's too)
    compiled = solve_scheduled_batch(*args, rtol=1e-11, full=full)
    monkeypatch.setattr(kernel, "schedule_table", lambda *a, **k: None)
    monkeypatch.setattr(kernel, "scheduled", lambda *a, **k: pytest.fail("the kernel ran without a table"))
    python = solve_scheduled_batch(*args, rtol=1e-11, full=full)
    for c, p in zip(compiled, python):
        assert rel(c, p) < 1e-11


@pytest.mark.parametrize("Q, S, cause", [(-50.0, 0.0, "step size too small"), (1.0, 1e200, "diverged (non-finite")])
def test_a_diverging_horizon_fails_as_in_python(Q, S, cause):
    """A horizon whose solution escapes to infinity (negative weights: a finite escape time
    inside it, the steps shrink to nothing) or overflows at once (a terminal weight of 1e200):
    the same GameSolverError, naming the cause, compiled and in Python."""
    Q, S = Q * np.eye(6), S * np.eye(6)
    args = (A, B, B, Q, Q, 0.01, 0.01, np.array([0.0]), 3.0, _sigmoid, (1.0, 3.0), S, S)
    full = ric.full_authority(A, B, B, np.eye(6), np.eye(6), 0.01, 0.01, 3.0)
    with np.errstate(all="ignore"), pytest.raises(GameSolverError) as compiled:
        solve_scheduled_batch(*args, rtol=1e-9, full=full)
    with kernel.python_only(), np.errstate(all="ignore"), pytest.raises(GameSolverError) as python:
        solve_scheduled_batch(*args, rtol=1e-9, full=full)
    assert str(compiled.value) == str(python.value)
    assert str(compiled.value).startswith(f"the coupled Riccati integration {'failed: ' if 'step' in cause else ''}{cause}")


def test_arrays_of_another_shape_are_refused():
    """The call's arrays are checked against one problem's shapes (here 3 members, 2 segments)
    before the kernel reads them, and a table the kernel would misread is refused by it too."""
    table = kernel.schedule_table(_sigmoid, 0.0, 4.0, (1.0, 3.0))
    good = dict(A=A, F=np.zeros((2, 6, 6)), Q=np.zeros((2, 6, 6)), segments=np.zeros((4, 2, 3)),
                h_max=np.ones((2, 3)), atol=np.zeros((2, 3)), P=np.zeros((2, 3, 6, 6)))
    for name, shape in (("segments", (4, 2, 2)), ("h_max", (2, 2)), ("atol", (3, 2)), ("P", (2, 3, 6, 5)),
                        ("P", (2, 4, 6, 6)), ("P", (3, 3, 6, 6)), ("P", (2, 3, 7, 6)), ("F", (2, 6, 5)),
                        ("Q", (1, 6, 6))):
        bad = {**good, name: np.zeros(shape)}
        with pytest.raises(ValueError, match="shapes"):
            kernel.scheduled(bad["A"], bad["F"], bad["Q"], bad["segments"], bad["h_max"], bad["atol"], 1e-9, 1e-6,
                             table, bad["P"])
    from fmus.common.dop853 import IntegrationError
    for n in (kernel.MAX_N, kernel.MAX_N + 1):  # the largest state it integrates, and one more
        eye, one = np.eye(n), np.ones((1, 1))
        args = (-eye, np.stack((eye, eye)), np.stack((eye, eye)), np.array([1e-3, 1e-3, 1e-9, 1e-3 - 1e-9]).reshape(4, 1, 1),
                np.full((1, 1), np.inf), np.full((2, 1), 1e-12), 1e-9, 1e-6, table, np.zeros((2, 1, n, n)))
        if n <= kernel.MAX_N:
            P, evals = kernel.scheduled(*args)  # P' = -2P - 2P^2 + c_i I from 0: P ~ c_i t after 1 ms
            assert np.all(np.isfinite(P)) and P[0, 0, 0, 0] > 0 and evals[0] > 0
        else:
            with pytest.raises(ValueError, match=f"up to {kernel.MAX_N}, not {n}"):
                kernel.scheduled(*args)
    table.knots[1] = table.knots[0]  # changed behind the table's own check
    with pytest.raises(IntegrationError, match="schedule table"):
        kernel.scheduled(good["A"], good["F"], good["Q"], good["segments"], good["h_max"], good["atol"], 1e-9, 1e-6,
                         table, good["P"])


def test_python_only_and_the_switch_by_environment(tmp_path):
    """``python_only`` switches this process to the Python integration and back;
    ``TAKEOVER_KERNEL=python`` does it for a whole process (a child here), and says so."""
    with kernel.python_only():
        assert not kernel.available() and "python_only" in kernel.status()
    assert kernel.available()
    code = "from fmus.common import kernel; print(kernel.available(), kernel.status())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "TAKEOVER_KERNEL": "python"}).stdout
    assert out.startswith("False") and "TAKEOVER_KERNEL=python" in out


def test_each_fmu_ships_the_kernel_of_its_sources(built_fmus, tmp_path):
    """A player FMU holds ``riccati_kernel-<hash>.so`` beside its copy of kernel.py (the hash
    of the riccati_kernel.c it ships); extracted elsewhere, its own package loads that library,
    not the repository's (in a child process: this one may hold the package already, from the
    FMUs the other tests ran)."""
    with zipfile.ZipFile(built_fmus["DriverPlayer"]) as z:
        names = z.namelist()
        z.extractall(tmp_path)
    package = next(n.split("/")[1] for n in names if n.endswith("/common/kernel.py"))
    assert f"resources/{package}/common/{kernel.library_name()}" in names
    code = (f"import sys; sys.path.insert(0, {str(tmp_path / 'resources')!r}); "
            f"from {package}.common import kernel; print(kernel.available()); print(kernel.status())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path).stdout
    loaded, how = out.splitlines()
    assert loaded == "True" and str(tmp_path / "resources" / package / "common" / kernel.library_name()) in how, out


def _batch_call():
    """One kernel call of 12 members of the vehicle game (a sigmoid transition)."""
    ts = np.linspace(-0.5, 3.0, 12)
    captured = {}
    integrate = kernel.scheduled

    def spy(*a, **k):
        captured["args"] = (a, k)
        return integrate(*a, **k)
    kernel.scheduled = spy
    try:
        solve_scheduled_batch(A, B, B, Q_A_MAX, Q_D_MAX, 0.2, 1.0, ts, 1.5, _sigmoid, (1.0, 3.0), rtol=1e-10,
                              full=ric.full_authority(A, B, B, Q_A_MAX, Q_D_MAX, 0.2, 1.0, 1.5))
    finally:
        kernel.scheduled = integrate
    a, k = captured["args"]
    return a, k


def test_threads_and_builds_give_the_same_numbers(monkeypatch):
    """The members are integrated one by one, whichever thread takes them: 1, 2 and 5 threads
    give the same numbers bit for bit. The AVX2/FMA build (where this processor has it; else the
    call falls back to the other build, bit for bit) rounds its sums otherwise, and so takes
    other steps now and then: within a tenth of rtol (1e-10) of the build for any x86-64 (measured
    at most 6.2e-13), and within 2 % as many evaluations in all."""
    a, k = _batch_call()
    runs = {}
    for threads in (1, 2, 5):
        monkeypatch.setenv("TAKEOVER_KERNEL_THREADS", str(threads))
        runs[threads] = kernel.scheduled(*a, **k, avx2=False)
    for threads in (2, 5):
        assert np.array_equal(runs[threads][0], runs[1][0]) and np.array_equal(runs[threads][1], runs[1][1])
    base, fast = runs[1], kernel.scheduled(*a, **k, avx2=True)
    has = bool(kernel._load().tk_has_avx2())
    assert ("with AVX2 and FMA" in kernel.status()) == has
    if not has:
        assert np.array_equal(fast[0], base[0])
    scale = np.abs(base[0]).max(axis=(2, 3))
    assert np.all(np.abs(fast[0] - base[0]).max(axis=(2, 3)) <= 1e-11 * scale)
    assert abs(fast[1].sum() - base[1].sum()) <= 0.02 * base[1].sum()


@pytest.mark.parametrize("name, value", [("TAKEOVER_KERNEL_THREADS", "0"), ("TAKEOVER_KERNEL_THREADS", "two"),
                                         ("TAKEOVER_KERNEL_THREADS", "65"), ("TAKEOVER_KERNEL_AVX2", "yes"),
                                         ("TAKEOVER_KERNEL", "pyhton")])
def test_a_bad_setting_is_named(monkeypatch, name, value):
    """A setting of the kernel's environment that is not one: an error naming it and its value."""
    monkeypatch.setenv(name, value)
    read = {"TAKEOVER_KERNEL_THREADS": kernel.threads, "TAKEOVER_KERNEL_AVX2": kernel.avx2_wanted,
            "TAKEOVER_KERNEL": kernel._load}[name]
    monkeypatch.setattr(kernel, "_state", {})  # read afresh (the loader reads its setting once)
    with pytest.raises(ValueError, match=f"{name} = {value!r}"):
        read()


def test_the_settings_default_and_their_ends(monkeypatch):
    """Unset: the AVX2 build where there is one, the compiled kernel; 1 and 64 threads are
    both accepted, and 'compiled' is the default said out loud."""
    for name in ("TAKEOVER_KERNEL_AVX2", "TAKEOVER_KERNEL_THREADS"):
        monkeypatch.delenv(name, raising=False)
    assert kernel.avx2_wanted() is True
    for value in ("1", "64"):
        monkeypatch.setenv("TAKEOVER_KERNEL_THREADS", value)
        assert kernel.threads() == int(value)
    monkeypatch.setenv("TAKEOVER_KERNEL_AVX2", "0")
    assert kernel.avx2_wanted() is False
    monkeypatch.setenv("TAKEOVER_KERNEL_AVX2", "1")
    assert kernel.avx2_wanted() is True
    monkeypatch.setenv("TAKEOVER_KERNEL", "compiled")
    monkeypatch.setattr(kernel, "_state", {})
    assert kernel.available()


def test_full_authority_compiled_and_in_python():
    """full_authority's two frozen solves (each player alone, rtol 1e-6: a scale) compiled and in
    Python: sizes, gains and rates within 1e-6 (measured about 1e-8)."""
    strong = np.diag([0, 0, 0, 5.0, 0, 20.0])
    for Q_A, R_A in ((Q_A_MAX, 1.0), (strong, 0.05)):
        compiled = ric.full_authority(A, B, B, Q_A, Q_D_MAX, R_A, 1.0, 1.5, np.eye(6), None)
        with kernel.python_only():
            python = ric.full_authority(A, B, B, Q_A, Q_D_MAX, R_A, 1.0, 1.5, np.eye(6), None)
        for x, y in zip((*compiled.sizes, *compiled.gains, compiled.rate, *compiled.alone),
                        (*python.sizes, *python.gains, python.rate, *python.alone)):
            assert x == pytest.approx(y, rel=1e-6)


def test_a_polynomial_schedule_is_held_by_its_own_coefficients():
    """A cubic (the smoothstep 3u^2 - 2u^3 from 1 to 3 s) is one piece of 4 coefficients
    between the breakpoints, and a constant before and after: the trailing coefficients of
    rounding size are left out (each costs the kernel a term at every evaluation)."""
    def smooth(s):
        u = np.clip((np.asarray(s, float) - 1.0) / 2.0, 0.0, 1.0)
        return 3 * u * u - 2 * u ** 3

    table = kernel.schedule_table(smooth, 0.0, 4.0, (1.0, 3.0))
    assert table.knots.tolist() == [0.0, 1.0, 3.0, 4.0]
    assert np.diff(table.offsets).tolist() == [1, 4, 1]
    s = np.linspace(1.0, 3.0, 1001)[1:-1]
    assert np.abs(table(s) - smooth(s)).max() <= kernel.TABLE_TOL


def test_a_schedule_that_looks_constant_at_the_nodes_is_not_taken_for_one():
    """A schedule that is 0 at every one of the first piece's 32 nodes and 0.5 + 0.4 sin(s)
    everywhere else: not a constant piece, whatever its nodes say (the check points between
    them see the rest); the table holds the smooth part away from those 32 points."""
    nodes = 1.0 + np.cos(np.pi * (np.arange(kernel.TABLE_NODES) + 0.5) / kernel.TABLE_NODES)  # on [0, 2]

    def sneaky(s):
        s = np.asarray(s, float)
        return np.where(np.isin(s, nodes), 0.0, 0.5 + 0.4 * np.sin(s))

    table = kernel.schedule_table(sneaky, 0.0, 2.0)
    assert table is not None and len(table.knots) > 2
    s = np.linspace(0.0, 2.0, 4001)
    s = s[~np.isin(s, nodes)]
    assert np.abs(table(s) - sneaky(s)).max() <= kernel.TABLE_TOL


def test_a_schedule_not_finite_where_the_table_looks_is_refused():
    """NaN at one time between the first piece's nodes (a check point), finite everywhere else:
    refused (the Python integration then runs, and reports what the schedule gives it)."""
    m = kernel.TABLE_NODES
    between = 1.0 + np.cos(np.pi * (m // 2) / m)

    def holed(s):
        s = np.asarray(s, float)
        return np.where(s == between, np.nan, 0.5 + 0.4 * np.sin(s))

    assert kernel.schedule_table(holed, 0.0, 2.0) is None


def test_a_narrow_feature_between_the_nodes_is_seen():
    """A bump 1e-4 s wide on top of a smooth schedule, centred between two nodes of the first
    piece where no node sees it: the check points between the nodes see it, and the table holds
    it (pieces split around it) to its tolerance, at the bump's centre too."""
    m = kernel.TABLE_NODES
    between = 1.0 + np.cos(np.pi * (m // 2) / m)  # a check point of the piece [0, 2], between two nodes

    def bumped(s):
        s = np.asarray(s, float)
        return 0.5 + 0.4 * np.sin(s) + 1e-3 * np.exp(-((s - between) / 1e-4) ** 2)

    table = kernel.schedule_table(bumped, 0.0, 2.0)
    s = np.concatenate((np.linspace(0.0, 2.0, 4001), between + np.linspace(-3e-4, 3e-4, 61)))
    assert np.abs(table(s) - bumped(s)).max() <= kernel.TABLE_TOL


@pytest.mark.parametrize("width", [2.0, 2000.0])
def test_an_undeclared_jump_is_refused(width):
    """A jump the caller did not name as a breakpoint, on a stretch of 2 s and of 2000 s: the
    pieces around it shrink to TABLE_MIN_WIDTH of the stretch and the table is refused (the
    Python integration then runs), not built with pieces of zero width."""
    jump = 0.65 * width
    assert kernel.schedule_table(lambda s: (np.asarray(s, float) > jump).astype(float), 0.0, width) is None


def test_the_table_at_and_beyond_its_ends():
    """A breakpoint at an end of the range is not a piece of its own; beyond the range the table
    holds its end values (as the kernel clamps); a range that is empty or reversed is refused."""
    table = kernel.schedule_table(_sigmoid, 1.0, 3.0, (1.0, 2.0, 3.0))
    assert table.knots.tolist() == [1.0, 2.0, 3.0]
    assert table(0.0)[0] == table(1.0)[0] and table(9.0)[0] == table(3.0)[0]
    assert table(3.0)[0] == pytest.approx(float(_sigmoid(3.0)), abs=kernel.TABLE_TOL)
    assert kernel.schedule_table(_sigmoid, 3.0, 1.0) is None
    # a constant exactly (0.003: the interpolant's mean of its 32 values rounds to another number)
    shared = kernel.schedule_table(lambda s: np.full(np.shape(s), 0.003), 0.0, 5.0)
    assert np.diff(shared.offsets).tolist() == [1] and np.all(shared(np.linspace(0.0, 5.0, 101)) == 0.003)
    assert kernel.schedule_table(_sigmoid, 1.0, np.inf) is None
    for knots, offsets, coeffs in (([0.0, 0.0], [0, 1], [0.5]), ([0.0, 1.0], [0, 2], [0.5]),
                                   ([0.0, 1.0, 2.0], [0, 1, 1], [0.5]), ([0.0, 1.0], [0, 1], [np.nan]),
                                   ([1.0, 0.0], [0, 1], [0.5]), ([0.0, 1.0], [0, 1, 2], [0.5, 0.5]),
                                   ([[0.0, 1.0]], [[0, 1]], [0.5]), ([0.0, 1.0], [-1, 0], []), (0.0, 0, [0.5]),
                                   ([0.0, 1.0], [1, 2], [0.5, 0.5]), ([0.0, 1.0], [0, 1], [0.5, 0.5]),
                                   ([0.0, 1.0, 2.0], [0, 1], [0.5]), ([0.0, 1.0, 2.0], [0, 2, 1], [0.5]),
                                   ([0.0], [0], [])):
        with pytest.raises(ValueError, match="schedule table"):
            kernel.ScheduleTable(knots, offsets, coeffs)


def test_too_many_steps_is_named_as_in_python():
    """A member that needs more steps than it may take: IntegrationError naming the limit."""
    from fmus.common.dop853 import IntegrationError

    a, k = _batch_call()
    with pytest.raises(IntegrationError, match="needed more than 3 steps"):
        kernel.scheduled(*a, **{**k, "max_steps": 3})


def test_threads_by_default(monkeypatch):
    """Without the setting: the processors this process may run on, at most DEFAULT_THREADS;
    where there is no affinity (not Linux) the processors' count, 1 if unknown."""
    import os as os_module

    monkeypatch.delenv("TAKEOVER_KERNEL_THREADS", raising=False)
    assert kernel.threads() == min(len(os_module.sched_getaffinity(0)), kernel.DEFAULT_THREADS)
    monkeypatch.setattr(os_module, "sched_getaffinity", lambda pid: set(range(20)))
    assert kernel.threads() == kernel.DEFAULT_THREADS
    monkeypatch.delattr(os_module, "sched_getaffinity")
    monkeypatch.setattr(os_module, "cpu_count", lambda: 3)
    assert kernel.threads() == 3
    monkeypatch.setattr(os_module, "cpu_count", lambda: None)
    assert kernel.threads() == 1


def _package_copy(root, libraries):
    """A package ``pkg`` in ``root`` with kernel.py, its source and ``libraries`` (file name ->
    bytes) beside them, as an FMU holds them."""
    common = root / "pkg" / "common"
    common.mkdir(parents=True)
    for init in (root / "pkg" / "__init__.py", common / "__init__.py"):
        init.write_text("")
    for name in ("kernel.py", "riccati_kernel.c", "dop853.py", "chebyshev.py", "errors.py"):
        (common / name).write_bytes((kernel.SOURCE.parent / name).read_bytes())
    for name, data in libraries.items():
        (common / name).write_bytes(data)
    code = "import pkg.common.kernel as k; print(k.available()); print(k.status())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root).stdout
    return out.splitlines()


def test_a_library_that_is_not_the_kernel_is_refused(tmp_path):
    """Under the kernel's name: a file that is no library (OSError) or a library without its
    functions (the master's tick: AttributeError). Not loaded, the Python integration runs, and
    the status names the file and why."""
    from takeover.engine import stepper

    name = kernel.library_name()
    cases = {"garbage": b"not a shared library", "another library": (stepper.NATIVE_OUT / stepper.library_name()).read_bytes()}
    for i, (what, data) in enumerate(cases.items()):
        loaded, how = _package_copy(tmp_path / str(i), {name: data})
        assert loaded == "False", what
        assert f"{tmp_path / str(i) / 'pkg' / 'common' / name} does not load" in how, (what, how)
    loaded, how = _package_copy(tmp_path / "none", {})
    assert loaded == "False" and f"no {name}" in how
    # one that does not load is passed over for the next
    (tmp_path / "next" / "build" / "out" / "native").mkdir(parents=True)
    (tmp_path / "next" / "build" / "out" / "native" / name).write_bytes((stepper.NATIVE_OUT / name).read_bytes())
    loaded, how = _package_copy(tmp_path / "next", {name: b"not a shared library"})
    assert loaded == "True" and f"compiled ({tmp_path / 'next' / 'build' / 'out' / 'native' / name})" in how, how
    # the first that loads: an FMU's own beside its kernel.py, before one in build/out/native above it
    good = (stepper.NATIVE_OUT / name).read_bytes()
    (tmp_path / "both" / "build" / "out" / "native").mkdir(parents=True)
    (tmp_path / "both" / "build" / "out" / "native" / name).write_bytes(good)
    loaded, how = _package_copy(tmp_path / "both", {name: good})
    assert loaded == "True" and f"compiled ({tmp_path / 'both' / 'pkg' / 'common' / name})" in how, how
