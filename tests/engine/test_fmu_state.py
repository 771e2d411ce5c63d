"""FMU state: rollback of the whole system and of each FMU alone, bit for bit.

The system (Runner/Master, every FMU through fmpy) runs to 5 s; every FMU's state is taken
(fmi2GetFMUstate), the run goes on to 10 s, the states are set back (fmi2SetFMUstate) and
5 -> 10 s is run again: the trajectories must be identical (np.array_equal), also after
fmi2SerializeFMUstate -> bytes -> fmi2DeSerializeFMUstate, and in a second master restored
from those bytes. Per FMU, a state deserialised into a fresh instance continues identically.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from harness import open_fmu  # noqa: E402

from takeover.engine import state  # noqa: E402

MODELS = ("Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer")
from takeover.engine.master import CosimError, Master, algorithm_class  # noqa: E402
from takeover.engine.system import apply_overrides  # noqa: E402

# the adaptive strategy (errors move alpha), the DLC, and the players' torques in play
OVERRIDES = {"Track.maneuver": 1, "strategy": 5}
_SAVED: dict = {}  # ordering -> (bytes of the state at 5 s, the rows 5 -> 10 s)


@pytest.fixture(scope="module", params=["gauss-seidel", "jacobi"])
def session(request, runner):
    m = runner.master
    algo = algorithm_class(request.param)(m)
    params = apply_overrides(runner.system, OVERRIDES)
    assert m.initialize(params, algo, 10.0) is None
    return runner, m, algo, params


def test_whole_system_rollback_is_bit_identical(session):
    runner, m, algo, params = session
    head = state.advance(m, algo, 0, 500)
    saved = state.save(m, tick=500)
    first = state.advance(m, algo, 500, 500)
    assert np.abs(first["Vehicle.y"]).max() > 1.0  # the DLC happened after 5 s
    assert np.ptp(first["Arbiter.alpha"]) > 0.0  # the adaptive alpha moved

    state.restore(m, saved)
    again = state.advance(m, algo, 500, 500)
    assert np.array_equal(first.data, again.data)

    blob = state.to_bytes(m, saved)
    state.free(m, saved)
    state.restore(m, state.from_bytes(m, blob))
    from_bytes = state.advance(m, algo, 500, 500)
    assert np.array_equal(first.data, from_bytes.data)

    # taking the state did not disturb the run: the same as one uninterrupted run
    whole = runner.run(OVERRIDES, ordering=algo.name, stop_time=10.0)
    assert whole.ok
    assert np.array_equal(whole.record.data[:501], head.data)
    assert np.array_equal(whole.record.data[500:], first.data)
    _SAVED[algo.name] = (blob, first.data)


def test_a_second_master_restored_from_bytes_continues_identically(session):
    runner, m, algo, params = session
    if algo.name not in _SAVED:  # run alone (-k): make the saved state here; a failure fails
        assert m.initialize(params, algo, 10.0) is None
        test_whole_system_rollback_is_bit_identical(session)
    assert algo.name in _SAVED, "the rollback set-up did not save a state"
    blob, expected = _SAVED[algo.name]
    other = Master(runner.system)  # second instances of every FMU, in this process
    try:
        algo2 = algorithm_class(algo.name)(other)
        with pytest.raises(CosimError, match="initialize the master first"):
            state.restore(other, state.from_bytes(other, blob))
        assert other.initialize(params, algo2, 10.0) is None
        restored = state.from_bytes(other, blob)
        assert restored.tick == 500
        state.restore(other, restored)
        assert np.array_equal(state.advance(other, algo2, 500, 500).data, expected)
    finally:
        other.close()


def test_bytes_of_another_system_are_refused(session):
    runner, m, algo, params = session
    with pytest.raises(CosimError, match="not a takeover system state"):
        state.from_bytes(m, b"nonsense")


# ---------------------------------------------------------------------- each FMU alone
def _inputs(name: str, fmu, t: float) -> dict:
    """Time-varying inputs that exercise the FMU (errors move the adaptive alpha, the
    players' torques follow a moving state and reference)."""
    s, c = math.sin(2.0 * t), math.cos(1.3 * t)
    if name == "Vehicle":
        return {"T_D": 0.8 * s, "T_A": -0.3 * c}
    if name == "Arbiter":
        return {"y": 0.4 * s, "psi": 0.05 * c, "y_ref": 0.1 * t, "psi_ref": 0.01}
    if name in ("AdasPlayer", "DriverPlayer"):
        return {"beta": 0.001 * s, "psi_dot": 0.02 * c, "psi": 0.03 * s, "y": 0.5 * s,
                "delta": 0.02 * c, "delta_dot": 0.1 * s, "y_ref": 0.3 * t, "psi_ref": 0.02,
                "psi_dot_ref": 0.0, "alpha": min(1.0, max(0.0, (t - 0.3) / 0.5))}
    return {}


PARAMETERS = {"Arbiter": {"strategy": 5, "t_S": 0.3, "t_E": 0.8}, "Track": {"maneuver": 1, "t_start": 0.2,
                                                                          "dlc_duration": 0.4},
              # the scheduled horizon (its verified map is part of the state): a sigmoid from 0.3 s
              # to 0.8 s, which the 1.5 s horizon sees from the start
              "DriverPlayer scheduled": {"solver": 2, "strategy": 3, "t_S": 0.3, "t_E": 0.8}}


def _drive(name, fmu, k0, k1, h=0.01):
    outs = [v.name for v in fmu.md.modelVariables if v.causality == "output"]
    rows = []
    for k in range(k0, k1):
        t = k * h
        fmu.set(**_inputs(name, fmu, t))
        rows.append(fmu.get(*outs))
        fmu.slave.doStep(t, h)
    rows.append(fmu.get(*outs))
    return np.array(rows)


@pytest.mark.parametrize("case", MODELS + ("DriverPlayer scheduled",))
def test_state_set_into_a_fresh_instance_continues_identically(built_fmus, case):
    """Rollback in one instance, and a deserialised state set into fresh instances: one
    initialized with other (default) parameters, and one only instantiated, which the state
    brings to where it was taken in the FMI call sequence (as a Reference FMU's whole
    ModelInstance does). All continue identically."""
    name = case.split()[0]
    a = open_fmu(built_fmus[name], f"{name}_a")
    b = open_fmu(built_fmus[name], f"{name}_b")
    c = open_fmu(built_fmus[name], f"{name}_c")
    try:
        a.initialize(**PARAMETERS.get(case, {}))
        _drive(name, a, 0, 50)
        st = a.slave.getFMUstate()
        blob = a.slave.serializeFMUstate(st)
        expected = _drive(name, a, 50, 100)
        assert np.ptp(expected, axis=0).max() > 0.0  # the outputs do move

        a.slave.setFMUstate(st)  # rollback in the same instance, twice
        assert np.array_equal(_drive(name, a, 50, 100), expected)
        a.slave.setFMUstate(st)
        assert np.array_equal(_drive(name, a, 50, 100), expected)
        a.slave.freeFMUstate(st)

        b.initialize()  # a fresh instance with default parameters: the state brings a's
        for fresh in (b, c):  # c: fmi2Instantiate only
            st_fresh = fresh.slave.deSerializeFMUstate(blob)
            fresh.slave.setFMUstate(st_fresh)
            assert np.array_equal(_drive(name, fresh, 50, 100), expected)
            fresh.slave.freeFMUstate(st_fresh)
        assert a.errors() == [] and b.errors() == [] and c.errors() == []
    finally:
        a.close()
        b.close()
        c.close()


def test_bytes_that_are_no_state_are_refused_with_an_error(built_fmus):
    from fmpy.fmi1 import FMICallException
    v = open_fmu(built_fmus["Vehicle"], "v")
    try:
        v.initialize()
        for junk in (b"", b"TKS", b"not a state at all", b"TKS1\x09\x00\x00\x00rest"):
            with pytest.raises(FMICallException) as e:
                v.slave.deSerializeFMUstate(junk)
            assert e.value.status == 3
        assert any("fmi2DeSerializeFMUstate refused" in m for m in v.errors()), v.log
        v.slave.doStep(0.0, 0.01)  # the instance is unharmed
    finally:
        v.close()


def test_a_state_of_another_fmu_is_an_error_not_a_crash(built_fmus):
    from fmpy.fmi1 import FMICallException
    v = open_fmu(built_fmus["Vehicle"], "v")
    t = open_fmu(built_fmus["Track"], "t")
    try:
        v.initialize()
        t.initialize()
        blob = t.slave.serializeFMUstate(t.slave.getFMUstate())
        # refused where the bytes are read: the host gets fmi2Error and no state to set or free
        with pytest.raises(FMICallException) as e:
            v.slave.deSerializeFMUstate(blob)
        assert e.value.status == 3
        assert any("fmi2DeSerializeFMUstate refused" in m and "'Track'" in m for m in v.errors()), v.log
        with pytest.raises(FMICallException) as e:
            v.slave.deSerializeFMUstate(b"not a state")
        assert e.value.status == 3
        v.slave.doStep(0.0, 0.01)  # still usable
    finally:
        v.close()
        t.close()
