"""Fixtures of the master's tests: the FMUs built, and mock systems in tmp folders."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mockfmu import mock_ssd  # noqa: E402

MODELS = ("Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer")


def built(models=MODELS) -> bool:
    return all((ROOT / "build" / "out" / f"{m}.fmu").is_file() for m in models)


@pytest.fixture(scope="session")
def fmus_built():
    """The five FMUs in build/out (built once per session if missing or stale)."""
    subprocess.run([sys.executable, str(ROOT / "build" / "build_fmus.py")], check=True,
                   stdout=subprocess.DEVNULL)
    if not built():
        pytest.skip("not all five FMUs exist yet")
    return ROOT / "build" / "out"


@pytest.fixture(scope="session")
def mock_dir(tmp_path_factory):
    subprocess.run([sys.executable, str(ROOT / "build" / "build_fmus.py"), "vehicle", "track", "arbiter"],
                   check=True, stdout=subprocess.DEVNULL)
    folder = tmp_path_factory.mktemp("mock")
    mock_ssd(folder)
    return folder


@pytest.fixture(scope="session")
def runner(fmus_built):
    """One Runner for the session: the FMUs are loaded once and reset between runs (a second
    load of the player FMUs in one process is not possible, see docs/master.md)."""
    from cosim.run import Runner
    r = Runner()
    yield r
    r.close()
