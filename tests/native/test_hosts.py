"""Every FMU in a native (non-Python) host, against fmpy, with a clean environment.

A small C program (tests/native/host.c, compiled here with gcc) dlopens each built FMU's
``binaries/linux64/<Model>.so``, instantiates it, sets parameters and time-varying inputs,
steps it at 10 ms for one second and prints its outputs; it runs with ``env -i
PATH=/usr/bin:/bin`` (no LD_PRELOAD, no LD_LIBRARY_PATH, no PYTHON* variables). fmpy runs
the same FMU with the same inputs (the same doubles: both read one array) in this process;
the outputs must agree to 1e-12. The host also takes the FMU state at 0.5 s, serialises it,
runs on, restores it and runs 0.5 -> 1 s again: the rows must be identical.
"""
from __future__ import annotations

import csv
import io
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from harness import open_fmu  # noqa: E402

CLEAN_ENV = {"PATH": "/usr/bin:/bin"}
H, N = 0.01, 100  # 10 ms, one second
ROLLBACK = 50  # tick of the state taken by the host
T = np.arange(N + 1) * H

# Parameters (set in initialization mode) and inputs (as functions of t) that make each
# FMU do something non-trivial within one second.
CASES = {
    "Vehicle": ({"Cs": 1.3}, {
        "T_D": lambda t: 0.8 * np.sin(6 * t), "T_A": lambda t: -0.4 * np.cos(4 * t)}),
    "Track": ({"maneuver": 1, "t_start": 0.1, "dlc_duration": 0.35, "dlc_hold": 0.1}, {}),
    "Arbiter": ({"strategy": 5, "t_S": 0.2, "t_E": 0.8}, {  # adaptive: the errors move alpha
        "y": lambda t: 0.6 * np.sin(5 * t), "psi": lambda t: 0.08 * np.cos(3 * t),
        "y_ref": lambda t: 0.2 * t, "psi_ref": lambda t: 0.01 + 0 * t}),
    **{name: ({"T_horizon": 1.0}, {
        "beta": lambda t: 0.002 * np.sin(3 * t), "psi_dot": lambda t: 0.03 * np.cos(2 * t),
        "psi": lambda t: 0.04 * np.sin(2 * t), "y": lambda t: 0.5 * np.sin(4 * t),
        "delta": lambda t: 0.03 * np.cos(5 * t), "delta_dot": lambda t: 0.2 * np.sin(5 * t),
        "y_ref": lambda t: 0.8 * t, "psi_ref": lambda t: 0.02 + 0 * t,
        "psi_dot_ref": lambda t: 0.01 * np.sin(t),
        "alpha": lambda t: np.clip((t - 0.2) / 0.6, 0.0, 1.0)})
       for name in ("AdasPlayer", "DriverPlayer")},
}
# the scheduled horizon (its solves by the compiled kernel the FMU ships, loaded by the FMU's
# own Python in the host's process): a strong ADAS handing over from 0.5 to 1.5 s
CASES["DriverPlayer scheduled"] = ({**CASES["DriverPlayer"][0], "solver": 2, "strategy": 1, "t_S": 0.5,
                                    "t_E": 1.5, "R_A": 0.05, "Q_A_delta_dot": 20.0}, CASES["DriverPlayer"][1])
MAIN_OUTPUT = {"Vehicle": "y", "Track": "y_ref", "Arbiter": "alpha", "AdasPlayer": "T_A",
               "DriverPlayer": "T_D"}


def _fmu(case: str) -> str:
    """The FMU a case runs (a case name is the FMU's, or the FMU's and a word)."""
    return case.split()[0]


def _table(md, name):
    """The input array (N+1 rows) and its VRs, the Real/Integer parameters and the output VRs."""
    params, inputs = CASES[name]
    var = {v.name: v for v in md.modelVariables}
    in_names = list(inputs)
    values = np.column_stack([inputs[n](T) for n in in_names]) if in_names else np.zeros((N + 1, 0))
    outs = [v for v in md.modelVariables if v.causality == "output"]
    return var, in_names, values, params, outs


@pytest.fixture(scope="module")
def native_runs(host, built_fmus, tmp_path_factory):
    """All five host processes, started together (each starts its own Python)."""
    procs = {}
    for name in CASES:
        folder = Path(extract(str(built_fmus[_fmu(name)]), unzipdir=str(tmp_path_factory.mktemp(_fmu(name)))))
        md = read_model_description(str(folder))
        var, in_names, values, params, outs = _table(md, name)
        args = []
        for p, value in params.items():
            kind = "--set-int" if var[p].type == "Integer" else "--set"
            args += [kind, f"{var[p].valueReference}={value!r}"]
        if in_names:
            table = folder.parent / f"{_fmu(name)}_in.csv"
            with open(table, "w") as f:
                f.write("time," + ",".join(str(var[n].valueReference) for n in in_names) + "\n")
                for t, row in zip(T, values):
                    f.write(f"{t!r}," + ",".join(repr(float(x)) for x in row) + "\n")
            args += ["--input", str(table)]
        args += ["--out", ",".join(str(v.valueReference) for v in outs), "--step", repr(H),
                 "--stop", repr(N * H), "--rollback", str(ROLLBACK)]
        procs[name] = (subprocess.Popen([str(host), str(folder), *args], stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True, env=CLEAN_ENV), outs)
    results = {}
    for name, (p, outs) in procs.items():
        out, err = p.communicate(timeout=120)
        results[name] = (p.returncode, out, err, outs)
    return results


def _parse(stdout: str):
    text, _, again = stdout.partition("rollback\n")
    rows = list(csv.reader(io.StringIO(text)))
    first = np.array(rows[1:], dtype=float)
    second = np.array(list(csv.reader(io.StringIO(again))), dtype=float)
    return [int(vr) for vr in rows[0][1:]], first, second


def _fmpy_run(path, name, md):
    var, in_names, values, params, outs = _table(md, name)
    fmu = open_fmu(path, f"{name}_fmpy")
    try:
        fmu.initialize(stop_time=N * H, **params)  # the host's experiment (a scheduled map covers its times)
        rows = []
        for k, t in enumerate(T):
            if in_names:
                fmu.slave.setReal([var[n].valueReference for n in in_names], list(values[k]))
            rows.append([t, *fmu.slave.getReal([v.valueReference for v in outs])])
            if k < N:
                fmu.slave.doStep(t, H)
        assert fmu.errors() == [], fmu.errors()
        return np.array(rows)
    finally:
        fmu.close()


@pytest.mark.parametrize("name", list(CASES))
def test_native_host_matches_fmpy_and_rolls_back(native_runs, built_fmus, name):
    code, stdout, stderr, outs = native_runs[name]
    assert code == 0, stderr
    assert not re.search(r"^\[(error|fatal)\]", stderr, re.M), stderr
    vrs, native, again = _parse(stdout)
    assert vrs == [v.valueReference for v in outs]
    assert native.shape == (N + 1, 1 + len(outs))

    fmu = built_fmus[_fmu(name)]
    reference = _fmpy_run(fmu, name, read_model_description(str(fmu)))
    assert np.abs(native - reference).max() <= 1e-12
    main = 1 + [v.name for v in outs].index(MAIN_OUTPUT[_fmu(name)])
    assert np.ptp(native[:, main]) > 1e-3 * max(1.0, np.abs(native[:, main]).max()) or \
        np.ptp(native[:, main]) > 1e-4, f"{MAIN_OUTPUT[_fmu(name)]} hardly moves"
    # the state taken at tick 50 (serialised in the native host) gives the same rows again
    assert np.array_equal(again, native[ROLLBACK:])
    assert all(math.isfinite(x) for x in native.ravel())


def test_a_bad_kernel_setting_is_one_line_in_the_hosts_log(host, built_fmus, tmp_path):
    """TAKEOVER_KERNEL misspelt in the host's environment: the scheduled player's initialization
    fails with one log line naming the setting and its value (no traceback)."""
    folder = Path(extract(str(built_fmus["DriverPlayer"]), unzipdir=str(tmp_path / "dp")))
    var = {v.name: v.valueReference for v in read_model_description(str(folder)).modelVariables}
    result = subprocess.run([str(host), str(folder), "--set-int", f"{var['solver']}=2", "--out", str(var["T_D"]),
                             "--stop", "0.05"], capture_output=True, text=True, timeout=120,
                            env={**CLEAN_ENV, "TAKEOVER_KERNEL": "pyhton"})
    assert result.returncode == 3
    errors = [line for line in result.stderr.splitlines() if line.startswith("[error]")]
    assert len(errors) == 1 and "TAKEOVER_KERNEL = 'pyhton'" in errors[0], result.stderr
    assert "Traceback" not in result.stderr

