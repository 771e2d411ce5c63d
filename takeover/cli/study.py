"""The study's sub-commands of ``takeover``: ``sweep``, ``fit-driver``, ``report``, ``study``.

    takeover sweep --out results/sweep [--strategy step --strategy adaptive] [--maneuver DLC]
                   [--driver d01 --driver d02] [--grid Arbiter.k1=0.25,0.5] [--workers 2 | --scheduler ADDR]
    takeover fit-driver RUN.csv [RUN2.csv ...] --out weights.csv [--name NAME] [--method output-error]
    takeover report results/sweep [--driver d03]
    takeover study [--workers N] [--scheduler ADDR] [--out results/study] [--profile NAME ...]

Registered through :func:`takeover.cli.base.command` (imported once by :mod:`takeover.cli`).
Errors are one line (``takeover: error: ...``).
"""
from __future__ import annotations

import argparse
import contextlib
import sys

from .base import UsageError, UsageInterrupt, command


@contextlib.contextmanager
def resumable(out, what: str):
    """Ctrl-C during a sweep: one line that says what is kept and how to go on (exit 130)."""
    try:
        yield
    except KeyboardInterrupt:
        from ..study.sweep import Store
        kept = len(Store(out).done())
        raise UsageInterrupt(f"interrupted; {kept} finished runs are kept in {out}: "
                             f"the same '{what}' command resumes from there") from None


def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results/sweep", help="results folder (default results/sweep); "
                   "runs finished there are not redone")
    p.add_argument("--strategy", action="append", help="a strategy (name or index; repeatable; default the paper's six, "
                   "0-5; 6 hysteretic and 7 readiness when named)")
    p.add_argument("--maneuver", action="append", help="LC or DLC (repeatable; default both)")
    p.add_argument("--driver", action="append", help="a driver of the panel (repeatable; default all)")
    p.add_argument("--panel", help="driver panel CSV (default takeover/study/data/drivers.csv)")
    p.add_argument("--grid", action="append", metavar="COMPONENT.NAME=V1,V2,...", default=[],
                   help="a parameter grid axis (repeatable; the sweep is the product)")
    p.add_argument("--profile", action="append", default=[], help="a human-factor profile of the drivers "
                   "(takeover/study/data/profiles.csv: ideal, attentive, typical, distracted; repeatable: "
                   "a dimension of the sweep, column profile)")
    p.add_argument("--system", help="SystemStructure.ssd (default: the repository's)")
    p.add_argument("--ordering", default="gauss-seidel", choices=["gauss-seidel", "jacobi"])
    p.add_argument("--workers", type=int, default=2, help="local Dask worker processes (default 2)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port)")
    p.add_argument("--retries", type=int, default=2, help="retries of a run lost with its worker (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


@command("sweep", "run strategies x maneuvers x drivers (x a grid) on Dask; table CSV", _sweep_arguments)
def cmd_sweep(args) -> int:
    from fmus.common.transition import PAPER_STRATEGIES

    from ..study.sweep import Sweep, parse_grid, run_sweep

    sweep = Sweep(strategies=args.strategy or PAPER_STRATEGIES, maneuvers=args.maneuver or ("LC", "DLC"),
                  drivers=args.driver, grid=parse_grid(args.grid), panel=args.panel, profiles=args.profile,
                  system=args.system, ordering=args.ordering)
    specs = sweep.runs()
    print(f"sweep: {len(specs)} runs into {args.out}")
    with resumable(args.out, "sweep"):
        outcome = run_sweep(sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                            retries=args.retries, progress=not args.quiet, specs=specs)
    print(f"{outcome.ran} runs made, {outcome.skipped} already finished, {len(outcome.errors)} lost, "
          f"{outcome.wall:.1f} s (the runs {outcome.runs_wall:.1f} s); table: {outcome.table_path}")
    if outcome.worker_rss_mb:
        print("worker peak RSS: " + ", ".join(f"{v:.0f} MB" for v in outcome.worker_rss_mb.values()))
    failed = [r for r in outcome.table if not r.get("ok", True)]
    for r in failed[:5]:
        print(f"  failed {r['maneuver']} {r['strategy']} {r['driver']}: {r['failure']}", file=sys.stderr)
    warned = [r for r in outcome.table if r.get("warning")]
    if warned:  # runs that finished, but not as the game (e.g. a loop the step samples unstably)
        print(f"{len(warned)} of the runs with a warning (column 'warning' of the table), e.g. {warned[0]['maneuver']} "
              f"{warned[0]['strategy']} {warned[0]['driver']}: {warned[0]['warning'].split(' | ')[0]}", file=sys.stderr)
    for key, msg in outcome.errors[:5]:
        print(f"  lost {key}: {msg}", file=sys.stderr)
    return 1 if (failed or outcome.errors) else 0


def _fit_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", metavar="RUN.csv", help="run CSV(s) as 'takeover run' writes them, "
                   "with the driver in full control for a stretch (alpha = 1)")
    p.add_argument("--out", required=True, help="weights CSV in the panel's format (a row is added or replaced)")
    p.add_argument("--name", default="fitted", help="the driver's name in --out (default fitted)")
    p.add_argument("--method", default="output-error", choices=["output-error", "equation-error"])
    p.add_argument("--R-D", dest="R_D", type=float, default=1.0, help="the driver's fixed R_D (default 1)")
    p.add_argument("--Q-A-y", dest="Q_A_y", type=float, default=5.0, help="the ADAS's known Q_A_y (default 5)")


@command("fit-driver", "fit a driver's diagonal Q_D_max to recorded runs; write it in the panel's format",
         _fit_arguments)
def cmd_fit_driver(args) -> int:
    from ..study.drivers import STATES
    from ..study.fitting import GameData, fit_driver, read_run, write_fit

    if not args.R_D > 0:
        raise UsageError(f"--R-D {args.R_D}: must be > 0")
    data = [read_run(p) for p in args.runs]
    game = GameData(Q_A_max=(0.0, 0.0, 0.0, args.Q_A_y, 0.0, 0.0), R_D=args.R_D)
    res = fit_driver(data, game, method=args.method)
    note = f"fitted ({res.method}) to {', '.join(args.runs)}"
    path = write_fit(args.out, res, args.name, note)
    print(f"{args.name}: " + ", ".join(f"Q_D_{s} = {q:.6g}" for s, q in zip(STATES, res.Q)) + f", R_D = {res.R:g}")
    print(f"gain K_D = [{', '.join(f'{k:.6g}' for k in res.K)}]; {res.n_samples} samples, "
          f"RMS torque residual {res.rms_torque_residual:.3g} N m; the torque answers the state "
          f"{res.lag} tick(s) late" + (" (the paper's ordering)" if res.lag == 0 else ""))
    print(f"written: {path}")
    return 0


def _report_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", nargs="?", default="results/study", help="a sweep's or a population's results folder")
    p.add_argument("--driver", help="driver of the torque plots (default d03)")


@command("report", "table, figures and report.md from a sweep's (or a population's) results folder",
         _report_arguments)
def cmd_report(args) -> int:
    from pathlib import Path

    from ..study.population import is_population
    from ..study.report import make_report

    if is_population(args.results):
        from ..study.population_report import make_population_report
        rep = make_population_report(args.results)
        print(rep["report"].read_text())
        print(f"report: {rep['report']}  figure: {rep['figures']['distributions']}")
        return 0
    rep = make_report(args.results, driver=args.driver)
    print((Path(args.results) / "summary.md").read_text())
    print(f"report: {rep['report']}  figures: {', '.join(str(p) for p in rep['figures'].values())}")
    return 0


def _study_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=2, help="local Dask worker processes (default 2)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port)")
    p.add_argument("--out", help="results folder (default results/study; with --profile results/profiles)")
    p.add_argument("--driver", help="driver of the torque plots (default d03)")
    p.add_argument("--panel", help="driver panel CSV (default takeover/study/data/drivers.csv)")
    p.add_argument("--profile", action="append", default=[], help="drivers with this human-factor profile "
                   "(ideal, attentive, typical, distracted, or all; repeatable): all eight strategies, "
                   "the report compares the profiles (default out: results/profiles)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


@command("study", "the paper's study end to end: the full sweep on Dask and the report", _study_arguments)
def cmd_study(args) -> int:
    from pathlib import Path

    from ..study.paper import run_study

    from ..study.drivers import DriverError

    out = args.out or ("results/profiles" if args.profile else "results/study")
    try:
        with resumable(out, "study"):
            done = run_study(out, workers=args.workers, scheduler=args.scheduler, panel=args.panel,
                             driver=args.driver, progress=not args.quiet, profiles=args.profile)
    except DriverError as e:
        raise UsageError(str(e)) from None
    outcome, rep = done.sweep, done.report
    print(f"sweep: {outcome.ran} runs made, {outcome.skipped} already finished, {len(outcome.errors)} lost, "
          f"{outcome.wall:.1f} s; table: {outcome.table_path}")
    for key, msg in outcome.errors[:5]:
        print(f"  lost {key}: {msg}", file=sys.stderr)
    if outcome.worker_rss_mb:
        print("worker peak RSS: " + ", ".join(f"{v:.0f} MB" for v in outcome.worker_rss_mb.values()))
    print(f"report: {rep['report']}  figures: {', '.join(str(p) for p in rep['figures'].values())}")
    print((Path(out) / ("profiles.md" if args.profile else "summary.md")).read_text())
    print(f"study done in {done.wall:.1f} s")
    return 1 if outcome.errors else 0
