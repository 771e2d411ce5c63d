"""Memory per FMU instantiate/free cycle through fmpy, for all five FMUs (issue 13, item 10).

    .venv/bin/python benchmarks/bench_leak.py [CYCLES] [--warmup N] [--fmu NAME]... [--json]
                                              [--trace] [--inject-leak]

Two kinds of cycle per FMU, each repeated CYCLES times (default 1000) after N warm-up cycles
(default 300), with the FMU's library loaded once (fmpy's own per-load cost is not the FMU's):

* ``instance``: what a host does with a fresh instance: fmi2Instantiate, setup, initialize, one
  doStep, terminate, fmi2FreeInstance;
* ``state``: on one live instance, an FMU state taken, serialised and freed, deserialised, set
  and freed, and bytes that fmi2DeSerializeFMUstate refuses.

For each it prints the growth per cycle of the live memory, which does not depend on how the
allocators keep their pages: the bytes glibc's malloc has handed out and not got back
(``mallinfo2``: the front's allocations, numpy's data, Python's large objects) and the number of
blocks Python's small-object allocator has handed out (``sys.getallocatedblocks``); and of the
resident set (RSS), which also holds what the allocators keep for reuse. ``--trace`` adds the
three largest growths that tracemalloc attributes to a line, in a separate run (tracemalloc's
own tables would be counted otherwise). ``--json`` prints the figures as JSON (for
tests/reliability/test_memory.py); ``--inject-leak`` keeps 2 KB and 16 Python objects per cycle on
purpose, to show that the figures see a leak.

What was measured before (8.6 KB/cycle for the Vehicle) was the RSS of 300 cycles after 50, with
tracemalloc running: the resident set rises by 0.4-1.5 MB over the first few hundred cycles of a
process (the allocators' free lists and arenas reach their working size, bounded caches fill)
and then stays flat, and tracemalloc's own bookkeeping is resident too. No target is asserted here.
"""
from __future__ import annotations

import argparse
import ctypes
import gc
import json
import shutil
import sys
import tempfile
import tracemalloc
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                        fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, calloc, free)

OUT = Path(__file__).resolve().parents[1] / "build" / "out"
FMUS = ("Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer")
#: bytes that no FMU takes for a state: the front's header, then not the state codec's magic
REFUSED_STATE = b"TKS1\x03\x00\x00\x00" + b"\x00" * 64


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
                 "fordblks", "keepcost")]


def _mallinfo2():
    """glibc's mallinfo2 (glibc >= 2.33), or None where there is none."""
    try:
        fn = ctypes.CDLL(None).mallinfo2
    except (AttributeError, OSError):
        return None
    fn.restype = _MallInfo2
    return fn


_MALLINFO2 = _mallinfo2()


def rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def malloc_in_use() -> int | None:
    """Bytes glibc's malloc has handed out and not got back (small chunks and mmapped ones)."""
    if _MALLINFO2 is None:
        return None
    info = _MALLINFO2()
    return info.uordblks + info.hblkhd


def sample() -> dict:
    gc.collect()
    return {"rss": rss(), "malloc": malloc_in_use(), "blocks": sys.getallocatedblocks()}


class Cycler:
    """One FMU's library loaded once (one fmpy FMU2Slave) and the two kinds of cycle."""

    def __init__(self, name: str, folder: str):
        md = read_model_description(str(OUT / f"{name}.fmu"))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="leak")
        self.live = None  # the instance of the state cycles
        self.kept: list = []  # --inject-leak
        # a logger that drops the messages (the refused state logs an error every cycle)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(lambda *args: None)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    def _new(self):
        fmu = self.fmu
        fmu.instantiate(callbacks=self.callbacks)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 0.01)

    def instance(self) -> None:
        self._new()
        self.fmu.terminate()
        self.fmu.fmi2FreeInstance(self.fmu.component)
        self.fmu.component = None

    def state(self) -> None:
        fmu = self.fmu
        if self.live is None:
            self._new()
            self.live = fmu.component
        state = fmu.getFMUstate()
        blob = fmu.serializeFMUstate(state)
        fmu.freeFMUstate(state)
        state = fmu.deSerializeFMUstate(blob)
        fmu.setFMUstate(state)
        fmu.freeFMUstate(state)
        try:
            fmu.deSerializeFMUstate(REFUSED_STATE)
            raise RuntimeError("fmi2DeSerializeFMUstate took bytes that are no state")
        except FMICallException:
            pass

    def close(self) -> None:
        if self.live is not None:
            self.fmu.fmi2FreeInstance(self.live)
            self.live = None
        self.fmu.freeLibrary()

    def leak(self) -> None:
        self.kept.append((bytearray(2048), [object() for _ in range(16)]))


def per_cycle(before: dict, after: dict, cycles: int) -> dict:
    return {k: (None if before[k] is None else (after[k] - before[k]) / cycles) for k in before}


def measure(name: str, cycles: int, warmup: int, inject: bool = False) -> dict:
    """Growth per cycle (rss and malloc in bytes, blocks in Python blocks) of both kinds."""
    folder = extract(str(OUT / f"{name}.fmu"), unzipdir=tempfile.mkdtemp(prefix="bench-leak-"))
    out = {}
    try:
        for kind in ("instance", "state"):
            cycler = Cycler(name, folder)
            run = getattr(cycler, kind)
            try:
                for _ in range(warmup):
                    run()
                before = sample()
                for _ in range(cycles):
                    run()
                    if inject:
                        cycler.leak()
                after = sample()
            finally:
                cycler.close()
            out[kind] = per_cycle(before, after, cycles)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return out


def trace(name: str, cycles: int, warmup: int) -> list[tuple[float, str]]:
    """The three largest growths per cycle (bytes) that tracemalloc attributes to a line."""
    folder = extract(str(OUT / f"{name}.fmu"), unzipdir=tempfile.mkdtemp(prefix="bench-leak-"))
    cycler = Cycler(name, folder)
    try:
        for _ in range(warmup):
            cycler.instance()
        tracemalloc.start(1)
        gc.collect()
        s0 = tracemalloc.take_snapshot()
        for _ in range(cycles):
            cycler.instance()
        gc.collect()
        s1 = tracemalloc.take_snapshot()
        tracemalloc.stop()
    finally:
        cycler.close()
        shutil.rmtree(folder, ignore_errors=True)
    stats = s1.compare_to(s0, "lineno")[:3]
    return [(s.size_diff / cycles, f"{s.traceback[0].filename}:{s.traceback[0].lineno}") for s in stats]


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cycles", nargs="?", type=int, default=1000)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--fmu", action="append", choices=FMUS)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--trace", action="store_true")
    ap.add_argument("--inject-leak", action="store_true")
    args = ap.parse_args(argv)
    if args.cycles < 1 or args.warmup < 0:
        ap.error(f"cycles must be >= 1 and --warmup >= 0 (got {args.cycles}, {args.warmup})")
    results = {}
    for name in args.fmu or FMUS:
        results[name] = measure(name, args.cycles, args.warmup, args.inject_leak)
        if args.json:
            continue
        for kind, r in results[name].items():
            malloc = "n/a" if r["malloc"] is None else f"{r['malloc']:+7.1f} B"
            print(f"{name:>12} {kind:<8}: live memory {malloc} malloc + {r['blocks']:+6.2f} Python blocks "
                  f"per cycle; RSS {r['rss'] / 1024:+6.2f} KB/cycle  ({args.cycles} cycles after "
                  f"{args.warmup})", flush=True)
        if args.trace:
            for size, where in trace(name, args.cycles, args.warmup):
                print(f"{'':>14}traced {size:+8.1f} B/cycle  {where}")
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
