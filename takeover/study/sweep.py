"""Sweeps: many runs of the system on Dask, kept one file per finished run, resumable.

    sweep = Sweep(strategies=STRATEGIES, maneuvers=("LC", "DLC"), drivers=panel_names,
                  grid={"Arbiter.k1": [0.25, 0.5]})          # optional user grid
    table = run_sweep(sweep, "results/study", workers=2)     # or scheduler="tcp://host:8786"

* Every combination of strategy x maneuver x driver x the user grid (``component.name`` or a
  bare ``name`` -> list of values) is one run, named by a deterministic key: the hash of the
  run's overrides (driver weights, strategy, maneuver, grid values), the ordering and the
  system description. A finished run is written to ``<out>/runs/<key>.json`` (its row of the
  table) and ``<key>.npz`` (its traces for the figures), atomically (temporary file, then
  ``os.replace``, the JSON last), so an interrupted sweep resumes without redoing them.
* Dask: a :class:`distributed.LocalCluster` on this machine by default (processes, one
  thread per worker, no dashboard), or an existing scheduler. Each worker process keeps one
  :class:`takeover.engine.run.Runner` per system in a module-level cache: FMUs are loaded once per
  process and reset (``fmi2Reset``) between runs, never reloaded. Tasks are submitted with
  ``retries`` so a run lost with its worker is run again elsewhere. The runs of one driver
  share one game, whose gain map (cached per process by ``fmus.common.game``) is the costly
  part of initialization, so each driver's runs prefer one worker (:func:`driver_homes`).
* The table (one row per run, every metric) is written to ``<out>/table.csv`` (and
  ``table.parquet`` when pyarrow is installed). Normalisation across strategies is the
  report's job (:mod:`takeover.study.report`), not the sweep's.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence

import attrs
import numpy as np

from ..engine.fileio import atomic_write
from ..engine.limits import env_limit
from fmus.common.transition import PAPER_STRATEGIES

from ..engine.progress import progress_bar
from ..engine.names import MANEUVERS as TRACK_MANEUVERS, STRATEGIES, maneuver_index, strategy_index

#: the maneuvers a sweep runs (the scripted ones; a table needs its file): name -> Track.maneuver
MANEUVERS = {name: TRACK_MANEUVERS.index(name) for name in ("LC", "DLC")}
#: columns of the table, before the grid's
ID_COLUMNS = ("key", "maneuver", "strategy", "driver")
METRIC_COLUMNS = ("E", "e_y", "e_psi", "beta", "T_D", "T_D_min", "T_D_max", "T_A_min", "T_A_max",
                  "delta_dot_min", "delta_dot_max", "max_abs_e_y")
TAIL_COLUMNS = ("ok", "failure", "warning", "wall_s")
#: traces kept per run for the figures
TRACES = ("Arbiter.alpha", "DriverPlayer.T_D", "AdasPlayer.T_A", "Vehicle.y", "Track.y_ref")


class SweepError(ValueError):
    """A bad sweep specification or an unusable results folder (one line)."""


@attrs.define
class RunSpec:
    key: str
    strategy: str
    maneuver: str
    driver: str
    grid: dict
    overrides: dict
    ordering: str = "gauss-seidel"
    system: Optional[str] = None

    def as_task(self) -> dict:
        return attrs.asdict(self)


def run_key(overrides: Mapping[str, Any], ordering: str = "gauss-seidel", system: Optional[str] = None,
            fingerprint: str = "") -> str:
    """Deterministic name of a run: a hash of its overrides, ordering, system and the system's
    fingerprint (:meth:`takeover.engine.system.System.fingerprint`: the FMUs' GUIDs, parameter values,
    connections), so results stored by another build of the FMUs are never reused."""
    text = json.dumps({"overrides": {k: overrides[k] for k in sorted(overrides)}, "ordering": ordering,
                       "system": system or "default", "fingerprint": fingerprint},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def parse_grid(items: Iterable[str]) -> dict[str, list]:
    """``["Arbiter.k1=0.25,0.5", "t_E=7,8"]`` -> ``{"Arbiter.k1": ["0.25", "0.5"], ...}``."""
    grid: dict[str, list] = {}
    for item in items or ():
        if "=" not in item:
            raise SweepError(f"grid entry {item!r}: write component.name=v1,v2,...")
        name, values = item.split("=", 1)
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not name.strip() or not vals:
            raise SweepError(f"grid entry {item!r}: a name and at least one value are needed")
        grid[name.strip()] = [_number_or_text(v) for v in vals]
    return grid


def _number_or_text(v: str):
    """A grid or table value: an xs:int or xs:double as a number, anything else as text."""
    from ..engine.system import parse_value
    for type_ in ("Integer", "Real"):
        try:
            return parse_value(v, type_)
        except ValueError:
            pass
    return v


#: the most runs a sweep may have unless the user raises it (TAKEOVER_MAX_RUNS)
MAX_RUNS = 100_000


def max_runs() -> int:
    return env_limit("TAKEOVER_MAX_RUNS", MAX_RUNS, integer=True, error=SweepError)


def effective_key(params: Mapping[str, Mapping], ordering: str, system: Optional[str], fingerprint: str,
                  driver: str = "") -> str:
    """The key of a run from the parameter values it really runs with (every component's,
    after the overrides) and its driver's name, so two requests that run the same thing
    share one stored run and a request never takes another run's key."""
    flat = {f"{c}.{p}": v.value for c, ps in params.items() for p, v in ps.items()}
    flat["driver"] = driver
    return run_key(flat, ordering, system, fingerprint)


@attrs.define
class Sweep:
    """strategies x maneuvers x drivers x grid (a product); names as in the paper."""

    strategies: Sequence[str] = PAPER_STRATEGIES  #: the paper's six (the others: name them)
    maneuvers: Sequence[str] = ("LC", "DLC")
    drivers: Optional[Sequence[str]] = None  #: None: the whole panel
    grid: dict = attrs.field(factory=dict)  #: name -> list of values
    profiles: Sequence[str] = ()  #: human-factor profiles (a dimension, column ``profile``); () none
    panel: Optional[str] = None  #: driver panel CSV (default: the shipped one)
    profile_file: Optional[str] = None  #: profiles CSV (default: the shipped one)
    system: Optional[str] = None  #: .ssd (default: the repository's system)
    ordering: str = "gauss-seidel"

    def runs(self) -> list[RunSpec]:
        from .drivers import DriverError, get_driver, load_panel, load_profiles

        strategies = [_strategy_name(s) for s in self.strategies]
        maneuvers = [_maneuver_name(m) for m in self.maneuvers]
        names = list(load_panel(self.panel)) if self.drivers is None else list(self.drivers)
        drivers = {n: get_driver(n, self.panel) for n in names}
        grid_names = list(self.grid)
        count = len(names) * len(maneuvers) * len(strategies) * max(len(self.profiles), 1) * \
            math.prod(len(self.grid[g]) for g in grid_names)
        if count > max_runs():
            raise SweepError(f"the sweep has {count} runs, over the limit of {max_runs()} (raise it with "
                             "TAKEOVER_MAX_RUNS)")
        known = load_profiles(self.profile_file) if self.profiles else {}
        for p in self.profiles:
            if p not in known:
                raise SweepError(str(DriverError(f"unknown profile {p!r}; one of {', '.join(known)}")))
        profiles = [known[p] for p in self.profiles] or [None]
        from ..engine.system import SystemDescriptionError, apply_overrides, load_system
        system = load_system(self.system)
        fingerprint = system.fingerprint()
        out, seen = [], set()
        for prof, d, m, s, values in itertools.product(profiles, names, maneuvers, strategies,
                                                       itertools.product(*(self.grid[g] for g in grid_names))):
            grid = dict(zip(grid_names, values))
            overrides = {**drivers[d].overrides(), **(prof.overrides(d) if prof else {}),
                         "strategy": STRATEGIES.index(s), "Track.maneuver": MANEUVERS[m], **grid}
            try:  # a wrong name or value is one error before any cluster starts, not 120 lost runs
                params = apply_overrides(system, overrides)
            except SystemDescriptionError as e:
                raise SweepError(f"run {d}/{m}/{s}: {e}") from None
            key = effective_key(params, self.ordering, self.system, fingerprint, d)
            if key in seen:  # e.g. --grid strategy=... over several strategies: one run, stored once
                continue
            seen.add(key)
            # labelled with what runs: a grid may set the strategy or the maneuver itself
            s_run, m_run = _label(params, "Arbiter", "strategy", STRATEGIES, s), \
                _label(params, "Track", "maneuver", TRACK_MANEUVERS, m)
            ran = {g: _effective(params, g) for g in grid_names}
            if prof is not None:  # a label column of the table, like a grid axis
                ran = {"profile": prof.name, **ran}
            out.append(RunSpec(key, s_run, m_run, d, ran, overrides, self.ordering, self.system))
        return out


def _label(params, component: str, name: str, names: Sequence[str], default: str) -> str:
    p = params.get(component, {}).get(name)
    return names[p.value] if p is not None and isinstance(p.value, int) and 0 <= p.value < len(names) else default


def _effective(params, key: str):
    """The value a grid entry ``component.name`` or bare ``name`` runs with."""
    comp, _, name = key.rpartition(".")
    for c in ([comp] if comp else list(params)):
        if name in params.get(c, {}):
            return params[c][name].value
    return None


def make_spec(driver: str, weights: Mapping[str, Any], strategy: str, maneuver: str, grid: Mapping[str, Any],
              fingerprint: str, ordering: str = "gauss-seidel", system: Optional[str] = None) -> RunSpec:
    """The run of one driver (its parameter overrides), strategy and maneuver at a grid point,
    for the population and the tuner, which name every run's strategy and maneuver themselves
    and draw each driver once: keyed by the requested overrides (:func:`run_key`), without
    the cost of resolving every run's effective parameters that :meth:`Sweep.runs` pays to
    merge requests that run the same thing."""
    overrides = {**weights, "strategy": STRATEGIES.index(strategy), "Track.maneuver": MANEUVERS[maneuver], **grid}
    return RunSpec(run_key(overrides, ordering, system, fingerprint), strategy, maneuver, driver, dict(grid),
                   overrides, ordering, system)


def _strategy_name(s) -> str:
    try:
        return STRATEGIES[strategy_index(s)]
    except ValueError as e:
        raise SweepError(str(e)) from None


def _maneuver_name(m) -> str:
    try:
        return TRACK_MANEUVERS[maneuver_index(m, tuple(MANEUVERS))]
    except ValueError as e:
        raise SweepError(str(e)) from None


# ------------------------------------------------------------------ on the worker
_RUNNERS: dict = {}  # system -> Runner, one per process: FMUs loaded once, reset between runs


def _runner(system: Optional[str]):
    r = _RUNNERS.get(system)
    if r is None:
        from ..engine.run import Runner
        r = _RUNNERS[system] = Runner(system)
    return r


def execute(task: dict) -> dict:
    """Run one :class:`RunSpec` (as a dict) with this process's Runner; its row and traces
    (none when the task says ``"traces": False``)."""
    t0 = time.perf_counter()
    result = _runner(task["system"]).run(task["overrides"], ordering=task["ordering"])
    m = result.metrics or {}
    row: dict[str, Any] = {"key": task["key"], "maneuver": task["maneuver"], "strategy": task["strategy"],
                           "driver": task["driver"], **task["grid"]}
    for name in ("E", "e_y", "e_psi", "beta", "T_D", "max_abs_e_y"):
        row[name] = m.get(name, float("nan"))
    for name in ("T_D", "T_A", "delta_dot"):
        lo, hi = m.get(f"{name}_range", (float("nan"), float("nan")))
        row[f"{name}_min"], row[f"{name}_max"] = lo, hi
    row["ok"] = bool(result.ok)
    row["failure"] = "" if result.ok else str(result.failure)
    row["warning"] = " | ".join(result.warnings)  # e.g. a loop the step samples unstably: not the game's run
    row["wall_s"] = time.perf_counter() - t0
    rec = result.record
    traces = None
    if task.get("traces", True):
        traces = {"time": rec.time}
        for c in TRACES:
            if c in rec.index:
                traces[c] = rec[c].copy()
    return {"row": row, "traces": traces, "pid": os.getpid()}


def execute_chunk(tasks: Sequence[dict]) -> list[dict]:
    """Run several :class:`RunSpec` tasks (one driver and maneuver) one after the other."""
    return [execute(task) for task in tasks]


def chunks(specs: Sequence[RunSpec], size: int) -> list[list[RunSpec]]:
    """The runs grouped by driver and maneuver (the sweep's order kept), at most ``size`` each.

    One task per run cost the client's process (the scheduler of a LocalCluster lives there)
    about 15 ms of CPU a run, taken from the workers on a 2-core machine; a chunk of runs of
    one driver also keeps that driver's game, and its gain map, on one worker."""
    groups: dict[tuple, list[RunSpec]] = {}
    for s in specs:
        groups.setdefault((s.driver, s.maneuver), []).append(s)
    return [g[i:i + size] for g in groups.values() for i in range(0, len(g), size)]


def worker_peak_rss_mb() -> float:
    """Peak resident memory of this process [MB] (for ``client.run``)."""
    import resource
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 if sys.platform != "darwin" else kb / 2 ** 20


def warm_up(system: Optional[str] = None) -> int:
    """Load this worker's Runner (FMUs) ahead of the first run; returns the pid."""
    _runner(system)
    return os.getpid()


# ------------------------------------------------------------------ the store
class Store:
    """``<out>/runs/<key>.json`` + ``<key>.npz`` per finished run, verified when read.

    The JSON is ``{"schema", "key", "row", "row_sha256", "npz_sha256"}``: a stored run counts
    as done only if the JSON parses to that schema, names its own key (the file's name), its
    row matches its checksum and the ``.npz`` beside it matches its own. A run that does not
    verify (emptied, edited, truncated, another run's file copied over) is moved aside into
    ``runs/damaged/`` with a warning on stderr and is redone; nothing is deleted."""

    SCHEMA = 2

    def __init__(self, out, warn: Optional[Callable[[str], None]] = None):
        self.out = Path(out)
        self.runs = self.out / "runs"
        self.warn = warn or (lambda text: print(f"takeover: warning: {text}", file=sys.stderr))
        try:
            self.runs.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SweepError(f"{self.runs}: cannot create the results folder ({e.strerror})") from None

    @staticmethod
    def _digest(data: bytes) -> str:
        return hashlib.sha256(data).hexdigest()

    @staticmethod
    def _row_text(row: dict) -> bytes:
        return json.dumps(row, sort_keys=True, allow_nan=True, default=str).encode()

    def _verified(self, key: str) -> Optional[str]:
        """Why the stored run ``key`` does not verify, or None if it does."""
        try:
            record = json.loads((self.runs / f"{key}.json").read_bytes())
        except (OSError, ValueError, RecursionError) as e:
            return f"unreadable ({type(e).__name__})"
        if not isinstance(record, dict) or record.get("schema") != self.SCHEMA or \
                set(record) != {"schema", "key", "row", "row_sha256", "npz_sha256"}:
            return "not a stored run of this version (schema)"
        if record["key"] != key or not isinstance(record["row"], dict) or record["row"].get("key") != key:
            return "belongs to another run (its key)"
        if record["row_sha256"] != self._digest(self._row_text(record["row"])):
            return "its row does not match its checksum (edited?)"
        try:
            npz = (self.runs / f"{key}.npz").read_bytes()
        except OSError:
            return "its traces (.npz) are missing"
        if record["npz_sha256"] != self._digest(npz):
            return "its traces (.npz) do not match their checksum (truncated?)"
        return None

    def _set_aside(self, key: str, why: str) -> None:
        damaged = self.runs / "damaged"
        damaged.mkdir(exist_ok=True)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        for suffix in (".json", ".npz"):
            src = self.runs / f"{key}{suffix}"
            if src.exists():
                os.replace(src, damaged / f"{key}.{stamp}.{os.getpid()}{suffix}")
        self.warn(f"stored run {key} in {self.runs} is damaged: {why}; moved to {damaged} and redone")

    def done(self) -> set[str]:
        """The keys of the stored runs that verify (the others are set aside)."""
        keys = set()
        for p in self.runs.glob("*.json"):
            why = self._verified(p.stem)
            if why is None:
                keys.add(p.stem)
            else:
                self._set_aside(p.stem, why)
        return keys

    def row(self, key: str) -> dict:
        why = self._verified(key)
        if why is not None:
            raise SweepError(f"{self.runs / (key + '.json')}: {why}; run the sweep again to redo it")
        return json.loads((self.runs / f"{key}.json").read_bytes())["row"]

    def traces(self, key: str) -> dict[str, np.ndarray]:
        why = self._verified(key)
        if why is not None:
            raise SweepError(f"{self.runs / (key + '.npz')}: {why}; run the sweep again to redo it")
        with np.load(self.runs / f"{key}.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def put(self, key: str, row: dict, traces: Mapping[str, np.ndarray]) -> None:
        import io
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **traces)
        npz = buffer.getvalue()
        record = {"schema": self.SCHEMA, "key": key, "row": row,
                  "row_sha256": self._digest(self._row_text(row)), "npz_sha256": self._digest(npz)}
        atomic_write(self.runs / f"{key}.npz", lambda f: f.write(npz), binary=True)
        atomic_write(self.runs / f"{key}.json", lambda f: json.dump(record, f, allow_nan=True, default=str))


# ------------------------------------------------------------------ the client side
def stream_chunks(client, groups: Iterable[Sequence[RunSpec]], *, retries: int = 2, max_in_flight: int = 0,
                  homes: Optional[Mapping[str, list]] = None, traces: Callable[[RunSpec], bool] = lambda s: True):
    """Run chunks of runs on ``client``, yielding ``(group, results)`` as each chunk finishes.

    At most ``max_in_flight`` chunks are submitted at a time (0: all at once); the next ones
    are submitted as results come back, so neither the client nor the scheduler ever holds
    the whole study. ``results`` is the list of :func:`execute` results, or the exception of
    a chunk lost beyond its ``retries``. ``homes``: driver -> preferred workers
    (:func:`driver_homes`); ``traces(spec)``: whether a run sends its traces back."""
    from distributed import as_completed

    todo = iter(groups)
    pending: dict = {}
    finished = as_completed()

    def top_up() -> None:
        while not max_in_flight or len(pending) < max_in_flight:
            group = next(todo, None)
            if group is None:
                return
            key = "takeover-runs-" + hashlib.sha256("".join(s.key for s in group).encode()).hexdigest()[:20]
            home = (homes or {}).get(group[0].driver)
            fut = client.submit(execute_chunk, [{**s.as_task(), "traces": traces(s)} for s in group], key=key,
                                pure=False, retries=retries, workers=home, allow_other_workers=home is not None)
            pending[fut.key] = group
            finished.add(fut)

    top_up()
    try:
        for fut in finished:
            group = pending.pop(fut.key)
            try:
                results = fut.result()
            except Exception as e:  # noqa: BLE001 - runs lost beyond their retries
                results = e
            fut.release()
            yield group, results
            top_up()
    finally:  # an interruption (or the caller stopping) cancels what is still under way
        for key in list(pending):
            client.cancel(key)


@attrs.define
class SweepOutcome:
    table: list  #: rows (dicts), one per run of the sweep (finished earlier or now)
    ran: int  #: runs made now
    skipped: int  #: runs found finished in the results folder
    errors: list  #: (key, message) of runs that raised (their worker lost, ...)
    wall: float
    worker_rss_mb: dict  #: worker address -> peak RSS [MB]
    table_path: Optional[Path] = None
    runs_wall: float = 0.0  #: from the first task submitted to the last result [s]


#: Dask settings of the clients of :func:`make_client` and of our own LocalCluster (see there)
SHORT_LOGS = {"distributed.admin.low-level-log-length": 100,
              "distributed.diagnostics.computations.max-history": 10,
              "distributed.admin.system-monitor.log-length": 120}
#: ... and the periodic work of every Dask process that nobody reads without a dashboard: the
#: event-loop tick (50 a second by default), the system monitor (2 a second), the workers'
#: statistical profiler (a sample of the running thread's stack every 10 ms). Idle, our
#: LocalCluster of 2 workers spent 35 ms/s of CPU in the client's process and 40-54 ms/s in the
#: workers and nannies with Dask's defaults, 15 and 12.5 ms/s with these: about 3 % of a
#: 2-core machine given back to the runs.
QUIET = {"distributed.admin.tick.interval": "1s",
         "distributed.admin.system-monitor.interval": "2s",
         "distributed.worker.profile.enabled": False}
CLUSTER_SETTINGS = {**SHORT_LOGS, **QUIET}


def make_client(workers: int = 2, scheduler: Optional[str] = None):
    """A Dask client: the scheduler at ``scheduler``, or a new LocalCluster of ``workers``.

    Dask keeps logs for developers that nobody reads without a dashboard, and a LocalCluster's
    scheduler lives in this process: the last 1,000 messages of every batched stream (the
    client's to the scheduler, the scheduler's to each worker and to the client: each a task's
    whole specification), 1,000 transitions and events, 100 past computations, and the system
    monitor's samples for an hour (two a second). They grew the client by about 13 objects and
    3 KB a task until they filled (``benchmarks/bench_population.py --stand-in``). Each log's
    length is read when the object that keeps it is made, so the client, the cluster and the
    streams between them are all made under :data:`CLUSTER_SETTINGS` (those logs short, the
    periodic work of :data:`QUIET` less often); the workers' processes get the settings too (a
    nanny passes its configuration on). A worker that its nanny restarts later
    registers outside them: the scheduler's stream to it keeps the default 1,000 messages."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            with dask.config.set(CLUSTER_SETTINGS):  # the client's own stream and event loop
                return Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as e:
            raise SweepError(f"cannot connect to the Dask scheduler at {scheduler}: {e}") from None
    if workers < 1:
        raise SweepError(f"--workers {workers}: at least 1")
    import signal
    import warnings

    # The worker processes start with Ctrl-C ignored (a disposition a child keeps): the client
    # alone answers it, by cancelling the runs and closing the cluster, instead of every worker
    # printing its own traceback.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
    try:
        # the workers register (and the scheduler opens its streams to them) before LocalCluster
        # returns; the client's streams open in Client()
        with warnings.catch_warnings(), dask.config.set(CLUSTER_SETTINGS):
            warnings.filterwarnings("ignore", message="Port .* is already in use")  # its HTTP routes move on
            # Dask's own log lines are for its developers: a run or chunk that fails reaches the
            # sweep as its exception (retried, then reported). At level 40 (ERROR) a worker still
            # printed a traceback when the scheduler closed under its heartbeat, e.g. after Ctrl-C.
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=50)
            client = Client(cluster)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    return client


def close_client(client) -> None:
    """Close a client of :func:`make_client`, and the LocalCluster it started, if any."""
    cluster = getattr(client, "cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def driver_homes(specs: Sequence[RunSpec], workers: Sequence[str]) -> dict[str, list[str]]:
    """A preferred worker per driver, balancing the number of runs.

    Runs of one driver share one game, whose verified gain map is the expensive part of a
    run's initialization (up to tenths of a second: benchmarks/bench_game.py) and is cached
    per process (fmus.common.game); so each driver's runs go to one worker (a loose
    restriction: if that worker is lost, any other takes them). With one worker (or none known
    yet) there is nothing to choose."""
    if len(workers) < 2:
        return {}
    count: dict[str, int] = {}
    for s in specs:
        count[s.driver] = count.get(s.driver, 0) + 1
    load = {w: 0 for w in workers}
    homes = {}
    for d in sorted(count, key=lambda d: -count[d]):
        w = min(load, key=load.get)
        homes[d] = [w]
        load[w] += count[d]
    return homes


def run_sweep(sweep: Sweep, out, *, workers: int = 2, scheduler: Optional[str] = None, client=None,
              retries: int = 2, progress: bool = True, on_result: Optional[Callable] = None,
              chunk_size: int = 6, specs: Optional[Sequence[RunSpec]] = None) -> SweepOutcome:
    """Run the runs of ``sweep`` not yet in ``out``; write ``out/table.csv``; the outcome.

    Runs go to the workers in chunks of up to ``chunk_size`` runs of one driver and maneuver
    (:func:`chunks`); each finished run is stored as soon as its chunk returns, so an
    interrupted sweep loses at most the chunks under way, and a retried chunk (a lost
    worker) stores nothing twice. ``specs``: ``sweep.runs()``, when the caller has them already."""
    from ..engine.fileio import claim_folder

    t0 = time.perf_counter()
    specs = sweep.runs() if specs is None else specs
    with claim_folder(out, "sweep folder"):  # one sweep per folder at a time
        return _run_sweep(specs, out, t0, workers, scheduler, client, retries, progress, on_result, chunk_size)


def _run_sweep(specs, out, t0, workers, scheduler, client, retries, progress, on_result, chunk_size) -> SweepOutcome:
    store = Store(out)
    done = store.done()
    todo = [s for s in specs if s.key not in done]
    errors: list = []
    rss: dict = {}
    runs_wall = 0.0
    if todo:
        own = client is None
        client = make_client(workers, scheduler) if own else client
        try:
            t_submit = time.perf_counter()
            home = driver_homes(todo, list(client.scheduler_info()["workers"]))
            bar = progress_bar(len(specs), "sweep", "run", enabled=progress, initial=len(specs) - len(todo))
            stream = stream_chunks(client, chunks(todo, chunk_size), retries=retries, homes=home)
            with bar, contextlib.closing(stream):  # closing: an interruption cancels the chunks under way
                for group, results in stream:
                    if isinstance(results, Exception):
                        errors.extend((s.key, f"{type(results).__name__}: {results}") for s in group)
                        results = []
                    for res in results:
                        store.put(res["row"]["key"], res["row"], res["traces"])
                        if on_result is not None:
                            on_result(res)
                    bar.update(len(group))
            runs_wall = time.perf_counter() - t_submit
            try:
                rss = client.run(worker_peak_rss_mb)
            except Exception:  # noqa: BLE001 - informative only
                rss = {}
        finally:
            if own:
                close_client(client)
    table = collect(store, specs)
    path = write_table(table, Path(out) / "table.csv")
    return SweepOutcome(table, len(todo) - len(errors), len(specs) - len(todo), errors,
                        time.perf_counter() - t0, rss, path, runs_wall)


def collect(store: Store, specs: Sequence[RunSpec]) -> list[dict]:
    """The stored rows of ``specs`` (in the sweep's order), skipping runs not finished."""
    done = store.done()
    return [store.row(s.key) for s in specs if s.key in done]


def columns_of(table: Sequence[Mapping]) -> list[str]:
    extra = []
    for row in table:
        for k in row:
            if k not in ID_COLUMNS + METRIC_COLUMNS + TAIL_COLUMNS and k not in extra:
                extra.append(k)
    return list(ID_COLUMNS) + extra + list(METRIC_COLUMNS) + list(TAIL_COLUMNS)


def write_table(table: Sequence[Mapping], path) -> Path:
    """The table as CSV (and Parquet beside it when pyarrow is installed), atomically."""
    path = Path(path)
    cols = columns_of(table)

    def write(f):
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for row in table:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    atomic_write(path, write)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return path
    pq.write_table(pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in table]), path.with_suffix(".parquet"))
    return path


def read_table(path) -> list[dict]:
    """Read ``table.csv`` back (numbers as floats, ``ok`` as bool)."""
    path = Path(path)
    try:
        f = open(path, newline="")
    except OSError as e:
        raise SweepError(f"{path}: cannot read the table ({e.strerror})") from None
    with f:
        rows = []
        for row in csv.DictReader(f):
            out: dict[str, Any] = {}
            for k, v in row.items():
                if k in ID_COLUMNS or k in ("failure", "warning"):
                    out[k] = v
                elif k == "ok":
                    out[k] = v == "True"
                else:
                    out[k] = _number_or_text(v) if v != "" else None
                    if k in METRIC_COLUMNS or k == "wall_s":
                        out[k] = float(v) if v not in ("", None) else float("nan")
            rows.append(out)
    return rows


__all__ = ["Sweep", "RunSpec", "SweepError", "SweepOutcome", "Store", "run_sweep", "run_key",
           "parse_grid", "execute", "make_client", "close_client", "make_spec", "stream_chunks", "read_table", "write_table", "worker_peak_rss_mb",
           "MANEUVERS", "METRIC_COLUMNS", "TRACES"]
