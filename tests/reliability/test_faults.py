"""Issue 8, item 3: faults during a run. The master stops, names the FMU, the time and the
cause; what was recorded up to then is on disk and readable; the FMUs survive for the next run.

Two kinds of injected faults:

* inside an FMU: the mock players of ``tests/mockfmu.py`` (pythonfmu FMUs built in the
  test) whose doStep raises from ``fail_at``, whose output is NaN from ``nan_at`` and whose
  output getter raises from ``raise_at``, in a system with the real Vehicle, Track, Arbiter;
* around an FMU: the real system, with one FMU's raw ``fmi2DoStep``/``fmi2GetReal`` wrapped
  (monkeypatched on the master's Slave) to return fmi2Error or fmi2Discard, raise a Python
  exception, or write a NaN output at a chosen tick.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from ctypes import c_double
from pathlib import Path

import numpy as np
import pytest

from mockfmu import mock_ssd
from reliability_tally import tally

ROOT = Path(__file__).resolve().parents[2]
H = 0.01


@pytest.fixture(scope="module")
def runner(fmus):
    from takeover.engine.run import Runner
    r = Runner()
    yield r
    r.close()


def check_on_disk(result, out: Path, t_fault: float, component: str) -> int:
    """The CSV and JSON written after a failure: readable, complete up to the failing tick."""
    csv_path, json_path = result.write(out)
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert header[0] == "time" and len(body) == result.record.n
    assert all(len(r) == len(header) for r in body)
    summary = json.loads(json_path.read_text())
    assert summary["status"] == "failed"
    assert summary["failure"]["component"] == component
    assert abs(summary["failure"]["time"] - t_fault) <= H + 1e-9
    assert summary["ticks_recorded"] == len(body)
    if not body:  # the very first tick failed: a header, no rows
        assert t_fault == 0.0
        return 0
    data = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    assert data.shape == (result.record.n, len(header))
    times = data[:, 0]
    assert np.all(np.diff(times) > 0) and times[0] == 0.0
    assert times[-1] <= t_fault + H + 1e-9 and times[-1] >= t_fault - 2 * H - 1e-9, (times[-1], t_fault)
    vehicle = [i for i, c in enumerate(header) if c.startswith("Vehicle.")]
    assert np.all(np.isfinite(data[:, vehicle]))  # every recorded row is finite
    return len(body)


# --------------------------------------------------------------- faults inside an FMU
MOCK_FAULTS = [(comp, fault, t, ordering)
               for comp in ("DriverPlayer", "AdasPlayer")
               for fault, t in (("fail_at", 0.5), ("nan_at", 0.5), ("raise_at", 0.5), ("fail_at", 0.73),
                                ("nan_at", 0.0), ("raise_at", 0.27))
               for ordering in ("gauss-seidel", "jacobi")]
CAUSE = {"fail_at": "mock failure requested by fail_at", "nan_at": "non-finite",
         "raise_at": "mock getter exploded"}


@pytest.mark.parametrize("comp,fault,t_fault,ordering", MOCK_FAULTS)
def test_fault_inside_fmu(mock_runner, tmp_path, comp, fault, t_fault, ordering):
    result = mock_runner.run({f"{comp}.{fault}": t_fault, "Track.maneuver": 1}, ordering=ordering)
    f = result.failure
    assert f is not None, "the run did not stop"
    assert f.component == comp and abs(f.time - t_fault) <= H + 1e-9, str(f)
    assert CAUSE[fault] in f.reason, str(f)
    message = str(f)
    assert "\n" not in message and f"{comp} failed at t = " in message
    check_on_disk(result, tmp_path / "out", t_fault, comp)
    # nothing fatal: the same FMUs run again, cleanly
    again = mock_runner.run({"Track.maneuver": 1}, ordering=ordering, stop_time=0.3)
    assert again.ok, again.failure
    tally("3 faults injected inside an FMU (mock FMUs)")


# -------------------------------------------------------------- faults around an FMU
COMPONENTS = ("Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer")
WRAPPED = ("doStep-error", "doStep-discard", "doStep-raises", "getReal-nan", "getReal-raises", "getReal-error")
T_FAULT = 0.3


def _inject(monkeypatch, slave, kind: str, tick: int, h_ns: int):
    if kind.startswith("doStep"):
        orig = slave.doStep

        def do_step(c, t, h, flag):
            if round(t * 1e9 / h_ns) >= tick:
                if kind == "doStep-raises":
                    raise RuntimeError("injected exception in doStep")
                return 3 if kind == "doStep-error" else 2
            return orig(c, t, h, flag)
        monkeypatch.setattr(slave, "doStep", do_step)
    else:
        orig = slave.getReal
        calls = {"n": 0}  # Gauss-Seidel reads each FMU once per tick: call n is tick n

        def get_real(c, vr, n, ptr):
            k = calls["n"]
            calls["n"] += 1
            st = orig(c, vr, n, ptr)
            if k >= tick:
                if kind == "getReal-raises":
                    raise OSError("injected exception in getReal")
                if kind == "getReal-error":
                    return 3
                ptr[0] = c_double(math.nan).value
            return st
        monkeypatch.setattr(slave, "getReal", get_real)


@pytest.mark.parametrize("kind", WRAPPED)
@pytest.mark.parametrize("comp", COMPONENTS)
def test_fault_around_fmu(runner, tmp_path, monkeypatch, comp, kind):
    m = runner.master
    tick = int(round(T_FAULT / H))
    with monkeypatch.context() as mp:
        _inject(mp, m.index[comp], kind, tick, m.h_ns)
        result = runner.run({"Track.maneuver": 1}, stop_time=0.6)
    f = result.failure
    assert f is not None and f.component == comp, str(f)
    assert abs(f.time - T_FAULT) < 1e-9, str(f)
    cause = {"doStep-error": "fmi2DoStep(t = 0.3 s, h = 0.01 s) returned Error",
             "doStep-discard": "returned Discard", "doStep-raises": "raised RuntimeError: injected exception",
             "getReal-nan": "is nan (non-finite)", "getReal-raises": "raised OSError: injected exception",
             "getReal-error": "fmi2GetReal returned Error"}[kind]
    assert cause in f.reason, str(f)
    n = check_on_disk(result, tmp_path / "out", T_FAULT, comp)
    assert n == (tick + 1 if kind.startswith("doStep") else tick)  # the failing tick itself is kept
    assert runner.run({"Track.maneuver": 1}, stop_time=0.1).ok  # the runner goes on
    tally("3 faults injected around an FMU (wrapped fmi2 calls)")


def test_cli_failure_leaves_readable_results(tmp_path, fmus):
    """End to end in a child process: exit status 1, one line naming FMU, time and cause,
    and the files on disk."""
    folder = tmp_path / "mock"
    mock_ssd(folder, stop=1.0)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "takeover", "run", "--system", str(folder / "SystemStructure.ssd"),
                        "--set", "DriverPlayer.raise_at=0.4", "--driver", "none", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 1, p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("takeover: error: DriverPlayer failed at t = 0.4 s") and "mock getter exploded" in line
    assert "Traceback" not in p.stderr
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "time" and abs(float(rows[-1][0]) - 0.4) <= H + 1e-9
    assert json.loads((out / "results.json").read_text())["status"] == "failed"
    tally("3 faults injected inside an FMU (CLI child process)")


def test_interrupt_mid_run_keeps_what_was_recorded(runner, tmp_path):
    """Ctrl-C during a run (a KeyboardInterrupt from the progress callback, at tick 128)
    ends the run like a failure: the rows recorded so far are on disk and readable, and the
    summary says the run was interrupted and when."""
    calls = []

    def progress(fraction):
        calls.append(fraction)
        if len(calls) == 3:  # called every 64 ticks: ticks 0, 64, 128
            raise KeyboardInterrupt

    result = runner.run({"strategy": 5}, progress=progress)
    assert not result.ok and "KeyboardInterrupt" in result.failure.reason
    assert result.record.n == 129  # ticks 0 ... 128 were recorded before the interrupt
    assert check_on_disk(result, tmp_path, 1.28, "master") == 129
    again = runner.run({"strategy": 5})  # the runner goes on after an interrupt
    assert again.ok and np.array_equal(again.record.data[:129], result.record.data[:129])
