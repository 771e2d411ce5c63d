"""The DriverPlayer's human factors: their figures against the analytic values, and their cost.

    .venv/bin/python benchmarks/bench_human.py

Prints (nothing asserted; the tests in tests/fmus/test_human.py assert the same with tolerances):
* the lag's step response on the 10 ms grid against 1 - exp(-t/T_nm): the largest error;
* a step delayed by tau_delay on the grid: whether it is exact (bit for bit);
* the motor noise over 2000 s: mean (and its standard error), sd, correlation time from the
  lag-one autocorrelation, against the parameters;
* FMU state rollback across a noisy run through fmpy: whether the rerun is bit-identical;
* the cost of one step through fmpy, ideal driver vs all factors on.
"""
from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from fmus.driver_player.human import HumanDriver, HumanParams  # noqa: E402

H = 0.01
K = np.array([0.0, 0.0, 10.0, 2.0, 0.0, 0.0])
E = np.array([0.0, 0.0, 0.01, 0.5, 0.0, 0.0])
U = -float(K @ E)


def run(p, errors):
    core, out = HumanDriver(p), []
    for k, e in enumerate(errors):
        out.append(core.torque(k * H, e, K))
        core.advance(k * H, H, e, K)
    return np.array(out)


def main() -> int:
    for T_nm in (0.05, 0.11, 0.3):
        out = run(HumanParams(T_nm=T_nm), [E] * 301)
        t = np.arange(301) * H
        err = np.max(np.abs(out - U * (1 - np.exp(-t / T_nm)))) / abs(U)
        print(f"lag T_nm = {T_nm} s: largest error of the step response on the grid, relative: {err:.2e}")
    for tau in (0.05, 0.2, 0.3):
        errors = [np.zeros(6)] * 40 + [E] * 80
        out = run(HumanParams(tau_delay=tau), errors)
        d = int(round(tau / H))
        exact = np.array_equal(out, np.where(np.arange(120) >= 40 + d, U, 0.0))
        print(f"delay tau = {tau} s: step delayed by {d} ticks, bit for bit: {exact}")
    n, zero = 200_000, np.zeros(6)
    for sd, tc in ((0.1, 0.2), (0.3, 0.1), (1.0, 0.5), (0.5, 0.0)):
        core = HumanDriver(HumanParams(noise_sd=sd, noise_tc=tc, noise_seed=11))
        x = np.empty(n)
        for k in range(n):
            x[k] = core.torque(k * H, zero, zero)
            core.advance(k * H, H, zero, zero)
        se = sd * math.sqrt(2 * tc / (n * H)) if tc else sd / math.sqrt(n)
        rho = np.corrcoef(x[:-1], x[1:])[0, 1]
        tc_hat = -H / math.log(rho) if tc else float("nan")
        print(f"noise sd = {sd} N m, tc = {tc} s over {n * H:.0f} s: mean {x.mean():+.4f} (se {se:.4f}), "
              f"sd {x.std():.4f} ({100 * (x.std() / sd - 1):+.2f} %), "
              + (f"correlation time {tc_hat:.4f} s ({100 * (tc_hat / tc - 1):+.2f} %)" if tc else f"white: lag-1 autocorrelation {rho:+.4f}"))

    from harness import HUMAN_FACTORS, build_module, driver_run, open_fmu  # noqa: E402
    fmu_path = ROOT / "build" / "out" / "DriverPlayer.fmu"
    if not fmu_path.exists():
        print("build/out/DriverPlayer.fmu missing: make fmus")
        return 1
    fmu = open_fmu(fmu_path, "bench")
    fmu.initialize(**HUMAN_FACTORS)
    driver_run(fmu, 300)
    state = fmu.slave.getFMUstate()
    blob = fmu.slave.serializeFMUstate(state)
    tail = driver_run(fmu, 700, k0=300)
    fmu.slave.setFMUstate(state)
    again = driver_run(fmu, 700, k0=300)
    fmu.slave.setFMUstate(fmu.slave.deSerializeFMUstate(blob))
    from_bytes = driver_run(fmu, 700, k0=300)
    print(f"FMU rollback at t = 3 s over the next 7 s (700 steps, noise, delay, lag, ramp): "
          f"get/set bit for bit {again == tail}, serialized {len(blob)} bytes bit for bit {from_bytes == tail}")
    fmu.close()
    for label, params in (("ideal driver", {}), ("all factors on", HUMAN_FACTORS)):
        fmu = open_fmu(fmu_path, "bench")
        fmu.initialize(**params)
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            driver_run(fmu, 500)
            times.append((time.perf_counter() - t0) / 500)
            fmu.slave.reset()
            fmu.initialize(**params)
        print(f"through fmpy, one step (setReal x4, getReal x2, doStep), {label}: {1e6 * statistics.median(times):.1f} us")
        fmu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
