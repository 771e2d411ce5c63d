"""The master's tick in C: the standard FMI calls of one exchange (or of one step) run by
``takeover/engine/stepper.c`` in one call from Python, instead of one ctypes call per FMI
call and a ``numpy.take`` per FMU.

The FMUs see exactly the calls of the Python loop, in the same order with the same values
(copied, never converted): the results are the same bit for bit. A call whose status is above
fmi2Warning stops the plan, and :meth:`Plan.run` names the FMU and the call, so the
master's failure is the Python loop's.

The library is compiled by ``build/native.py`` (``make fmus``) into
``build/out/native/stepper-<hash of stepper.c>.so``; without it (or with
``TAKEOVER_STEPPER=python``) the master runs its Python loop. :func:`status` says which.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
from ctypes import POINTER, c_double, c_int, c_longlong, c_size_t, c_uint, c_void_p
from pathlib import Path
from typing import Optional

import numpy as np

from ..paths import BUILD_OUT

SOURCE = Path(__file__).with_name("stepper.c")
#: where build/native.py puts the compiled library
NATIVE_OUT = BUILD_OUT / "native"
OP_SET, OP_GET, OP_STEP = 0, 1, 2
#: what a failing call of each kind is called in a Failure (a step's names its time)
CALL_NAMES = {OP_SET: "fmi2SetReal", OP_GET: "fmi2GetReal"}


class TakeoverOp(ctypes.Structure):
    """One call of a plan (the layout of ``TakeoverOp`` in stepper.c)."""
    _fields_ = [("kind", c_longlong), ("fn", c_void_p), ("component", c_void_p),
                ("vr", POINTER(c_uint)), ("n", c_size_t), ("src", POINTER(c_longlong)),
                ("values", POINTER(c_double))]


def digest() -> str:
    """A hash of stepper.c: the library's name carries it, so a stale build is never loaded."""
    return hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:16]


def library_name() -> str:
    """The file name of the library compiled from the present stepper.c."""
    return f"stepper-{digest()}.so"


_loaded: dict = {}


def _load() -> tuple[Optional[tuple], str]:
    """``((run with the GIL held, run with it released), how)`` or ``(None, why not)``."""
    if os.environ.get("TAKEOVER_STEPPER", "").lower() == "python":
        return None, "the Python loop (TAKEOVER_STEPPER=python)"
    path = NATIVE_OUT / library_name()
    if not path.is_file():
        return None, f"the Python loop ({path} is not built: make fmus)"
    try:
        lib = ctypes.CDLL(str(path))
        abi = lib.takeover_stepper_abi()
        if abi != 1000 + ctypes.sizeof(TakeoverOp):
            return None, f"the Python loop ({path.name} has plan layout {abi}, not {1000 + ctypes.sizeof(TakeoverOp)})"
        address = ctypes.cast(lib.takeover_run_plan, c_void_p).value
    except (OSError, AttributeError) as e:
        return None, f"the Python loop ({path.name} does not load: {e})"
    signature = (c_longlong, c_void_p, c_longlong, c_void_p, c_double, c_double, POINTER(c_int))
    runs = (ctypes.PYFUNCTYPE(*signature)(address), ctypes.CFUNCTYPE(*signature)(address))
    runs[0]._library = runs[1]._library = lib  # keep it loaded
    return runs, f"native ({path.name})"


def _state() -> tuple[Optional[tuple], str]:
    """:func:`_load`'s answer for the present ``TAKEOVER_STEPPER``, loaded once per value."""
    key = os.environ.get("TAKEOVER_STEPPER", "")
    if key not in _loaded:
        _loaded[key] = _load()
    return _loaded[key]


def runners() -> Optional[tuple]:
    """The library's plan runners (GIL held, GIL released), or None (the Python loop)."""
    return _state()[0]


def status() -> str:
    """How the master steps: ``native (stepper-....so)`` or ``the Python loop (why)``."""
    return _state()[1]


def untouched(slave) -> bool:
    """Whether the slave's calls are still the raw fmi2 functions it was loaded with (a test or
    a profiler that wraps them in Python gets the Python loop, which calls the wrappers)."""
    return all(now is raw for now, raw in zip((slave.doStep, slave.getReal, slave.setReal), slave.raw_calls))


class Plan:
    """A sequence of ``(kind, slave)`` calls over the signal vector ``signals``, prepared once
    (valid while the signal vector and the slaves' buffers stay where they are)."""

    def __init__(self, calls: list, signals: np.ndarray, holds_gil: bool):
        run_gil, run_free = runners()
        self._run = run_gil if holds_gil else run_free
        self.calls = list(calls)
        self.ops = (TakeoverOp * max(1, len(self.calls)))()
        self._keep = [signals]
        address = lambda fn: ctypes.cast(fn, c_void_p).value  # noqa: E731
        for op, (kind, s) in zip(self.ops, self.calls):
            op.kind, op.component = kind, s.c
            if kind == OP_SET:
                src = np.ascontiguousarray(s.in_src, dtype=np.int64)
                self._keep.append(src)
                op.fn, op.vr, op.n = address(s.setReal), s.in_vr, s.n_in
                op.src = src.ctypes.data_as(POINTER(c_longlong))
                op.values = ctypes.cast(s.in_buf, POINTER(c_double))
            elif kind == OP_GET:
                op.fn, op.vr, op.n, op.values = address(s.getReal), s.out_vr, s.n_out, s.out_ptr
            else:
                op.fn = address(s.doStep)
        self._args = (ctypes.addressof(self.ops), len(self.calls), signals.ctypes.data)
        self._status = c_int(0)
        self._status_p = ctypes.pointer(self._status)

    def run(self, t: float, h: float = 0.0) -> Optional[tuple]:
        """Run the plan (a step from ``t`` over ``h``); None, or ``(kind, slave, status)`` of
        the call that failed (the plan stopped there)."""
        ops, n, signals = self._args
        i = self._run(ops, n, signals, t, h, self._status_p)
        if i == n:
            return None
        kind, s = self.calls[i]
        return kind, s, self._status.value
