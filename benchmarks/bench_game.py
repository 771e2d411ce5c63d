"""Benchmark: the cost of a new game (a new driver) and the accuracy of its gain map.

    .venv/bin/python benchmarks/bench_game.py                  # 6 random drivers per solver mode
    .venv/bin/python benchmarks/bench_game.py --n 16           # more
    .venv/bin/python benchmarks/bench_game.py --before main    # and the solver of a git revision,
                                                               # side by side (same parameter sets)
    .venv/bin/python benchmarks/bench_game.py --paper-vehicle  # random drivers on the paper's vehicle
                                                               # (a population study's games)
    .venv/bin/python benchmarks/bench_game.py --strategy sigmoid   # the scheduled horizon's transition
                                                               # (default linear)

For random parameter sets in the documented ranges (vehicle data x0.5-2 of the paper's,
v 10-50 m/s, each weight 0 or 0-50, R 0.05-20, horizon 0.3-3 s) it builds the players'
gain map from scratch (the process cache cleared) for the receding finite horizon, the
infinite horizon and the scheduled horizon (a sigmoid transition), and prints the median and
the largest build time, how many sets failed, and the largest gain error of the maps
against the exact solve (rtol 1e-12, through the public ``Game`` methods) at 7 random alphas
(or times) per set: relative per player, the fading player of an end piece measured against
1e-3 of its largest gain as the map does; for the receding horizon also against scipy's
solve_ivp on the plain equations (rtol 1e-13) at 3 more alphas, a reference that shares no
code with the solver. Every set is a new game, so no process cache helps.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from revision import measure_at, solver_root  # noqa: E402  (benchmarks/revision.py)

sys.path.insert(0, solver_root())  # --root DIR: the solver (fmus/) of another revision, for --before

from fmus.common.player import PlayerCore, PlayerParams, transition_schedule  # noqa: E402
from fmus.common.transition import TransitionParams  # noqa: E402
from fmus.common.vehicle_data import VehicleParams  # noqa: E402

sys.path.insert(1, str(ROOT / "tests"))
from game_reference import ref_coupled  # noqa: E402  (the tests' independent reference)

VEHICLE = dict(M=1600.0, Jz=1800.0, lf=0.9, lr=1.7, Cf=45000.0, Cr=75000.0, i_s=16.0, Js=0.04, Cs=1.1, Ds=0.3)


def draw(rng, solver: int, paper_vehicle: bool = False) -> PlayerParams:
    veh = {k: v * rng.uniform(0.5, 2.0) for k, v in VEHICLE.items()}
    veh["v"] = rng.uniform(10, 50)
    weights = lambda: tuple(float(x) for x in rng.uniform(0, 50, 6) * (rng.random(6) < 0.6))
    vehicle = VehicleParams() if paper_vehicle else VehicleParams(**veh)  # the same draws of the rest
    return PlayerParams(vehicle=vehicle, Q_A_max=weights(), Q_D_max=weights(),
                        R_A=float(rng.uniform(0.05, 20)), R_D=float(rng.uniform(0.05, 20)),
                        T_horizon=float(rng.uniform(0.3, 3)), solver=solver)


def error(K, ref, floor):
    s = max(np.abs(ref).max(), floor)
    return np.abs(K - ref).max() / s if s > 0 else np.abs(K).max()


def gain_error(core: PlayerCore, rng, transition) -> float:
    game, worst = core.game, 0.0
    if core.schedule_map is not None:
        sm = core.schedule_map
        schedule, breakpoints = transition_schedule(transition)
        ts = rng.uniform(sm.t_lo, sm.t_hi, 7)
        exact = np.vstack([np.hstack(game.gains_from_P(*game.solve_scheduled(t, schedule, breakpoints)))
                           for t in ts])  # the exact scheduled solves
        scale = np.abs(exact).max(axis=0)
        d = game.n
        for t, ref in zip(ts, exact):
            K = np.hstack(sm(t))
            worst = max(worst, error(K[:d], ref[:d], 1e-2 * scale[:d].max()),
                        error(K[d:], ref[d:], 1e-2 * scale[d:].max()))
        return worst
    gm = core.gain_map
    refs = [(a, game.gains(a, gm.mode)) for a in rng.uniform(0, 1, 7)]
    floor_A = 1e-3 * max(np.abs(r[0]).max() for _, r in refs)
    floor_D = 1e-3 * max(np.abs(r[1]).max() for _, r in refs)
    for a, (r_A, r_D) in refs:
        K_A, K_D = gm(a)
        worst = max(worst, error(K_A, r_A, floor_A), error(K_D, r_D, floor_D))
    return worst


def solve_ivp_gains(game, alpha):
    """The frozen-horizon gains at ``alpha`` from the plain equations with scipy's solve_ivp
    (rtol 1e-13; tests/game_reference.py): a reference independent of the project's integrator."""
    P_A, P_D = ref_coupled((1 - alpha) * game.Q_A_max, alpha * game.Q_D_max, game.R_A, game.R_D, T=game.T,
                           S_A=(1 - alpha) * game.S_A_max, S_D=alpha * game.S_D_max,
                           system=(game.A, game.B_A), rtol=1e-13, atol=1e-18)
    return game.gains_from_P(P_A, P_D)


def independent_error(core: PlayerCore, rng) -> float:
    """Receding horizon only: the map's largest relative gain error against solve_ivp at 3 alphas."""
    worst = 0.0
    for a in rng.uniform(0, 1, 3):
        for K, ref in zip(core.gain_map(a), solve_ivp_gains(core.game, a)):
            worst = max(worst, error(K, ref, 0.0))
    return worst


MODES = ((0, "receding finite"), (1, "infinite"), (2, "scheduled"))


def measure(n: int, verbose: bool = True, paper_vehicle: bool = False, strategy: str = "linear") -> dict:
    """Per mode: build times, failures, exact-fallback pieces, largest gain error."""
    transition = TransitionParams(strategy=strategy)
    out = {}
    for solver, name in MODES:
        rng = np.random.default_rng(100 + solver)
        times, errors, failed, exact_pieces, independent = [], [], 0, 0, []
        for _ in range(n):
            params = draw(rng, solver, paper_vehicle)
            t0 = time.perf_counter()
            try:
                core = PlayerCore("D", params, transition=transition if solver == 2 else None)
            except Exception as e:  # a failure is a figure here, not a crash
                failed += 1
                if verbose:
                    print(f"  {name}: failed: {type(e).__name__}: {e}", file=sys.stderr)
                continue
            times.append(time.perf_counter() - t0)
            m = core.schedule_map or core.gain_map
            exact_pieces += getattr(m, "n_exact", 0)
            errors.append(gain_error(core, rng, transition))
            if solver == 0:
                independent.append(independent_error(core, rng))
        out[name] = dict(times=times, errors=errors, failed=failed, exact=exact_pieces, independent=independent)
    return out


def line(label: str, r: dict, n: int) -> str:
    if not r["times"]:
        return f"  {label:24s}: every set failed"
    return (f"  {label:24s}: median {statistics.median(r['times']):6.2f} s, max {max(r['times']):6.2f} s; "
            f"failed {r['failed']}/{n}; exact-fallback pieces {r['exact']}; "
            f"largest gain error vs the exact solve {max(r['errors']):.1e}"
            + (f", vs solve_ivp {max(r['independent']):.1e}" if r.get("independent") else ""))


def before(rev: str, n: int, paper_vehicle: bool = False, strategy: str = "linear") -> dict:
    """:func:`measure` with the solver of git revision ``rev`` (its fmus/ in a temporary dir)."""
    return measure_at(rev, __file__, ["--n", n, "--strategy", strategy] + (["--paper-vehicle"] if paper_vehicle else []))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=6, help="random parameter sets per mode")
    parser.add_argument("--before", metavar="REV", help="also measure the solver of this git revision")
    parser.add_argument("--paper-vehicle", action="store_true",
                        help="the paper's vehicle (v included) for every set; the drivers and the ADAS drawn as before")
    parser.add_argument("--strategy", default="linear",
                        choices=("step", "linear", "cooperative", "sigmoid", "exponential"),
                        help="the transition of the scheduled horizon (t_S = 3 s, t_E = 8 s)")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--root", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.json:
        print(json.dumps(measure(args.n, verbose=False, paper_vehicle=args.paper_vehicle, strategy=args.strategy)))
        return 0
    on = "on the paper's vehicle" if args.paper_vehicle else "(vehicle data x0.5-2)"
    print(f"New game: gain-map build time over {args.n} random parameter sets per mode {on}; "
          f"scheduled: the {args.strategy} transition")
    old = before(args.before, args.n, args.paper_vehicle, args.strategy) if args.before else None
    new = measure(args.n, paper_vehicle=args.paper_vehicle, strategy=args.strategy)
    for _, name in MODES:
        if old is not None:
            print(line(f"{name} ({args.before})", old[name], args.n))
        print(line(f"{name} (this tree)", new[name], args.n))
    return 0


if __name__ == "__main__":
    sys.exit(main())
