"""Population studies: thousands of sampled drivers through the co-simulation, on Dask, into Parquet.

    pop = Population(seed=1, strategies=("step", "adaptive"), maneuvers=("LC", "DLC"))
    outcome = run_population(pop, 2500, "results/pop", workers=2)   # or scheduler="tcp://host:8786"
    table = read_dataset("results/pop")                            # a pyarrow Table, one row per run

* **The sampler** is a table of parameter names -> distributions (:func:`distributions`): the
  driver's weights ``Q_D_*`` log-normal around the panel (takeover/study/data/drivers.csv; a
  weight that is zero for some panel drivers is zero with that share), and the DriverPlayer's
  human factors log-normal around the profile's values (:func:`human_factors`,
  takeover/study/data/profiles.csv) for those the built DriverPlayer's modelDescription
  declares: the others are skipped and listed in the outcome.
  Driver ``i`` of seed ``S`` draws each parameter from its own stream
  (``numpy.random.default_rng([S, i, crc32(name)])``), so a driver does not depend on the
  population's size, on the other parameters, or on the order in which drivers are run.
* **The runs** are the sweep's (:func:`takeover.study.sweep.make_spec`, :func:`~takeover.study.sweep.execute`
  in each worker's Runner): one task per driver (all its strategies and maneuvers, so its game's
  gain map is built once), submitted in a bounded window (:func:`~takeover.study.sweep.stream_chunks`),
  so neither the client nor the scheduler holds the population.
* **The results** stream into a Parquet dataset, ``<out>/dataset/part-*.parquet``
  (:class:`RunDataset`): one row per run with the driver's parameters, every metric and the wall
  time, written in parts of ``batch_rows`` rows (atomically) as runs finish. Resume reads the
  stored keys and submits only the rest; a key is never written twice. Traces are not kept,
  except for the first ``keep_traces`` drivers (a random sample, drivers being drawn
  independently), which go to the sweep's store ``<out>/runs/`` (for the report's figures).
* ``<out>/population.json`` records the seed, profile, distributions and what was skipped; a
  second call into the same folder must use the same seed, profile, system and ordering.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import time
import zlib
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Optional, Sequence

import attrs
import numpy as np

from ..engine.fileio import atomic_write
from ..engine.names import STRATEGIES
from .drivers import WEIGHT_COLUMNS, load_panel, load_profiles
from ..engine.progress import progress_bar
from .sweep import (METRIC_COLUMNS, RunSpec, Store, SweepError, _maneuver_name, _strategy_name,
                    close_client, make_client, make_spec, stream_chunks, worker_peak_rss_mb)

MANIFEST = "population.json"
DATASET = "dataset"


class PopulationError(SweepError):
    """A bad population specification or an unusable results folder (one line)."""


# ------------------------------------------------------------------ distributions
@attrs.frozen
class LogNormal:
    """``median * exp(sigma * Z)``, Z standard normal (scipy: ``lognorm(s=sigma, scale=median)``)."""
    median: float
    sigma: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.median * math.exp(self.sigma * rng.standard_normal()))

    def describe(self) -> str:
        return f"log-normal(median {self.median:.4g}, sigma {self.sigma:.3g})"


@attrs.frozen
class ZeroOr:
    """0 with probability ``p_zero``, else a draw of ``other``."""
    p_zero: float
    other: Any

    def draw(self, rng: np.random.Generator) -> float:
        zero = rng.random() < self.p_zero
        value = self.other.draw(rng)  # drawn either way: the stream's use does not depend on the outcome
        return 0.0 if zero else value

    def describe(self) -> str:
        return f"0 with probability {self.p_zero:.2g}, else {self.other.describe()}"


@attrs.frozen
class Uniform:
    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    def describe(self) -> str:
        return f"uniform({self.low:g}, {self.high:g})"


@attrs.frozen
class Fixed:
    value: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.value)

    def describe(self) -> str:
        return f"fixed {self.value:g}"


@attrs.frozen
class Seed:
    """An integer seed in ``[0, 10**9]`` (the DriverPlayer's noise_seed range)."""

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(0, 10 ** 9 + 1))

    def describe(self) -> str:
        return "integer in [0, 10^9]"


#: spread of a weight seen non-zero in fewer than 3 panel drivers (log-sd)
DEFAULT_SIGMA = 0.5


def weight_distributions(panel: Optional[str] = None) -> dict[str, Any]:
    """Each ``Q_D_*`` weight around the panel: log-normal with the geometric mean and the
    log standard deviation (ddof 1) of the panel's non-zero values (``DEFAULT_SIGMA`` with
    fewer than 3), zero with the share of panel drivers for which it is zero; ``R_D`` as
    the panel's when all agree (the torque weight sets the cost's scale)."""
    drivers = list(load_panel(panel).values())
    out: dict[str, Any] = {}
    for j, name in enumerate(WEIGHT_COLUMNS):
        values = np.array([d.Q[j] for d in drivers])
        nonzero = np.log(values[values > 0])
        if len(nonzero) == 0:
            out[name] = Fixed(0.0)
            continue
        sigma = float(np.std(nonzero, ddof=1)) if len(nonzero) >= 3 else DEFAULT_SIGMA
        dist = LogNormal(float(np.exp(nonzero.mean())), sigma)
        p_zero = 1.0 - len(nonzero) / len(values)
        out[name] = ZeroOr(p_zero, dist) if p_zero > 0 else dist
    Rs = {d.R for d in drivers}
    out["R_D"] = Fixed(Rs.pop()) if len(Rs) == 1 else LogNormal(float(np.exp(np.mean(np.log(list(Rs))))), 0.3)
    return out


#: spread between the drivers of one profile (log-sd) of each human factor
HUMAN_SPREAD = 0.3
#: human factors held at the profile's value for every driver (not a trait that varies much)
HELD = ("noise_tc", "T_max")


def human_factors(profile: str, path: Optional[str] = None) -> dict[str, Any]:
    """The DriverPlayer's human factors of ``profile`` (takeover/study/data/profiles.csv, sources
    in docs/drivers.md): each log-normal around the profile's value (``HUMAN_SPREAD``), those in
    ``HELD`` and zeros fixed, and a noise seed per driver; ``ideal``: none."""
    profiles = load_profiles(path)
    if profile not in profiles:
        raise PopulationError(f"--profile {profile!r}: unknown; choose from {', '.join(profiles)}")
    out: dict[str, Any] = {}
    for name, value in profiles[profile].values.items():
        out[name] = Fixed(value) if name in HELD or value == 0 else LogNormal(float(value), HUMAN_SPREAD)
    if out:
        out["noise_seed"] = Seed()
    return out


def driver_player_parameters(system) -> set[str]:
    """The parameter names the system's (built) DriverPlayer declares."""
    comp = system.components.get("DriverPlayer")
    if comp is None or comp.model_description is None:
        return set()
    return {v.name for v in comp.model_description.modelVariables if v.causality == "parameter"}


def distributions(profile: str = "typical", panel: Optional[str] = None,
                  available: Optional[set] = None) -> tuple[dict[str, Any], list[str]]:
    """``(table, skipped)``: parameter override name -> distribution, and the human-factor
    parameters of ``profile`` not in ``available`` (the DriverPlayer's parameter names)."""
    factors = human_factors(profile)
    table = weight_distributions(panel)
    skipped = []
    for name, dist in factors.items():
        if available is not None and name not in available:
            skipped.append(name)
        else:
            table[f"DriverPlayer.{name}"] = dist
    return table, skipped


def draw(table: Mapping[str, Any], seed: int, index: int) -> dict[str, Any]:
    """Driver ``index`` of seed ``seed``: each parameter from its own stream."""
    return {name: dist.draw(np.random.default_rng([seed, index, zlib.crc32(name.encode())]))
            for name, dist in table.items()}


def column(name: str) -> str:
    """Dataset column of a parameter override (``DriverPlayer.t_react`` -> ``t_react``)."""
    return name.split(".")[-1]


# ------------------------------------------------------------------ the population
@attrs.define
class Population:
    """A seeded population of sampled drivers, run for strategies x maneuvers."""

    seed: int = 0
    profile: str = "typical"
    strategies: Sequence[str] = ("step", "adaptive")
    maneuvers: Sequence[str] = ("LC", "DLC")
    panel: Optional[str] = None  #: the panel the weights are drawn around (default: the shipped one)
    system: Optional[str] = None
    ordering: str = "gauss-seidel"
    table: dict = attrs.field(init=False, factory=dict)
    skipped: list = attrs.field(init=False, factory=list)
    fingerprint: str = attrs.field(init=False, default="")

    def __attrs_post_init__(self):
        from ..engine.system import SystemDescriptionError, apply_overrides, load_system

        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PopulationError(f"--seed {self.seed!r}: a non-negative integer")
        self.strategies = [_strategy_name(s) for s in self.strategies]
        self.maneuvers = [_maneuver_name(m) for m in self.maneuvers]
        system = load_system(self.system)
        self.fingerprint = system.fingerprint()
        self.table, self.skipped = distributions(self.profile, self.panel, driver_player_parameters(system))
        try:  # a wrong name or value is one error before any cluster starts
            for spec in self.specs(0):
                apply_overrides(system, spec.overrides)
        except SystemDescriptionError as e:
            raise PopulationError(f"driver {self.name(0)}: {e}") from None

    @staticmethod
    def name(index: int) -> str:
        return f"p{index:06d}"

    def driver(self, index: int) -> dict[str, Any]:
        return draw(self.table, self.seed, index)

    def specs(self, index: int, params: Optional[Mapping[str, Any]] = None) -> list[RunSpec]:
        """The runs of driver ``index`` (its parameters ``params`` when drawn already): every
        strategy and maneuver."""
        params = self.driver(index) if params is None else params
        return [make_spec(self.name(index), params, s, m, {}, self.fingerprint, self.ordering, self.system)
                for m in self.maneuvers for s in self.strategies]

    def manifest(self) -> dict:
        return {"seed": self.seed, "profile": self.profile, "panel": self.panel, "system": self.system,
                "ordering": self.ordering, "fingerprint": self.fingerprint,
                "distributions": {n: d.describe() for n, d in self.table.items()},
                "skipped": self.skipped}


# ------------------------------------------------------------------ the Parquet dataset
class RunDataset:
    """``<out>/dataset/part-*.parquet``: one row per run, written in parts, atomically."""

    def __init__(self, out):
        self.dir = Path(out) / DATASET
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise PopulationError(f"{self.dir}: cannot create the dataset folder ({e.strerror})") from None
        self.session = f"{int(time.time() * 1000):x}-{os.getpid()}"
        self.parts = 0

    def files(self) -> list[Path]:
        return sorted(self.dir.glob("part-*.parquet"))

    def keys(self) -> set[str]:
        return set(self.columns("key")["key"])

    def columns(self, *names: str) -> dict[str, list]:
        """Some columns of every stored row (name -> values)."""
        import pyarrow.parquet as pq
        out: dict[str, list] = {n: [] for n in names}
        for f in self.files():
            part = pq.read_table(f, columns=list(names))
            for n in names:
                out[n].extend(part.column(n).to_pylist())
        return out

    def write(self, rows: Sequence[Mapping]) -> Optional[Path]:
        """A new part with ``rows`` (same columns in every row)."""
        if not rows:
            return None
        import pyarrow as pa
        import pyarrow.parquet as pq
        table = pa.Table.from_pylist(list(rows))
        path = self.dir / f"part-{self.session}-{self.parts:05d}.parquet"
        self.parts += 1
        return atomic_write(path, lambda f: pq.write_table(table, f), binary=True)

    def read(self):
        """Every stored row as one pyarrow Table (empty folder: None)."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        files = self.files()
        if not files:
            return None
        return pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")


def read_dataset(out):
    """The population's runs (a pyarrow Table); one line of error when there are none."""
    table = RunDataset(out).read() if (Path(out) / DATASET).is_dir() else None
    if table is None:
        raise PopulationError(f"{out}: no population dataset there (run 'takeover population' first)")
    return table


def is_population(out) -> bool:
    return (Path(out) / MANIFEST).is_file()


def read_manifest(out) -> dict:
    return json.loads((Path(out) / MANIFEST).read_text())


def _check_manifest(pop: Population, out: Path) -> None:
    if not is_population(out):
        return
    old = read_manifest(out)
    for field in ("seed", "profile", "panel", "system", "ordering"):
        if old.get(field) != getattr(pop, field):
            raise PopulationError(f"{out} holds a population of {field} {old.get(field)!r}, not "
                                  f"{getattr(pop, field)!r}: use another --out")


# ------------------------------------------------------------------ running
@attrs.define
class PopulationOutcome:
    drivers: int
    runs: int  #: runs of the population (finished earlier or now)
    ran: int  #: runs made now
    skipped: int  #: runs found in the dataset
    errors: list  #: (key, message) of runs lost beyond their retries (not stored: a resume redoes them)
    failed: int  #: runs stored whose co-simulation failed (ok = False)
    wall: float
    runs_wall: float
    worker_rss_mb: dict
    skipped_parameters: list
    dataset: Path


def dataset_row(spec: RunSpec, index: int, params: Mapping[str, Any], result_row: Mapping[str, Any]) -> dict:
    """The dataset's row of a run: who (key, driver, its index, maneuver, strategy), the
    driver's parameters, every metric of the worker's row, ok, failure, warning, wall time."""
    row = {"key": spec.key, "driver": spec.driver, "index": index, "maneuver": spec.maneuver,
           "strategy": spec.strategy}
    row.update({column(n): v for n, v in params.items()})
    row.update({k: result_row[k] for k in METRIC_COLUMNS})
    row.update(ok=result_row["ok"], failure=result_row["failure"], warning=result_row.get("warning", ""),
               wall_s=result_row["wall_s"])
    return row


def run_population(pop: Population, n: int, out, *, workers: int = 2, scheduler: Optional[str] = None,
                   client=None, retries: int = 2, progress: bool = True, keep_traces: int = 0,
                   batch_rows: int = 500, flush_s: float = 30.0, in_flight_per_worker: int = 3,
                   on_row: Optional[Callable[[dict, int], None]] = None) -> PopulationOutcome:
    """Run the ``n`` first drivers of ``pop`` (the runs not yet in ``out``) into ``out``'s dataset.

    Rows are written in parts of ``batch_rows`` (or after ``flush_s`` seconds), and whatever is
    buffered when the loop ends for any reason (an interruption included);
    ``on_row(row, runs_finished)`` is called for every row stored (runs_finished counts the
    runs of the population found in the dataset too)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise PopulationError(f"--drivers {n!r}: at least 1")
    if keep_traces < 0:
        raise PopulationError(f"--keep-traces {keep_traces}: 0 or more")
    t0 = time.perf_counter()
    out = Path(out)
    _check_manifest(pop, out)
    dataset = RunDataset(out)
    atomic_write(out / MANIFEST, lambda f: json.dump({**pop.manifest(), "strategies": list(pop.strategies),
                                                       "maneuvers": list(pop.maneuvers)}, f, indent=1))
    stored = dataset.columns("key", "index", "strategy", "maneuver")
    done = set(stored["key"])  # the stored keys only (resume); the keys written now are not kept
    total = n * len(pop.strategies) * len(pop.maneuvers)
    found = sum(i < n and s in pop.strategies and m in pop.maneuvers
                for i, s, m in zip(stored["index"], stored["strategy"], stored["maneuver"]))
    del stored
    under_way: dict[str, tuple[int, dict]] = {}  # driver -> (index, parameters) of the chunks submitted

    def todo() -> Iterator[list[RunSpec]]:
        for i in range(n):
            params = pop.driver(i)  # drawn once per driver
            group = [s for s in pop.specs(i, params) if s.key not in done]
            if group:
                under_way[group[0].driver] = (i, params)
                yield group

    groups = todo()
    first = next(groups, None)
    errors: list = []
    rss: dict = {}
    buffer: list[dict] = []
    ran = failed = 0
    store = Store(out) if keep_traces else None
    last_flush = t_runs = time.perf_counter()
    own = client is None and first is not None
    if own:
        client = make_client(workers, scheduler)
    bar = progress_bar(total, "population", "run", enabled=progress and first is not None, initial=found)
    try:
        if first is not None:
            n_workers = max(len(client.scheduler_info()["workers"]), 1)
            t_runs = time.perf_counter()
            stream = stream_chunks(client, itertools.chain([first], groups), retries=retries,
                                   max_in_flight=in_flight_per_worker * n_workers,
                                   traces=lambda s: int(s.driver[1:]) < keep_traces)
            with contextlib.closing(stream):  # an interruption cancels the tasks under way
                for group, results in stream:
                    index, params = under_way.pop(group[0].driver)
                    if isinstance(results, Exception):
                        errors.extend((s.key, f"{type(results).__name__}: {results}") for s in group)
                        results = []
                    # A key is written once without a set of the keys written now (a per-run
                    # object in the client): the stored keys are left out of every group, each
                    # driver's group is submitted once, and stream_chunks yields each once
                    # (a retried task is the same future).
                    for spec, res in zip(group, results):
                        row = dataset_row(spec, index, params, res["row"])
                        buffer.append(row)
                        ran += 1
                        failed += not row["ok"]
                        if store is not None and res["traces"] is not None:
                            store.put(spec.key, res["row"], res["traces"])
                        if on_row is not None:
                            on_row(row, found + ran)
                        bar.update(1)
                    if len(results) < len(group):
                        bar.update(len(group) - len(results))
                    if len(buffer) >= batch_rows or time.perf_counter() - last_flush >= flush_s:
                        dataset.write(buffer)
                        buffer.clear()
                        last_flush = time.perf_counter()
            try:
                rss = client.run(worker_peak_rss_mb)
            except Exception:  # noqa: BLE001 - informative only
                rss = {}
    finally:
        bar.close()
        dataset.write(buffer)  # nothing computed is lost, an interruption included
        if own:
            close_client(client)
    return PopulationOutcome(n, total, ran, found, errors, failed,
                             time.perf_counter() - t0, time.perf_counter() - t_runs, rss, pop.skipped,
                             dataset.dir)


__all__ = ["Population", "PopulationError", "PopulationOutcome", "RunDataset", "run_population", "read_dataset",
           "distributions", "weight_distributions", "human_factors", "draw", "LogNormal", "ZeroOr",
           "Uniform", "Fixed", "Seed", "is_population", "read_manifest", "STRATEGIES"]
