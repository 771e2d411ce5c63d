"""The ``takeover`` command line (also ``python -m cosim``), sub-commands in fmpy's style.

    takeover info                                   # the system: components, connections, parameters
    takeover run --maneuver DLC --strategy adaptive # run, print the metrics, write results/
    takeover run --set Vehicle.v=25 --set t_S=4 --ordering jacobi --out results/x

Sub-commands are registered with :func:`command`; a new one is a function taking the parsed
arguments plus a function adding its arguments::

    @command("sweep", "run a set of parameter variations")
    def sweep(args): ...
    sweep.arguments = lambda p: p.add_argument(...)

Errors are one line (``takeover: error: ...``), exit status 2; a run whose FMU failed prints
which FMU, when and why, still writes what was recorded, and exits with status 1.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

COMMANDS: dict[str, tuple[str, Callable, Callable]] = {}


def command(name: str, help: str, arguments: Callable | None = None):
    """Register a sub-command ``name`` (decorator)."""
    def wrap(fn):
        COMMANDS[name] = (help, fn, arguments or (lambda p: None))
        return fn
    return wrap


class UsageError(Exception):
    pass


# ------------------------------------------------------------------------ helpers
def open_system(path):
    """A validated System from an .ssd, a folder, an .ssp (unpacked to a temp folder) or None."""
    from .system import load_system, read_ssp

    if path is not None and str(path).endswith(".ssp"):
        into = Path(tempfile.mkdtemp(prefix="takeover-ssp-"))
        return read_ssp(path, into).validate()
    return load_system(path)


def strategy_value(text: str) -> int:
    from .names import strategy_index
    try:
        return strategy_index(text)
    except ValueError as e:
        raise UsageError(str(e)) from None


def parse_sets(items) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise UsageError(f"--set {item!r}: write component.name=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise UsageError(f"--set {item!r}: empty name")
        if key.split(".")[-1] == "strategy" and not value.strip().lstrip("-").isdigit():
            value = str(strategy_value(value.strip()))
        out[key] = value.strip()
    return out


class Progress:
    """A one-line progress display on stderr, shown only once a run has taken over 0.5 s."""

    def __init__(self, label: str, enabled: bool = True):
        self.label, self.enabled = label, enabled
        self.t0 = time.perf_counter()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        if elapsed < 0.5:
            return
        self.shown = True
        bar = "#" * int(30 * fraction)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * fraction:5.1f} %  {elapsed:5.1f} s")
        sys.stderr.flush()

    def done(self) -> None:
        if self.shown:
            sys.stderr.write("\r" + " " * 80 + "\r")
            sys.stderr.flush()


def format_metrics(m: dict) -> str:
    rows = [("E (total)", m["E"]), ("  e_y^2 dt", m["e_y"]), ("  e_psi^2 dt", m["e_psi"]),
            ("  beta^2 dt", m["beta"]), ("  T_D^2 dt", m["T_D"])]
    lines = [f"{k:<14} {v:12.6g}" for k, v in rows]
    for name in ("T_D_range", "T_A_range", "delta_dot_range"):
        lo, hi = m[name]
        lines.append(f"{name:<14} [{lo:.4g}, {hi:.4g}]")
    lines.append(f"{'max |e_y|':<14} {m['max_abs_e_y']:12.6g} m")
    return "\n".join(lines)


# ----------------------------------------------------------------------- commands
def _run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--system", help="SystemStructure.ssd, a folder holding one, or an .ssp "
                                    "(default: the repository's cosim/systems/takeover)")
    p.add_argument("--maneuver", choices=["LC", "DLC", "table", "lc", "dlc"], help="sets Track.maneuver")
    p.add_argument("--strategy", help="transition strategy (name or index), set on every component "
                                      "binding 'strategy' (the Arbiter and both players)")
    p.add_argument("--driver", default="default", help="driver weights (cosim/drivers.py; default: default; none: the .ssd's weights)")
    p.add_argument("--set", action="append", metavar="COMPONENT.NAME=VALUE", default=[],
                   help="override a parameter (repeatable); a bare NAME=VALUE sets it on every "
                        "component that binds it")
    p.add_argument("--ordering", default="gauss-seidel", choices=["gauss-seidel", "jacobi"],
                   help="gauss-seidel: the paper's Algorithm 1 (default); jacobi: as libcosim")
    p.add_argument("--stop-time", type=float, help="end of the run [s] (default: the .ssd's stopTime)")
    p.add_argument("--out", help="results folder (default: results/<maneuver>-<strategy>-<driver>)")
    p.add_argument("--no-write", action="store_true", help="do not write results")
    p.add_argument("--quiet", action="store_true", help="no progress display")


@command("run", "run the system once, print the metrics and write results (CSV + JSON)", _run_arguments)
def cmd_run(args) -> int:
    from fmus.common.transition import STRATEGIES

    from .drivers import load_driver
    from .names import MANEUVERS, maneuver_index
    from .run import Runner

    overrides: dict = {}
    if args.driver != "none":  # none: keep the weights written in the system description
        overrides.update(load_driver(args.driver))
    if args.maneuver:
        overrides["Track.maneuver"] = maneuver_index(args.maneuver)
    if args.strategy is not None:
        overrides["strategy"] = strategy_value(args.strategy)
    overrides.update(parse_sets(args.set))
    system = open_system(args.system)
    runner = Runner(system)
    try:
        from .system import apply_overrides
        params = apply_overrides(system, overrides)  # unknown names fail here, before running
        man = params["Track"]["maneuver"].value if "Track" in params and "maneuver" in params["Track"] else None
        strat = params["Arbiter"]["strategy"].value if "Arbiter" in params and "strategy" in params["Arbiter"] else None
        label = "-".join([MANEUVERS[man] if isinstance(man, int) and 0 <= man < len(MANEUVERS) else "run",
                          STRATEGIES[strat] if isinstance(strat, int) and 0 <= strat < len(STRATEGIES) else "x",
                          args.driver])
        progress = Progress(label, enabled=not args.quiet and sys.stderr.isatty())
        result = runner.run(overrides, ordering=args.ordering, stop_time=args.stop_time, progress=progress)
        progress.done()
    finally:
        runner.close()
    print(f"{label}: {max(result.record.n - 1, 0)} steps of {system.step_size:g} s, ordering {result.ordering}, "
          f"{result.wall:.3f} s wall")
    if result.metrics:
        print(format_metrics(result.metrics))
    if not args.no_write:
        out = Path(args.out) if args.out else Path("results") / label
        csv, js = result.write(out)
        print(f"results: {csv} {js}")
    if not result.ok:
        print(f"takeover: error: {result.failure}", file=sys.stderr)
        return 130 if result.failure.component == "master" and "KeyboardInterrupt" in result.failure.reason else 1
    return 0


def _info_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("system", nargs="?", help="SystemStructure.ssd, a folder or an .ssp (default: the repository's)")


@command("info", "show the system: components, connections, parameters", _info_arguments)
def cmd_info(args) -> int:
    system = open_system(args.system)
    print(f"system {system.name}: {system.path}")
    print(f"step size {system.step_size:g} s, start {system.start_time:g} s, stop "
          f"{system.stop_time if system.stop_time is not None else '-'} s")
    print("\ncomponents:")
    for c in system.components.values():
        md = c.model_description
        n_in = sum(v.causality == "input" for v in md.modelVariables)
        n_out = sum(v.causality == "output" for v in md.modelVariables)
        ft = [u.variable.name for u in md.outputs if u.dependencies]
        print(f"  {c.name:<13} {c.fmu_path}  ({n_in} inputs, {n_out} outputs"
              + (f"; direct feedthrough: {', '.join(ft)}" if ft else "") + ")")
    print(f"\nconnections ({len(system.connections)}):")
    for conn in system.connections:
        print(f"  {conn.source:<24} -> {conn.target}")
    print("\nparameters:")
    for c in system.components.values():
        for p in c.parameters.values():
            print(f"  {c.name + '.' + p.name:<28} = {p.value!r:<22} ({p.type}, {p.origin})")
    return 0


from . import cli_study  # noqa: E402,F401  (registers sweep, fit-driver, report, study)

# ---------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="takeover", description="Game-theoretic steering takeover "
                                     "(ADAS -> driver) as FMI 2.0 co-simulation")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help, fn, arguments) in COMMANDS.items():
        p = sub.add_parser(name, help=help, description=help)
        arguments(p)
        p.set_defaults(func=fn)
    return parser


def main(argv=None) -> int:
    from .drivers import DriverError
    from .master import CosimError
    from .system import SystemDescriptionError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (UsageError, SystemDescriptionError, CosimError, DriverError, ValueError, OSError) as e:
        print(f"takeover: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("takeover: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
