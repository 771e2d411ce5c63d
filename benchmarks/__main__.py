"""Run every benchmark, one after the other, each in its own process (``make bench``).

    .venv/bin/python -m benchmarks            # all
    .venv/bin/python -m benchmarks master     # those whose name contains "master"

Each benchmark prints its own figures (medians, ratios measured side by side in the same
run); none asserts a target: the machines are shared and noisy.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    scripts = sorted(HERE.glob("bench_*.py"))
    if argv:
        scripts = [s for s in scripts if any(a in s.stem for a in argv)]
    worst = 0
    for script in scripts:
        print(f"\n=== {script.relative_to(HERE.parent)} ===", flush=True)
        worst = max(worst, subprocess.call([sys.executable, str(script)]))
    return worst


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
