"""Benchmark of the master: the 10 s double lane change, five FMUs, 10 ms.

    .venv/bin/python benchmarks/bench_master.py [--repeat 7]

Prints: the median wall time of a whole run in the default (Gauss-Seidel) ordering, with and
without initialization (the players tabulate their gains when initialization ends); per-step
latency p50/p99; the cost of a step and its ratio to the in-process Algorithm 1 (plain numpy,
same cores, no FMI), with the master's native tick (takeover/engine/stepper.c, the default
when it is built) and with its Python loop, all three run alternately so that they see the
same machine load; the
same for libcosim and Ecos stepping the same .ssp (each in a child process, their
fixed-step Jacobi algorithms) against our Jacobi ordering; and how a step splits between the
calls into the FMUs and the master's own bookkeeping (routing values, recording, checks) in
the Python loop, the latter measured by running the same loop with the FMU calls replaced by
no-op stubs.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from takeover.engine import reference, stepper  # noqa: E402
from takeover.engine.master import GaussSeidel  # noqa: E402
from takeover.engine.recorder import Recorder  # noqa: E402
from takeover.engine.run import Runner  # noqa: E402

DLC = {"Track.maneuver": 1, "strategy": 5}


def python_loop():
    """Runs in the block step with the master's Python loop instead of its native tick."""
    return mock.patch.dict(os.environ, {"TAKEOVER_STEPPER": "python"})


def stepping_wall(runner, ordering, overrides=DLC):
    """(whole run wall, stepping-only wall) of one run."""
    res = runner.run(overrides, ordering=ordering, timed=True)
    assert res.ok, res.failure
    return res.wall, float(np.sum(res.step_times)), res.step_times


def bookkeeping_per_step(runner, n=1000):
    """The master's own time per step: the GS loop with every FMU call replaced by a stub."""
    m = runner.master
    runner.run(DLC, stop_time=0.05)  # initialized FMUs, realistic buffers
    saved = [(s.doStep, s.getReal, s.setReal) for s in m.slaves]
    stub = lambda *a: 0  # noqa: E731
    try:
        for s in m.slaves:
            s.doStep = s.getReal = s.setReal = stub
        rec = Recorder(m.columns, n + 1, m.h_ns)
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            GaussSeidel(m).run(n, 0, rec.observe, None)
            best = min(best, time.perf_counter() - t0)
        # the stubs' own call overhead (a Python call each) is not the master's: subtract it
        calls = sum(2 + (1 if s.n_in else 0) for s in m.slaves)
        t0 = time.perf_counter()
        for _ in range(n * calls):
            stub(0, 0, 0, 0)
        stub_cost = time.perf_counter() - t0
    finally:
        for s, (d, g, st) in zip(m.slaves, saved):
            s.doStep, s.getReal, s.setReal = d, g, st
    return best / n, max(best - stub_cost, 0.0) / n


def ecos_wall(n_steps=1000):
    """(load wall, run wall) of Ecos stepping build/out/takeover.ssp, in a child process
    (LD_LIBRARY_PATH on the venv's lib/: ecospy needs libtbb.so.12 from the tbb wheel)."""
    import importlib.util
    import os
    if importlib.util.find_spec("ecospy") is None:
        return None
    env = dict(os.environ, LD_LIBRARY_PATH=os.pathsep.join(
        p for p in (str(Path(sys.prefix) / "lib"), os.environ.get("LD_LIBRARY_PATH")) if p))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ecos.npz"
        subprocess.run([sys.executable, str(ROOT / "tests" / "ecos_child.py"),
                        str(ROOT / "build" / "out" / "takeover.ssp"), str(n_steps), str(out), "time"],
                       check=True, capture_output=True, timeout=600, env=env)
        data = np.load(out)
        return float(data["_load"]), float(data["_run"])


def libcosim_wall(n_steps=1000):
    """(load wall, run wall) of libcosim stepping build/out/takeover.ssp, in a child process."""
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return None
    subprocess.run([sys.executable, str(ROOT / "build" / "pack_ssp.py")], check=True, stdout=subprocess.DEVNULL)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "lc.npz"
        subprocess.run([sys.executable, str(ROOT / "tests" / "libcosim_child.py"),
                        str(ROOT / "build" / "out" / "takeover.ssp"), str(n_steps), str(out)],
                       check=True, capture_output=True, timeout=600)
        data = np.load(out)
        return float(data["_load"]), float(data["_run"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    runner = Runner()
    print(f"load (unpack + instantiate 5 FMUs): {time.perf_counter() - t0:.3f} s")
    n = 1000

    values = reference.component_values(runner.system, DLC)
    t0 = time.perf_counter()
    algo = reference.Algorithm1(values)
    build = time.perf_counter() - t0

    def in_process() -> float:
        t0 = time.perf_counter()
        algo.simulate(n, 0.01)
        return time.perf_counter() - t0

    # co-simulation with the native tick, with the Python loop, and the in-process reference
    # alternately, so all three see the same load
    print(f"the master steps with: {stepper.status()}")
    whole, stepping, steps, ref_walls, loop = [], [], [], [], []
    for _ in range(args.repeat):
        w, s, st = stepping_wall(runner, "gauss-seidel")
        whole.append(w), stepping.append(s), steps.append(st)
        with python_loop():
            loop.append(stepping_wall(runner, "gauss-seidel")[1])
        ref_walls.append(in_process())
    st = np.concatenate(steps) * 1e6
    ref = statistics.median(ref_walls)
    print("\n10 s DLC (adaptive), 5 FMUs, 1000 steps, default ordering (Gauss-Seidel, Algorithm 1):")
    print(f"  whole run median          {statistics.median(whole):.4f} s  (incl. initialization of the FMUs)")
    print(f"  stepping only, median     {statistics.median(stepping):.4f} s  "
          f"({10.0 / statistics.median(stepping):.0f}x real time)   target <= 0.1 s")
    print(f"  per step                  p50 {np.percentile(st, 50):.1f} us   p99 {np.percentile(st, 99):.1f} us"
          f"   max {st.max():.0f} us   target p99 < 1000 us")
    print("\nPer-step cost against the in-process Algorithm 1 (plain numpy, the same cores, no FMI), "
          "run alternately:")
    print(f"  in-process                {ref / n * 1e6:.1f} us/step (median of {len(ref_walls)}); "
          f"building the cores {build:.3f} s")
    for label, walls in (("ours, GS", stepping), ("ours, GS, Python loop", loop)):
        print(f"  co-simulation ({label + ')':22s} {statistics.median(walls) / n * 1e6:.1f} us/step   "
              f"ratio co-simulation/in-process  {statistics.median(walls) / ref:.2f}   target <= 2.5")
        print(f"    (median of the run-by-run ratios: "
              f"{statistics.median(a / b for a, b in zip(walls, ref_walls)):.2f})")

    jw, js, jref = [], [], []
    for _ in range(max(3, args.repeat // 2)):
        w, s, _ = stepping_wall(runner, "jacobi")
        jw.append(w), js.append(s)
        jref.append(in_process())
    lc = libcosim_wall(n)
    lc_ref = in_process()
    ec = ecos_wall(n)
    ec_ref = in_process()
    print("\nThe same .ssp in other masters, each with the in-process reference timed right after it:")
    print(f"  ours (Jacobi)             {statistics.median(js) / n * 1e6:.1f} us/step   ratio to in-process "
          f"{statistics.median(js) / statistics.median(jref):.2f}   ({statistics.median(jw):.4f} s whole)")
    for label, res, r in (("libcosim", lc, lc_ref), ("Ecos", ec, ec_ref)):
        if res is None:
            print(f"  {label:25s} not installed (pip install {'libcosimpy' if label == 'libcosim' else 'ecospy tbb'})")
            continue
        load, run = res
        print(f"  {label:25s} {run / n * 1e6:.1f} us/step   ratio to in-process {run / r:.2f}   "
              f"({load:.3f} s load)   ratio ours/{label} {statistics.median(js) / run:.3f}")

    total, own = bookkeeping_per_step(runner, n)
    with python_loop():
        per_step = np.median(stepping_wall(runner, "gauss-seidel")[2]) * 1e6
    print("\nPer-step split (default ordering, the Python loop: its FMU calls can be stubbed):")
    print(f"  whole step (p50)          {per_step:.1f} us")
    print(f"  master's own bookkeeping  {own * 1e6:.1f} us  (routing, recording, finiteness check, loop)"
          f"   target <= 20 us")
    print(f"  calls into the FMUs       {per_step - own * 1e6:.1f} us")
    runner.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
