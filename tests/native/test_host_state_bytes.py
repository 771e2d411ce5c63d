"""State bytes from anywhere, in the native host (issue 13): fmi2DeSerializeFMUstate refuses bytes
that are not a state of the FMU itself (fmi2Error, no state handed out) or hands out a state
that fmi2SetFMUstate takes; the instance steps on afterwards.

Hypothesis draws batches of random bytes behind the front's header and mutations of a real
Vehicle state (bit flips, cuts, splices); the C host (host.c --states) deserialises each in one
process, with no Python of its own, and prints its verdict. fmpy, a second host, gives the
same verdict for every record."""
from __future__ import annotations

import ctypes
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract
from fmpy.fmi1 import FMICallException
from hypothesis import HealthCheck, given, settings, strategies as st

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from harness import mutated_bytes, open_fmu  # noqa: E402

CLEAN_ENV = {"PATH": "/usr/bin:/bin"}
HEADER = b"TKS1\x03\x00\x00\x00"


@pytest.fixture(scope="module")
def vehicle(built_fmus, tmp_path_factory):
    """An fmpy Vehicle after one step, a real state of it, and the Vehicle extracted for the host."""
    fmu = open_fmu(built_fmus["Vehicle"], "vehicle")
    fmu.initialize(Cs=1.3)
    fmu.slave.setReal([fmu.vr["T_D"]], [0.5])
    fmu.slave.doStep(0.0, 0.01)
    state = fmu.slave.getFMUstate()
    blob = bytes(fmu.slave.serializeFMUstate(state))
    fmu.slave.freeFMUstate(state)
    folder = extract(str(built_fmus["Vehicle"]), unzipdir=str(tmp_path_factory.mktemp("vehicle")))
    yield fmu, blob, Path(folder)
    fmu.close()


def _mutant(data, good: bytes) -> bytes:
    how = data.draw(st.sampled_from(["random", "flip", "cut", "splice", "good"]))
    return mutated_bytes(data, good, how, HEADER)


def _fmpy_verdict(fmu, blob: bytes) -> str:
    state = ctypes.c_void_p()
    try:
        fmu.slave.deSerializeFMUstate(blob, state)
    except FMICallException as e:
        assert e.status == 3 and state.value is None
        return "error"
    fmu.slave.setFMUstate(state)
    fmu.slave.freeFMUstate(state)
    return "ok"


@settings(max_examples=3, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_the_native_host_gets_ok_or_error_and_steps_on(host, vehicle, tmp_path_factory, data):
    fmu, good, folder = vehicle
    blobs = [_mutant(data, good) for _ in range(30)] + [good]
    records = tmp_path_factory.mktemp("states") / "states.bin"
    records.write_bytes(b"".join(struct.pack("<I", len(b)) + b for b in blobs))
    p = subprocess.run([str(host), str(folder), "--states", str(records), "--out", "0", "--stop", "0.05"],
                       capture_output=True, text=True, env=CLEAN_ENV, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    lines = p.stdout.splitlines()
    verdicts = [line.split()[2] for line in lines if line.startswith("state ")]
    assert len(verdicts) == len(blobs), p.stdout[:500]
    assert verdicts[-1] == "ok"  # the real state, after all the others
    assert [_fmpy_verdict(fmu, b) for b in blobs] == verdicts
    rows = lines[len(blobs) + 1:]  # after the header: the host stepped on to 0.05 s
    assert len(rows) == 6 and rows[-1].startswith("0.05"), p.stdout[-300:]
    # every refusal was one line on the host's logger, naming the call
    refused = [line for line in p.stderr.splitlines() if "fmi2DeSerializeFMUstate refused" in line]
    assert len(refused) == verdicts.count("error")
