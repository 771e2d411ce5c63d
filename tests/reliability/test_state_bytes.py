"""Issue 13, item 1: FMU state bytes are data, never code.

A host may store a serialised FMU state and load it from anywhere, so
``fmi2DeSerializeFMUstate`` + ``fmi2SetFMUstate`` must not run or construct anything from
the bytes. A pickle payload behind the front's ``TKS1`` header used to run (and return
fmi2OK); now it is refused with fmi2Error and runs nothing. Bytes are parsed and checked
against the FMU's own layout by ``fmi2DeSerializeFMUstate`` itself: bytes that do not fit are
refused there (fmi2Error, one error line, no state handed out), and a state it hands out
always sets. Hypothesis feeds random bytes and mutations of a real state (bit flips, cuts,
splices, edited JSON), with logging on and off: every call either succeeds or returns
fmi2Error (never fmi2Fatal, never a crash), and the instance steps on. The codec alone
(``fmus.common.state_codec``) is tried the same way without FMI."""
from __future__ import annotations

import ctypes
import json
import os
import pickle
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from fmpy.fmi1 import FMICallException
from harness import mutated_bytes, open_fmu
from reliability_tally import tally

from fmus.common import state_codec

FRONT_HEADER = b"TKS1\x03\x00\x00\x00"  # the front's header: "TKS1", the phase (initialized), 0 0 0


class _Marker:
    """Unpickling this touches a file: proof that pickle ran code."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (os.mknod if hasattr(os, "mknod") else open, (self.path,))


@pytest.fixture(scope="module")
def vehicle(built_fmus):
    fmu = open_fmu(built_fmus["Vehicle"], "vehicle")
    fmu.initialize()
    fmu.slave.doStep(0.0, 0.01)
    yield fmu
    fmu.close()


@pytest.fixture(scope="module")
def good_blob(vehicle):
    st_ = vehicle.slave.getFMUstate()
    blob = bytes(vehicle.slave.serializeFMUstate(st_))
    vehicle.slave.freeFMUstate(st_)
    return blob


def _try(fmu, blob: bytes) -> str:
    """Deserialise and set ``blob``: "ok", or "error" when fmi2DeSerializeFMUstate refuses it
    (fmi2Error, one error line naming the call, and no state for the host to free). A state
    that deserialises must set: anything else fails."""
    state = ctypes.c_void_p()
    n_log = len(fmu.log)
    try:
        fmu.slave.deSerializeFMUstate(blob, state)
    except FMICallException as e:
        assert e.status == 3, (e.status, blob[:40])
        assert state.value is None, "a refused state was handed out (the host would leak it)"
        new = [m for s, m in fmu.log[n_log:] if s == "error"]
        assert len(new) == 1 and "fmi2DeSerializeFMUstate refused" in new[0] and "\n" not in new[0], new
        return "error"
    try:
        fmu.slave.setFMUstate(state)  # raises on fmi2Error: a deserialised state always sets
    finally:
        fmu.slave.freeFMUstate(state)
    return "ok"


def _still_steps(fmu) -> None:
    assert fmu.slave.doStep(0.0, 0.01) in (None, 0)


def test_a_pickle_payload_runs_nothing_and_is_refused(vehicle, tmp_path):
    marker = tmp_path / "pickle-ran"
    for protocol in (0, 2, pickle.HIGHEST_PROTOCOL):
        payload = FRONT_HEADER + pickle.dumps(_Marker(str(marker)), protocol=protocol)
        assert _try(vehicle, payload) == "error"
        assert not marker.exists(), "the state bytes ran code"
        tally("FMU state: pickle payload refused, nothing run")
    assert any("fmi2DeSerializeFMUstate refused" in m and "not a takeover-cosim FMU state" in m
               for m in vehicle.errors()), vehicle.log[-3:]
    _still_steps(vehicle)


def test_a_real_state_still_round_trips(vehicle, good_blob):
    y0 = vehicle.get("y", "delta")
    assert _try(vehicle, good_blob) == "ok"
    assert good_blob[8:8 + len(state_codec.MAGIC)] == state_codec.MAGIC
    assert b"pickle" not in good_blob and b"\x80\x05" not in good_blob[:16]
    assert vehicle.get("y", "delta") == y0
    tally("FMU state: a real state round-trips")


def _header_of(blob: bytes) -> tuple[dict, bytes]:
    body = blob[8:]
    _, _, n = struct.unpack_from("<16sII", body)
    return json.loads(body[24:24 + n]), body[24 + n:]


def _with_header(head: dict, arrays: bytes) -> bytes:
    text = json.dumps(head).encode()
    return FRONT_HEADER + struct.pack("<16sII", state_codec.MAGIC, state_codec.FORMAT, len(text)) + text + arrays


def test_crafted_states_that_fit_the_grammar_are_checked_against_the_layout(vehicle, good_blob):
    """Well-formed bytes that try to name classes, plumbing or other shapes: each refused."""
    head, arrays = _header_of(good_blob)
    crafted = []
    h = json.loads(json.dumps(head))
    h["state"]["core"]["object"] = "os.system"  # a class by name: never looked up
    crafted.append(h)
    h = json.loads(json.dumps(head))
    h["state"]["vars"] = {"dict": []}  # FMI plumbing is not state
    crafted.append(h)
    h = json.loads(json.dumps(head))
    h["state"]["core"]["fields"]["__class__"] = "x"
    crafted.append(h)
    h = json.loads(json.dumps(head))
    h["arrays"][0][1] = [3, 3]  # a 6x6 matrix said to be 3x3 (the bytes no longer fit)
    crafted.append(h)
    h = json.loads(json.dumps(head))
    h["state"]["M"] = -5.0  # a name that is no attribute of the instance (M lives in the value buffer)
    crafted.append(h)
    h = json.loads(json.dumps(head))
    h["fmu"] = "Track"
    crafted.append(h)
    h = json.loads(json.dumps(head))
    h["state"]["core"] = 1.0  # a number where the FMU has its core
    crafted.append(h)
    for forged in ("0.01", True):  # a text, a truth value where the FMU has a number (its step)
        h = json.loads(json.dumps(head))
        h["state"]["clock"]["fields"]["h"] = forged
        crafted.append(h)
    before = vehicle.get("y", "delta", "beta")
    blobs = [_with_header(h, arrays) for h in crafted]
    # a parameter the FMU refuses (M = -5), written into the Reals' value buffer (array 0)
    one = struct.pack("<d", 1600.0)
    start, size = head["arrays"][0][2], head["arrays"][0][3]
    assert one in arrays[start:start + size]
    blobs.append(_with_header(head, arrays.replace(one, struct.pack("<d", -5.0), 1)))
    for blob in blobs:
        assert _try(vehicle, blob) == "error", blob[:200]
        assert vehicle.get("y", "delta", "beta") == before  # unchanged
        tally("FMU state: crafted well-formed bytes refused")
    _still_steps(vehicle)


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_random_and_mutated_bytes_give_ok_or_error_never_fatal(vehicle, good_blob, data):
    how = data.draw(st.sampled_from(["random", "flip", "cut", "splice", "json"]))
    logging = data.draw(st.booleans())  # errors reach the host either way
    vehicle.slave.setDebugLogging(logging, [])
    if how != "json":  # past the front's 8-byte header
        blob = mutated_bytes(data, good_blob, how, FRONT_HEADER, start=8, flips=8, random_size=400, splice_size=64)
    else:  # a value in the JSON header replaced by another JSON value
        head, arrays = _header_of(good_blob)
        key = data.draw(st.sampled_from(sorted(head["state"])))
        head["state"][key] = data.draw(st.recursive(
            st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
            lambda c: st.lists(c, max_size=3) | st.dictionaries(st.sampled_from(["object", "fields", "array",
                                                                                 "list", "dict", "same"]), c,
                                                                max_size=2), max_leaves=6))
        blob = bytearray(_with_header(head, arrays))
    # ok (a mutation that is still a state: a flipped digit of a value) or refused at
    # fmi2DeSerializeFMUstate, never at fmi2SetFMUstate
    outcome = _try(vehicle, bytes(blob))
    assert _try(vehicle, good_blob) == "ok"  # the instance takes a good state afterwards
    _still_steps(vehicle)
    vehicle.slave.setDebugLogging(True, [])
    tally(f"FMU state: {how} bytes -> {'set' if outcome == 'ok' else 'refused at deserialise'}, instance alive")


def test_the_state_of_another_fmu_is_refused_at_deserialise(fmus):
    """Each FMU's real state sets into a fresh instance of the same FMU and is refused by
    every other FMU's fmi2DeSerializeFMUstate, naming the state's owner; both instances go on."""
    opened = {name: open_fmu(path, name.lower()) for name, path in sorted(fmus.items())}
    try:
        blobs = {}
        for name, fmu in opened.items():
            fmu.initialize()
            state = fmu.slave.getFMUstate()
            blobs[name] = bytes(fmu.slave.serializeFMUstate(state))
            fmu.slave.freeFMUstate(state)
        for owner, blob in blobs.items():
            for name, fmu in opened.items():
                assert _try(fmu, blob) == ("ok" if name == owner else "error"), (owner, name)
                if name != owner:
                    assert f"belongs to '{owner}', not to '{name}'" in fmu.errors()[-1], fmu.errors()[-1]
                tally("FMU state: another FMU's state refused at deserialise" if name != owner
                      else "FMU state: its own state sets")
        for fmu in opened.values():
            fmu.slave.doStep(0.0, 0.01)
    finally:
        for fmu in opened.values():
            fmu.close()


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=300))
def test_the_codec_alone_refuses_random_bytes_with_a_state_error(raw):
    for data in (raw, state_codec.MAGIC + struct.pack("<I", state_codec.FORMAT) + raw):
        try:
            state_codec.decode(data)
        except state_codec.StateError as e:
            assert "\n" not in str(e)
    tally("FMU state codec: random bytes")


def test_the_codec_round_trips_plain_values_and_arrays():
    class Box:
        def __init__(self):
            self.a = np.arange(6.0).reshape(2, 3)
            self.items = [1, 2.5, "x", None, True, (3, 4.0)]
            self.table = {0.01: (np.eye(2), np.int64(7)), "k": [np.float64(1.5)]}

    box = Box()
    blob = state_codec.encode("Box", {"box": box, "again": box, "n": 3})
    decoded = state_codec.decode(blob)
    template = Box()
    template.a = np.zeros((2, 3))
    values, dropped = state_codec.apply_fields({"box": template, "again": template, "n": 0},
                                               decoded.tree, decoded, "", [])
    assert dropped == [] and values["n"] == 3 and values["again"] is values["box"] is template
    assert np.array_equal(template.a, box.a) and template.items == box.items
    assert np.array_equal(template.table[0.01][0], np.eye(2)) and template.table[0.01][1] == 7
    with pytest.raises(state_codec.StateError, match="where this FMU has"):
        state_codec.apply_fields({"box": object(), "again": object(), "n": 0}, decoded.tree, decoded, "", [])
    tally("FMU state codec: round trip onto a template")
