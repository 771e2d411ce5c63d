"""Test fixtures: the built FMUs (the build step skips FMUs whose sources are unchanged)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _build_module():
    spec = importlib.util.spec_from_file_location("build_fmus", ROOT / "build" / "build_fmus.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, Path]:
    """Every FMU of the project, built (or found up to date) once per session: name -> path."""
    paths = _build_module().build_all(quiet=True)
    return {p.stem: p for p in paths}
