"""The engine's sub-commands of ``takeover``: ``run`` (one run of the system) and ``info``.

    takeover info                                   # the system: components, connections, parameters
    takeover run --maneuver DLC --strategy adaptive # run, print the metrics, write results/
    takeover run --set v=25 --set t_S=4 --ordering jacobi --out results/x

A run whose FMU failed prints which FMU, when and why, still writes what was recorded, and
exits with status 1.
"""
from __future__ import annotations

import argparse
import signal
import sys
import types
from pathlib import Path

from .base import (UsageError, command, finite_seconds, parse_sets, print_result, progress_bar,
                   run_overrides)


def _run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--system", help="SystemStructure.ssd, a folder holding one, or an .ssp "
                                    "(default: the repository's takeover/systems/takeover)")
    p.add_argument("--maneuver", choices=["LC", "DLC", "table", "lc", "dlc"],
                   help="sets Track.maneuver: LC lane change, DLC double lane change (the system's), "
                        "table: the path in the CSV file given by --set Track.table_file=PATH "
                        "(rows: time [s] or distance [m] with --set Track.table_axis=distance, y_ref [m])")
    p.add_argument("--strategy", help="transition strategy (name or index), set on every component "
                                      "binding 'strategy' (the Arbiter and both players)")
    p.add_argument("--driver", default=None, help="a driver of the panel (default: default, i.e. d03; "
                   "none: the .ssd's weights); with --panel a driver of that file (default: its only one)")
    p.add_argument("--panel", "--driver-file", dest="driver_file", metavar="WEIGHTS.csv",
                   help="a driver panel file (the format of takeover/study/data/drivers.csv), e.g. one "
                        "written by 'takeover fit-driver'")
    p.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE", default=[],
                   help="override a parameter (repeatable); a bare NAME=VALUE sets it on every "
                        "component that binds it")
    p.add_argument("--ordering", default="gauss-seidel", choices=["gauss-seidel", "jacobi"],
                   help="gauss-seidel: the paper's Algorithm 1 (default); jacobi: as libcosim")
    p.add_argument("--stop-time", type=finite_seconds, help="end of the run [s] (default: the .ssd's stopTime)")
    p.add_argument("--out", help="results folder (default: results/<maneuver>-<strategy>-<driver>, "
                   "followed by the --set values)")
    p.add_argument("--no-write", action="store_true", help="do not write results")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--real-time", nargs="?", type=float, const=1.0, default=None, metavar="FACTOR",
                   help="pace the run to the wall clock (FACTOR 1 = real time, the default; 2 = twice "
                        "as fast); results.json gets the lateness statistics")


@command("run", "run the system once, print the metrics and write results (CSV + JSON)", _run_arguments)
def cmd_run(args) -> int:
    from ..engine.fileio import claim_folder
    from ..engine.names import run_label
    from ..engine.run import Runner, interruptible, signal_status, time_grid
    from ..engine.system import apply_overrides, open_system

    overrides, driver = run_overrides(args)
    args.driver = driver
    sets = parse_sets(args.set)
    if args.real_time is not None and not (0 < args.real_time < 1e6):
        raise UsageError(f"--real-time {args.real_time:g}: the factor must be > 0")
    with open_system(args.system) as system:
        # everything that can be wrong with the request is found before an FMU is loaded
        label = run_label(apply_overrides(system, overrides), args.driver)  # names and values
        n_steps = time_grid(system, args.stop_time, "--stop-time")[1]
        out = None if args.no_write else (Path(args.out) if args.out else Path("results") / folder_name(label, sets))
        claim = None if out is None else claim_folder(out, "--out")
        try:
            # from loading the FMUs to writing the results a signal is only noted: one during
            # the run stops it at the next tick, one before it stops it at its first tick, one
            # after it lets the results be written; the exit status says so in every case
            pending = types.SimpleNamespace(interrupted=None)
            with interruptible(pending):
                runner = Runner(system)
                try:
                    with progress_bar(n_steps, label, "step", enabled=not args.quiet) as bar:
                        runner.master.interrupted = pending.interrupted
                        result = runner.run(overrides, ordering=args.ordering, stop_time=args.stop_time,
                                            progress=lambda f: bar.update(round(f * n_steps) - bar.n),
                                            real_time=args.real_time)
                finally:
                    runner.close()
                if not result.ok and result.stage == "initialize":
                    # a value an FMU refused at start is a bad value, as in the .ssd/.ssv: status 2
                    print(f"takeover: error: {result.failure}", file=sys.stderr)
                    return 2
                print(f"{label}: {max(result.record.n - 1, 0)} steps of {system.step_size:g} s, ordering "
                      f"{result.ordering}, {result.wall:.3f} s wall")
                print_result(result)
                for warning in result.warnings:
                    print(f"takeover: warning: {warning}", file=sys.stderr)
                if out is not None:
                    csv, js = result.write(out)
                    print(f"results: {csv} {js}")
            if result.ok and pending.interrupted:  # the signal came after the last tick
                status = 128 + int(pending.interrupted)
                print(f"takeover: interrupted ({signal.Signals(pending.interrupted).name}) after the run; "
                      "its results are complete", file=sys.stderr)
                return status
        finally:
            if claim is not None:
                claim.release()
    if not result.ok:
        status = signal_status(result.failure)
        print(f"takeover: {'error: ' if status is None else ''}{result.failure}", file=sys.stderr)
        return status or 1
    return 0


def folder_name(label: str, sets: dict) -> str:
    """``DLC-adaptive-d05`` and the ``--set`` values, so runs that differ there do not share a
    folder: ``DLC-adaptive-d05_Arbiter.k1=0.3``; a long list is shortened to a hash."""
    import hashlib
    import re

    if not sets:
        return label
    text = "_".join(f"{k}={v}" for k, v in sets.items())
    text = re.sub(r"[^A-Za-z0-9._=+-]", "-", text)
    if len(text) > 60:
        text = "set-" + hashlib.sha256(repr(sorted(sets.items())).encode()).hexdigest()[:10]
    return f"{label}_{text}"


def _info_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("system", nargs="?", help="SystemStructure.ssd, a folder or an .ssp (default: the repository's)")


@command("info", "show the system: components, connections, parameters", _info_arguments)
def cmd_info(args) -> int:
    from ..engine.names import display
    from ..engine.system import open_system

    with open_system(args.system) as system:
        return _show(system, display)


def _show(system, display) -> int:
    print(f"system {system.name}: {system.shown(system.path)}")
    print(f"step size {system.step_size:g} s, start {system.start_time:g} s, stop "
          f"{system.stop_time if system.stop_time is not None else '-'} s")
    from ..engine import stepper
    print(f"the master steps with {stepper.status()}")
    print("\ncomponents:")
    for c in system.components.values():
        md = c.model_description
        n_in = sum(v.causality == "input" for v in md.modelVariables)
        n_out = sum(v.causality == "output" for v in md.modelVariables)
        ft = [u.variable.name for u in md.outputs if u.dependencies]
        print(f"  {c.name:<13} {system.shown(c.fmu_path)}  ({n_in} inputs, {n_out} outputs"
              + (f"; direct feedthrough: {', '.join(ft)}" if ft else "") + ")")
    print(f"\nconnections ({len(system.connections)}):")
    for conn in system.connections:
        print(f"  {conn.source:<24} -> {conn.target}")
    print("\nparameters:")
    for c in system.components.values():
        for p in c.parameters.values():
            print(f"  {c.name + '.' + p.name:<28} = {display(p.name, p.value):<22} ({p.type}, {p.origin})")
    return 0
