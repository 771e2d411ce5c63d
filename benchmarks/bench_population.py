"""Benchmark of population studies (issue 17): N runs of sampled drivers on local workers.

    .venv/bin/python benchmarks/bench_population.py [--runs 400] [--ratio-runs 80] [--seed 0]
    .venv/bin/python benchmarks/bench_population.py --runs 10000          # the targets, measured (~12 min)
    .venv/bin/python benchmarks/bench_population.py --stand-in --runs 10000   # the client alone (~1 min)

Every driver is run for step and adaptive in LC and DLC (4 runs), so N runs are N/4 drivers,
each a new game (its players build their gain map at initialization). Prints:

* the wall time of N runs on 2 local workers, including start-up (the LocalCluster, FMU
  loading in each worker; not the interpreter's start and imports), and the rate;
* the client's RSS (this process, which also holds a LocalCluster's scheduler) and its number
  of gc-tracked objects when N/10, N/2 and N runs are stored (with ``--runs 10000``: at 1,000,
  5,000 and 10,000), and their ratio (flat in N: the population is never held); the client's
  CPU time per run (the client's and the scheduler's bookkeeping, taken from the workers on a
  2-core machine);
* the workers' peak RSS;
* how much CPU two processes of this session get side by side (the ceiling of any speed-up);
* the speed-up of 2 workers over 1 on ``--ratio-runs`` runs of the same drivers, measured
  one after the other in this run (interleaved 1, 2 when ``--repeat`` > 1; medians).

``--stand-in`` measures the client's bookkeeping alone: the same population, task stream,
worker function (:func:`takeover.study.sweep.execute`) and dataset, but each worker's Runner
replaced by :class:`StandInRunner`, which runs nothing and returns a run's metrics at once
(numbers drawn from the run's overrides), so 10,000 runs take about a minute instead of
twelve. It prints the client's RSS, objects and CPU per run (``--json``: one JSON line).

Targets (issue 17): 10,000 runs <= 10 min on 2 workers, speed-up >= 1.8, client RSS at 10,000
within 10 % of 1,000, each worker <= 400 MB. Numbers, not assertions; with ``--runs`` below
10,000 the wall time for 10,000 is extrapolated at the measured rate, and says so.
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import sys
import tempfile
import time
import zlib
from pathlib import Path

import attrs

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PER_DRIVER = 4  # step, adaptive x LC, DLC


def rss_mb() -> float:
    import psutil
    return psutil.Process().memory_info().rss / 2 ** 20


def cpu_s() -> float:
    """CPU time of this process (every thread: the client's and the LocalCluster scheduler's) [s]."""
    t = os.times()
    return t.user + t.system


def children_cpu_s() -> float:
    """CPU time of this process's children, theirs included (a LocalCluster's nannies and workers) [s]."""
    import psutil
    total = 0.0
    for p in psutil.Process().children(recursive=True):
        try:
            t = p.cpu_times()
        except psutil.Error:  # gone meanwhile
            continue
        total += t.user + t.system
    return total


# ------------------------------------------------------------------ the stand-in for a co-simulation
@attrs.define
class StandInResult:
    """What :func:`takeover.study.sweep.execute` reads of a :class:`takeover.engine.run.RunResult`."""
    metrics: dict
    ok: bool = True
    failure: object = None
    record: object = None
    warnings: tuple = ()


class StandInRunner:
    """A Runner that runs nothing: the metrics of a run are drawn from its overrides (the same
    run, the same numbers), with the names and ranges a real run's metrics have."""

    def run(self, overrides, ordering="gauss-seidel"):
        import numpy as np
        rng = np.random.default_rng(zlib.crc32(json.dumps(overrides, sort_keys=True, default=str).encode()))
        m = {name: float(v) for name, v in zip(("E", "e_y", "e_psi", "beta", "T_D", "max_abs_e_y"),
                                              rng.lognormal(0.0, 1.0, 6))}
        for name in ("T_D", "T_A", "delta_dot"):
            lo, hi = sorted(float(v) for v in rng.normal(0.0, 3.0, 2))
            m[f"{name}_range"] = (lo, hi)
        return StandInResult(m)


def install_stand_in() -> int:
    """In a worker: its Runner (of the default system) becomes a :class:`StandInRunner`."""
    from takeover.study import sweep
    sweep._RUNNERS[None] = StandInRunner()
    return os.getpid()


# ------------------------------------------------------------------ one measurement
@attrs.define
class Measured:
    wall: float  #: incl. start-up [s]
    marks: dict  #: runs stored -> (client RSS MB, gc-tracked objects)
    worker_rss: dict  #: worker -> peak RSS MB
    per_run: float  #: mean wall of a run in its worker [s]
    client_cpu: float  #: client CPU per run, from the first run stored to the last [s]
    workers_cpu: float  #: the same of the local workers and nannies together [s]
    steady: float  #: wall per run from the first run stored to the last [s]


def one(runs: int, workers: int, seed: int, sample=(), stand_in: bool = False, **settings) -> Measured:
    """``runs`` runs of the population of ``seed`` on ``workers`` local workers; ``settings``:
    more keyword arguments of :func:`run_population` (``in_flight_per_worker``, ``batch_rows``)."""
    from takeover.study.population import Population, run_population
    from takeover.study.sweep import close_client, make_client

    marks: dict = {}
    # sum, count, then (client CPU, workers' CPU, clock) at the first row and at the last:
    # nothing kept per run
    per_run = [0.0, 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]

    def on_row(row, done):
        per_run[0] += row["wall_s"]
        per_run[1] += 1
        if per_run[1] == 1 or done == runs:
            per_run[2 if per_run[1] == 1 else 3] = (cpu_s(), children_cpu_s(), time.perf_counter())
        if done in sample:
            gc.collect()
            marks[done] = (rss_mb(), len(gc.get_objects()))

    pop = Population(seed=seed, strategies=("step", "adaptive"), maneuvers=("LC", "DLC"))
    with tempfile.TemporaryDirectory(prefix="bench-pop-") as tmp:
        t0 = time.perf_counter()
        client = None
        if stand_in:
            client = make_client(workers)
            client.run(install_stand_in)
        try:
            out = run_population(pop, runs // PER_DRIVER, tmp, workers=workers, client=client, progress=False,
                                 on_row=on_row, **settings)
        finally:
            if client is not None:
                close_client(client)
        wall = time.perf_counter() - t0
    if out.errors or out.ran != runs:
        sys.exit(f"bench_population: {out.ran} of {runs} runs made, {len(out.errors)} lost: {out.errors[:2]}")
    between = max(per_run[1] - 1, 1)
    (c0, w0, t0), (c1, w1, t1) = per_run[2], per_run[3]
    return Measured(wall, marks, out.worker_rss_mb, per_run[0] / max(per_run[1], 1), (c1 - c0) / between,
                    (w1 - w0) / between, (t1 - t0) / between)


def compare(runs: int, repeat: int, seed: int, settings: dict) -> None:
    """Our cluster settings against Dask's defaults for :data:`takeover.study.sweep.QUIET` (the
    short logs kept in both), interleaved ``repeat`` times on the same drivers; medians."""
    from takeover.study import sweep

    ours = sweep.CLUSTER_SETTINGS
    got: dict[str, list[Measured]] = {"Dask's defaults": [], "ours": []}
    for r in range(repeat):
        for name in got:
            sweep.CLUSTER_SETTINGS = ours if name == "ours" else sweep.SHORT_LOGS
            try:
                got[name].append(one(runs, 2, seed + r, **settings))
            finally:
                sweep.CLUSTER_SETTINGS = ours
    med = lambda name, f: statistics.median(f(m) for m in got[name])  # noqa: E731
    for name in got:
        print(f"  {name:16} wall {med(name, lambda m: m.wall):6.1f} s incl. start-up, "
              f"{1e3 * med(name, lambda m: m.steady):6.1f} ms a run after the first; CPU a run: client "
              f"{1e3 * med(name, lambda m: m.client_cpu):5.2f} ms, workers and nannies "
              f"{1e3 * med(name, lambda m: m.workers_cpu):6.1f} ms (medians of {repeat}; walls "
              f"{', '.join(f'{m.wall:.1f}' for m in got[name])} s)")
    ratio = med("Dask's defaults", lambda m: m.wall) / med("ours", lambda m: m.wall)
    print(f"  wall, Dask's defaults / ours: {ratio:.3f}")


def memory_line(n: int, m: Measured) -> tuple[str, float, float]:
    """The client's RSS and objects at the marks, and (RSS at n/10, RSS at n)."""
    at = lambda k: m.marks.get(k, (float("nan"), 0))  # noqa: E731
    lo, mid, hi = at(n // 10), at(n // 2), at(n)
    text = (f"client RSS: {lo[0]:.1f} MB at {n // 10} runs, {mid[0]:.1f} MB at {n // 2}, {hi[0]:.1f} MB at {n} "
            f"({100 * (hi[0] / lo[0] - 1):+.1f} % from {n // 10} to {n}); gc-tracked objects {lo[1]}, {mid[1]}, "
            f"{hi[1]} ({hi[1] - lo[1]:+d}); client CPU {1e3 * m.client_cpu:.2f} ms a run "
            "(client and scheduler threads)")
    return text, lo[0], hi[0]


SPIN = "import time\nt = time.perf_counter()\nx = 0\nfor i in range(8_000_000): x += i\nprint(time.perf_counter() - t)"


def parallel_capacity() -> float:
    """How many processes' worth of CPU this session gets: ``2 * wall(one spin alone) / wall(two
    spins side by side)`` (2.0 on two idle cores; about 1 when the machine's load or a quota
    shares the CPU among sessions, not among processes). The ceiling of any 2-worker speed-up now."""
    import subprocess

    def spins(k: int) -> float:
        procs = [subprocess.Popen([sys.executable, "-c", SPIN], stdout=subprocess.PIPE, text=True) for _ in range(k)]
        return statistics.fmean(float(p.communicate()[0]) for p in procs)

    return 2 * spins(1) / spins(2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=None,
                    help="runs of the main measurement (a multiple of 4; default 400, with --stand-in 10000)")
    ap.add_argument("--ratio-runs", type=int, default=80, help="runs of the 1- vs 2-worker comparison (default 80)")
    ap.add_argument("--repeat", type=int, default=1, help="measurements per worker count in the comparison")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stand-in", action="store_true",
                    help="the client's bookkeeping alone: workers that run nothing (StandInRunner)")
    ap.add_argument("--json", action="store_true", help="with --stand-in: one JSON line")
    ap.add_argument("--marks", type=int, default=0, metavar="K",
                    help="with --stand-in: the client's RSS and objects at K evenly spaced marks too")
    ap.add_argument("--in-flight", type=int, default=None, metavar="K", help="tasks in flight per worker")
    ap.add_argument("--batch-rows", type=int, default=None, metavar="R", help="rows per Parquet part")
    ap.add_argument("--compare", type=int, default=0, metavar="R",
                    help="only: --runs runs with our cluster settings against Dask's defaults, R times each, "
                         "interleaved")
    args = ap.parse_args(argv)
    if args.runs is None:
        args.runs = 10_000 if args.stand_in else 400
    for name in ("runs", "ratio_runs"):
        v = getattr(args, name)
        if v < PER_DRIVER or v % PER_DRIVER:
            ap.error(f"--{name.replace('_', '-')} {v}: a multiple of {PER_DRIVER} (runs per driver)")
    settings = {k: v for k, v in (("in_flight_per_worker", args.in_flight), ("batch_rows", args.batch_rows))
                if v is not None}
    n = args.runs
    sample = {n // 10, n // 2, n} | {n * j // args.marks for j in range(1, args.marks + 1) if args.stand_in}
    if args.compare:
        print(f"load: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
        print(f"{n} runs on 2 workers{' (stand-in)' if args.stand_in else ''}, side by side:")
        compare(n, args.compare, args.seed, {**settings, "stand_in": args.stand_in})
        print(f"load at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        return 0
    if args.stand_in:
        m = one(n, 2, args.seed, sample=sample, stand_in=True, **settings)
        if args.json:
            print(json.dumps({"runs": n, "wall_s": m.wall, "client_cpu_s_per_run": m.client_cpu,
                              "marks": {str(k): {"rss_mb": v[0], "objects": v[1]} for k, v in sorted(m.marks.items())},
                              "load": os.getloadavg()[0]}))
            return 0
        print(f"load: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
        print(f"stand-in runs (no co-simulation: the client's and the scheduler's bookkeeping alone): {n} runs "
              f"in {m.wall:.1f} s incl. start-up, {n / m.wall:.0f} runs/s")
        text, lo, hi = memory_line(n, m)
        print(text)
        print(f"client RSS flat within 10 % ({n // 10} -> {n} runs): {'met' if hi <= 1.1 * lo else 'NOT met'}")
        return 0

    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1, 5, 15 min) "
          f"on {os.cpu_count()} cores; two CPU-bound processes side by side get {parallel_capacity():.2f} "
          f"processes' worth of CPU (2.00 on idle cores: the ceiling of a 2-worker speed-up now)")
    main_run = one(n, 2, args.seed, sample=sample, **settings)
    wall, rss = main_run.wall, main_run.worker_rss
    print(f"2 workers: {n} runs ({n // PER_DRIVER} drivers) in {wall:.1f} s wall incl. start-up, "
          f"{n / wall:.2f} runs/s; a run took {main_run.per_run:.2f} s in its worker (mean, its driver's gain map "
          "included)")
    if n < 10_000:
        print(f"  10,000 runs at this rate: {10_000 / (n / wall) / 60:.1f} min (extrapolated, not measured)")
    text, lo, hi = memory_line(n, main_run)
    print(text)
    print("worker peak RSS: " + ", ".join(f"{v:.0f} MB" for v in rss.values()))

    m = args.ratio_runs
    measured: dict[int, list[float]] = {1: [], 2: []}
    slowed: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(args.repeat):
        for workers in (1, 2):
            r = one(m, workers, args.seed + 1, **settings)
            measured[workers].append(r.wall)
            slowed[workers].append(r.per_run)
    w1, w2 = statistics.median(measured[1]), statistics.median(measured[2])
    print(f"{m} runs: 1 worker {w1:.1f} s, 2 workers {w2:.1f} s (all: 1: "
          f"{', '.join(f'{w:.1f}' for w in measured[1])}; 2: {', '.join(f'{w:.1f}' for w in measured[2])} s); "
          f"speed-up {w1 / w2:.2f}x incl. start-up; a run took {statistics.median(slowed[1]):.2f} s in its worker "
          f"with 1 worker, {statistics.median(slowed[2]):.2f} s with 2 (medians)")
    minutes = (10_000 / (n / wall)) / 60
    print(f"targets: 10,000 runs <= 10 min: {'met' if minutes <= 10 else 'NOT met'} "
          f"({'measured' if n >= 10_000 else 'extrapolated'} {minutes:.1f} min); "
          f"speed-up >= 1.8: {'met' if w1 / w2 >= 1.8 else 'NOT met'}; "
          f"client RSS flat within 10 % ({n // 10} -> {n} runs{'' if n >= 10_000 else ', not 1,000 -> 10,000'}): "
          f"{'met' if hi <= 1.1 * lo else 'NOT met'}; "
          f"workers <= 400 MB: {'met' if max(rss.values(), default=0) <= 400 else 'NOT met'}")
    print(f"load at the end: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}; "
          f"parallel capacity {parallel_capacity():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
