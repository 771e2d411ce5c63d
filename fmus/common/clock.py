"""The time of an FMU on an integer grid of ticks (used by every facade that needs its time)."""
from __future__ import annotations


class TickClock:
    """The time of an FMU as ``base + n * h`` on integer ticks, so a 10 ms grid never drifts.

    :meth:`advance` takes what ``doStep`` reports. While the master keeps the step size and
    steps from where the FMU is (within a relative 1e-9), the tick count ``n`` grows and the
    time is recomputed as ``base + n * h``, never accumulated (``300 * 0.01 == 3.0`` exactly,
    where a sum of 300 steps of 0.01 is not). A new step size or a jump restarts the count
    at ``current_time``.
    """

    __slots__ = ("base", "h", "n")

    def __init__(self, start: float = 0.0):
        self.reset(start)

    def reset(self, start: float) -> None:
        self.base, self.h, self.n = float(start), 0.0, 0

    @property
    def time(self) -> float:
        return self.base + self.n * self.h if self.n else self.base

    def advance(self, current_time: float, step_size: float) -> float:
        n, h = self.n, self.h
        if n and step_size == h:  # (the common case, written out: every FMU's every step)
            now = self.base + n * h
            scale = abs(now)
            if abs(current_time - now) <= 1e-9 * (scale if scale > 1.0 else 1.0):
                self.n = n = n + 1
                return self.base + n * h
        self.base, self.h, self.n = float(current_time), float(step_size), 1
        return self.base + self.h

    def __getstate__(self):
        return (self.base, self.h, self.n)

    def __setstate__(self, state):
        self.base, self.h, self.n = state
