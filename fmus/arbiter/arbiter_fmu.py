"""Arbiter FMU: the driver's authority ``alpha``; a thin facade over :mod:`fmus.common.transition`.

``alpha`` has direct feedthrough from the inputs (the adaptive strategy), so it is computed
lazily when it is read, from the current inputs and the FMU's current time (the start time
after initialization, then the end of the last doStep). A master that sets ``y, psi, y_ref,
psi_ref`` at ``t_k`` and reads ``alpha`` before stepping gets ``alpha(t_k)``.

The hysteretic and readiness strategies have a memory (:class:`fmus.common.transition.
Transition`), committed by ``doStep``; readiness also takes the driver's torques ``T_D`` and
``T_D_nash`` at the start of each step (inputs without direct feedthrough to ``alpha``).
"""
from __future__ import annotations

import math

from fmus.common.clock import TickClock
from fmus.common.errors import ParameterError
from fmus.common.fmi import Slave, SlotRange, check_range
from fmus.common.transition import (LIMITS, READINESS, STATEFUL, STRATEGIES, STRATEGY_MAPPING, Transition,
                                    TransitionParams, strategy_index)

_finite = check_range()
INPUTS = ("y", "psi", "y_ref", "psi_ref")  #: alpha depends on these directly
TORQUES = ("T_D", "T_D_nash")  #: readiness: taken when a step is taken


def _check_strategy(name, value):
    strategy_index(value)  # raises ParameterError("strategy", value, "... 0 step, 1 linear, ...")


class Arbiter(Slave):
    """Transition of control authority from the ADAS to the driver (docs/model.md section 5)."""

    description = ("Driver's control authority alpha(t) in [0, 1] during the takeover window "
                   "[t_S, t_E]: step, linear, cooperative, sigmoid, exponential, adaptive (the paper's), "
                   "hysteretic or readiness.")

    _inputs_at = SlotRange(INPUTS)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = TransitionParams(strategy=STRATEGIES.index("adaptive"))
        self.parameter("strategy", d.index, None, f"transition strategy: {STRATEGY_MAPPING}",
                       check=_check_strategy, kind="Integer", min=0, max=len(STRATEGIES) - 1)
        self.parameter("t_S", d.t_S, "s", "start of the takeover window (alpha = 0 before)", check=_finite)
        self.parameter("t_E", d.t_E, "s", "end of the takeover window (alpha = 1 from t_E on); > t_S",
                       check=_finite)
        self.parameter("k", d.k, "1", "sigmoid steepness: 1/(1+exp(-k (tau - 1/2))); > 0 for the sigmoid",
                       check=_finite)
        # "lambda" is a Python keyword: the attribute is set and read with setattr/getattr
        self.parameter("lambda", d.lam, "1", "exponential rate: 1 - exp(-lambda tau); > 1 for the exponential",
                       check=_finite)
        self.parameter("k1", d.k1, "1/m", "adaptive: weight of the lateral error e_y = y - y_ref",
                       check=_finite)
        self.parameter("k2", d.k2, "1/rad", "adaptive: weight of the heading error e_psi = psi - psi_ref",
                       check=_finite)
        descriptions = {
            "rate": "hysteretic, readiness: bound on |d alpha/dt|; >= 1/(t_E - t_S) for them",
            "band": "hysteretic: half-width of the play operator on the adaptive value (hysteresis)",
            "alpha_0": "readiness: the authority of a driver not (yet) engaged",
            "T_g": "readiness: time constant of the engagement filter on T_D T_D_nash and T_D_nash^2",
            "T_eps": "readiness: torque scale below which the engagement is not measured "
                     "(g = S_DN / (S_NN + T_eps^2))"}
        for name, lo, hi, lo_open, unit in LIMITS:
            self.parameter(name, getattr(d, name), {"": "1", "N m": "N.m"}.get(unit, unit), descriptions[name],
                           check=check_range(lo, hi, lo_open=lo_open, unit=unit), min=lo, max=hi)
        self.input("y", 0.0, "m", "lateral position of the vehicle")
        self.input("psi", 0.0, "rad", "yaw angle of the vehicle")
        self.input("y_ref", 0.0, "m", "reference lateral position")
        self.input("psi_ref", 0.0, "rad", "reference yaw angle")
        self.input("T_D", 0.0, "N.m", "readiness: the driver's measured torque (used when a step is taken)")
        self.input("T_D_nash", 0.0, "N.m", "readiness: the torque an engaged driver would apply "
                   "(the DriverPlayer's T_D_nash; used when a step is taken)")
        self.output("alpha", "1", "driver's control authority (0: ADAS in full control, 1: driver)",
                    depends_on=INPUTS, getter=self._alpha)
        self.output("e_y", "m", "lateral error y - y_ref", depends_on=("y", "y_ref"),
                    getter=lambda: self._errors()[0])
        self.output("e_psi", "rad", "heading error psi - psi_ref", depends_on=("psi", "psi_ref"),
                    getter=lambda: self._errors()[1])
        self.clock = TickClock(0.0)

    # ------------------------------------------------------------------ FMI side
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.clock.reset(start_time)

    def make_core(self) -> Transition:
        return Transition(TransitionParams(strategy=self.strategy, t_S=float(self.t_S), t_E=float(self.t_E),
                                           k=float(self.k), lam=float(getattr(self, "lambda")),
                                           k1=float(self.k1), k2=float(self.k2),
                                           **{name: float(getattr(self, name)) for name, *_ in LIMITS}))

    def _inputs_invalid(self, names=INPUTS):
        for name in names:
            value = getattr(self, name)
            if not math.isfinite(value):
                return ParameterError(name, value, "input must be finite", kind="input")
        return None

    def _errors(self) -> tuple:
        """``(e_y, e_psi, finite)``: the tracking errors from the inputs, and whether the four
        inputs alpha depends on are finite."""
        lo, hi = self._inputs_at
        y, psi, y_ref, psi_ref = self._fmi_values[lo:hi].tolist()
        # a non-finite input makes the sum non-finite (an overflowing sum is checked one by one)
        finite = math.isfinite(y + psi + y_ref + psi_ref) or self._inputs_invalid() is None
        return y - y_ref, psi - psi_ref, finite

    def step(self, t: float, h: float) -> None:
        core = self.core
        e_y, e_psi, finite = self._errors()
        if not finite:
            raise self._inputs_invalid()
        if core.index == READINESS:
            error = self._inputs_invalid(TORQUES)
            if error is not None:
                raise error
        if core.index in STATEFUL:
            now = self.clock.time
            core.advance(now if abs(t - now) <= 1e-9 * max(1.0, abs(now)) else t, h, e_y, e_psi,
                         self.T_D, self.T_D_nash)
        self.clock.advance(t, h)

    def _alpha(self, errors=None) -> float:
        params = self.core
        if params is None:
            # in initialization mode (an initial unknown): from the parameters as set so
            # far; 0 if they are invalid (exitInitializationMode reports why)
            if self.failed is not None:
                return 0.0
            try:
                params = self.make_core()
            except ParameterError:
                return 0.0
        e_y, e_psi, finite = self._errors() if errors is None else errors
        if not finite:
            self._error(f"alpha at t = {self.clock.time:.6g} s is undefined: {self._inputs_invalid()}")
            return math.nan
        return params.alpha(self.clock.time, e_y, e_psi)

    def computed_outputs(self) -> tuple:
        """``(alpha, e_y, e_psi)``, the inputs read once."""
        errors = self._errors()
        return self._alpha(errors), errors[0], errors[1]

    @property
    def time(self) -> float:
        """The FMU's current time [s]."""
        return self.clock.time

