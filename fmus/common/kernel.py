"""The scheduled horizon's Riccati solve compiled (``riccati_kernel.c``), and what it needs: the
schedule as a verified table.

:func:`fmus.common.riccati.solve_scheduled_batch` integrates its members here when the library
is there: the same DOP853 steps as :func:`fmus.common.dop853.dop853` with ``members`` (each
member's own step sizes, restarts at the breakpoints, the per-row error measure) and the same
right-hand side, member after member in C, so no Python runs between two stages. The numbers
agree with the Python integration to the integration's tolerance, not bit for bit (sums in
another order, alpha from the table), which ``tests/fmus/test_kernel.py`` checks against it and
against scipy.

The library is compiled by ``build/native.py`` (``make fmus``) as
``riccati_kernel-<hash of riccati_kernel.c>.so``: into ``build/out/native`` for the repository's
own runs, and into each FMU next to this file (``resources/<package>/common``), so an FMU
carries the one it was built with. A library of other sources is never loaded (the name holds
the hash of the source beside this file). Without it, or with ``TAKEOVER_KERNEL=python``, the
Python integration runs; :func:`status` says which.

Settings (environment; a value that is not one is a ParameterError naming it, which an FMU
reports as a one-line error):

* ``TAKEOVER_KERNEL``: ``compiled`` (the default where the library is there) or ``python``;
* ``TAKEOVER_KERNEL_THREADS``: the threads a call's members are shared among, 1 to 64 (default:
  the processors this process may run on, at most 8; the numbers do not depend on it: each
  member is integrated alone). A study that runs a process per processor may set 1;
* ``TAKEOVER_KERNEL_AVX2``: ``0`` keeps the build for any x86-64 where the processor has AVX2
  and FMA (default ``1``: that build, chosen by CPUID; its sums round otherwise, the numbers
  agree to the last few bits).

The schedule ``alpha(s)`` is a Python function; the kernel evaluates :func:`schedule_table`'s
piecewise Chebyshev interpolant of it instead, built on the smooth stretches between the
breakpoints and accepted only where it is within :data:`TABLE_TOL` of ``alpha`` at fresh points
between its nodes (else the Python integration runs): ``alpha`` scales the weights, and a change
of 1e-13 in it is below the solves' tolerance (1e-9 to 1e-12, relative) and about the rounding of
the steepest transitions' own formulas (an exponential one over 0.1 s: 2e-14).
"""
from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
from ctypes import POINTER, c_double, c_int, c_long
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from . import chebyshev
from .errors import ParameterError

__all__ = ["status", "available", "python_only", "threads", "avx2_wanted", "schedule_table", "scheduled",
           "ScheduleTable", "TABLE_TOL", "library_name", "SOURCE"]

SOURCE = Path(__file__).with_name("riccati_kernel.c")
#: the schedule table's largest error against alpha at its check points (alpha is in [0, 1])
TABLE_TOL = 1e-13
#: nodes per piece of the schedule table; the most pieces, and the narrowest (of its stretch)
TABLE_NODES, TABLE_PIECES, TABLE_MIN_WIDTH = 32, 2048, 1e-9
#: the largest state the kernel integrates (its work for the right-hand side is on the stack:
#: 4 n^2 doubles); a larger game is integrated in Python
MAX_N = 64
#: the most threads (riccati_kernel.c's TK_MAX_THREADS), and the most by default
MAX_THREADS, DEFAULT_THREADS = 64, 8
#: what the kernel's failure codes mean (the messages of fmus.common.dop853.IntegrationError)
FAILURES = {1: "diverged (non-finite values): the solution escapes to infinity within the horizon?",
            2: "failed: step size too small", 3: "needed more than {max_steps} steps",
            4: "failed: out of memory", 5: "failed: the schedule table is not one"}


def library_name() -> str:
    """The file name of the library compiled from the present ``riccati_kernel.c``."""
    return f"riccati_kernel-{hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:16]}.so"


def _candidates() -> list[Path]:
    name = library_name()
    here = Path(__file__).resolve().parent
    # inside an FMU: beside this file; in the repository: build/out/native (build/native.py)
    return [here / name, here.parents[1] / "build" / "out" / "native" / name]


_state: dict = {}
#: the kernel's right-hand-side evaluations (all members) in this process (benchmarks)
COUNTS = {"evals": 0}


def _open(path: Path):
    """The library at ``path`` with its functions declared; OSError or AttributeError (a
    function missing) if it is not one."""
    lib = ctypes.CDLL(str(path))
    pd, pl = POINTER(c_double), POINTER(c_long)
    lib.tk_scheduled.argtypes = [c_int, c_int, c_int, pd, pd, pd, pd, pd, pd, c_double, c_double, c_long,
                                 c_int, c_long, pd, pl, pd, pd, pl, c_int, c_int]
    lib.tk_scheduled.restype = c_int
    lib.tk_has_avx2.restype = c_int
    return lib


def _load():
    if "lib" in _state:
        return _state["lib"]
    lib, how = None, ""
    setting = os.environ.get("TAKEOVER_KERNEL", "").strip().lower()
    if setting not in ("", "compiled", "python"):
        raise ParameterError("TAKEOVER_KERNEL", os.environ["TAKEOVER_KERNEL"], "must be 'compiled' or 'python' "
                             "(or unset: compiled where the library is there)", kind="setting")
    if setting == "python":
        how = "the Python integration (TAKEOVER_KERNEL=python)"
    elif not SOURCE.is_file():
        how = f"the Python integration ({SOURCE.name} is missing)"
    else:
        found = [p for p in _candidates() if p.is_file()]
        how = f"the Python integration (no {library_name()}: `make fmus` compiles it)"
        refused = []
        for path in found:  # the first that loads
            try:
                lib = _open(path)
            except (OSError, AttributeError) as e:
                refused.append(f"{path} does not load: {e}")
                continue
            build = "with AVX2 and FMA" if lib.tk_has_avx2() else "for any x86-64 (no AVX2 and FMA here)"
            how = f"compiled ({path}), {build}"
            break
        if lib is None and refused:
            how = f"the Python integration ({'; '.join(refused)})"
    _state["lib"], _state["how"] = lib, how
    return lib


def threads() -> int:
    """The threads the kernel integrates a batch's members on: ``TAKEOVER_KERNEL_THREADS`` (1 to
    :data:`MAX_THREADS`), else the processors this process may run on, at most
    :data:`DEFAULT_THREADS` (a process of a study that runs one per processor: set it to 1)."""
    value = os.environ.get("TAKEOVER_KERNEL_THREADS", "").strip()
    if not value:
        try:
            cpus = len(os.sched_getaffinity(0))  # at least 1
        except (AttributeError, OSError):  # not Linux
            cpus = os.cpu_count() or 1
        return min(cpus, DEFAULT_THREADS)
    if not value.isdigit() or not 1 <= int(value) <= MAX_THREADS:
        raise ParameterError("TAKEOVER_KERNEL_THREADS", value, f"must be a whole number from 1 to {MAX_THREADS}",
                             kind="setting")
    return int(value)


def avx2_wanted() -> bool:
    """Whether the kernel may take its AVX2/FMA build (not with ``TAKEOVER_KERNEL_AVX2=0``)."""
    value = os.environ.get("TAKEOVER_KERNEL_AVX2", "").strip()
    if value not in ("", "0", "1"):
        raise ParameterError("TAKEOVER_KERNEL_AVX2", value, "must be 0 or 1", kind="setting")
    return value != "0"


def status() -> str:
    """How the scheduled horizon is integrated in this process: compiled (and from where), or
    the Python integration and why."""
    _load()
    return _state["how"]


def available() -> bool:
    """Whether the compiled integration is loaded."""
    return _load() is not None


@contextlib.contextmanager
def python_only():
    """Within it, this process integrates in Python (as without the library): e.g. to compare
    the two, or to time the Python integration."""
    lib, how = _load(), _state["how"]
    _state["lib"], _state["how"] = None, "the Python integration (kernel.python_only)"
    try:
        yield
    finally:
        _state["lib"], _state["how"] = lib, how


class ScheduleTable:
    """``alpha`` as the kernel reads it: pieces ``[knots[p], knots[p + 1]]`` with Chebyshev
    coefficients ``coeffs[offsets[p]:offsets[p + 1]]`` (first kind, on the piece mapped to
    [-1, 1]). ValueError unless the knots are finite and increasing and every piece has
    coefficients of its own (the kernel checks the same again)."""

    def __init__(self, knots: np.ndarray, offsets: np.ndarray, coeffs: np.ndarray):
        self.knots = np.ascontiguousarray(knots, dtype=float)
        self.offsets = np.ascontiguousarray(offsets, dtype=np.dtype(c_long))
        self.coeffs = np.ascontiguousarray(coeffs, dtype=float)
        k, o = self.knots, self.offsets
        if not (k.ndim == 1 and len(k) >= 2 and o.shape == k.shape and np.all(np.isfinite(k))
                and np.all(np.diff(k) > 0) and o[0] == 0 and np.all(np.diff(o) > 0)
                and o[-1] == len(self.coeffs) and np.all(np.isfinite(self.coeffs))):
            raise ValueError("a schedule table needs increasing finite knots and coefficients for each piece")

    @property
    def pieces(self) -> int:
        return len(self.knots) - 1

    def __call__(self, s) -> np.ndarray:
        """The table at times ``s`` (as the kernel evaluates it, before clamping to [0, 1])."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        p = np.clip(np.searchsorted(self.knots, s, side="right") - 1, 0, len(self.knots) - 2)
        out = np.empty(s.shape)
        for k in np.unique(p):
            a, b = self.knots[k], self.knots[k + 1]
            x = np.clip((2.0 * s[p == k] - a - b) / (b - a), -1.0, 1.0)
            out[p == k] = np.polynomial.chebyshev.chebval(x, self.coeffs[self.offsets[k]:self.offsets[k + 1]])
        return out


def schedule_table(alpha: Callable[[np.ndarray], np.ndarray], lo: float, hi: float,
                   breakpoints: Sequence[float] = ()) -> Optional[ScheduleTable]:
    """A piecewise Chebyshev interpolant of ``alpha`` on ``[lo, hi]``, pieces never across a
    breakpoint, each within half :data:`TABLE_TOL` of ``alpha`` at the points between its nodes
    and at its ends; None where that takes more than :data:`TABLE_PIECES` pieces or pieces narrower
    than :data:`TABLE_MIN_WIDTH` of their stretch (or ``alpha`` is not finite)."""
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        return None
    knots = [lo, *sorted(b for b in set(breakpoints) if lo < b < hi), hi]
    m = TABLE_NODES
    u = chebyshev.points(m)
    # the check points: halfway (in angle) between neighbouring nodes, and both ends
    check = np.concatenate(([1.0], np.cos(np.pi * np.arange(1, m) / m), [-1.0]))
    T_check = np.cos(np.outer(np.arccos(check), np.arange(m)))
    pieces = []
    for a0, b0 in zip(knots[:-1], knots[1:]):
        todo = [(a0, b0)]
        while todo:
            a, b = todo.pop()
            mid, half = 0.5 * (a + b), 0.5 * (b - a)
            # strictly inside the piece: a breakpoint's value on this side, not the next one's
            inner = lambda x: np.clip(mid + half * x, np.nextafter(a, b), np.nextafter(b, a))
            values = np.asarray(alpha(inner(u)), dtype=float)
            exact = np.asarray(alpha(inner(check)), dtype=float)
            if not (np.all(np.isfinite(values)) and np.all(np.isfinite(exact))):
                return None
            least, most = min(values.min(), exact.min()), max(values.max(), exact.max())
            if least == most:  # constant: exactly (a player alone stays alone)
                pieces.append((a, b, np.array([least])))
                continue
            c = chebyshev.coefficients(values)
            # the fewest leading coefficients within half the tolerance at the check points (the
            # other half for the times between them): those of rounding size are left out (each
            # costs the kernel a term at every evaluation), and what is checked is what it evaluates
            errors = np.abs(np.cumsum(T_check * c, axis=1) - exact[:, None]).max(axis=0)  # per length
            within = np.flatnonzero(errors <= 0.5 * TABLE_TOL)
            if len(within):
                pieces.append((a, b, c[: within[0] + 1]))
            elif half <= 0.5 * TABLE_MIN_WIDTH * (b0 - a0) or len(pieces) + len(todo) >= TABLE_PIECES:
                return None
            else:
                todo += [(mid, b), (a, mid)]  # left first
    # (the pieces come out left to right: each stretch's left half first)
    knots_out = np.array([p[0] for p in pieces] + [pieces[-1][1]])
    offsets = np.concatenate(([0], np.cumsum([len(p[2]) for p in pieces])))
    return ScheduleTable(knots_out, offsets, np.concatenate([p[2] for p in pieces]))


def scheduled(A: np.ndarray, F: np.ndarray, Q: np.ndarray, segments: np.ndarray, h_max: np.ndarray,
              atol: np.ndarray, rtol: float, row_floor: float, table: ScheduleTable, P: np.ndarray,
              max_steps: Optional[int] = None, avx2: Optional[bool] = None) -> tuple[np.ndarray, np.ndarray]:
    """The members' solutions ``(2, M, n, n)`` from their terminal values ``P`` (same shape), and
    each member's number of right-hand-side evaluations (M,). ``A`` (n, n); ``F``, ``Q``:
    both players' (2, n, n); ``segments``: (4, m, M) each segment's end, length and the range of
    times strictly inside it; ``h_max`` (m, M) the largest step in warped time; ``atol`` (2, M).
    ``avx2``: the build for AVX2 and FMA where the processor has them (None: unless
    ``TAKEOVER_KERNEL_AVX2=0``), else the one for any x86-64; their sums round differently (the
    same numbers to the last few bits). Raises :class:`fmus.common.dop853.IntegrationError` as the
    Python integration does."""
    from .dop853 import MAX_STEPS, IntegrationError

    max_steps = MAX_STEPS if max_steps is None else max_steps
    lib = _load()
    if lib is None:
        raise RuntimeError(f"the compiled Riccati kernel is not loaded: {status()}")
    n = A.shape[0]
    M = P.shape[1]
    m = segments.shape[1]
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (A, F, Q, segments, h_max, atol)]
    shapes = [(n, n), (2, n, n), (2, n, n), (4, m, M), (m, M), (2, M)]
    if [x.shape for x in arrays] != shapes or P.shape != (2, M, n, n):
        raise ValueError("the kernel's arrays do not have the shapes of one problem")
    if n > MAX_N:
        raise ValueError(f"the kernel integrates states of up to {MAX_N}, not {n}")
    out = np.array(P, dtype=float, order="C")
    evals = np.zeros(M, dtype=np.dtype(c_long))
    pd = lambda x: x.ctypes.data_as(POINTER(c_double))
    code = lib.tk_scheduled(n, M, m, *(pd(x) for x in arrays), float(rtol), float(row_floor), int(max_steps),
                            table.pieces, len(table.coeffs), pd(table.knots),
                            table.offsets.ctypes.data_as(POINTER(c_long)), pd(table.coeffs), pd(out), evals.ctypes.data_as(POINTER(c_long)),
                            threads(), int(avx2_wanted() if avx2 is None else avx2))
    COUNTS["evals"] += int(evals.sum())
    if code:
        raise IntegrationError(FAILURES.get(code, f"failed (code {code})").format(max_steps=max_steps))
    return out, evals.astype(int)
