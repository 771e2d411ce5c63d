"""The paper's study end to end (``make demo``; ``python -m cosim.study``; ``takeover study``).

    python -m cosim.study [--workers N] [--scheduler ADDR] [--out results/study]

Runs the sweep (6 strategies x 2 maneuvers x the 10 drivers of the panel, on Dask; finished
runs are kept, so a second call only redoes what is missing) and writes the report: the
table, the bar chart, the torque plots of one driver and ``report.md`` into ``--out``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=2, help="local Dask worker processes (default 2)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port)")
    p.add_argument("--out", default="results/study", help="results folder (default results/study)")
    p.add_argument("--driver", help="driver of the torque plots (default d03)")
    p.add_argument("--panel", help="driver panel CSV (default cosim/data/drivers.csv)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from .report import make_report
    from .sweep import Sweep, run_sweep

    t0 = time.perf_counter()
    outcome = run_sweep(Sweep(panel=args.panel), args.out, workers=args.workers, scheduler=args.scheduler,
                        progress=not args.quiet)
    print(f"sweep: {outcome.ran} runs made, {outcome.skipped} already finished, {len(outcome.errors)} lost, "
          f"{outcome.wall:.1f} s; table: {outcome.table_path}")
    for key, msg in outcome.errors[:5]:
        print(f"  lost {key}: {msg}", file=sys.stderr)
    if outcome.worker_rss_mb:
        print("worker peak RSS: " + ", ".join(f"{v:.0f} MB" for v in outcome.worker_rss_mb.values()))
    rep = make_report(args.out, driver=args.driver)
    print(f"report: {rep['report']}  figures: {', '.join(str(p) for p in rep['figures'].values())}")
    print((Path(args.out) / "summary.md").read_text())
    print(f"study done in {time.perf_counter() - t0:.1f} s")
    return 1 if outcome.errors else 0


def main(argv=None) -> int:
    from .cli import main as cli_main
    return cli_main(["study", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
