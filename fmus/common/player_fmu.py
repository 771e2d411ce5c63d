"""The FMI facade shared by the AdasPlayer and DriverPlayer FMUs (over :class:`PlayerCore`).

Both FMUs have the same variables but their output (``T_A`` / ``T_D``); a subclass names
its role (the DriverPlayer adds its human factors: :mod:`fmus.driver_player.human`). The
outputs have direct feedthrough from all ten inputs: they are computed lazily when read,
from the current inputs and the FMU's current time (the start time after initialization,
then the end of the last doStep), and cached until an input is set (the input generation of
:class:`Slave` changes) or the time advances. A master that sets the inputs at ``t_k`` and
reads the torque before stepping gets ``u(t_k)``.

A non-finite input (or an ``alpha`` outside [0, 1]) makes ``doStep`` fail with a message
naming the input and its value; reading the torque then logs the same error and returns
NaN (not the last valid torque: a stale value would hide the failure, a NaN propagates to
the vehicle, whose own doStep then refuses it).
"""
from __future__ import annotations

import math

import numpy as np
from pythonfmu.enums import Fmi2Status

from .clock import TickClock
from .errors import ParameterError
from .fmi import Slave, SlotRange, check_range
from .errors import GameSolverError
from .player import (PlayerCore, PlayerParams, Q_A_DEFAULT, Q_D_DEFAULT, SOLVER_MAPPING, SOLVERS)
from .vehicle_data import STATE_DESCRIPTIONS, STATE_NAMES, STATE_UNITS, VehicleParams, field_bound

REFERENCES = (("y_ref", "m", "reference lateral position"),
              ("psi_ref", "rad", "reference yaw angle (kinematic heading)"),
              ("psi_dot_ref", "rad/s", "reference yaw rate"))
INPUTS = STATE_NAMES + tuple(r[0] for r in REFERENCES) + ("alpha",)
#: the unit of a state weight: 1 / (unit of the state)^2, so that x' Q x and R u^2 are numbers
WEIGHT_UNITS = ("1/rad2", "s2/rad2", "1/rad2", "1/m2", "1/rad2", "s2/rad2")

_finite = check_range()
_weight = check_range(0.0)
_positive = check_range(0.0, lo_open=True)
_horizon = check_range(0.0, 600.0, lo_open=True, unit="s")


def _check_vehicle_datum(name, value):
    VehicleParams.FIELDS[name][2](name, value, VehicleParams.FIELDS[name][0])


def _check_solver(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < len(SOLVERS):
        raise ParameterError(name, value, f"must be one of {SOLVER_MAPPING}")


def _check_strategy(name, value):
    from .transition import strategy_index
    strategy_index(value)


class PlayerSlave(Slave):
    """Facade of one game player; subclasses set :attr:`ROLE` ("A"/"D") and :attr:`OUTPUT`."""

    ROLE = "A"
    OUTPUT = "T_A"
    STATE_KINDS = {"_loop_h": (type(None), float, int), "_span_start": (type(None), float, int),
                   "_span_stop": (type(None), float, int), "_cached": (type(None), tuple),
                   "_cached_at": (float, int)}
    _inputs_at = SlotRange(INPUTS)
    WHO = "ADAS"
    T_S_DESCRIPTION = "solver = 2 only: start of the takeover window"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        vehicle = VehicleParams()
        for name, (unit, desc, _) in VehicleParams.FIELDS.items():
            lo, lo_open, words = field_bound(name)
            self.parameter(name, float(getattr(vehicle, name)), unit, f"{desc}; {words}",
                           check=_check_vehicle_datum, min=lo, min_open=lo_open)
        for player, who, Q in (("A", "ADAS", Q_A_DEFAULT), ("D", "driver", Q_D_DEFAULT)):
            for state, q, desc, unit in zip(STATE_NAMES, Q, STATE_DESCRIPTIONS, WEIGHT_UNITS):
                self.parameter(f"Q_{player}_{state}", float(q), unit,
                               f"{who}'s maximal state weight on the {desc} ({state}); "
                               f"Q_{player} = {'(1 - alpha)' if player == 'A' else 'alpha'} Q_{player}_max; >= 0",
                               check=_weight, min=0.0)
            self.parameter(f"R_{player}", 1.0, "1/(N.m)2", f"{who}'s torque weight R_{player}; > 0",
                           check=_positive)
            for state, desc, unit in zip(STATE_NAMES, STATE_DESCRIPTIONS, WEIGHT_UNITS):
                self.parameter(f"S_{player}_{state}", 0.0, unit,
                               f"{who}'s maximal terminal weight on the {desc} ({state}) at the end of the "
                               f"horizon; scaled by the authority like Q_{player}; >= 0", check=_weight, min=0.0)
        self.parameter("T_horizon", 1.5, "s", "preview horizon of the game; > 0, <= 600 s", check=_horizon)
        self.parameter("solver", 0, None, f"game solution: {SOLVER_MAPPING}", check=_check_solver,
                       kind="Integer", min=0, max=len(SOLVERS) - 1)
        # the transition, for solver = 2 only (the same names as the Arbiter's parameters)
        from .transition import STRATEGIES, STRATEGY_MAPPING, TransitionParams
        d = TransitionParams(strategy=1)
        self.parameter("strategy", d.index, None, f"solver = 2 only: the transition scheduled over the "
                       f"horizon: {STRATEGY_MAPPING} (adaptive, hysteretic and readiness are not "
                       f"schedulable)",
                       check=_check_strategy, kind="Integer", min=0, max=len(STRATEGIES) - 1)
        self.parameter("t_S", d.t_S, "s", self.T_S_DESCRIPTION, check=_finite)
        self.parameter("t_E", d.t_E, "s", "solver = 2 only: end of the takeover window; > t_S", check=_finite)
        self.parameter("k", d.k, "1", "solver = 2 only: sigmoid steepness", check=_finite)
        self.parameter("lambda", d.lam, "1", "solver = 2 only: exponential rate; > 1", check=_finite)
        for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS):
            self.input(name, 0.0, unit, desc)
        for name, unit, desc in REFERENCES:
            self.input(name, 0.0, unit, desc)
        self.input("alpha", 0.0, "1", "driver's control authority in [0, 1] (not used with solver = 2)")
        self.output(self.OUTPUT, "N.m", f"{self.WHO}'s torque on the steering wheel, "
                    f"-K_{self.ROLE} (x - x_ref)", depends_on=INPUTS, getter=lambda: self._outputs()[0])
        self.clock = TickClock(0.0)
        self._span_start = self._span_stop = None  # the experiment's start and stop, once set up
        self._cached = None  # the outputs for the current inputs and time, once computed
        self._cached_at = -1.0  # ... at this input generation
        self._loop_h = None  # the longest step the sampled loop was checked for

    # ------------------------------------------------------------------ FMI side
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.clock.reset(start_time)
        # the run's times: a scheduled map is built for them alone (PlayerCore's span); two plain
        # values, so that a state's own are set before its core is rebuilt (_state_from_decoded)
        self._span_start = float(start_time)
        self._span_stop = None if stop_time is None else float(stop_time)
        self._cached = None

    def _vector(self, prefix: str) -> tuple:
        return tuple(float(getattr(self, f"{prefix}_{s}")) for s in STATE_NAMES)

    def make_core(self) -> PlayerCore:
        params = PlayerParams(
            vehicle=VehicleParams(**{name: float(getattr(self, name)) for name in VehicleParams.FIELDS}),
            Q_A_max=self._vector("Q_A"), R_A=float(self.R_A), Q_D_max=self._vector("Q_D"),
            R_D=float(self.R_D), S_A_max=self._vector("S_A"), S_D_max=self._vector("S_D"),
            T_horizon=float(self.T_horizon), solver=int(self.solver))
        transition = None
        if params.solver == 2:
            from .transition import TransitionParams
            transition = TransitionParams(strategy=int(self.strategy), t_S=float(self.t_S),
                                          t_E=float(self.t_E), k=float(self.k),
                                          lam=float(getattr(self, "lambda")))
        try:
            core = PlayerCore(self.ROLE, params, transition=transition, span=self._run_span())
        except GameSolverError as e:
            raise ParameterError("solver", int(self.solver), str(e)) from e
        self._cached = None
        self._loop_h = None  # a new game: its sampled loop is checked at its first step
        return core

    def _run_span(self):
        """``(start, stop)`` of the experiment for the scheduled map, or None (every time) where
        they are not set up or not a span (from a host or a state's bytes: never trusted)."""
        start, stop = self._span_start, self._span_stop
        if type(start) is not float or not math.isfinite(start):
            return None
        if stop is not None and (type(stop) is not float or not math.isfinite(stop) or stop < start):
            return None
        return (start, stop)

    def _fresh(self) -> bool:
        """Whether the cached torque is the one of the current inputs and time."""
        return self._cached is not None and self._cached_at == self._fmi_view[-1]

    def _inputs(self):
        """``(e, alpha)``: the tracking error ``e = x - x_ref`` (shape (6,)) and the driver's
        authority, from the inputs; ParameterError naming a bad input."""
        lo, hi = self._inputs_at
        v = self._fmi_values[lo:hi].tolist()
        if not math.isfinite(sum(v)):  # some input is not finite (or the sum overflowed)
            for name, value in zip(INPUTS, v):
                if not math.isfinite(value):
                    raise ParameterError(name, value, "input must be finite", kind="input")
        alpha = v[9]
        if self.core.schedule_map is None and not (-1e-12 <= alpha <= 1.0 + 1e-12):
            raise ParameterError("alpha", alpha, "the driver's authority must be in [0, 1]", kind="input")
        # x - x_ref, x_ref = (0, psi_dot_ref, psi_ref, y_ref, 0, 0): the same subtractions as
        # numpy's, element by element, so the same bits (x_i - 0.0 is x_i)
        e = np.array((v[0], v[1] - v[8], v[2] - v[7], v[3] - v[6], v[4], v[5]))
        return e, alpha

    def step(self, t: float, h: float) -> None:
        # cached outputs (see _fresh) were computed from these inputs, which checked them
        if self._cached is None or self._cached_at != self._fmi_view[-1]:
            self._inputs()  # a bad input fails the step, naming it
        if self._loop_h is None or h > 1.1 * self._loop_h:  # the first step, or one 10 % longer than
            self._loop_h = h  # any checked (a shorter step samples the loop no worse, and a host that
            self._check_sampled_loop(h)  # varies its steps is not checked at each of them)
        self.clock.advance(t, h)
        self._cached = None

    def _check_sampled_loop(self, h: float) -> None:
        """A warning (at the first step and at a step 10 % longer than any checked) where the
        steering loop of this game, sampled every ``h`` as the co-simulation runs it, is unstable
        although the game's continuous loop is not (:mod:`fmus.common.sampled`): the run still
        steps, but is not the game's."""
        try:
            loop = self.core.sampled_loop(h)
        except Exception as e:  # the check must not stop a run it only comments on
            self.log(f"{self.instance_name}: the steering loop sampled every {h * 1e3:.4g} ms could not be "
                     f"checked ({type(e).__name__}: {e})", Fmi2Status.warning)
            return
        if not loop.stable:
            self.log(f"{self.instance_name}: sampled every {h * 1e3:.4g} ms, the steering loop "
                     f"with this game's gains is unstable (spectral radius {loop.radius:.4g} at {loop.where}; "
                     f"its fastest mode {loop.rate:.4g} 1/s), so the run is not the continuous game's: a step "
                     f"of {loop.h_stable * 1e3:.3g} ms or less samples it stably, or larger torque weights "
                     f"(R_A = {float(self.R_A):g}, R_D = {float(self.R_D):g}) slow it", Fmi2Status.warning)

    def compute(self, e, alpha) -> tuple:
        """The outputs at the current time from the tracking error ``e`` and ``alpha``, in the
        order declared (here: the torque alone)."""
        return (self.core.torque_of_error(self.clock.time, e, alpha),)

    def _outputs(self) -> tuple:
        if self._cached is not None and self._cached_at == self._fmi_view[-1]:
            return self._cached
        if self.core is None:  # before or after a failed initialization
            return (0.0, 0.0)
        try:
            e, alpha = self._inputs()
        except ParameterError as err:
            self._error(f"{self.OUTPUT} at t = {self.clock.time:.6g} s is undefined: {err}")
            return (math.nan, math.nan)
        self._cached = self.compute(e, alpha)
        self._cached_at = self._fmi_view[-1]
        return self._cached

    computed_outputs = _outputs

    @property
    def time(self) -> float:
        """The FMU's current time [s]."""
        return self.clock.time
