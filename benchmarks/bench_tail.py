"""Benchmark: the slowest new scheduled games (the tail that bench_game's medians hide).

    .venv/bin/python benchmarks/bench_tail.py                   # the scheduled ones of 225 draws
    .venv/bin/python benchmarks/bench_tail.py --draws 60        # fewer
    .venv/bin/python benchmarks/bench_tail.py --before 17d5663  # and the solver of a git revision,
                                                                # side by side (the same games)
    .venv/bin/python benchmarks/bench_tail.py --python          # and this tree without its kernel

The games are the scheduled draws (solver 2) among the first ``--draws`` in-process draws of
tests/reliability/test_properties.py: seeded, so the same games in every run, with the vehicle
data drawn too (x0.5-2, v 10-50 m/s), every weight 0 or up to 50, R 0.05-20, horizon 0.3-3 s,
a transition known in advance. Each is built from scratch as the driver's player core (the
process cache cleared) for a run of the FMUs' default experiment, 0 to 10 s (a revision whose
core takes no run span builds its map over all times). Per game: the wall time, a modelled
cost that does not depend on the machine's load (counted: 30 us per call of the right-hand side
in Python plus 1.24 us per member it evaluates, the figures of numpy on this kind of machine,
and 0.36 us per evaluation in the compiled kernel, fmus/common/kernel.py, measured on it),
the map's exact solves, the rate of the equations' fastest mode, and whether the 10 ms step
samples the game's loop unstably (the players warn). Prints the median and the largest of both
costs, how many games cost over a second, and the slowest eight. ``--python``: this tree with the
Python integration as well (``kernel.python_only``), side by side in the same run.
"""
from __future__ import annotations

import argparse
import inspect
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from revision import measure_at, solver_root  # noqa: E402  (benchmarks/revision.py)

sys.path.insert(0, solver_root())  # --root DIR: the solver (fmus/) of another revision, for --before
sys.path.insert(1, str(ROOT / "tests" / "reliability"))

from fmus.common import gainmap, riccati  # noqa: E402
from fmus.common.player import PlayerCore, PlayerParams  # noqa: E402
from fmus.common.transition import TransitionParams  # noqa: E402
from fmus.common.vehicle_data import VehicleParams  # noqa: E402
from test_properties import Draws, parameters  # noqa: E402  (the property test's seeded draws)

STATES = ("beta", "psi_dot", "psi", "y", "delta", "delta_dot")
VEHICLE = ("M", "Jz", "lf", "lr", "Cf", "Cr", "i_s", "Js", "Cs", "Ds", "v")
PER_CALL, PER_MEMBER = 30e-6, 1.24e-6  # s: numpy's cost per call of the right-hand side and per member
PER_KERNEL_EVAL = 0.36e-6  # s: the compiled kernel's per evaluation (zig cc -O2 for x86-64, glibc 2.17)
RUN = {"span": (0.0, 10.0)} if "span" in inspect.signature(PlayerCore).parameters else {}  # the default run


def games(draws: int):
    """``(draw index, PlayerParams, TransitionParams)`` of the scheduled draws."""
    for i in range(draws):
        ov = parameters(Draws(0, i))
        if ov["solver"] != 2:
            continue
        params = PlayerParams(vehicle=VehicleParams(**{k: ov[k] for k in VEHICLE}),
                              Q_A_max=tuple(ov[f"Q_A_{s}"] for s in STATES), R_A=ov["R_A"],
                              Q_D_max=tuple(ov[f"Q_D_{s}"] for s in STATES), R_D=ov["R_D"],
                              T_horizon=ov["T_horizon"], solver=2)
        yield i, params, TransitionParams(strategy=ov["strategy"], t_S=ov["t_S"], t_E=ov["t_E"], k=ov["k"],
                                          lam=ov["lambda"])


def _kernel_evals() -> int:
    """The compiled kernel's evaluations so far (0 for a revision without one)."""
    try:
        from fmus.common import kernel
    except ImportError:
        return 0
    return kernel.COUNTS["evals"]


def measure(draws: int, python: bool = False) -> list[dict]:
    if python:
        from fmus.common import kernel
        with kernel.python_only():
            return measure(draws)
    counts = [0, 0]
    integrate = riccati.dop853

    def counted(fun, *args, **kwargs):  # the calls of the right-hand side and the members they evaluate
        def f(t, y, idx=None, seg=None):
            counts[0] += 1
            counts[1] += 1 if idx is None else len(idx)
            return fun(t, y) if idx is None else fun(t, y, idx, seg)
        return integrate(f, *args, **kwargs)

    riccati.dop853 = counted
    out = []
    for i, params, transition in games(draws):
        gainmap._GAIN_MAPS.clear()
        counts[:] = [0, 0]
        compiled = _kernel_evals()
        t0 = time.perf_counter()
        core = PlayerCore("D", params, transition=transition, **RUN)
        wall = time.perf_counter() - t0
        compiled = _kernel_evals() - compiled
        g = core.game
        full = riccati.full_authority(g.A, g.B_A, g.B_D, g.Q_A_max, g.Q_D_max, g.R_A, g.R_D, g.T,
                                      g.S_A_max, g.S_D_max)
        loop = core.sampled_loop(0.01) if hasattr(core, "sampled_loop") else None
        model = PER_CALL * counts[0] + PER_MEMBER * counts[1] + PER_KERNEL_EVAL * compiled
        out.append(dict(draw=i, wall=wall, model=model,
                        solves=core.schedule_map.n_solves, rate=full.rate,
                        unstable=None if loop is None else not loop.stable))
    return out


def before(rev: str, draws: int) -> list[dict]:
    """:func:`measure` with the solver of git revision ``rev`` (its fmus/ in a temporary dir)."""
    return measure_at(rev, __file__, ["--draws", draws])


def summary(label: str, rows: list[dict]) -> str:
    wall, model = [r["wall"] for r in rows], [r["model"] for r in rows]
    return (f"  {label:22s}: {len(rows)} games; wall median {statistics.median(wall):5.2f} s, max {max(wall):5.2f} s, "
            f"over 1 s {sum(w > 1 for w in wall)}; modelled median {statistics.median(model):5.2f} s, "
            f"max {max(model):5.2f} s, over 1 s {sum(m > 1 for m in model)}; solves {sum(r['solves'] for r in rows)}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--draws", type=int, default=225, help="the property test's in-process draws to look at")
    parser.add_argument("--before", metavar="REV", help="also measure the solver of this git revision")
    parser.add_argument("--python", action="store_true", help="also measure this tree with the Python integration")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--root", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.draws < 1:
        parser.error(f"--draws {args.draws}: 1 or more")
    if args.json:
        print(json.dumps(measure(args.draws)))
        return 0
    print(f"New scheduled games: the scheduled draws among test_properties' first {args.draws}, each built "
          f"from scratch (modelled: {PER_CALL * 1e6:.0f} us a call + {PER_MEMBER * 1e6:.2f} us a member evaluation "
          f"in Python, {PER_KERNEL_EVAL * 1e6:.2f} us an evaluation in the kernel)")
    from fmus.common import kernel
    old = before(args.before, args.draws) if args.before else None
    python = measure(args.draws, python=True) if args.python else None
    new = measure(args.draws)
    if old is not None:
        print(summary(args.before, old))
    if python is not None:
        print(summary("this tree, Python", python))
    print(summary("this tree", new))
    print(f"  this tree integrates with {kernel.status()}")
    prior = {r["draw"]: r for r in old or python or []}
    label = args.before if old else "Python" if python else None
    print("  the slowest eight (modelled), wall / modelled / solves" + (f" ({label} -> this tree)" if label else ""))
    for r in sorted(new, key=lambda r: -r["model"])[:8]:
        flag = "  sampled-unstable at 10 ms" if r["unstable"] else ""
        was = prior.get(r["draw"])
        then = f"{was['wall']:5.2f} / {was['model']:5.2f} / {was['solves']:4d} -> " if was else ""
        print(f"    draw {r['draw']:3d}: {then}{r['wall']:5.2f} s / {r['model']:5.2f} s / {r['solves']:4d}; "
              f"rate {r['rate']:6.0f} 1/s{flag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
