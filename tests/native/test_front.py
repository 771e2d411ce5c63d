"""The native front library (build/native/fmi2_front.c) that every FMU ships as its binary.

Through fmpy (a Python host: the front must use the host's interpreter) and through a
native C host (tests/native/host.c, run with a clean environment: the front must load
libpython and find the venv's packages by itself).
"""
from __future__ import annotations

import csv
import io
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from harness import build_module, open_fmu  # noqa: E402

CLEAN_ENV = {"PATH": "/usr/bin:/bin"}  # no LD_PRELOAD, no PYTHON*, no LD_LIBRARY_PATH
STATES = ["beta", "psi_dot", "psi", "y", "delta", "delta_dot"]


@pytest.fixture(scope="module")
def vehicle_fmu(built_fmus) -> Path:
    return built_fmus["Vehicle"]


@pytest.fixture(scope="module")
def vehicle_dir(vehicle_fmu, tmp_path_factory) -> Path:
    return Path(extract(str(vehicle_fmu), unzipdir=str(tmp_path_factory.mktemp("vehicle_fmu"))))


@pytest.fixture
def vehicle(vehicle_fmu):
    fmu = open_fmu(vehicle_fmu, "vehicle")
    yield fmu
    fmu.close()


def run_host(host: Path, fmu_dir: Path, *args: str, env: dict | None = None):
    return subprocess.run([str(host), str(fmu_dir), *args], capture_output=True, text=True,
                          env={**CLEAN_ENV, **(env or {})}, timeout=60)


def outputs_of(fmu_dir: Path) -> list:
    md = read_model_description(str(fmu_dir))
    return [v for v in md.modelVariables if v.causality == "output"]


def host_run_csv(result) -> tuple[list[int], np.ndarray]:
    assert result.returncode == 0, result.stderr
    rows = list(csv.reader(io.StringIO(result.stdout)))
    return [int(vr) for vr in rows[0][1:]], np.array(rows[1:], dtype=float)


# ------------------------------------------------------------------ the FMU layout

def test_fmu_ships_one_native_library_and_python_txt(vehicle_dir):
    linux64 = vehicle_dir / "binaries" / "linux64"
    assert sorted(p.name for p in linux64.iterdir()) == ["Vehicle.so"]  # no pythonfmu library
    settings = dict(line.split("=", 1) for line in (vehicle_dir / "resources" / "python.txt")
                    .read_text().splitlines() if "=" in line and not line.startswith("#"))
    assert settings["version"] == f"{sys.version_info.major}.{sys.version_info.minor}"
    assert Path(settings["libpython"]).is_file()
    assert Path(settings["home"]) == Path(sys.base_prefix)


def _glibc_versions(library: Path) -> set[tuple[int, ...]]:
    """The GLIBC_x.y symbol versions a shared library needs (objdump -T)."""
    dump = subprocess.run(["objdump", "-T", str(library)], capture_output=True, text=True, check=True).stdout
    return {tuple(int(x) for x in v.split(".")) for v in re.findall(r"\bGLIBC_([0-9.]+)\b", dump)}


@pytest.mark.skipif(shutil.which("objdump") is None, reason="objdump (binutils) is needed")
def test_every_native_library_of_every_fmu_needs_at_most_glibc_2_17(built_fmus, tmp_path):
    """Both libraries of every FMU: its front (binaries/linux64) and the Riccati kernel beside its
    copy of fmus/common (fmus/common/kernel.py), which Python loads; no other."""
    import zipfile
    from fmus.common import kernel
    checked = 0
    for name, path in built_fmus.items():
        with zipfile.ZipFile(path) as z:
            libraries = sorted(n for n in z.namelist() if ".so" in n)
            assert len(libraries) == 2 and libraries[0] == f"binaries/linux64/{name}.so", libraries
            assert libraries[1].startswith("resources/_takeover_") and \
                libraries[1].endswith(f"/common/{kernel.library_name()}"), libraries
            for arc in libraries:
                library = Path(z.extract(arc, tmp_path / name))
                versions = _glibc_versions(library)
                assert versions, f"{arc}: objdump found no GLIBC symbol versions"  # it does read them
                assert max(versions) <= (2, 17), f"{name}: {arc} needs GLIBC_{'.'.join(map(str, max(versions)))}"
                checked += 1
    assert checked == 10


@pytest.mark.skipif(shutil.which("objdump") is None, reason="objdump (binutils) is needed")
def test_the_masters_native_tick_needs_at_most_glibc_2_17(built_fmus):
    from takeover.engine import stepper
    library = stepper.NATIVE_OUT / stepper.library_name()
    assert library.is_file(), "the build step compiles the master's native tick with the FMUs"
    versions = _glibc_versions(library)
    assert max(versions, default=(0,)) <= (2, 17), f"{library.name} needs GLIBC_{'.'.join(map(str, max(versions)))}"


def test_front_is_compiled_once_and_cached(tmp_path):
    native = build_module().native  # build/native.py, as the build step imports it
    first = native.compile_front(tmp_path)
    mtime = first.stat().st_mtime_ns
    assert native.compile_front(tmp_path) == first and first.stat().st_mtime_ns == mtime
    assert native.source_digest()[:16] in first.name


# ------------------------------------------------------------- through fmpy (Python host)

def test_fmpy_uses_the_hosts_interpreter_and_runs(vehicle):
    assert ("ok", "Python: the host's interpreter") in vehicle.log  # no second libpython
    vehicle.initialize()
    vehicle.set(T_D=1.0)
    for k in range(100):
        vehicle.slave.doStep(k * 0.01, 0.01)
    assert all(math.isfinite(x) for x in vehicle.get(*STATES)) and vehicle.get("delta")[0] > 0
    assert vehicle.errors() == []


def test_bad_parameter_is_fmi2_error_on_set_and_on_exit_initialization(vehicle):
    vehicle.slave.setupExperiment(startTime=0.0)
    vehicle.slave.enterInitializationMode()
    with pytest.raises(FMICallException) as set_error:
        vehicle.set(M=-1.0)
    assert set_error.value.status == 3
    assert any("parameter M = -1.0" in m for m in vehicle.errors()), vehicle.log
    with pytest.raises(FMICallException) as exit_error:
        vehicle.slave.exitInitializationMode()
    assert exit_error.value.status == 3
    assert any("initialization failed" in m for m in vehicle.errors()), vehicle.log


def test_nan_torque_makes_do_step_fmi2_error_not_discard_and_keeps_state(vehicle):
    vehicle.initialize()
    vehicle.set(T_D=0.5)
    for k in range(5):
        vehicle.slave.doStep(k * 0.01, 0.01)
    before = vehicle.get(*STATES)
    vehicle.set(T_D=float("nan"))
    with pytest.raises(FMICallException) as step_error:
        vehicle.slave.doStep(0.05, 0.01)
    assert step_error.value.status == 3
    assert vehicle.get(*STATES) == before


def test_do_step_before_initialization_is_an_error_not_a_crash(vehicle):
    with pytest.raises(FMICallException) as step_error:
        vehicle.slave.doStep(0.0, 0.01)
    assert step_error.value.status == 3
    assert any("fmi2DoStep refused" in m and "fmi2ExitInitializationMode" in m
               for m in vehicle.errors()), vehicle.log
    vehicle.initialize()  # the instance is still usable
    vehicle.slave.doStep(0.0, 0.01)


def test_an_unknown_value_reference_is_an_error_and_the_instance_goes_on(vehicle):
    vehicle.initialize()
    for call in (lambda: vehicle.slave.getReal([999999]), lambda: vehicle.slave.setReal([999999], [1.0]),
                 lambda: vehicle.slave.getInteger([vehicle.vr["T_D"]])):
        with pytest.raises(FMICallException) as refused:
            call()
        assert refused.value.status == 3
    assert any("value reference 999999 is no variable of this FMU" in m for m in vehicle.errors()), vehicle.log
    assert any("T_D, a Real input" in m for m in vehicle.errors()), vehicle.log
    vehicle.set(T_D=1.0)  # still usable
    vehicle.slave.doStep(0.0, 0.01)
    assert vehicle.get("delta_dot")[0] > 0


def test_an_exception_in_the_facade_is_an_error_with_its_traceback(vehicle, vehicle_fmu, monkeypatch):
    """A bug in a facade (an exception escaping its method) is fmi2Error with the traceback on
    the logger; the instance is not destroyed (pythonfmu made it fmi2Fatal)."""
    module = sys.modules[(Path(vehicle._dir) / "resources" / "slavemodule.txt").read_text().strip()]

    def broken(self, start_time, stop_time=None, tolerance=None):
        raise RuntimeError("a bug in setup_experiment")

    monkeypatch.setattr(module.Vehicle, "setup_experiment", broken)
    other = open_fmu(vehicle_fmu, "broken")  # looks its methods up now: the broken one
    try:
        with pytest.raises(FMICallException) as error:
            other.slave.setupExperiment(startTime=0.0)
        assert error.value.status == 3
        message = next(m for m in other.errors() if "fmi2SetupExperiment failed" in m)
        assert "RuntimeError: a bug in setup_experiment" in message and "Traceback" in message
        other.slave.enterInitializationMode()  # the instance goes on
        other.slave.exitInitializationMode()
        other.slave.doStep(0.0, 0.01)
    finally:
        other.close()


# ------------------------------------------------------------------ a native host

def test_native_host_matches_fmpy_to_1e_12(host, vehicle_dir, vehicle):
    md = read_model_description(str(vehicle_dir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in outputs_of(vehicle_dir)]
    result = run_host(host, vehicle_dir, "--set", f"{vr['T_D']}=1", "--out", ",".join(map(str, outs)),
                      "--step", "0.01", "--stop", "1")
    got_vrs, native = host_run_csv(result)
    assert got_vrs == outs and native.shape == (101, 1 + len(outs))
    assert not re.search(r"^\[(error|fatal)\]", result.stderr, re.M), result.stderr

    vehicle.slave.setupExperiment(startTime=0.0)
    vehicle.slave.enterInitializationMode()
    vehicle.set(T_D=1.0)
    vehicle.slave.exitInitializationMode()
    rows = [[0.0, *vehicle.slave.getReal(outs)]]
    for k in range(100):
        vehicle.slave.doStep(k * 0.01, 0.01)
        rows.append([(k + 1) * 0.01, *vehicle.slave.getReal(outs)])
    reference = np.array(rows)
    assert np.abs(native - reference).max() <= 1e-12
    assert native[-1, 1 + outs.index(vr["delta"])] > 0  # the torque did act


def test_native_host_reads_a_spec_file(host, vehicle_dir, tmp_path):
    vr = {v.name: v.valueReference for v in read_model_description(str(vehicle_dir)).modelVariables}
    spec = tmp_path / "vehicle.spec"
    spec.write_text(f"# Vehicle, 1 N m driver torque\n--set {vr['T_D']}=1\n--out {vr['delta']},{vr['y']}\n"
                    "--step 0.01 --stop 0.1\n")
    from_spec = host_run_csv(run_host(host, vehicle_dir, "--spec", str(spec)))
    from_argv = host_run_csv(run_host(host, vehicle_dir, "--set", f"{vr['T_D']}=1", "--out",
                                      f"{vr['delta']},{vr['y']}", "--stop", "0.1"))
    assert from_spec[0] == from_argv[0] and np.array_equal(from_spec[1], from_argv[1])


@pytest.mark.parametrize("variable, value, expected", [
    ("TAKEOVER_FMU_LIBPYTHON", "/nonexistent/libpython3.11.so", "libpython not found: /nonexistent"),
    ("TAKEOVER_FMU_PYTHONHOME", "/nonexistent", "Python standard library was not found"),
    ("TAKEOVER_FMU_SITE_PACKAGES", "/nonexistent", "cannot be imported: numpy"),
])
def test_native_host_without_python_gets_null_and_a_message_naming_the_fix(host, vehicle_dir,
                                                                            variable, value, expected):
    result = run_host(host, vehicle_dir, "--out", "1", env={variable: value})
    assert result.returncode == 2, (result.stdout, result.stderr)  # fmi2Instantiate returned NULL
    assert "fmi2Instantiate failed" in result.stderr and expected in result.stderr, result.stderr
    assert variable in result.stderr, result.stderr  # the message says which variable to set


# ------------------------------------------------- on a machine without the build's Python
@pytest.fixture
def moved_dir(vehicle_dir, tmp_path) -> Path:
    """The extracted FMU as on another machine: the Python that resources/python.txt names
    (the one it was built with) does not exist there."""
    moved = tmp_path / "moved"
    shutil.copytree(vehicle_dir, moved)
    txt = moved / "resources" / "python.txt"
    lines = [ln if not ln.split("=")[0] in ("libpython", "home", "site") else
             ln.split("=")[0] + "=/gone/" + ln.split("=")[0] for ln in txt.read_text().splitlines()]
    txt.write_text("\n".join(lines) + "\n")
    return moved


def _venv_python() -> Path:
    return Path(sys.executable)  # the tests' interpreter: a Python 3.11 with the packages


def _torque_step_args(fmu_dir: Path) -> tuple:
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu_dir)).modelVariables}
    return ("--set", f"{vr['T_D']}=1", "--out", f"{vr['delta']},{vr['y']}", "--stop", "0.5")


def test_moved_fmu_finds_the_python_named_by_takeover_fmu_python(host, vehicle_dir, moved_dir):
    args = _torque_step_args(vehicle_dir)
    reference = host_run_csv(run_host(host, vehicle_dir, *args))
    assert reference[1][-1, 1] > 0  # the torque turned the wheel
    moved = run_host(host, moved_dir, *args, env={"TAKEOVER_FMU_PYTHON": str(_venv_python())})
    assert np.array_equal(host_run_csv(moved)[1], reference[1])


def test_moved_fmu_finds_python3_11_on_path(host, vehicle_dir, moved_dir, tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python3.11").symlink_to(_venv_python())
    args = _torque_step_args(vehicle_dir)
    reference = host_run_csv(run_host(host, vehicle_dir, *args))
    moved = run_host(host, moved_dir, *args, env={"PATH": f"{bin_dir}:/usr/bin:/bin"})
    assert np.array_equal(host_run_csv(moved)[1], reference[1])


def test_moved_fmu_without_a_usable_python_says_which_variable_to_set(host, moved_dir, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    result = run_host(host, moved_dir, "--out", "1", env={"PATH": str(empty)})
    assert result.returncode == 2, (result.stdout, result.stderr)  # fmi2Instantiate returned NULL
    assert "fmi2Instantiate failed" in result.stderr and "TAKEOVER_FMU_PYTHON" in result.stderr, result.stderr



def test_a_mistyped_takeover_fmu_python_is_an_error_that_names_it(host, vehicle_dir):
    """Even where the build's Python exists: a TAKEOVER_FMU_PYTHON that does not run is not
    silently replaced by resources/python.txt's."""
    result = run_host(host, vehicle_dir, "--out", "1", env={"TAKEOVER_FMU_PYTHON": "/opt/nowhere/python3.1l"})
    assert result.returncode == 2, (result.stdout, result.stderr)  # fmi2Instantiate returned NULL
    assert "TAKEOVER_FMU_PYTHON=/opt/nowhere/python3.1l is not a usable Python" in result.stderr, result.stderr
