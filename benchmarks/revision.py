"""The solver of another git revision, side by side with this tree's (``--before REV`` of
bench_game.py and bench_tail.py).

A benchmark measures itself a second time in a child process whose ``fmus/`` is that revision's
(``git archive``, extracted to a temporary folder and put first on ``sys.path`` through the
hidden ``--root`` argument), so both sets of figures come from the same draws in one run."""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def solver_root(argv=None) -> str:
    """The folder whose ``fmus/`` to import: ``--root DIR`` if given (the child), else this tree."""
    argv = sys.argv if argv is None else argv
    return argv[argv.index("--root") + 1] if "--root" in argv else str(ROOT)


def measure_at(rev: str, script: str, args: list) -> object:
    """Run ``script`` with ``args + ["--json", "--root", <rev's fmus>]`` and return its JSON."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "fmus"], check=True,
                                 capture_output=True).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(tmp, filter="data")
        res = subprocess.run([sys.executable, script, *map(str, args), "--json", "--root", tmp],
                             check=True, capture_output=True, text=True, env={**os.environ})
        return json.loads(res.stdout)
