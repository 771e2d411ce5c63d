"""A refused value is an error in every host, with its message, whatever the logging.

Each FMU gets one bad parameter value (a value its check refuses) in:

* fmpy (``simulate_fmu``) with ``debug_logging`` off and on: ``fmi2SetReal``/``fmi2SetInteger``
  fails with status 3 (fmi2Error) and the message reaches the logger both times;
* the native C host (tests/native/host.c, which instantiates with ``loggingOn = fmi2False``):
  the call fails (exit status 3) and the message is on its logger;
* libcosim and Ecos (child processes): the message arrives with status error (libcosim
  stops the run, Ecos logs it at its debug level and steps on, each FMU step refused).

And the messages that are not errors stay away when logging is off: the start-up line
``Python: the host's interpreter`` is a debug message.
"""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException

HERE = Path(__file__).resolve().parent
CLEAN_ENV = {"PATH": "/usr/bin:/bin"}

#: FMU -> (variable, a value its check refuses, what the message says)
BAD = {
    "Vehicle": ("M", -5.0, "parameter M = -5.0 is invalid: must be a finite number > 0 kg"),
    "Track": ("v", 0.0, "parameter v = 0.0 is invalid: must be > 0"),
    "Arbiter": ("strategy", 9, "strategy"),
    "AdasPlayer": ("R_A", 0.0, "parameter R_A = 0.0 is invalid: must be > 0"),
    "DriverPlayer": ("T_horizon", -1.0, "parameter T_horizon = -1.0 is invalid"),
}


def _variable(path, name):
    return next(v for v in read_model_description(str(path)).modelVariables if v.name == name)


@pytest.mark.parametrize("logging_on", [False, True], ids=["logging-off", "logging-on"])
@pytest.mark.parametrize("name", list(BAD))
def test_fmpy_gets_an_error_and_its_message_with_logging_off_and_on(built_fmus, name, logging_on):
    variable, value, expected = BAD[name]
    messages = []

    def logger(env, instance, status, category, message):
        messages.append((status, message.decode(errors="replace")))

    with pytest.raises(FMICallException) as failed:
        simulate_fmu(str(built_fmus[name]), start_values={variable: value}, stop_time=0.05,
                     debug_logging=logging_on, logger=logger)
    assert failed.value.status == 3  # fmi2Error
    assert any(status == 3 and expected in text for status, text in messages), messages
    debug_lines = [text for status, text in messages if status == 0 and "Python: the host's interpreter" in text]
    assert bool(debug_lines) == logging_on  # a debug message only with logging on


@pytest.mark.parametrize("name", list(BAD))
def test_a_c_host_with_logging_off_gets_an_error_and_its_message(host, built_fmus, name, tmp_path):
    variable, value, expected = BAD[name]
    folder = Path(extract(str(built_fmus[name]), unzipdir=str(tmp_path / name)))
    var = _variable(folder, variable)
    kind = "--set-int" if var.type == "Integer" else "--set"
    result = subprocess.run([str(host), str(folder), kind, f"{var.valueReference}={value!r}", "--out", "0",
                             "--stop", "0.05"], capture_output=True, text=True, env=CLEAN_ENV, timeout=60)
    assert result.returncode == 3, (result.stdout, result.stderr)  # a call returned fmi2Error
    assert any(line.startswith("[error]") and expected in line for line in result.stderr.splitlines()), result.stderr


def _other_master(master, path, name, env=None):
    variable, value, expected = BAD[name]
    var = _variable(path, variable)
    return subprocess.run([sys.executable, str(HERE / "bad_value_child.py"), master, str(path), name, variable,
                           str(var.valueReference), var.type, repr(value)],
                          capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("libcosimpy") is None, reason="libcosimpy is not installed")
@pytest.mark.parametrize("name", list(BAD))
def test_libcosim_gets_an_error_and_its_message(built_fmus, name):
    result = _other_master("libcosim", built_fmus[name], name)
    output = result.stdout + result.stderr
    assert f"FMI status=error" in output and BAD[name][2] in output, output
    assert "STATUS ok" not in output  # libcosim stopped the run (it aborts on the error)


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ecospy") is None, reason="ecospy is not installed")
@pytest.mark.parametrize("name", list(BAD))
def test_ecos_gets_an_error_and_its_message(built_fmus, name):
    lib = Path(sys.prefix) / "lib"
    env = dict(os.environ, LD_LIBRARY_PATH=os.pathsep.join(p for p in (str(lib), os.environ.get("LD_LIBRARY_PATH")) if p))
    result = _other_master("ecos", built_fmus[name], name, env=env)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output  # no crash
    lines = [line for line in output.splitlines() if "fmi2Error" in line]
    assert any(BAD[name][2] in line for line in lines), output
    assert any("fmi2DoStep refused" in line for line in lines), output  # and it cannot step on


#: a game whose steering loop the 10 ms step samples unstably (tests/fmus/test_sampled.py): the
#: players warn and step on
STIFF = {"Q_D_delta_dot": 50.0, "R_D": 0.3}


def _stiff_arguments(path):
    return [a for name, value in STIFF.items() for a in (name, str(_variable(path, name).valueReference), "Real",
                                                         repr(value))]


def test_a_c_host_with_logging_off_steps_a_sampled_unstable_game_on(host, built_fmus, tmp_path):
    """The DriverPlayer with a game its 10 ms step samples unstably, in the C host (logging off):
    every step is fmi2OK (a warning, not an error) and the warning is not sent."""
    folder = Path(extract(str(built_fmus["DriverPlayer"]), unzipdir=str(tmp_path / "d")))
    sets = [a for name, value in STIFF.items() for a in ("--set", f"{_variable(folder, name).valueReference}={value!r}")]
    result = subprocess.run([str(host), str(folder), *sets, "--out", "0", "--stop", "0.05"], capture_output=True,
                            text=True, env=CLEAN_ENV, timeout=60)
    assert result.returncode == 0, (result.stdout, result.stderr)
    assert "is unstable" not in result.stderr


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("libcosimpy") is None, reason="libcosimpy is not installed")
def test_libcosim_gets_the_sampled_loop_warning_and_steps_on(built_fmus):
    """libcosim (which instantiates with logging on) gets the one-line warning with status
    warning, once, and the run steps on."""
    path = built_fmus["DriverPlayer"]
    result = subprocess.run([sys.executable, str(HERE / "bad_value_child.py"), "libcosim", str(path), "DriverPlayer",
                             *_stiff_arguments(path)], capture_output=True, text=True, timeout=120)
    output = result.stdout + result.stderr
    warned = [line for line in output.splitlines() if "FMI status=warning" in line and "is unstable" in line]
    assert len(warned) == 1 and "6.34 ms or less" in warned[0], output
    assert "STATUS ok" in output, output


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ecospy") is None, reason="ecospy is not installed")
def test_ecos_steps_a_sampled_unstable_game_on(built_fmus):
    """Ecos (which instantiates with logging off: none of the FMU's non-error messages arrive)
    steps the same game on without a failure."""
    lib = Path(sys.prefix) / "lib"
    env = dict(os.environ, LD_LIBRARY_PATH=os.pathsep.join(p for p in (str(lib), os.environ.get("LD_LIBRARY_PATH")) if p))
    path = built_fmus["DriverPlayer"]
    result = subprocess.run([sys.executable, str(HERE / "bad_value_child.py"), "ecos", str(path), "DriverPlayer",
                             *_stiff_arguments(path)], capture_output=True, text=True, timeout=120, env=env)
    output = result.stdout + result.stderr
    assert result.returncode == 0 and "STATUS ok" in output and "fmi2Error" not in output, output
