"""FMI 2.0 rules that every FMU follows the same way (through fmpy, i.e. the FMU's own
native library), each tried on every FMU:

* a fixed parameter set after fmi2ExitInitializationMode is fmi2Error, and fmi2Get* reports
  the value in use (unchanged);
* an unknown value reference, a value reference of another type and invalid UTF-8 in
  fmi2SetString are fmi2Error (not fmi2Fatal): the instance goes on;
* fmi2Instantiate with a GUID that is not the FMU's is refused (NULL, with a message);
* fmi2DoStep with a step size <= 0 (or a non-finite time) is fmi2Error for every FMU, and the
  state is unchanged.
"""
from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from harness import open_fmu  # noqa: E402

NAMES = ["Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer"]
#: a fixed Real parameter of each FMU and another accepted value
FIXED = {"Vehicle": ("M", 1700.0), "Track": ("t_start", 2.0), "Arbiter": ("t_S", 2.0),
         "AdasPlayer": ("R_A", 2.0), "DriverPlayer": ("R_D", 2.0)}


@pytest.fixture(params=NAMES)
def fmu(request, built_fmus):
    f = open_fmu(built_fmus[request.param], request.param.lower())
    f.name = request.param
    yield f
    f.close()


def _status(call) -> int:
    try:
        call()
        return 0
    except FMICallException as e:
        return e.status


def test_a_fixed_parameter_set_after_initialization_is_an_error_and_the_value_stays(fmu):
    name, other = FIXED[fmu.name]
    fmu.initialize()
    before = fmu.get(name)[0]
    assert before != other
    assert _status(lambda: fmu.set(**{name: other})) == 3
    assert fmu.get(name) == [before]  # the value in use
    assert any(f"{name} is a fixed parameter" in m for m in fmu.errors()), fmu.log
    fmu.slave.doStep(0.0, 0.01)  # and the instance goes on


def test_a_fixed_parameter_is_settable_in_initialization_mode(fmu):
    name, other = FIXED[fmu.name]
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.set(**{name: other})
    fmu.slave.exitInitializationMode()
    assert fmu.get(name) == [other]


def test_unknown_and_mistyped_value_references_are_errors_not_fatal(fmu):
    fmu.initialize()
    real = next(v.valueReference for v in fmu.md.modelVariables if v.type == "Real")
    for call in (lambda: fmu.slave.getReal([10 ** 6]), lambda: fmu.slave.setReal([10 ** 6], [1.0]),
                 lambda: fmu.slave.getInteger([real]), lambda: fmu.slave.setInteger([real], [1]),
                 lambda: fmu.slave.getString([real]), lambda: fmu.slave.getBoolean([real])):
        assert _status(call) == 3
    assert any("is no variable of this FMU" in m for m in fmu.errors())
    fmu.slave.doStep(0.0, 0.01)
    assert len(fmu.slave.getReal([real])) == 1


def test_invalid_utf8_in_set_string_is_an_error_and_nothing_is_set(built_fmus):
    fmu = open_fmu(built_fmus["Track"], "track")
    try:
        vr = fmu.vr["table_file"]
        before = fmu.slave.getString([vr])
        assert _status(lambda: fmu.slave.fmi2SetString(fmu.slave.component, (ctypes.c_uint * 1)(vr), 1,
                                                       (ctypes.c_char_p * 1)(b"tables/\xff\xfe.csv"))) == 3
        assert any("not valid UTF-8" in m for m in fmu.errors()), fmu.log
        assert fmu.slave.getString([vr]) == before
        fmu.initialize()  # the instance goes on
        fmu.slave.doStep(0.0, 0.01)
    finally:
        fmu.close()


@pytest.mark.parametrize("name", NAMES)
def test_a_wrong_guid_is_refused_at_instantiation(built_fmus, name, tmp_path):
    right = open_fmu(built_fmus[name], "right")  # (extracts the FMU, whose GUID we know)
    try:
        messages = []
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: messages.append(msg.decode()))
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        wrong = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=right._dir,
                          modelIdentifier=right.md.coSimulation.modelIdentifier, instanceName="wrong")
        with pytest.raises(Exception, match="instantiate"):
            wrong.instantiate(loggingOn=False, callbacks=callbacks)  # NULL: fmpy raises
        assert any("fmi2Instantiate refused: the GUID {00000000" in m and right.md.guid in m
                   for m in messages), messages
    finally:
        right.close()


@pytest.mark.parametrize("h", [0.0, -0.01, float("nan"), float("inf")])
def test_do_step_needs_a_finite_step_size_above_zero_in_every_fmu(fmu, h):
    fmu.initialize()
    fmu.slave.doStep(0.0, 0.01)
    outputs = [v.valueReference for v in fmu.md.modelVariables if v.causality == "output"]
    before = fmu.slave.getReal(outputs)
    assert _status(lambda: fmu.slave.doStep(0.01, h)) == 3
    assert any("communicationStepSize" in m for m in fmu.errors()), fmu.log
    assert fmu.slave.getReal(outputs) == before  # the state is unchanged
    fmu.slave.doStep(0.01, 0.01)  # and it steps on


#: the slots each facade's per-step path reads or writes (SlotRange class attributes)
PER_STEP_SLOTS = {
    "Vehicle": ("fmus.vehicle.vehicle_fmu", {"_states_at": ("beta", "psi_dot", "psi", "y", "delta", "delta_dot"),
                                            "_s_a_y_at": ("s", "a_y")}),
    "Track": ("fmus.track.track_fmu", {"_outputs_at": ("y_ref", "psi_ref", "psi_dot_ref")}),
    "Arbiter": ("fmus.arbiter.arbiter_fmu", {"_inputs_at": ("y", "psi", "y_ref", "psi_ref")}),
    "AdasPlayer": ("fmus.adas_player.adas_player_fmu", {"_inputs_at": (
        "beta", "psi_dot", "psi", "y", "delta", "delta_dot", "y_ref", "psi_ref", "psi_dot_ref", "alpha")}),
    "DriverPlayer": ("fmus.driver_player.driver_player_fmu", {"_inputs_at": (
        "beta", "psi_dot", "psi", "y", "delta", "delta_dot", "y_ref", "psi_ref", "psi_dot_ref", "alpha")}),
}


@pytest.mark.parametrize("name", NAMES)
def test_the_slots_a_facade_steps_with_are_its_value_references(built_fmus, name, tmp_path):
    # a facade's per-step path reads and writes its value buffer by slot ranges: they must be
    # the value references the built modelDescription gives those variables (what a host uses)
    import importlib

    from fmpy import read_model_description
    module, ranges = PER_STEP_SLOTS[name]
    vr = {v.name: v.valueReference for v in read_model_description(str(built_fmus[name])).modelVariables}
    facade = getattr(importlib.import_module(module), name)
    facade(instance_name="x", resources=str(tmp_path), visible=False)  # declares the variables
    for attr, names in ranges.items():
        assert list(range(*getattr(facade, attr))) == [vr[n] for n in names], attr
    first, *_, last = next(iter(ranges.values()))  # not consecutive: refused, naming them
    with pytest.raises(TypeError, match=rf"{name}: the variables \('{first}', '{last}'\) are not declared"):
        facade.slot_range((first, last))
