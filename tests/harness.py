"""Drive one built FMU through fmpy's FMU2Slave, with its log messages captured.

Shared by the FMU tests: ``open_fmu(path)`` returns an :class:`FmuUnderTest` that knows
its value references by name and keeps every message the FMU logged.
"""
from __future__ import annotations

import functools
import importlib.util
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free
from fmpy.fmi1 import FMICallException

ROOT = Path(__file__).resolve().parents[1]

#: both players on the scheduled horizon of a sigmoid transition: our master's overrides, the
#: same values as :func:`scheduled_ssp` packs for a foreign host
SCHEDULED = {"strategy": 3, "AdasPlayer.solver": 2, "DriverPlayer.solver": 2}


def scheduled_ssp(folder: Path) -> Path:
    """The system with :data:`SCHEDULED`'s values, packed as ``folder/scheduled.ssp`` by
    build/pack_ssp.py: a copy of the system's own files, the strategy set in transition.ssv
    (the Arbiter's and both players') and the solver in weights.ssv (the players')."""
    system = ROOT / "takeover" / "systems" / "takeover"
    for f in system.iterdir():
        shutil.copy(f, folder / f.name)
    transition = (folder / "transition.ssv").read_text()
    old = '<ssv:Parameter name="strategy"><ssv:Integer value="5"/>'
    assert old in transition, "transition.ssv no longer sets the adaptive strategy"
    strategy = old.replace('"5"', f'"{SCHEDULED["strategy"]}"')
    (folder / "transition.ssv").write_text(transition.replace(old, strategy))
    weights = (folder / "weights.ssv").read_text()
    old = '<ssv:Parameter name="solver"><ssv:Integer value="0"/>'
    assert old in weights, "weights.ssv no longer sets the receding horizon"
    solver = old.replace('"0"', f'"{SCHEDULED["DriverPlayer.solver"]}"')
    (folder / "weights.ssv").write_text(weights.replace(old, solver))
    out = folder / "scheduled.ssp"
    subprocess.run([sys.executable, str(ROOT / "build" / "pack_ssp.py"), "--ssd", str(folder / "SystemStructure.ssd"),
                    "--out", str(out)], check=True, stdout=subprocess.DEVNULL)
    return out


def case_ssp(case: str, folder: Path) -> tuple[Path, dict]:
    """``(.ssp, our master's overrides)`` of a foreign host's test case: ``"system"``, the
    system as it is (build/out/takeover.ssp, packed anew), or ``"scheduled"`` (:func:`scheduled_ssp`)."""
    if case == "scheduled":
        return scheduled_ssp(folder), SCHEDULED
    subprocess.run([sys.executable, str(ROOT / "build" / "pack_ssp.py")], check=True, stdout=subprocess.DEVNULL)
    return ROOT / "build" / "out" / "takeover.ssp", {}


@functools.lru_cache(maxsize=None)
def build_module():
    """``build/build_fmus.py`` as a module (it is a script, not a package)."""
    spec = importlib.util.spec_from_file_location("build_fmus", ROOT / "build" / "build_fmus.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}


class FmuUnderTest:
    """One instance of an FMU, with name-based get/set and the log it wrote."""

    def __init__(self, path: Path, instance_name: str = "instance"):
        self.path = Path(path)
        self.md = read_model_description(str(self.path))
        self._dir = extract(str(self.path), unzipdir=tempfile.mkdtemp(prefix="fmu_test_"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[str, str]] = []  # (status, message)

        def logger(env, name, status, category, message):
            self.log.append((STATUS.get(status, str(status)), message.decode(errors="replace")))

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)

    # -- convenience ------------------------------------------------------------
    def set(self, **values) -> None:
        for name, value in values.items():
            kind = self.var[name].type
            if kind == "Real":
                self.slave.setReal([self.vr[name]], [float(value)])
            elif kind == "Integer":
                self.slave.setInteger([self.vr[name]], [int(value)])
            elif kind == "String":
                self.slave.setString([self.vr[name]], [str(value)])
            else:
                raise TypeError(f"{name}: unsupported type {kind}")

    def get(self, *names) -> list[float]:
        return self.slave.getReal([self.vr[n] for n in names])

    def initialize(self, start_time: float = 0.0, stop_time=None, **parameters) -> None:
        self.slave.setupExperiment(startTime=start_time, stopTime=stop_time)
        self.slave.enterInitializationMode()
        self.set(**parameters)
        self.slave.exitInitializationMode()

    def exit_initialization_despite_refusals(self, **parameters) -> None:
        """Set ``parameters`` and leave initialization mode, going on past refused calls
        (fmi2Error): the caller asserts on the log and on what the FMU does next."""
        for name, value in parameters.items():
            try:
                self.set(**{name: value})
            except FMICallException:
                pass
        try:
            self.slave.exitInitializationMode()
        except FMICallException:
            pass

    def errors(self) -> list[str]:
        return [m for s, m in self.log if s in ("error", "fatal")]

    def close(self) -> None:
        try:
            self.slave.terminate()
        except Exception:
            pass
        self.slave.freeInstance()
        shutil.rmtree(self._dir, ignore_errors=True)


def open_fmu(path, instance_name: str = "instance") -> FmuUnderTest:
    return FmuUnderTest(path, instance_name)


#: every human factor of the DriverPlayer switched on (docs/drivers.md), its request at t_S = 0.2 s
HUMAN_FACTORS = dict(t_react=0.4, T_ready=0.5, tau_delay=0.2, T_nm=0.1, noise_sd=0.3, noise_tc=0.15,
                     noise_seed=42, T_max=5.0, t_S=0.2)


def driver_run(fmu, n, k0=0, h=0.01):
    """Steps ``k0 .. k0 + n`` of a DriverPlayer under test with moving inputs (authority ramp,
    lateral and heading errors): its ``(T_D, T_D_nash)`` before each step."""
    import math
    out = []
    for k in range(k0, k0 + n):
        fmu.set(alpha=min(1.0, k / 100), y=0.5 * math.sin(k / 20), psi=0.01 * math.cos(k / 30), y_ref=0.2)
        out.append(tuple(fmu.get("T_D", "T_D_nash")))
        fmu.slave.doStep(k * h, h)
    return out


def mutated_bytes(data, good: bytes, how: str, header: bytes, start: int = 0, flips: int = 6,
                  random_size: int = 300, splice_size: int = 32) -> bytes:
    """State bytes for the hostile-state tests, drawn with hypothesis's ``data``: ``how`` is
    "random" (``header`` and random bytes), "flip" (1 to ``flips`` bits of ``good``), "cut" (a
    prefix) or "splice" (random bytes inserted), changes at offset ``start`` or later; any other
    ``how`` returns ``good``."""
    from hypothesis import strategies as st
    blob = bytearray(good)
    if how == "random":
        return header + data.draw(st.binary(max_size=random_size))
    if how == "flip":
        for _ in range(data.draw(st.integers(1, flips))):
            i = data.draw(st.integers(start, len(blob) - 1))
            blob[i] ^= 1 << data.draw(st.integers(0, 7))
    elif how == "cut":
        blob = blob[:data.draw(st.integers(start, len(blob) - 1))]
    elif how == "splice":
        i = data.draw(st.integers(start, len(blob)))
        blob = blob[:i] + bytearray(data.draw(st.binary(min_size=1, max_size=splice_size))) + blob[i:]
    return bytes(blob)
