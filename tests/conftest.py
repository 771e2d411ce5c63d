"""Test fixtures: the built FMUs (the build step skips FMUs whose sources are unchanged), one
Runner of the whole system for the session, and mock systems in tmp folders.

Helpers every folder of tests uses (``harness``: an FMU under test through fmpy; ``mockfmu``:
mock FMUs, mock systems and the command line in a child process) sit beside this file."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


#: set (to 1) by ``make mutation``: the cores are tested in process only; every test that
#: needs the FMUs built from the (mutated) sources is skipped instead of rebuilding them
CORES_ONLY = "TAKEOVER_TEST_CORES_ONLY"


@pytest.fixture
def python_integration():
    """The scheduled horizon integrated in Python for the test, not by the compiled kernel
    (``fmus.common.kernel.python_only``): where a test counts the Python integration's work."""
    from fmus.common import kernel
    with kernel.python_only():
        yield


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, Path]:
    """Every FMU of the project, built (or found up to date) once per session: name -> path."""
    if os.environ.get(CORES_ONLY):
        pytest.skip(f"{CORES_ONLY} is set: no FMU build (the mutation run tests the cores in process)")
    from harness import build_module
    paths = build_module().build_all(quiet=True)
    return {p.stem: p for p in paths}


@pytest.fixture(scope="session")
def fmus_built(built_fmus) -> Path:
    """The folder of the five built FMUs (build/out)."""
    return ROOT / "build" / "out"


@pytest.fixture(scope="session")
def system_descriptions():
    """The default system read with the FMUs of build/out for their model descriptions (the
    parameters' start values), without building them when ``TAKEOVER_TEST_CORES_ONLY`` is set
    (the in-process Algorithm 1 then runs the cores as they are in the source tree)."""
    from takeover.engine.system import load_system
    if os.environ.get(CORES_ONLY):
        if not (ROOT / "build" / "out" / "Vehicle.fmu").is_file():
            pytest.skip("build/out has no FMUs: run `make fmus` first")
    else:
        from harness import build_module
        build_module().build_all(quiet=True)
    return load_system()


@pytest.fixture(scope="session")
def mock_dir(built_fmus, tmp_path_factory) -> Path:
    """A folder with a mock system (``mockfmu.mock_ssd``): real Vehicle, Track and Arbiter."""
    from mockfmu import mock_ssd
    folder = tmp_path_factory.mktemp("mock")
    mock_ssd(folder)
    return folder


@pytest.fixture(scope="module")
def mock_runner(built_fmus, tmp_path_factory):
    """A Runner of a 1 s mock system (``mockfmu.mock_ssd``): mock players whose faults
    (``fail_at``, ``nan_at``, ``raise_at``) a parameter injects."""
    from mockfmu import mock_ssd
    from takeover.engine.run import Runner
    folder = tmp_path_factory.mktemp("mock")
    mock_ssd(folder, stop=1.0)
    r = Runner(folder / "SystemStructure.ssd")
    yield r
    r.close()


@pytest.fixture(scope="session")
def runner(fmus_built):
    """One Runner for the session: the FMUs are loaded once and reset between runs."""
    from takeover.engine.run import Runner
    r = Runner()
    yield r
    r.close()
