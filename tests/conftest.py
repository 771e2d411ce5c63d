"""Test fixtures: the built FMUs (the build step skips FMUs whose sources are unchanged)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, Path]:
    """Every FMU of the project, built (or found up to date) once per session: name -> path."""
    from harness import build_module
    paths = build_module().build_all(quiet=True)
    return {p.stem: p for p in paths}
