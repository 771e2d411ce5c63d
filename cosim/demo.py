"""``make demo``: both maneuvers x the six strategies, default driver, through the master.

Prints, per maneuver, the cumulative error of SPEC.md section 7 (each term and the total),
its normalised form across the strategies (each term divided by its largest value), and the
torque ranges. A thin script over :class:`cosim.run.Runner`; one Runner (FMUs loaded once,
reset between runs).
"""
from __future__ import annotations

import sys
import time

from fmus.common.transition import STRATEGIES

from .drivers import load_driver
from .metrics import normalise
from .run import Runner


def main(argv=None) -> int:
    t0 = time.perf_counter()
    with Runner() as runner:
        for man, label in ((0, "LC"), (1, "DLC")):
            results = {}
            for i, name in enumerate(STRATEGIES):
                res = runner.run({**load_driver("default"), "Track.maneuver": man, "strategy": i})
                if not res.ok:
                    print(f"{label} {name}: {res.failure}", file=sys.stderr)
                    return 1
                results[name] = res.metrics
            norm = normalise(results)
            print(f"\n{label}, default driver: cumulative error E = sum (e_y^2 + e_psi^2 + beta^2 + T_D^2) dt")
            print(f"{'strategy':<12} {'e_y':>9} {'e_psi':>9} {'beta':>9} {'T_D':>9} {'E':>9} {'E norm':>7}"
                  f" {'vs step':>8}  {'T_D range':>17} {'T_A range':>17}")
            for name, m in results.items():
                vs = 100 * (m["E"] / results["step"]["E"] - 1)
                print(f"{name:<12} {m['e_y']:9.4f} {m['e_psi']:9.5f} {m['beta']:9.5f} {m['T_D']:9.4f} "
                      f"{m['E']:9.4f} {norm[name]['E']:7.3f} {vs:+7.1f}%  "
                      f"[{m['T_D_range'][0]:6.2f}, {m['T_D_range'][1]:5.2f}] "
                      f"[{m['T_A_range'][0]:6.2f}, {m['T_A_range'][1]:5.2f}]")
    print(f"\n12 runs in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
