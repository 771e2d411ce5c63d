"""The gain maps (fmus/common/gainmap.py): alpha -> (K_A, K_D) and t -> (K_A, K_D) against the
exact solves of tests/game_reference.py (solve_ivp) and scipy's solve_continuous_are."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from fmus.common.gainmap import MAP_TOL, GainMap, ScheduleGainMap
from fmus.common.game import Game
from fmus.common.riccati import solve_infinite
from game_reference import A, B, Bc, Q_A_MAX, Q_D_MAX, T, gain, random_weights, ref_coupled, rel


# --------------------------------------------------------------------- fast path
ALPHAS = np.concatenate(([0.0, 1e-9, 1e-4, 0.5, 1 - 1e-6, 1.0], np.random.default_rng(0).random(8)))


def _check_map(gm, Q_Am, Q_Dm, R_A, R_D, alphas, tol=1e-7):
    for alpha in alphas:
        K_A, K_D = gm(alpha)
        r_A, r_D = ref_coupled((1 - alpha) * Q_Am, alpha * Q_Dm, R_A, R_D)
        for K, r, silent, R in ((K_A, r_A, alpha == 1.0, R_A), (K_D, r_D, alpha == 0.0, R_D)):
            if silent:
                assert not np.any(K)  # an exactly zero gain
            else:
                assert rel(K, gain(r, R)) < tol, alpha


def test_gain_map_default_weights_within_1e7_of_reference():
    # the map's own verification holds it to MAP_TOL (1e-8) against its build solves; measured
    # 6.3e-11 there, and 6.5e-11 against the independent rtol-1e-12 solve_ivp reference
    gm = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T))
    assert gm.max_error <= MAP_TOL
    _check_map(gm, Q_A_MAX, Q_D_MAX, 1.0, 1.0, ALPHAS, tol=MAP_TOL)


def test_gain_map_cache_is_shared_and_keyed_by_the_game():
    """A second map of the same game comes from the process cache, identical to the first;
    any change of the game's data builds a new one."""
    import sys
    from fmus.common import gainmap as game_module
    game_module._GAIN_MAPS.clear()
    first = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T))
    again = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T))
    assert (first.from_cache, again.from_cache) == (False, True)
    assert sys._takeover_gain_maps is game_module._GAIN_MAPS  # shared by every copy in the process
    for alpha in np.linspace(0.0, 1.0, 37):
        for k1, k2 in zip(first(alpha), again(alpha)):
            assert np.array_equal(k1, k2)
    other = GainMap(Game(A, B, B, Q_A_MAX, np.asarray(Q_D_MAX) * 1.01, 1.0, 1.0, T))
    assert not other.from_cache
    assert not np.allclose(other(0.5)[1], first(0.5)[1])
    assert not GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, 1.2 * T)).from_cache


def test_process_caches_keep_the_most_recently_used():
    """A process cache holds at most its size: the least recently used entry leaves (a read
    makes an entry the most recent), never the one just stored."""
    import collections
    from fmus.common.gainmap import cache_get, cache_put
    cache = collections.OrderedDict()
    for k in range(3):
        cache_put(cache, k, str(k), size=3)
    assert cache_get(cache, 0) == "0"  # 0 is now the most recent: 1 is the oldest
    cache_put(cache, 3, "3", size=3)
    assert list(cache) == [2, 0, 3] and cache_get(cache, 1) is None
    cache_put(cache, 4, "4", size=3)
    assert list(cache) == [0, 3, 4]


def test_the_solver_digest_covers_the_compiled_kernel(tmp_path):
    """The process cache's key holds a digest of the solver's sources: a copy of fmus/common
    whose kernel source, kernel loader or interpolation differs by a comment has another digest
    (so an FMU built from it never reuses this copy's maps), and an unchanged copy the same."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path
    from fmus.common import gainmap
    digests = []
    for i, changed in enumerate((None, "riccati_kernel.c", "kernel.py", "chebyshev.py")):
        root = tmp_path / str(i)
        shutil.copytree(Path(gainmap.__file__).parent, root / "pkg" / "common",
                        ignore=shutil.ignore_patterns("__pycache__", "*.so"))
        (root / "pkg" / "__init__.py").write_text("")
        if changed:
            with open(root / "pkg" / "common" / changed, "a") as f:
                f.write("\n/* changed */\n" if changed.endswith(".c") else "\n# changed\n")
        code = "import pkg.common.gainmap as g; print(g._SOLVER_DIGEST.hex())"
        digests.append(subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True,
                                      check=True).stdout.strip())
    assert digests[0] == gainmap._SOLVER_DIGEST.hex()
    assert len(set(digests)) == 4, digests


@pytest.mark.parametrize("seed", [11, 12])
def test_gain_map_random_user_weights(seed):
    Q_Am, Q_Dm, R_A, R_D = random_weights(seed)
    gm = GainMap(Game(A, B, B, Q_Am, Q_Dm, R_A, R_D, 2.3))
    for alpha in np.random.default_rng(seed).random(4):
        K_A, K_D = gm(alpha)
        r_A, r_D = ref_coupled((1 - alpha) * Q_Am, alpha * Q_Dm, R_A, R_D, T=2.3)
        assert rel(K_A, gain(r_A, R_A)) < 1e-7 and rel(K_D, gain(r_D, R_D)) < 1e-7


def test_gain_map_stiff_weights_still_exact():
    """Heavy weights (a fast closed loop, the gain bends sharply near alpha = 0: the map
    needs pieces or a high degree) and a longer horizon."""
    Q_Am, Q_Dm = np.diag([0, 0, 0, 50.0, 0, 0]), np.diag([0, 0, 200.0, 30.0, 0, 0])
    gm = GainMap(Game(A, B, B, Q_Am, Q_Dm, 0.2, 0.1, 3.0))
    assert gm.pieces > 1 or gm.degree > 26  # more than one piece of the first level
    for alpha in (0.003, 0.03, 0.5, 0.97):
        K_A, K_D = gm(alpha)
        r_A, r_D = ref_coupled((1 - alpha) * Q_Am, alpha * Q_Dm, 0.2, 0.1, T=3.0)
        assert rel(K_A, gain(r_A, 0.2)) < 1e-7 and rel(K_D, gain(r_D, 0.1)) < 1e-7


def test_gain_map_infinite_matches_care_at_endpoints_and_residual_inside():
    gm = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T), mode="infinite")
    K_A, K_D = gm(0.0)
    assert rel(K_A, gain(solve_continuous_are(A, Bc, Q_A_MAX, np.eye(1)))) < 1e-9 and not np.any(K_D)
    K_A, K_D = gm(1.0)
    assert rel(K_D, gain(solve_continuous_are(A, Bc, Q_D_MAX, np.eye(1)))) < 1e-9 and not np.any(K_A)
    for alpha in (0.123, 0.5, 0.91):
        K_A, K_D = gm(alpha)
        P_A, P_D = solve_infinite(A, B, B, (1 - alpha) * Q_A_MAX, alpha * Q_D_MAX, 1.0, 1.0)
        assert rel(K_A, gain(P_A)) < 1e-8 and rel(K_D, gain(P_D)) < 1e-8


def step_schedule(s):
    return 1.0 if 3.0 <= s else 0.0


def test_schedule_gain_map_cache_is_keyed_by_the_game_and_the_schedules_name():
    """A scheduled map with a name for its schedule (the players give their transition's
    parameters) is cached like the frozen ones: the second of the same game and name is the
    first's, the same numbers to the bit before, inside and after the window; another name
    (t_E moved), another game or no name at all builds its own. Through the players: the
    DriverPlayer's core reuses the AdasPlayer's map of the same run."""
    from fmus.common import gainmap as game_module
    from fmus.common.player import PlayerCore, PlayerParams
    from fmus.common.transition import TransitionParams

    game_module._GAIN_MAPS.clear()
    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    first = ScheduleGainMap(game, step_schedule, (3.0,), schedule_id="step at 3")
    again = ScheduleGainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T), step_schedule, (3.0,), schedule_id="step at 3")
    assert (first.from_cache, again.from_cache) == (False, True) and again.n_solves == first.n_solves
    for t in np.linspace(first.t_lo - 0.5, first.t_hi + 0.5, 41):
        for k1, k2 in zip(first(t), again(t)):
            assert np.array_equal(k1, k2), t
    assert not ScheduleGainMap(game, step_schedule, (3.0,), schedule_id="another").from_cache
    assert not ScheduleGainMap(game, step_schedule, (3.0,)).from_cache  # a callable without a name
    assert not ScheduleGainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 2.0, T), step_schedule, (3.0,),
                               schedule_id="step at 3").from_cache
    params, linear = PlayerParams(solver=2), TransitionParams(strategy=1)
    adas, driver = PlayerCore("A", params, transition=linear), PlayerCore("D", params, transition=linear)
    assert (adas.schedule_map.from_cache, driver.schedule_map.from_cache) == (False, True)
    other = PlayerCore("D", params, transition=TransitionParams(strategy=1, t_E=7.0))
    assert not other.schedule_map.from_cache
    assert not np.allclose(other.schedule_map(6.0)[1], driver.schedule_map(6.0)[1])


def test_schedule_gain_map_step_transition():
    """A jump of alpha inside the horizon: the gains anticipate the takeover. Every piece is
    interpolated (none solved exactly at each call, which would hide a wrong interpolant)."""
    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    sm = ScheduleGainMap(game, step_schedule, (3.0,))
    assert sm.n_exact == 0
    for t in (0.5, 1.8, 2.5, 2.99, 3.0, 4.0):
        K_A, K_D = sm(t)
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=step_schedule, t0=t, breaks=(3.0,))
        scale_A, scale_D = 1e-2 * 45.0, 1e-2 * 59.0  # the measure's floor: 1 % of the largest gain
        assert np.abs(K_A - gain(r_A)).max() <= 1e-7 * max(np.abs(gain(r_A)).max(), scale_A)
        assert np.abs(K_D - gain(r_D)).max() <= 1e-7 * max(np.abs(gain(r_D)).max(), scale_D)
    assert np.any(sm(2.5)[1])  # the driver acts before t_S: the horizon sees its authority
    assert not np.any(sm(1.4)[1])  # ... but not before t_S - T


def test_piecewise_interpolant_of_a_boundary_layer_is_within_its_tolerance():
    """A function with a layer of width 1/3000 at one end (as a scheduled gain has where a
    breakpoint of alpha nears the horizon's start) needs pieces cut towards the layer; a child
    piece is checked at its parent's solves inside it and at two fresh points next to its ends.
    The interpolant is within its tolerance of the function everywhere (2001 points), not only
    where it was checked. Its largest error lies at the layer's end, so each cut is at CHASE
    (1/5) of the piece from there: the layer is reached in fewer rounds and solves than by
    halving (measured: 210 solves in 4 rounds, 3 pieces, against 384 in 7 and 6 halved)."""
    from fmus.common import gainmap
    from fmus.common.gainmap import _Piecewise

    def f(x):
        return np.stack((np.exp(-3000.0 * (1.0 - x)), np.cos(3.0 * x)), axis=1)

    rounds = []

    def solve(requests):
        rounds.append(len(requests))
        return [f(a + (b - a) * 0.5 * (u + 1.0)) for _, a, b, u in requests]

    err = lambda approx, exact, kind: np.abs(approx - exact).max(axis=1)
    x = np.linspace(0.0, 1.0, 2001)
    built = {}
    for chase in (0.5, gainmap.CHASE):  # halving, then the cut near the layer
        rounds.clear()
        it = _Piecewise(solve, 0.0, 1.0, err, 1e-8, m0=27, m_max=81, chase=chase)
        approx = np.array([it.basis(it.piece(v), it.plain_u(it.piece(v), v)) @ it.coeffs[it.piece(v)] for v in x])
        assert np.abs(approx - f(x)).max() <= 1e-8 and it.n_exact == 0  # measured 1.3e-13 / 2.4e-13
        inner = np.array(it.breaks[1:-1])  # each cut at `chase` of the piece from x = 1: 1 - chase^k
        assert len(inner) >= 2 and np.allclose(inner, 1.0 - chase ** np.arange(1, len(inner) + 1), rtol=0, atol=1e-15)
        built[chase] = (it, len(rounds))
    (halved, r_half), (chased, r_chase) = built[0.5], built[gainmap.CHASE]
    assert chased.n_solves < 0.6 * halved.n_solves and r_chase < r_half


def test_piecewise_halves_a_piece_whose_largest_error_is_inside():
    """Cutting near an end is for a layer at that end: a piece whose largest error lies inside
    (a bump at the middle of [0, 1], width 0.02) is halved, so its first cut is at 0.5 however
    small ``chase`` is, and the interpolant is within its tolerance (2001 points)."""
    from fmus.common.gainmap import _Piecewise

    def f(x):
        return np.stack((1.0 / (1.0 + ((x - 0.5) / 0.02) ** 2), np.cos(3.0 * x)), axis=1)

    def solve(requests):
        return [f(a + (b - a) * 0.5 * (u + 1.0)) for _, a, b, u in requests]

    err = lambda approx, exact, kind: np.abs(approx - exact).max(axis=1)
    it = _Piecewise(solve, 0.0, 1.0, err, 1e-8, m0=27, m_max=81, chase=0.2)
    assert 0.5 in it.breaks and it.n_exact == 0, it.breaks
    x = np.linspace(0.0, 1.0, 2001)
    approx = np.array([it.basis(it.piece(v), it.plain_u(it.piece(v), v)) @ it.coeffs[it.piece(v)] for v in x])
    assert np.abs(approx - f(x)).max() <= 1e-8


def test_schedule_map_steps_the_drivers_stretch_alone_at_its_own_rate(monkeypatch, python_integration):
    """The scheduled map tells its solves the schedule's value after the last breakpoint (1):
    there the ADAS is silent (its P exactly 0) and a weak driver's stretch is stepped at the
    driver's rate, not a strong ADAS's (R_A = 0.05 on the steering rate: the pair's rate about
    1000 1/s, the driver's alone 15; a 0.8 s horizon). Counted: fewer member evaluations than the
    same map built without it (measured 828 k -> 621 k), the same gains to the maps' tolerance.
    Counted in the Python integration (the compiled one takes its steps: tests/fmus/test_kernel.py)."""
    from fmus.common import gainmap, riccati

    counts = []
    integrate, solve = riccati.dop853, gainmap.solve_scheduled_batch

    def counted(fun, *args, **kwargs):
        def f(t, y, idx=None, seg=None):
            counts[-1] += 1 if idx is None else len(idx)
            return fun(t, y) if idx is None else fun(t, y, idx, seg)
        return integrate(f, *args, **kwargs)

    monkeypatch.setattr(riccati, "dop853", counted)
    def ramp(s):  # the linear takeover from 3 to 8 s
        return np.clip((np.asarray(s, float) - 3.0) / 5.0, 0.0, 1.0)

    game = Game(A, B, B, np.diag([0, 0, 0, 5.0, 0, 20.0]), Q_D_MAX, 0.05, 10.0, 0.8)
    maps = []
    for after_known in (True, False):
        if not after_known:
            monkeypatch.setattr(gainmap, "solve_scheduled_batch", lambda *a, **k: solve(*a, **{**k, "after": None}))
        counts.append(0)
        maps.append(ScheduleGainMap(game, ramp, (3.0, 8.0)))
    assert counts[0] < 0.85 * counts[1], counts
    full = riccati.full_authority(game.A, game.B_A, game.B_D, game.Q_A_max, game.Q_D_max, game.R_A, game.R_D, game.T)
    for t in np.linspace(maps[0].t_lo, maps[0].t_hi, 23):  # each gain by the maps' measure
        for k0, k1, size in zip(maps[0](t), maps[1](t), full.gains):
            assert np.abs(k0 - k1).max() <= 1e-7 * max(np.abs(k1).max(), 1e-2 * size), t


def test_schedule_map_cuts_towards_a_layer_where_the_step_enters_the_horizon():
    """A game drawn by test_properties (draw 77, rounded; its tiny weights dropped): the ADAS
    weighs only the steering angle, the driver only the lateral position, at 44 m/s with a
    3 s horizon. Where the step of alpha just enters the horizon's end (t = t_S - T + eps),
    the driver's gain rises from 0 to 9.5 within eps = 1e-3 (y is a double integrator nobody
    weights before t_S): a layer at the map's left end. The map's largest errors lie there, so
    its cuts are at CHASE of each piece from it (t_lo + T CHASE^k; the piece left over is cut
    near t_S, where the step nears the horizon's start): 460 solves, 6 pieces, where halving
    took 728 and 11. Inside the layer the map is within 1e-7 of the independent solve_ivp
    reference (measured at most 1.1e-9), by the map's own measure."""
    from fmus.common import gainmap
    from fmus.common.vehicle_data import VehicleParams

    A, B = VehicleParams(M=1070.0, Jz=3126.0, lf=0.45, lr=1.117, Cf=87613.0, Cr=128405.0, i_s=16.16,
                         Js=0.02, Cs=1.365, Ds=0.153, v=44.0).matrices()
    Q_A, Q_D = np.diag([0, 0, 0, 0, 26.6, 0.0]), np.diag([0, 0, 0, 47.5, 0, 0.0])
    R_A, R_D, T, t_S = 16.9, 1.57, 2.58, 0.25

    def step(s):
        return (np.asarray(s) >= t_S).astype(float)

    sm = ScheduleGainMap(Game(A, B, B, Q_A, Q_D, R_A, R_D, T), step, (t_S,))
    assert (sm.t_lo, sm.t_hi) == pytest.approx((t_S - T, t_S))
    cuts = np.array(sm._interp.breaks[1:-1]) - sm.t_lo
    chased = T * gainmap.CHASE ** np.arange(1, 5)
    assert np.all(np.min(np.abs(cuts[:, None] - chased[None, :]), axis=0) < 1e-12), cuts
    Bc = np.asarray(B, float).reshape(6, 1)
    full = [np.abs(Bc.T @ P).max() / R for P, R in
            ((ref_coupled(Q_A, 0 * Q_D, R_A, R_D, T=T, system=(A, B))[0], R_A),
             (ref_coupled(0 * Q_A, Q_D, R_A, R_D, T=T, system=(A, B))[1], R_D))]
    for eps in (1e-5, 1e-4, 3e-4, 1e-3, 1e-2, 0.3):
        refs = ref_coupled(Q_A, Q_D, R_A, R_D, T=T, alpha_of=step, t0=sm.t_lo + eps, breaks=(t_S,), system=(A, B))
        for K, P, R, size in zip(sm(sm.t_lo + eps), refs, (R_A, R_D), full):
            g = (Bc.T @ P)[0] / R
            assert np.abs(K - g).max() <= 1e-7 * max(np.abs(g).max(), 1e-2 * size), eps


def test_a_near_miss_gets_a_few_more_nodes_and_is_within_its_tolerance():
    """A piece just missing its tolerance at 27 nodes (a Runge function with poles at +-2.5i on
    [-4, 4]: 27 nodes are about 1e-7 off) gets the level its convergence predicts (35 fresh
    nodes, checked at the 27-level's solves), not the nested 81: 77 solves instead of 121. The
    interpolant is within its tolerance everywhere (2001 points; measured 1.1e-9)."""
    from fmus.common.gainmap import _Piecewise

    def f(x):
        return np.stack((1.0 / (1.0 + (x / 2.5) ** 2), np.cos(3.0 * x)), axis=1)

    def solve(requests):
        return [f(a + (b - a) * 0.5 * (u + 1.0)) for _, a, b, u in requests]

    err = lambda approx, exact, kind: np.abs(approx - exact).max(axis=1)
    it = _Piecewise(solve, -4.0, 4.0, err, 1e-8, m0=27, m_max=81)
    assert len(it.coeffs) == 1 and 27 < len(it.coeffs[0]) < 40 and it.n_solves < 90
    x = np.linspace(-4.0, 4.0, 2001)
    approx = np.array([it.basis(0, it.plain_u(0, v)) @ it.coeffs[0] for v in x])
    assert np.abs(approx - f(x)).max() <= 1e-8


def test_infinite_map_where_one_player_alone_cannot_stabilise():
    """The driver weights the heading but not the lateral position: alone (alpha = 1) it
    leaves y's integrator undetectable, and the ADAS's normalised gain grows like
    (1 - alpha)^-1/2. The map resolves that end in its own variable (no error, no exact
    fallback); near the end it matches scipy's single-player ARE of the driver against the
    coupled Newton solve, and at alpha = 1 the ADAS's gain is exactly zero."""
    Q_Am, Q_Dm = np.diag([0, 0, 0, 5.0, 0, 0]), np.diag([0, 0, 20.0, 0, 0, 0])
    gm = GainMap(Game(A, B, B, Q_Am, Q_Dm, 1.0, 1.0, T), mode="infinite")
    assert gm.n_exact == 0 and gm.max_error <= MAP_TOL  # measured 4.6e-11
    for alpha in (0.3, 0.9, 0.999, 1 - 1e-6, 1 - 1e-9):
        K_A, K_D = gm(alpha)
        P_A, P_D = solve_infinite(A, B, B, (1 - alpha) * Q_Am, alpha * Q_Dm, 1.0, 1.0)
        # the fading ADAS: measured against 1e-3 of its largest gain on the end piece
        assert np.abs(K_A - gain(P_A)).max() < 1e-7 * max(np.abs(gain(P_A)).max(), 1e-3), alpha
        assert rel(K_D, gain(P_D)) < 1e-7, alpha
    K_A, K_D = gm(1.0)
    assert not np.any(K_A)
    # the limit: the driver's gain tends to its own (non-stabilising, minimal) ARE solution
    P_lim = solve_continuous_are(A + 1e-9 * np.eye(6) * 0, Bc, Q_Dm + 1e-12 * np.eye(6), np.eye(1))
    assert rel(K_D, gain(P_lim)) < 1e-3


def test_infinite_map_whose_refined_end_nodes_defeat_newton():
    """A game drawn by benchmarks/bench_game.py that failed to build: its alpha = 0 end piece,
    refined to 81 nodes in the variable (w / W)^(1/4), asks for the driver's authority 7e-25,
    where Newton's method cannot meet its tolerance. Such points now mark their piece
    unresolved (split, or solved exactly), never the whole map. Checked independently: at any
    alpha each player's gain is its best response to the other's (scipy's single-player ARE
    of the system closed by the other player), the defining property of a feedback Nash pair."""
    from fmus.common.player import PlayerCore, PlayerParams
    from fmus.common.vehicle_data import VehicleParams, vehicle_matrices

    vehicle = VehicleParams(M=1206.5222193789082, Jz=1439.7355440771553, v=34.99272701168772,
                            lf=1.6872528953602872, lr=0.9866123873477748, Cf=50869.689924770784,
                            Cr=131774.35911760386, i_s=13.178249540490189, Js=0.027506371567256854,
                            Cs=0.9548558607414231, Ds=0.4685570106598555)
    Q_Am = (4.508826704772156, 0.0, 0.0, 0.0, 0.0, 11.49596394901149)
    Q_Dm = (0.0, 48.72590776068834, 30.773736647889482, 7.53310047790664, 19.226176391541966, 0.0)
    R_A, R_D = 0.9599598389238705, 3.738255055830304
    core = PlayerCore("D", PlayerParams(vehicle=vehicle, Q_A_max=Q_Am, Q_D_max=Q_Dm, R_A=R_A, R_D=R_D,
                                         T_horizon=0.8417836758046251, solver=1))
    gm = core.gain_map
    Am, Bm = vehicle_matrices(vehicle)
    Bm = np.asarray(Bm, float).reshape(6, 1)
    alphas = (1e-6, 0.01, 0.3, 0.7, 0.99, 1 - 1e-6)
    errors, sizes = {"A": [], "D": []}, {"A": [], "D": []}
    for alpha in alphas:
        K_A, K_D = (np.asarray(k, float).reshape(1, 6) for k in gm(alpha))
        for name, K, K_other, Q, R in (("A", K_A, K_D, (1 - alpha) * np.diag(Q_Am), R_A),
                                       ("D", K_D, K_A, alpha * np.diag(Q_Dm), R_D)):
            P = solve_continuous_are(Am - Bm @ K_other, Bm, Q, np.array([[R]]))
            best = (Bm.T @ P) / R
            errors[name].append(np.abs(K - best).max())
            sizes[name].append(np.abs(best).max())
    for name in "AD":  # relative, a fading player's against 1e-3 of its largest gain (the map's measure)
        floor = 1e-3 * max(sizes[name])
        rel_err = [e / max(s, floor) for e, s in zip(errors[name], sizes[name])]
        assert max(rel_err) < 1e-7, (name, rel_err)


# --------------------------------------------------------------- the maps' other paths
def test_each_players_own_gain_is_its_part_of_the_pair():
    """``gain_A`` and ``gain_D`` (a player evaluates only its own gain) are the map's pair,
    to the bit, inside pieces and at alpha = 0 and 1 (where the silent player's is 0)."""
    gm = GainMap(Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T))
    for alpha in (0.0, 0.2, 0.5, 0.77, 1.0):
        K_A, K_D = gm(alpha)
        assert np.array_equal(gm.gain_A(alpha), K_A) and np.array_equal(gm.gain_D(alpha), K_D), alpha


@pytest.mark.parametrize("piece", [0, -1])
def test_a_piece_without_coefficients_is_solved_exactly(piece):
    """A piece no interpolant resolved is solved exactly at each call: a map whose cached data
    has its first (last) piece's coefficients removed says so (``exact_at_ends``) and gives
    there the solve_ivp reference's gains (each player's own gain the same), and the
    interpolant's elsewhere."""
    from fmus.common import gainmap as gainmap_module

    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    gm = GainMap(game)
    data = gm._interp.data()
    data["coeffs"][piece] = None
    pieces = len(data["coeffs"])
    gainmap_module._GAIN_MAPS[gm.key] = data
    try:
        exact = GainMap(game)
    finally:
        gainmap_module._GAIN_MAPS.pop(gm.key, None)
    assert exact.from_cache and exact.n_exact == 1
    assert exact.exact_at_ends == ((True, pieces == 1) if piece == 0 else (pieces == 1, True))
    lo, hi = data["breaks"][piece % pieces], data["breaks"][piece % pieces + 1]
    alpha = lo + 0.3 * (hi - lo)
    r_A, r_D = ref_coupled((1 - alpha) * Q_A_MAX, alpha * Q_D_MAX)
    K_A, K_D = exact(alpha)
    assert rel(K_A, gain(r_A)) < 1e-9 and rel(K_D, gain(r_D)) < 1e-9  # the exact solve: rtol 1e-12
    assert np.array_equal(exact.gain_A(alpha), K_A) and np.array_equal(exact.gain_D(alpha), K_D)


def test_two_input_players_get_matrix_gains():
    """Players with two inputs: B_i = [b, b] with R_i = 2 I is the single-input game of b with
    R_i = 1 (B R^-1 B' the same), whose gain is split evenly over both inputs: K_i = [k/2; k/2]
    (2 x 6) against the solve_ivp reference, for the frozen and the scheduled map."""
    B2 = np.column_stack((B, B))
    game = Game(A, B2, B2, Q_A_MAX, Q_D_MAX, 2.0 * np.eye(2), 2.0 * np.eye(2), T)
    gm = GainMap(game)
    for alpha in (0.25, 0.8):
        K_A, K_D = gm(alpha)
        r_A, r_D = ref_coupled((1 - alpha) * Q_A_MAX, alpha * Q_D_MAX)
        assert K_A.shape == K_D.shape == (2, 6)
        for K, r in ((K_A, r_A), (K_D, r_D)):
            assert rel(K, np.vstack((gain(r), gain(r))) / 2.0) < 1e-7, alpha
    sm = ScheduleGainMap(game, step_schedule, (3.0,))
    assert sm.n_exact == 0
    for t in (1.0, 2.5, 3.5):
        K_A, K_D = sm(t)
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=step_schedule, t0=t, breaks=(3.0,))
        assert K_A.shape == K_D.shape == (2, 6)
        for K, r, size in ((K_A, r_A, 45.0), (K_D, r_D, 59.0)):
            half = np.vstack((gain(r), gain(r))) / 2.0
            assert np.abs(K - half).max() <= 1e-7 * max(np.abs(half).max(), 1e-2 * size / 2.0), t


def ramp_schedule(s):
    return min(1.0, max(0.0, (s - 2.0) / 4.0))


def test_schedule_gain_map_of_a_ramp_before_inside_and_after():
    """A linear takeover from t_S = 2 to t_E = 6 (two breakpoints, each a kink of K(t) there and
    T before): the constant gains before t_S - T (alpha 0 over the whole horizon) and from t_E
    (alpha 1), and the interpolated ones in between, against the solve_ivp reference."""
    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    sm = ScheduleGainMap(game, ramp_schedule, (2.0, 6.0))
    assert (sm.t_lo, sm.t_hi) == (2.0 - T, 6.0) and sm.n_exact == 0  # every piece interpolated
    for t in (0.0, 0.5, 1.0, 2.0, 3.7, 4.5, 5.0, 6.0, 8.0):
        K_A, K_D = sm(t)
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=ramp_schedule, t0=t, breaks=(2.0, 6.0))
        for K, r, size in ((K_A, r_A, 45.0), (K_D, r_D, 59.0)):
            assert np.abs(K - gain(r)).max() <= 1e-7 * max(np.abs(gain(r)).max(), 1e-2 * size), t


def test_schedule_gain_map_covers_the_runs_times_only(monkeypatch):
    """With the run's ``span``, the interpolant covers only the times the run can ask for: a
    run from 0 of a ramp from t_S = 1 (T = 1.5, so the gain moves from -0.5 on) that stops at
    4.5, before t_E = 6. Inside, the gains are those of the map over all times (both within
    their tolerance of the solve_ivp reference); outside the covered range (a host that goes
    back before its start) each call is the exact solve; fewer solves are needed. A run that
    starts after t_E asks for the constant gain alone: the two constant ends are all it
    solves, and a call inside the transition is still the exact solve."""
    def ramp(s):
        return min(1.0, max(0.0, (s - 1.0) / 5.0))

    game = Game(A, B, B, Q_A_MAX, Q_D_MAX, 1.0, 1.0, T)
    full = ScheduleGainMap(game, ramp, (1.0, 6.0))
    run = ScheduleGainMap(game, ramp, (1.0, 6.0), span=(0.0, 4.5))
    assert (run.t_lo, run.t_hi) == (full.t_lo, full.t_hi) == (1.0 - T, 6.0)
    assert run.covered == pytest.approx((0.0, 4.5), abs=1e-8) and full.covered == (1.0 - T, 6.0)
    assert run.n_exact == full.n_exact == 0
    assert run.n_solves < full.n_solves  # measured: 80 against 120 (two pieces of 27 nodes, not three)

    def within(K_pair, t, tol=1e-7):
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=ramp, t0=t, breaks=(1.0, 6.0))
        return all(np.abs(K - gain(r)).max() <= tol * max(np.abs(gain(r)).max(), 1e-2 * size)
                   for K, r, size in zip(K_pair, (r_A, r_D), (45.0, 59.0)))

    exact, solved = run._exact, []
    monkeypatch.setattr(run, "_exact", lambda ts: solved.extend(ts) or exact(ts))
    # the run's times, its ends a rounding outside included (a host's clock), are interpolated
    for t in (np.nextafter(0.0, -1.0), 0.0, 0.7, 1.0, 2.2, 3.1, 4.5, np.nextafter(4.5, 5.0)):
        assert within(run(t), t), t
        assert all(np.abs(a - b).max() <= 2e-8 * max(np.abs(b).max(), 0.45) for a, b in zip(run(t), full(t)))
    assert solved == []
    for t in (-0.3, 5.2):  # not the run's: the exact solve at each call
        assert within(run(t), t), t
    assert solved == [-0.3, 5.2]
    for t in (-2.0, 7.0):  # the constant ends
        assert all(np.array_equal(a, b) for a, b in zip(run(t), full(t)))

    late = ScheduleGainMap(game, ramp, (1.0, 6.0), span=(6.5, None))
    assert late.covered is None and late.n_solves == 2 and late.pieces == [] and late.n_exact == 0
    assert late.max_error == 0.0  # nothing interpolated
    assert all(np.array_equal(a, b) for a, b in zip(late(6.5), full(6.5)))
    assert within(late(3.0), 3.0)


def test_piecewise_coefficients_are_numpys_chebyshev_interpolant():
    """One piece of 9 first-kind nodes: its coefficients are those of numpy's interpolant of
    degree 8 at the first-kind points (``chebinterpolate``), the degree reported 8, the solves
    reported those the function was asked for."""
    from fmus.common.gainmap import _Piecewise

    def f(x):
        return np.stack((np.cos(x), np.exp(x)), axis=1)

    asked = [0]

    def solve(requests):
        asked[0] += sum(len(u) for _, _, _, u in requests)
        return [f(a + (b - a) * 0.5 * (u + 1.0)) for _, a, b, u in requests]

    err = lambda approx, exact, kind: np.abs(approx - exact).max(axis=1)
    it = _Piecewise(solve, -1.0, 1.0, err, 1e-4, m0=9, m_max=81)
    assert len(it.coeffs) == 1 and it.degree == 8 and it.n_solves == asked[0]  # the solves it asked for
    for j, g in enumerate((np.cos, np.exp)):
        np.testing.assert_allclose(it.coeffs[0][:, j], np.polynomial.chebyshev.chebinterpolate(g, 8), atol=1e-14)
