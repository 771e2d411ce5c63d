"""The co-simulation master: loads each FMU once (fmpy ``FMU2Slave``) and steps them on an
integer grid of ticks, ``t_k = k h`` with ``h`` held in integer nanoseconds (as in libcosim),
so that a 10 ms grid never drifts (``t_k`` is ``k * h_ns / 1e9``, correctly rounded).

Split as in libcosim:

* the **algorithm** says how to step: :class:`GaussSeidel` (the default; the paper's
  Algorithm 1) or :class:`Jacobi` (what libcosim's fixed-step algorithm does);
* the **observer** is the recorder (:mod:`takeover.engine.recorder`), which gets every signal at every
  tick;
* **manipulators** (:mod:`takeover.engine.manipulator`) replace the value an output carries
  on its connections during a run (the live mode puts a person's torque in place of the
  DriverPlayer's) and record signals of their own; parameter overrides are applied before
  initialization;
* a **pacer** (:mod:`takeover.engine.realtime`) holds each tick until it is due on the wall
  clock (real time).

The hot loop does no dict lookups: every output of every FMU is read with one
``fmi2GetReal`` per FMU straight into its slice of one float64 array (``signals``); every
FMU's inputs are gathered from it into a ctypes buffer that one ``fmi2SetReal`` passes on.
The raw fmi2 functions of the loaded library are called directly (fmpy's friendly layer adds
a Python wrapper per call), without per-call argument conversion, and for this project's FMUs
with the GIL held (see :class:`Slave`). The calls of an exchange, and those of a round of
steps, run as one plan in C (:mod:`takeover.engine.stepper`, the native tick) where it is
built; the Python loop, which makes the same calls, runs otherwise.

Failure handling: a call that returns fmi2Discard/Error/Fatal, an exception and a non-finite
output all stop the run with a :class:`Failure` naming the FMU, the time and the reason
(with the FMU's last log messages); what was recorded up to then is kept.
"""
from __future__ import annotations

import ctypes
import functools
import math
import shutil
import time as _time
from collections import deque
from ctypes import POINTER, c_double, c_int, c_uint
from pathlib import Path
from typing import Callable, Optional

import attrs
import numpy as np

from . import stepper
from .system import ParameterValue, System, SystemDescriptionError

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class CosimError(Exception):
    """A failure of the co-simulation (loading, initialization or stepping an FMU)."""


@attrs.define
class Failure:
    component: str
    time: float
    reason: str

    def __str__(self) -> str:
        return f"{self.component} failed at t = {self.time:.6g} s: {self.reason}"


def raised(slave, what: str, t: float, e: Exception) -> Failure:
    """The Failure of a call into ``slave`` that raised a Python exception (a raw fmi2 call
    does not, but a wrapped or instrumented one may): the run stops, nothing is lost."""
    msgs = slave.last_messages() if hasattr(slave, "last_messages") else ""
    return Failure(getattr(slave, "name", "?"), t, f"{what} raised {type(e).__name__}: {e}"
                   + (f" ({msgs})" if msgs else ""))


def tick_time(k: int, h_ns: int) -> float:
    """``t_k`` in seconds, correctly rounded from integer nanoseconds."""
    return (k * h_ns) / 1e9


# ---------------------------------------------------------------------------- one FMU
_EXTRACTED: dict[tuple, str] = {}


def extracted(fmu_path: Path) -> str:
    """The FMU unpacked once per process (per file and content), removed at exit.

    pythonfmu FMUs import their Python facade and the shared ``fmus`` package into the host's
    interpreter, where a module stays cached: a second copy of the same FMU unpacked elsewhere
    would find the first copy's modules (and fail to instantiate). So every Runner of a process
    instantiates from the same unpacked folder."""
    import atexit
    import hashlib

    from . import tempdirs
    from .archive import check_archive, extract

    fmu_path = Path(fmu_path).resolve()
    check_archive(fmu_path, "FMU")  # zip slip, zip bombs, not a regular file: before reading it
    digest = hashlib.sha256(fmu_path.read_bytes()).hexdigest()[:16]
    key = (str(fmu_path), digest)
    folder = _EXTRACTED.get(key)
    if folder is None or not Path(folder).is_dir():
        if not _EXTRACTED:
            atexit.register(lambda: [shutil.rmtree(d, ignore_errors=True) for d in _EXTRACTED.values()])
        into = str(tempdirs.make(fmu_path.stem))
        folder = str(extract(fmu_path, into, "FMU"))  # removes ``into`` if it fails
        _EXTRACTED[key] = folder
    return folder


class Slave:
    """One loaded FMU instance and its pre-resolved value references."""

    def __init__(self, name: str, fmu_path: Path, md, workdir: Optional[Path] = None):
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
            fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free

        self.name = name
        self.md = md
        self.unzipdir = extracted(fmu_path)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.messages: deque[str] = deque(maxlen=20)
        self.warnings: list[str] = []  # this run's warnings (the first line of each, the first 10)

        def logger(env, instance, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            self.messages.append(f"[{STATUS[status] if 0 <= status < 6 else status}] {text}")
            if status == 1 and len(self.warnings) < 10 and text.strip():
                self.warnings.append(text.strip().splitlines()[0])

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # No fmpy.logging.addLoggerProxy here: it keeps ONE global target, so every FMU's
        # messages would reach the last-registered logger. Our FMUs' front library formats
        # each message itself, so the plain ctypes logger gets the full text.
        self._callbacks = callbacks  # keep the C callbacks alive
        self._logger = logger
        try:
            self.fmu.instantiate(callbacks=callbacks, loggingOn=True)
        except Exception as e:
            raise CosimError(f"fmi2Instantiate failed{': ' + self.last_messages() if self.messages else ''}") from e
        self.c = self.fmu.component
        dll = self.fmu.dll
        # The three calls of the hot loop. This project's FMUs (their library exports
        # takeover_front_takes_the_gil, see build/native/fmi2_front.c) take the GIL themselves
        # whenever they need Python: they are called with the GIL held (PYFUNCTYPE), which spares
        # the release and re-take around every call; any other FMU with the GIL released, as
        # fmpy calls it. fmi2GetReal/fmi2SetReal have no argtypes: fmpy's POINTER argtypes
        # convert each array argument on every call (about 1 us a call, more than the FMU's own
        # work for a set of inputs); they take the component (cp), the counts and the arrays as
        # the ctypes objects prepared here, passed as they are. Only push/pull call them.
        self.holds_gil = hasattr(dll, "takeover_front_takes_the_gil")
        proto = ctypes.PYFUNCTYPE if self.holds_gil else ctypes.CFUNCTYPE

        def address(fn) -> int:
            return ctypes.cast(fn, ctypes.c_void_p).value

        self.cp = ctypes.c_void_p(self.c)
        self.doStep = proto(c_int, ctypes.c_void_p, c_double, c_double, c_int)(address(dll.fmi2DoStep))
        self.getReal = proto(c_int)(address(dll.fmi2GetReal))
        self.setReal = proto(c_int)(address(dll.fmi2SetReal))
        #: the three as loaded: the native tick (stepper.py) runs only while they are in place
        self.raw_calls = (self.doStep, self.getReal, self.setReal)
        self.variables = {v.name: v for v in md.modelVariables}
        self.outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
        self.inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        deps = {u.variable.name: [d.name for d in (u.dependencies or [])] for u in md.outputs}
        self.feedthrough = any(deps.get(v.name) for v in self.outputs)
        #: the inputs some output depends on directly; the others are only used by doStep
        self.direct_inputs = frozenset(d for v in self.outputs for d in deps.get(v.name) or ())
        self.n_out, self.n_in = len(self.outputs), len(self.inputs)
        self.out_vr = (c_uint * max(1, self.n_out))(*[v.valueReference for v in self.outputs])
        self.in_vr = (c_uint * max(1, self.n_in))(*[v.valueReference for v in self.inputs])
        self.in_buf = (c_double * max(1, self.n_in))()
        self.in_np = np.frombuffer(self.in_buf, dtype=np.float64)[: self.n_in]
        self.n_out_c, self.n_in_c = ctypes.c_size_t(self.n_out), ctypes.c_size_t(self.n_in)
        self.in_src = np.zeros(self.n_in, dtype=np.intp)  # index into signals, set by the Master
        self.out_ptr = None  # pointer into signals, set by the Master
        self.manipulated = False  # a manipulator overrides some output (set by Master.attach)

    def push(self, signals: np.ndarray) -> int:
        """Gather this FMU's inputs from the signal vector and ``fmi2SetReal`` them; the status."""
        signals.take(self.in_src, out=self.in_np)  # the method: no numpy wrapper per call
        return self.setReal(self.cp, self.in_vr, self.n_in_c, self.in_buf)

    def pull(self) -> int:
        """``fmi2GetReal`` of this FMU's outputs straight into the signal vector; the status."""
        return self.getReal(self.cp, self.out_vr, self.n_out_c, self.out_ptr)

    def last_messages(self, n: int = 3) -> str:
        # the first line of each (a message may carry a traceback after it): a Failure is one line
        msgs = [m.strip().splitlines()[0] for m in self.messages if m.strip() and not m.startswith("[OK]")]
        return " | ".join(msgs[-n:])

    def check(self, status: int, what: str, t: float) -> Optional[Failure]:
        if status > 1:
            if status == 4:  # fmi2Fatal: the instance is gone, no further call is allowed
                self.fatal = True
            why = f"{what} returned {STATUS[status] if status < 6 else status}"
            msgs = self.last_messages()
            return Failure(self.name, t, why + (f": {msgs}" if msgs else ""))
        return None

    def set_parameters(self, params: dict[str, ParameterValue], t: float) -> Optional[Failure]:
        for p in params.values():
            var = self.variables[p.name]
            vr = (c_uint * 1)(var.valueReference)
            try:
                if p.type == "Real":
                    st = self.fmu.fmi2SetReal(self.c, vr, 1, (c_double * 1)(float(p.value)))
                elif p.type == "Integer":
                    st = self.fmu.fmi2SetInteger(self.c, vr, 1, (c_int * 1)(int(p.value)))
                elif p.type == "Boolean":
                    st = self.fmu.fmi2SetBoolean(self.c, vr, 1, (c_int * 1)(int(bool(p.value))))
                else:
                    st = self.fmu.fmi2SetString(self.c, vr, 1, (ctypes.c_char_p * 1)(str(p.value).encode()))
            except Exception as e:  # fmpy raises FMICallException on an error status
                return Failure(self.name, t, f"setting parameter {p.name} = {p.value!r} failed: "
                                             f"{self.last_messages() or e}")
            f = self.check(st, f"setting parameter {p.name} = {p.value!r}", t)
            if f:
                return f
        return None

    def call(self, what: str, fn: Callable, t: float, *args) -> Optional[Failure]:
        try:
            st = fn(*args)
        except Exception as e:
            msgs = self.last_messages()
            return Failure(self.name, t, f"{what} failed: {msgs or e}")
        return self.check(st if isinstance(st, int) else 0, what, t)

    def close(self) -> None:
        if getattr(self, "fatal", False):
            return  # after fmi2Fatal not even fmi2FreeInstance is safe (pythonfmu destroyed it)
        try:
            self.fmu.terminate()
        except Exception:
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass


# --------------------------------------------------------------------------- algorithms
class Algorithm:
    """How to step: the order of the get/set calls around ``fmi2DoStep``."""

    name = ""

    def __init__(self, master: "Master"):
        self.m = master

    def plan(self, calls: list) -> Optional["stepper.Plan"]:
        """``calls`` (``(stepper.OP_*, slave)``) as one native call per run of them, or None
        where the Python loop runs instead: no library, a manipulator (it acts between the
        calls), or a slave whose calls were wrapped (a test's fault, a profiler)."""
        m = self.m
        if m.manipulator is not None or stepper.runners() is None or not all(map(stepper.untouched, m.slaves)):
            return None
        return stepper.Plan(calls, m.signals, all(s.holds_gil for s in m.slaves))

    @staticmethod
    def plan_failure(failed: tuple, t: float, h: float) -> Failure:
        """The Failure of the call a plan stopped at, as the Python loop words it."""
        kind, s, status = failed
        what = stepper.CALL_NAMES.get(kind) or f"fmi2DoStep(t = {t:.6g} s, h = {h:g} s)"
        return s.check(status, what, t) or Failure(s.name, t, f"{what} returned status {status}")

    def run_plan(self, plan: "stepper.Plan", t: float, h: float = 0.0) -> Optional[Failure]:
        try:
            failed = plan.run(t, h)
        except Exception as e:  # the raw calls raise nothing; an FMU that leaves a Python error set may
            return Failure("master", t, f"the native tick raised {type(e).__name__}: {e}")
        return None if failed is None else self.plan_failure(failed, t, h)

    def push_all(self, slaves, t: float) -> Optional[Failure]:
        """``fmi2SetReal`` of the inputs of ``slaves`` from the signal vector; the first failure."""
        sig, s = self.m.signals, None
        try:
            for s in slaves:
                st = s.push(sig)
                if st > 1:
                    return s.check(st, "fmi2SetReal", t)
        except Exception as e:
            return raised(s, "fmi2SetReal", t, e)
        return None

    def step_all(self, t: float) -> Optional[Failure]:
        """``fmi2DoStep`` of every FMU over ``[t, t + h)``; the first failure, if any."""
        h, s = self.m.h, None
        try:
            for s in self.m.slaves:
                st = s.doStep(s.cp, t, h, 1)
                if st > 1:
                    return s.check(st, f"fmi2DoStep(t = {t:.6g} s, h = {h:g} s)", t)
        except Exception as e:
            return raised(s, f"fmi2DoStep(t = {t:.6g} s, h = {h:g} s)", t, e)
        return None


def exchange_order(slaves: list[Slave], connections, index: dict[str, Slave]) -> list[Slave]:
    """Topological order of the direct-feedthrough graph (an FMU comes after the FMUs whose
    outputs feed its direct-feedthrough inputs; a connection into an input no output depends on
    directly, e.g. the Arbiter's ``T_D``, is no edge). Raises on an algebraic loop."""
    names = [s.name for s in slaves]
    preds: dict[str, set[str]] = {n: set() for n in names}
    for c in connections:
        target = index[c.end_element]
        direct = getattr(target, "direct_inputs", None)  # None: every input (a slave without the detail)
        if direct is not None and c.end_connector not in direct:
            continue
        if target.feedthrough and c.start_element != c.end_element:
            preds[c.end_element].add(c.start_element)
        elif target.feedthrough:
            raise CosimError(f"algebraic loop: {c.source} -> {c.target} feeds {c.end_element} through")
    order, done = [], set()
    while len(order) < len(names):
        ready = [n for n in names if n not in done and preds[n] <= done]
        if not ready:
            left = [n for n in names if n not in done]
            raise CosimError(f"algebraic loop among {', '.join(left)} (direct feedthrough in a cycle); "
                             "use the Jacobi ordering")
        for n in ready:
            order.append(index[n])
            done.add(n)
    return order


class GaussSeidel(Algorithm):
    """The paper's Algorithm 1. At each tick ``t_k``, in the topological order of the
    direct-feedthrough graph, every FMU gets its inputs and its outputs are read: the Vehicle
    and the Track give ``x_k`` and the reference at ``t_k``, the Arbiter ``alpha_k`` from
    them, the players their torques from ``x_k``, the reference and ``alpha_k``. Then the
    Vehicle gets the torques and every FMU steps over ``[t_k, t_k+1)``: the torques act with
    a zero-order hold over the interval. The last tick ``t_N`` is exchanged and recorded
    without a step."""

    name = "gauss-seidel"

    def initialize(self) -> Optional[Failure]:
        m = self.m
        for s in m.slaves:
            f = s.call("fmi2ExitInitializationMode", s.fmu.fmi2ExitInitializationMode, m.t0, s.c)
            if f:
                return f
        return None

    @functools.cached_property
    def exchange_calls(self) -> list:
        """The calls of the exchange at ``t_k``, in order, as ``(stepper.OP_*, slave)``: each FMU
        in the exchange order gets its inputs if it has feedthrough, then is read. The Python
        loop (:meth:`exchange`) and the native plan both run this list, then set the inputs of
        :attr:`Master.plain_with_inputs` for the step."""
        calls = []
        for s in self.m.order:
            if s.feedthrough and s.n_in:
                calls.append((stepper.OP_SET, s))
            if s.n_out:
                calls.append((stepper.OP_GET, s))
        return calls

    def exchange(self, t: float) -> Optional[Failure]:
        sig = self.m.signals
        manip = self.m.manipulator
        s = None
        try:
            for kind, s in self.exchange_calls:  # (push and pull written out: this loop runs every tick)
                if kind == stepper.OP_SET:
                    sig.take(s.in_src, out=s.in_np)
                    st = s.setReal(s.cp, s.in_vr, s.n_in_c, s.in_buf)
                    if st > 1:
                        return s.check(st, "fmi2SetReal", t)
                else:
                    st = s.getReal(s.cp, s.out_vr, s.n_out_c, s.out_ptr)
                    if st > 1:
                        return s.check(st, "fmi2GetReal", t)
                    if s.manipulated:
                        manip.override(s.name, sig)
        except Exception as e:
            return raised(s, "the exchange (fmi2SetReal/fmi2GetReal)", t, e)
        return self.push_all(self.m.plain_with_inputs, t)

    def native_tick(self) -> tuple[Callable, Callable]:
        """``(exchange, step_all)``: the native plans of the exchange (its calls, then the
        inputs set for the step) and of the steps where they can run, else the Python loop's."""
        m = self.m
        exchange = self.plan(self.exchange_calls + [(stepper.OP_SET, s) for s in m.plain_with_inputs])
        steps = self.plan([(stepper.OP_STEP, s) for s in m.slaves])
        if exchange is None or steps is None:
            return self.exchange, self.step_all
        run, h = self.run_plan, m.h
        return (lambda t: run(exchange, t)), (lambda t: run(steps, t, h))

    def run(self, n_steps: int, k0: int, observe, progress, stamps=None,
            pacer=None) -> tuple[int, Optional[Failure]]:
        m = self.m
        h_ns = m.h_ns
        exchange, step_all = self.native_tick()
        sig, manip = m.signals, m.manipulator
        clock = _time.perf_counter
        last = k0 + n_steps  # t_N is exchanged and recorded, not stepped
        for k in range(k0, last + 1):
            if pacer is not None:
                pacer.wait(k)
            if stamps is not None:
                stamps[k - k0] = clock()
            t = (k * h_ns) / 1e9
            if m.interrupted:
                return k, m.interruption(t)
            if manip is not None:
                manip.begin(k, t)
            f = exchange(t)
            f = m.check_finite(t) if f is None else m.root_cause(f, t)
            if f is not None:
                return k, f
            observe(k, sig)
            if k == last:
                break
            f = step_all(t)
            if f is not None:
                return k + 1, f
            if progress is not None and (k & 63) == 0:
                progress(k)
        return last + 1, None


class Jacobi(Algorithm):
    """Every FMU sees the others' outputs of the previous communication point, with libcosim's
    exact exchange semantics (its ``fixed_step_algorithm``): each step sets the inputs from the
    values read after the previous step, steps every FMU, then reads every output.
    Initialization as libcosim: in initialization mode N rounds (N = number of FMUs) of
    set-inputs/read-outputs, the first without a set; then the inputs are set once more,
    initialization mode is left and the outputs are read. Row ``k`` of the record holds the
    outputs read at ``t_k`` (after the step that ended there)."""

    name = "jacobi"

    def _set_all(self, t: float) -> Optional[Failure]:
        return self.push_all(self.m.with_inputs, t)

    def _get_all(self, t: float) -> Optional[Failure]:
        s = None
        try:
            for s in self.m.slaves:
                if s.n_out:
                    st = s.pull()
                    if st > 1:
                        return s.check(st, "fmi2GetReal", t)
        except Exception as e:
            return raised(s, "fmi2GetReal", t, e)
        return None

    def initialize(self) -> Optional[Failure]:
        m = self.m
        t = m.t0
        f = self._get_all(t)
        for _ in range(len(m.slaves) - 1):
            f = f or self._set_all(t) or self._get_all(t)
        f = f or self._set_all(t)
        if f:
            return f
        for s in m.slaves:
            f = s.call("fmi2ExitInitializationMode", s.fmu.fmi2ExitInitializationMode, t, s.c)
            if f:
                return f
        return self._get_all(t)

    def _manipulate(self) -> None:
        manip, sig = self.m.manipulator, self.m.signals
        if manip is not None:
            for s in self.m.slaves:
                if s.manipulated:
                    manip.override(s.name, sig)

    def run(self, n_steps: int, k0: int, observe, progress, stamps=None,
            pacer=None) -> tuple[int, Optional[Failure]]:
        m = self.m
        h_ns, step_all = m.h_ns, self.step_all
        sig, set_all, get_all = m.signals, self._set_all, self._get_all
        plans = [self.plan([(stepper.OP_SET, s) for s in m.with_inputs]),
                 self.plan([(stepper.OP_STEP, s) for s in m.slaves]),
                 self.plan([(stepper.OP_GET, s) for s in m.slaves if s.n_out])]
        if None not in plans:  # the native tick
            run, h = self.run_plan, m.h
            set_all, step_all, get_all = ((lambda t, p=p, h=h_p: run(p, t, h))
                                          for p, h_p in zip(plans, (0.0, h, 0.0)))
        manip, manipulate = m.manipulator, self._manipulate
        clock = _time.perf_counter
        if pacer is not None:
            pacer.wait(k0)
        if manip is not None:
            manip.begin(k0, (k0 * h_ns) / 1e9)
        manipulate()
        f = m.check_finite((k0 * h_ns) / 1e9)
        if f:
            return k0, f
        observe(k0, sig)
        for k in range(k0, k0 + n_steps):
            if stamps is not None:
                stamps[k - k0] = clock()
            t = (k * h_ns) / 1e9
            if m.interrupted:
                return k + 1, m.interruption(t)
            f = set_all(t)
            if f:
                return k + 1, f
            f = step_all(t)
            if f:
                return k + 1, f
            t1 = ((k + 1) * h_ns) / 1e9
            if pacer is not None:  # the outputs at t_k+1 are read when t_k+1 is due
                pacer.wait(k + 1)
            f = get_all(t1)
            if f:
                return k + 1, f
            if manip is not None:
                manip.begin(k + 1, t1)
                manipulate()
            f = m.check_finite(t1)
            if f:
                return k + 1, f
            observe(k + 1, sig)
            if progress is not None and (k & 63) == 0:
                progress(k)
        if stamps is not None:
            stamps[n_steps] = clock()
        return k0 + n_steps + 1, None


ALGORITHMS = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}
ALIASES = {"default": "gauss-seidel", "gs": "gauss-seidel", "algorithm1": "gauss-seidel",
           "gauss-seidel": "gauss-seidel", "jacobi": "jacobi"}


def algorithm_class(name: str) -> type:
    try:
        return ALGORITHMS[ALIASES[name.lower()]]
    except KeyError:
        raise SystemDescriptionError(f"unknown ordering {name!r}: use gauss-seidel (default) or jacobi") from None


# ------------------------------------------------------------------------------ master
class Master:
    """Loads a validated :class:`System` once; :meth:`initialize` + :meth:`run` per run;
    :meth:`reset` between runs (``fmi2Reset``, which re-creates pythonfmu's Python instance)."""

    def __init__(self, system: System):
        if not system.validated:
            system.validate()
        self.system = system
        self.h_ns = system.step_ns
        self.h = self.h_ns / 1e9
        self.t0 = system.start_time
        self.slaves: list[Slave] = []
        try:
            for comp in system.components.values():
                try:
                    self.slaves.append(Slave(comp.name, comp.fmu_path, comp.model_description))
                except Exception as e:
                    raise CosimError(f"{comp.name}: cannot load {comp.fmu_path}: {e}") from None
        except BaseException:
            self.close()
            raise
        self.index = {s.name: s for s in self.slaves}
        # one float64 slot per Real output of every FMU
        self.columns: list[str] = []
        offsets = {}
        for s in self.slaves:
            offsets[s.name] = len(self.columns)
            self.columns += [f"{s.name}.{v.name}" for v in s.outputs]
        self.fmu_columns = list(self.columns)
        self._offsets = offsets
        self.manipulator = None
        self._layout([])
        col = {c: i for i, c in enumerate(self.columns)}
        for s in self.slaves:
            src = {c.end_connector: col[c.source] for c in system.connections if c.end_element == s.name}
            s.in_src[:] = [src[v.name] for v in s.inputs]
        self.order = exchange_order(self.slaves, system.connections, self.index)
        self.with_inputs = [s for s in self.slaves if s.n_in]
        # the FMUs whose inputs are (also) set after the exchange, for the step: those without
        # feedthrough and those with inputs used only by doStep (fed, maybe, by FMUs later in
        # the order: the Arbiter's T_D at t_k comes from the DriverPlayer after it)
        self.plain_with_inputs = [s for s in self.slaves if s.n_in and (
            not s.feedthrough or any(v.name not in s.direct_inputs for v in s.inputs))]
        self.connected = sorted({col[c.source] for c in system.connections})
        self.initialized = False
        self.fresh = True
        #: the signal that asked the run to stop (set by a signal handler, see
        #: takeover.engine.run.interruptible): checked at every tick, so an interrupt never
        #: lands inside an FMU's Python code (pythonfmu would make it fmi2Fatal)
        self.interrupted: Optional[int] = None

    def interruption(self, t: float) -> Failure:
        import signal
        try:
            name = signal.Signals(self.interrupted).name
        except ValueError:
            name = f"signal {self.interrupted}"
        return Failure("master", t, f"interrupted ({name})")

    def _layout(self, extra: list[str]) -> None:
        """The signal vector: the FMUs' outputs, then ``extra`` columns (a manipulator's)."""
        self.columns = self.fmu_columns + list(extra)
        self.signals = np.zeros(len(self.columns))
        base = self.signals.ctypes.data
        for s in self.slaves:
            s.out_ptr = ctypes.cast(base + 8 * self._offsets[s.name], POINTER(c_double))

    def attach(self, manipulator) -> None:
        """Use ``manipulator`` (a :class:`~takeover.engine.manipulator.Manipulator`) in the
        following runs: its columns are added to the signals (and so to the record)."""
        self.detach()
        extra = [f"{manipulator.name}.{c}" for c in manipulator.columns]
        dup = sorted(set(extra) & set(self.fmu_columns))
        if dup:
            raise CosimError(f"manipulator {manipulator.name}: columns {dup} clash with FMU outputs")
        for name in manipulator.overrides:
            if name not in self.fmu_columns:
                raise CosimError(f"manipulator {manipulator.name}: cannot override {name!r}: "
                                 "no such output (Component.variable)")
        self._layout(extra)
        owners = {name.split(".", 1)[0] for name in manipulator.overrides}
        for s in self.slaves:
            s.manipulated = s.name in owners
        self.manipulator = manipulator
        manipulator.attach({c: i for i, c in enumerate(self.columns)}, self.signals)

    def detach(self) -> None:
        if self.manipulator is not None:
            self.manipulator = None
            for s in self.slaves:
                s.manipulated = False
            self._layout([])

    # ------------------------------------------------------------------ life cycle
    def check_finite(self, t: float) -> Optional[Failure]:
        total = float(self.signals.sum())
        if total - total == 0.0:
            return None
        bad = [i for i, v in enumerate(self.signals) if not math.isfinite(v)]
        if not bad:
            return None
        name = self.columns[bad[0]]
        comp = name.split(".")[0]
        slave = getattr(self, "index", {}).get(comp)
        msgs = slave.last_messages() if slave is not None else ""
        return Failure(comp, t, f"output {name.split('.', 1)[1]} is {self.signals[bad[0]]} (non-finite)"
                                + (f": {msgs}" if msgs else ""))

    def root_cause(self, failure: Failure, t: float) -> Failure:
        """``failure`` of an FMU that was given a non-finite input by another FMU within the
        same exchange (Gauss-Seidel) is that other FMU's: it produced the non-finite output."""
        for i, v in enumerate(self.signals):
            comp, var = self.columns[i].split(".", 1)
            if comp != failure.component and not math.isfinite(v):
                slave = self.index.get(comp)
                msgs = slave.last_messages() if slave is not None else ""
                return Failure(comp, t, f"output {var} is {v} (non-finite){': ' + msgs if msgs else ''}; "
                                        f"then {failure}")
        return failure

    def reset(self) -> Optional[Failure]:
        for s in self.slaves:
            if getattr(s, "fatal", False):
                return Failure(s.name, self.t0, "cannot be reset: it returned fmi2Fatal in the previous run")
            f = s.call("fmi2Reset", s.fmu.fmi2Reset, self.t0, s.c)
            if f:
                return f
            s.messages.clear()
            s.warnings.clear()
        self.signals[:] = 0.0
        self.initialized = False
        self.fresh = True
        return None

    def initialize(self, parameters: dict[str, dict[str, ParameterValue]], algorithm: Algorithm,
                   stop_time: Optional[float] = None) -> Optional[Failure]:
        """Set up, apply the parameters (before initialization mode, as start values) and
        initialize with the algorithm's protocol."""
        if not self.fresh:
            f = self.reset()
            if f:
                return f
        self.fresh = False
        t0 = self.t0
        for s in self.slaves:
            f = s.call("fmi2SetupExperiment", s.fmu.fmi2SetupExperiment, t0, s.c, 0, 0.0, t0,
                       1 if stop_time is not None else 0, stop_time or 0.0)
            f = f or s.set_parameters(parameters.get(s.name, {}), t0)
            if f:
                return f
        for s in self.slaves:
            f = s.call("fmi2EnterInitializationMode", s.fmu.fmi2EnterInitializationMode, t0, s.c)
            if f:
                return f
        f = algorithm.initialize()
        self.initialized = f is None
        return f

    def close(self) -> None:
        for s in getattr(self, "slaves", []):
            s.close()
        self.slaves = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
