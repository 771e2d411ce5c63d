"""Running the system: :class:`Runner` loads the FMUs once and runs many times.

    runner = Runner()                                   # the repository's system
    result = runner.run({"Track.maneuver": 1, "strategy": 5})
    result.metrics["E"]; result.record["Vehicle.y"]; result.write("results/run")
    runner.close()

Between runs every FMU is reset with ``fmi2Reset`` (for pythonfmu this re-creates the
Python slave object, so nothing of the previous run survives: reset, not reload).
"""
from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional

import attrs
import numpy as np

from . import metrics as _metrics
from .manipulator import Manipulator
from .master import Failure, Master, algorithm_class
from .realtime import Pacer
from .recorder import Recorder, write_csv, write_json
from .limits import env_limit
from .system import System, SystemDescriptionError, apply_overrides, load_system

#: the largest record a run may preallocate [MB] (every signal at every tick); raise it with
#: the environment variable TAKEOVER_MAX_RECORD_MB
MAX_RECORD_MB = 2048


def max_record_mb() -> float:
    return env_limit("TAKEOVER_MAX_RECORD_MB", MAX_RECORD_MB)


def time_grid(system: System, stop_time: Optional[float] = None, what: str = "stop_time") -> tuple[int, int]:
    """``(k0, n_steps)`` of a run of ``system`` to ``stop_time`` (default: the .ssd's stopTime,
    else 10 s) on its integer grid; SystemDescriptionError naming ``what`` and the value if
    the time is not finite, not after the start by a step, or the record would not fit
    :func:`max_record_mb`."""
    stop = system.stop_time if stop_time is None else stop_time
    if stop is None:
        stop = 10.0
    h_ns, start = system.step_ns, system.start_time
    if isinstance(stop, bool) or not isinstance(stop, (int, float)) or not math.isfinite(stop):
        raise SystemDescriptionError(f"{what} = {stop!r}: must be a finite number of seconds")
    n_steps = round((stop - start) * 1e9 / h_ns)
    if n_steps < 1:
        raise SystemDescriptionError(f"{what} = {stop!r} s: must be at least one step ({system.step_size:g} s) "
                                     f"after the start time {start:g} s")
    columns = sum(1 for c in system.components.values() for v in c.model_description.modelVariables
                  if v.causality == "output" and v.type == "Real") if system.validated else 1
    mb = (n_steps + 1) * (columns + 1) * 8 / 2 ** 20
    limit = max_record_mb()
    if mb > limit:
        raise SystemDescriptionError(f"{what} = {stop!r} s: {n_steps + 1} ticks of {system.step_size:g} s would "
                                     f"record {mb:.0f} MB, over the limit of {limit:.0f} MB (raise it with "
                                     "TAKEOVER_MAX_RECORD_MB)")
    return round(start * 1e9 / h_ns), n_steps




@attrs.define
class RunResult:
    system: System
    ordering: str
    parameters: dict
    record: Recorder
    failure: Optional[Failure]
    wall: float
    n_steps: int
    step_times: Any = None  # per-step wall times [s] when timed
    realtime: Optional[dict] = None  # the pacer's statistics (real-time runs)
    extra: dict = attrs.field(factory=dict)  # more blocks for results.json (a manipulator's)
    #: where the failure happened: "initialize" (an FMU refused a parameter or its rules
    #: between parameters at start: a bad value, as in the system description) or "run"
    stage: str = "run"
    #: the FMUs' warnings during the run (one line each), e.g. a steering loop that the
    #: communication step samples unstably (fmus/common/sampled.py)
    warnings: tuple = ()

    @property
    def ok(self) -> bool:
        return self.failure is None

    @property
    def metrics(self) -> Optional[dict]:
        if self.record.n < 2:
            return None
        try:
            return _metrics.run_metrics(self.record.as_dict())
        except KeyError:
            return None

    def summary(self) -> dict:
        return {
            "system": str(self.system.path),
            "ordering": self.ordering,
            "step_size": self.system.step_size,
            "steps_requested": self.n_steps,
            "ticks_recorded": self.record.n,
            "t_end": float(self.record.time[-1]) if self.record.n else None,
            "status": "ok" if self.ok else "failed",
            "failed_at": None if self.ok else self.stage,
            "failure": None if self.ok else {"component": self.failure.component,
                                             "time": self.failure.time, "reason": self.failure.reason,
                                             "message": str(self.failure)},
            "wall_time_s": self.wall,
            "metrics": self.metrics,
            **({"warnings": list(self.warnings)} if self.warnings else {}),
            **({"realtime": self.realtime} if self.realtime is not None else {}),
            **self.extra,
            "parameters": {c: {p.name: p.value for p in ps.values()} for c, ps in self.parameters.items()},
        }

    def write(self, out, stem: str = "results") -> tuple[Path, Path]:
        """Write ``<out>/<stem>.csv`` and ``<out>/<stem>.json`` (everything recorded so far)."""
        out = Path(out)
        return write_csv(out / f"{stem}.csv", self.record), write_json(out / f"{stem}.json", self.summary())


@contextlib.contextmanager
def interruptible(master):
    """SIGINT and SIGTERM only set ``master.interrupted`` while a run is under way: the master
    stops at the next tick with an "interrupted" failure, keeping what was recorded. (A
    KeyboardInterrupt raised inside an FMU's Python code would be fmi2Fatal.) Outside the
    main thread, where no handler can be installed, nothing changes. ``master`` may be any
    object with an ``interrupted`` attribute (the command line defers a signal that arrives
    while the FMUs load, and hands it to the run, which then stops at its first tick)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        master.interrupted = signum

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


#: the exit status of a process stopped by a signal, as a shell reports it (128 + the number)
def signal_status(failure) -> Optional[int]:
    if failure is not None and failure.component == "master" and failure.reason.startswith("interrupted"):
        for sig in (signal.SIGINT, signal.SIGTERM):
            if sig.name in failure.reason:
                return 128 + int(sig)
        return 130
    return None


class Runner:
    """Loads a system's FMUs once; :meth:`run` as often as needed with other parameters."""

    def __init__(self, system: System | str | Path | None = None):
        self.system = system if isinstance(system, System) else load_system(system)
        if not self.system.validated:
            self.system.validate()
        self.master = Master(self.system)

    def stop_time(self, stop_time: Optional[float] = None) -> float:
        """The end of a run [s]: ``stop_time``, else the system's, else 10 s."""
        stop = self.system.stop_time if stop_time is None else stop_time
        return 10.0 if stop is None else stop

    def n_steps(self, stop_time: Optional[float] = None) -> int:
        """The communication steps of a run to ``stop_time`` (see :meth:`stop_time`; checked
        by :func:`time_grid`)."""
        return time_grid(self.system, stop_time)[1]

    def run(self, overrides: Optional[dict[str, Any]] = None, ordering: str = "gauss-seidel",
            stop_time: Optional[float] = None, progress: Optional[Callable[[float], None]] = None,
            timed: bool = False, real_time: Optional[float] = None,
            manipulator: Optional[Manipulator] = None) -> RunResult:
        """One run. ``real_time``: pace the ticks to the wall clock at that factor (1: real
        time; :class:`~takeover.engine.realtime.Pacer`); ``manipulator``: override outputs'
        connection values and record its own columns during this run."""
        m = self.master
        params = apply_overrides(self.system, overrides or {})
        algo = algorithm_class(ordering)(m)
        k0, n_steps = time_grid(self.system, stop_time)
        stop = (k0 + n_steps) * m.h_ns / 1e9
        pacer = None if real_time is None else Pacer(m.h_ns, real_time, n_ticks=n_steps + 1)
        if manipulator is not None:
            m.attach(manipulator)
        try:
            rec = Recorder(m.columns, n_steps + 1, m.h_ns, k0)
            t_start = time.perf_counter()
            step_times = None
            k_done = 0
            with interruptible(m):
                failure = m.initialize(params, algo, stop)
                if failure is None and m.interrupted:
                    failure = m.interruption(self.system.start_time)
                stage = "initialize" if failure is not None and not m.interrupted else "run"
                if failure is None:
                    prog = None if progress is None else (lambda k: progress((k - k0) / max(n_steps, 1)))
                    stamps = np.empty(n_steps + 1) if timed else None
                    if manipulator is None:
                        observe = rec.observe
                    else:
                        def observe(k, sig, _rec=rec.observe, _man=manipulator.observed):
                            _rec(k, sig)
                            _man(k, sig)
                    try:
                        k_done, failure = algo.run(n_steps, k0, observe, prog, stamps, pacer)
                    except KeyboardInterrupt:
                        # Ctrl-C outside the main thread's handler: stop like a failure, keep the record
                        t_last = float(rec.time[rec.n - 1]) if rec.n else self.system.start_time
                        failure = Failure("master", t_last, "interrupted (SIGINT: KeyboardInterrupt)")
                    if timed:
                        step_times = np.diff(stamps) if failure is None else None
            wall = time.perf_counter() - t_start
            extra = {}
            if manipulator is not None:
                manipulator.end(k_done, failure)
                extra = {manipulator.name.lower(): manipulator.summary()}
        finally:
            if manipulator is not None:
                m.detach()
        m.interrupted = None  # handled: the next run starts afresh
        result = RunResult(self.system, algo.name, params, rec, failure, wall, n_steps, step_times,
                           None if pacer is None else pacer.stats(), extra, stage,
                           tuple(w for s in m.slaves for w in s.warnings))
        if failure is None:
            result.failure = non_finite_metrics(result)
        return result

    def close(self) -> None:
        self.master.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def non_finite_metrics(result: RunResult) -> Optional[Failure]:
    """A run whose signals stayed finite but whose metrics overflow (squares of 1e200) did
    not succeed: the Failure naming the metric and the largest signal, or None."""
    m = result.metrics
    if not m:
        return None
    bad = [k for k, v in m.items() if not np.all(np.isfinite(np.asarray(v, dtype=float)))]
    if not bad:
        return None
    rec = result.record
    data = np.abs(rec.data[: rec.n])
    col = int(np.argmax(data.max(axis=0))) if rec.n else 0
    t_end = float(rec.time[-1]) if rec.n else result.system.start_time
    return Failure("master", t_end, f"metric {bad[0]} = {m[bad[0]]} is not finite: the signal "
                                    f"{rec.columns[col]} reaches {data[:, col].max():.3g}; check the "
                                    "physical parameters and initial values")


def run_once(overrides=None, system=None, **kw) -> RunResult:
    with Runner(system) as r:
        return r.run(overrides, **kw)
