"""The native test host (host.c), compiled once per session for every native test."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HOST_C = Path(__file__).resolve().parent / "host.c"


@pytest.fixture(scope="session")
def host(tmp_path_factory) -> Path:
    """The compiled C host: loads an FMU with dlopen, knows nothing of Python."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to compile the native test host")
    exe = tmp_path_factory.mktemp("host") / "host"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I",
                    str(ROOT / "build" / "native"), "-o", str(exe), str(HOST_C), "-ldl"], check=True)
    return exe
