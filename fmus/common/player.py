"""The game player core shared by the AdasPlayer and DriverPlayer FMUs (no FMI here).

A player knows the vehicle and both players' cost functionals (docs/model.md section 4,
cooperative information) and plays its feedback Nash strategy

    u_i = -K_i(alpha) (x - x_ref),   K_i = R_i^-1 B_i' P_i,

with ``P_i`` from :mod:`fmus.common.game`. Usage::

    core = PlayerCore("D", PlayerParams())            # the driver, default weights
    T_D = core.torque(t, x, x_ref, alpha)             # N m
    K_A, K_D = core.gains(t, alpha)                   # both gains, shape (6,)

State order ``x = [beta, psi_dot, psi, y, delta, delta_dot]``; ``x_ref = [0, psi_dot_ref,
psi_ref, y_ref, 0, 0]`` (docs/model.md section 6).

Solver modes (:attr:`PlayerParams.solver`, the FMU's Integer parameter ``solver``):

0. **receding finite horizon, frozen weights** (default; the paper's Algorithm 1): at every
   call the game over ``[t, t + T_horizon]`` with the current ``alpha`` held is solved and the
   gain at the start of the horizon applied.
1. **infinite horizon**: the stabilising solution of the coupled algebraic Riccati equations
   for the current ``alpha``.
2. **scheduled horizon**: the weights over ``[t, t + T_horizon]`` follow a known schedule
   ``alpha(s)`` (a time-scheduled transition), so the gains anticipate the transition. The
   ``alpha`` argument is then not used: the schedule's own value at ``t`` is.

The solves are not repeated per call: at construction the gains are tabulated as functions
of ``alpha`` (modes 0, 1) or of ``t`` (mode 2) by :class:`fmus.common.game.GainMap` /
:class:`~fmus.common.game.ScheduleGainMap`, interpolants whose error against the exact
solve is measured at construction and refined below ``tol`` (1e-8 relative). A call costs a
few microseconds and is exact to that tolerance; it is *not* a coarse table.
"""
from __future__ import annotations

import collections
import math
import sys
from typing import Callable, Optional, Sequence

import attrs
import numpy as np

from .errors import ParameterError
from .errors import GameSolverError
from .gainmap import MAP_TOL, GainMap, ScheduleGainMap, cache_get, cache_put, source_digest
from .game import Game
from .sampled import SampledLoop, check_loop
from .vehicle_data import N_STATES, STATE_NAMES, VehicleParams

ROLES = ("A", "D")
#: solver modes: index -> name (FMU Integer parameter ``solver``)
SOLVERS = ("receding", "infinite", "scheduled")
SOLVER_MAPPING = "0 receding finite horizon (frozen weights), 1 infinite horizon, 2 scheduled horizon"

#: the ADAS's maximal weights (docs/model.md section 4): lateral position only
Q_A_DEFAULT = (0.0, 0.0, 0.0, 5.0, 0.0, 0.0)
#: the default driver's maximal weights: heading 20 1/rad^2 and lateral position 4 1/m^2
#: (a plausible driver who cares for heading more than the ADAS does; see the README)
Q_D_DEFAULT = (0.0, 0.0, 20.0, 4.0, 0.0, 0.0)
ZERO6 = (0.0,) * N_STATES


def _weight_vector(name: str, value) -> tuple:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2:  # a full matrix: symmetric positive semi-definite
        if arr.shape != (N_STATES, N_STATES) or not np.all(np.isfinite(arr)):
            raise ParameterError(name, value, f"must be finite with shape ({N_STATES}, {N_STATES})")
        if not np.allclose(arr, arr.T) or np.linalg.eigvalsh(0.5 * (arr + arr.T)).min() < -1e-12 * max(1, np.abs(arr).max()):
            raise ParameterError(name, value, "must be symmetric positive semi-definite")
        return tuple(map(tuple, arr))
    if arr.shape != (N_STATES,):
        raise ParameterError(name, value, f"must have {N_STATES} diagonal entries (state order {STATE_NAMES})")
    for state, q in zip(STATE_NAMES, arr):
        if not (math.isfinite(q) and q >= 0.0):
            raise ParameterError(f"{name}[{state}]", float(q), "weight must be a finite number >= 0")
    return tuple(float(q) for q in arr)


@attrs.frozen(kw_only=True)
class PlayerParams:
    """Everything a player knows: the vehicle, both cost functionals, horizon, solver mode.

    Weights are the *maximal* ones: ``Q_A = (1 - alpha) Q_A_max``, ``Q_D = alpha Q_D_max``
    (docs/model.md section 2); the terminal weights ``S_*_max`` follow the same authority factor.
    Each weight is a diagonal (6 entries, state order) or a full 6x6 PSD matrix.
    """

    vehicle: VehicleParams = attrs.field(factory=VehicleParams)
    Q_A_max: tuple = Q_A_DEFAULT
    R_A: float = 1.0
    Q_D_max: tuple = Q_D_DEFAULT
    R_D: float = 1.0
    S_A_max: tuple = ZERO6
    S_D_max: tuple = ZERO6
    T_horizon: float = 1.5  #: preview horizon [s]
    solver: int = 0  #: 0 receding (frozen weights), 1 infinite, 2 scheduled

    def validate(self) -> "PlayerParams":
        """Raise :class:`ParameterError` naming the first invalid parameter; return self."""
        self.vehicle.validate()
        for name in ("Q_A_max", "Q_D_max", "S_A_max", "S_D_max"):
            _weight_vector(name, getattr(self, name))
        for name in ("R_A", "R_D"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(name, value, "must be a finite number > 0")
        if not (math.isfinite(self.T_horizon) and self.T_horizon > 0):
            raise ParameterError("T_horizon", self.T_horizon, "must be a finite number > 0 s")
        if self.solver not in range(len(SOLVERS)):
            raise ParameterError("solver", self.solver, f"must be one of {SOLVER_MAPPING}")
        return self

    def game(self) -> Game:
        A, B = self.vehicle.matrices()
        return Game(A, B, B, np.asarray(self.Q_A_max, float), np.asarray(self.Q_D_max, float),
                    self.R_A, self.R_D, self.T_horizon, np.asarray(self.S_A_max, float),
                    np.asarray(self.S_D_max, float))


def transition_schedule(transition) -> tuple[Callable, tuple[float, ...]]:
    """``(alpha(s), breakpoints)`` of a schedulable transition (:mod:`fmus.common.transition`):
    the times where alpha is not smooth, ``t_S`` and ``t_E``, or ``t_S`` alone for the step
    (1 from ``t_S`` on, so nothing changes at ``t_E``: its gain map ends at ``t_S``)."""
    from .transition import STEP, alpha_array, is_schedulable  # lazy: only mode 2 needs it

    transition.validate()
    if not is_schedulable(transition.strategy):
        raise ParameterError("strategy", transition.strategy,
                             "the adaptive transition depends on the tracking errors, so it is not "
                             "known in advance: it cannot be used with solver = 2 (scheduled horizon)")
    step = transition.index == STEP
    return (lambda s: alpha_array(transition, s)), ((float(transition.t_S),) if step else
                                                     (float(transition.t_S), float(transition.t_E)))


#: the most DOP853 steps a horizon may need before the finite-horizon solvers give up at once
#: (the integrator's own limit is 100 000 steps, reached after about a minute)
MAX_HORIZON_STEPS = 20_000
#: which vehicle parameters make each row of A fast (vehicle_data.vehicle_matrices)
_ROW_PARAMETERS = {0: ("v", "M", "Cf", "Cr"), 1: ("v", "Jz", "Cf", "Cr", "lf", "lr"), 3: ("v",),
                   5: ("Js", "Cs", "Ds")}


def check_integrable(vehicle: VehicleParams, A: np.ndarray, T: float) -> None:
    """Refuse at once vehicle data so stiff that the coupled Riccati equations cannot be
    integrated over the horizon ``T`` by an explicit method: DOP853 is stable for steps up
    to about ``6 / |lambda|``, and the Riccati equations move about twice as fast as the
    system, so it needs at least ``2 ||A|| T / 6`` steps. Names the parameters of the
    fastest row of ``A``, instead of failing after a minute on the solver."""
    norm = float(np.linalg.norm(A, 2))
    steps = 2.0 * norm * T / 6.0
    if math.isfinite(steps) and steps <= MAX_HORIZON_STEPS:
        return
    row = int(np.argmax(np.abs(A).sum(axis=1)))
    names = _ROW_PARAMETERS.get(row, ("v", "Js"))
    values = ", ".join(f"{n} = {getattr(vehicle, n):g}" for n in names)
    raise ParameterError(names[0], getattr(vehicle, names[0]),
                         f"the vehicle is too stiff for the finite-horizon game over T_horizon = {T:g} s "
                         f"(||A|| = {norm:.3g} 1/s, about {steps:.2g} integration steps; {values}): "
                         "check the physical parameters")


class PlayerCore:
    """One player (``role`` "A": ADAS, "D": driver) of the takeover game.

    ``schedule``/``breakpoints`` (or ``transition``, a :class:`fmus.common.transition.
    TransitionParams`) are needed for ``solver = 2`` only: ``schedule(s)`` is alpha at time
    ``s``, smooth between ``breakpoints`` and constant before the first and after the last.
    Raises :class:`ParameterError` for invalid parameters and
    :class:`fmus.common.game.GameSolverError` when the game has no solution of the kind asked
    (e.g. no stabilising infinite-horizon solution).

    ``span``: ``(start, stop)`` [s] of the run (``stop`` None: open), or None: with
    ``solver = 2`` the scheduled map is built for the times the run can ask for only
    (:class:`ScheduleGainMap`); any other time is still right, solved exactly at each call.
    """

    def __init__(self, role: str, params: Optional[PlayerParams] = None, *,
                 schedule: Optional[Callable] = None, breakpoints: Sequence[float] = (),
                 transition=None, tol: float = MAP_TOL, span: Optional[tuple] = None):
        if role not in ROLES:
            raise ParameterError("role", role, "must be 'A' (ADAS) or 'D' (driver)", kind="argument")
        self.role = role
        self.params = (PlayerParams() if params is None else params).validate()
        self.game = self.params.game()
        self.mode = SOLVERS[self.params.solver]
        if self.mode != "infinite":
            check_integrable(self.params.vehicle, self.game.A, self.params.T_horizon)
        self.schedule = None
        self.gain_map: Optional[GainMap] = None
        self.schedule_map: Optional[ScheduleGainMap] = None
        if self.mode == "scheduled":
            schedule_id = None  # a schedule given as a callable has no name: its map is not cached
            if transition is not None:
                schedule, breakpoints = transition_schedule(transition)
                schedule_id = f"{type(transition).__name__}{attrs.astuple(transition)!r}|{_TRANSITION_DIGEST.hex()}"
            if schedule is None:
                raise ParameterError("schedule", None, "solver = 2 (scheduled horizon) needs the "
                                     "transition's schedule alpha(t)", kind="argument")
            self.schedule = schedule
            self.schedule_map = ScheduleGainMap(self.game, schedule, breakpoints, tol=tol, schedule_id=schedule_id,
                                                span=span)
        else:
            if self.mode == "infinite":
                _check_detectable(self.game)
            self.gain_map = GainMap(self.game, "finite" if self.mode == "receding" else "infinite", tol)
            if self.mode == "infinite":
                _check_unresolved_ends(self.game, self.gain_map)
        self._own_gain = (self.gain_map.gain_A if role == "A" else self.gain_map.gain_D) \
            if self.gain_map is not None else None
        self._index = 0 if role == "A" else 1
        self._loops: dict = {}  # sampled_loop's results per step size

    # ------------------------------------------------------------------ the law
    def gains(self, t: float, alpha: float):
        """``(K_A, K_D)`` [N m per state unit] at time ``t`` [s] and driver authority ``alpha``."""
        if self.schedule_map is not None:
            return self.schedule_map(t)
        return self.gain_map(_check_alpha(alpha))

    def gain(self, t: float, alpha: float) -> np.ndarray:
        """This player's own gain ``K_i`` (shape (6,))."""
        if self.schedule_map is not None:
            return self.schedule_map(t)[self._index]
        return self._own_gain(_check_alpha(alpha))

    def torque(self, t: float, x, x_ref, alpha: float) -> float:
        """This player's torque ``u_i = -K_i (x - x_ref)`` [N m].

        ``x``, ``x_ref``: arrays of 6 in state order; ``alpha``: the driver's authority in
        [0, 1] (ignored with the scheduled horizon, which uses its own schedule).
        """
        return self.torque_of_error(t, np.asarray(x, float) - np.asarray(x_ref, float), alpha)

    def sampled_loop(self, h: float) -> SampledLoop:
        """The steering loop of this game (its vehicle, both players' gains) sampled every ``h``
        [s], as a co-simulation runs it (:mod:`fmus.common.sampled`): the least stable over the
        authority (11 alphas in [0, 1]) or, with the scheduled horizon, over the schedule (its
        constant ends and 41 times across the map). Cached per step size."""
        h = float(h)
        the_map = self.schedule_map if self.schedule_map is not None else self.gain_map
        shared = None if the_map.key is None else (the_map.key, _SAMPLED_DIGEST, h)  # the same game elsewhere
        loop = self._loops.get(h) or (None if shared is None else cache_get(_LOOPS, shared))
        if loop is None:
            game = self.game
            B = np.hstack((game.B_A, game.B_D))
            stack = lambda K: np.vstack([np.reshape(k, (-1, game.n)) for k in K])  # noqa: E731
            if self.schedule_map is None:
                points = [(f"alpha = {a:g}", stack(self.gains(0.0, a))) for a in np.linspace(0.0, 1.0, 11)]
            else:
                sm = self.schedule_map
                inside = [] if sm.covered is None else np.linspace(*sm.covered, 41)  # the run's times
                times = [sm.t_lo - 1.0, *inside, sm.t_hi + 1.0]
                points = [(f"t = {t:.4g} s", stack(sm(t))) for t in times]
            loop = check_loop(game.A, B, points, h)
            if shared is not None:
                cache_put(_LOOPS, shared, loop, 256)
        self._loops[h] = loop
        return loop

    def torque_of_error(self, t: float, e: np.ndarray, alpha: float, gain: Optional[np.ndarray] = None) -> float:
        """:meth:`torque` of the tracking error ``e = x - x_ref`` (a float64 array of 6);
        ``gain``, if given, is this player's gain at ``(t, alpha)`` already evaluated."""
        return -float((self.gain(t, alpha) if gain is None else gain) @ e)


#: the sampled loops checked in this process, per (gain map key, step): each run of a driver and
#: both players of a run play the same game (on ``sys``, like the gain maps: shared by the
#: players' private copies of this module)
_LOOPS: "collections.OrderedDict[tuple, SampledLoop]" = sys.__dict__.setdefault(
    "_takeover_sampled_loops", collections.OrderedDict())
#: the check's own code: a loop checked by another version of it is never reused
_SAMPLED_DIGEST = source_digest("sampled")
#: the transitions' code, part of a scheduled map's name: a map of another version's schedule is
#: never reused
_TRANSITION_DIGEST = source_digest("transition")


def _undetected_modes(A: np.ndarray, Q: np.ndarray):
    """The states of the modes of ``A`` that do not decay by themselves (Re >= 0) and that ``Q``
    does not see (PBH test), with their eigenvalues: ``[(eigenvalue, [state names])]``."""
    lam, V = np.linalg.eig(A)
    scale = max(np.abs(Q).max(), 1e-300)
    out = []
    for k in np.flatnonzero(lam.real >= -1e-12 * max(1.0, np.abs(lam).max())):
        v = V[:, k] / np.abs(V[:, k]).max()
        if np.abs(Q @ v).max() <= 1e-9 * scale:
            out.append((lam[k], [STATE_NAMES[i] for i in np.flatnonzero(np.abs(v) > 1e-6)]))
    return out


def _check_unresolved_ends(game: Game, gain_map: GainMap) -> None:
    """At an end of [0, 1] where the player with full authority alone leaves a mode that does
    not decay unweighted, the infinite-horizon game has no stabilising solution, and the map
    gives the limit of the other authorities' solutions, interpolated in its own variable. If
    that limit could not be resolved (the map's end piece is an exact one, whose solve has no
    solution at the end itself), the game is refused here, naming the weights, instead of the
    run failing when alpha reaches that end."""
    for end, exact, player, name, Q in zip((0.0, 1.0), gain_map.exact_at_ends, "AD", ("ADAS", "driver"),
                                           (game.Q_A_max, game.Q_D_max)):
        if not exact:
            continue
        missing = _undetected_modes(game.A, Q)
        if not missing:
            continue
        states = sorted({s for _, ss in missing for s in ss}, key=STATE_NAMES.index)
        eigs = ", ".join(f"{lam.real:.3g}" for lam, _ in missing)
        names = ", ".join(f"Q_{player}_max[{s}]" for s in states)
        raise GameSolverError(
            f"solver = 1 (infinite horizon) has no stabilising solution at alpha = {end:g}: the {name} "
            f"alone leaves the vehicle's modes with eigenvalue {eigs} (states {', '.join(states)}) unweighted "
            f"({names} {'is' if len(states) == 1 else 'are'} 0), and the limit of the solutions next to that "
            f"end could not be resolved; weight {'it' if len(states) == 1 else 'them'} or use a finite horizon")


def _check_detectable(game: Game) -> None:
    """The infinite-horizon game has a stabilising solution for some alpha in (0, 1) only if
    every mode of the vehicle that does not decay by itself (Re >= 0: the heading and lateral
    position integrators, an unstable vehicle) is seen by one player's weights (PBH test on
    ``Q_A_max + Q_D_max``); else :class:`GameSolverError` names the weights that are 0."""
    for lam, states in _undetected_modes(game.A, game.Q_A_max + game.Q_D_max)[:1]:
        names = ", ".join(f"Q_{p}_max[{s}]" for p in "AD" for s in states)
        raise GameSolverError(
            f"solver = 1 (infinite horizon) has no stabilising solution: the vehicle's mode with "
            f"eigenvalue {lam.real:.3g} (states {', '.join(states)}) is weighted by neither "
            f"player ({names} are 0); weight one of them or use a finite horizon")


def _check_alpha(alpha: float) -> float:
    a = float(alpha)
    if not (0.0 <= a <= 1.0):
        if math.isfinite(a) and -1e-12 <= a <= 1.0 + 1e-12:  # rounding of an upstream 1 - x
            return min(max(a, 0.0), 1.0)
        raise ParameterError("alpha", alpha, "the driver's authority must be in [0, 1]", kind="input")
    return a


__all__ = ["PlayerCore", "PlayerParams", "ROLES", "SOLVERS", "SOLVER_MAPPING", "Q_A_DEFAULT",
           "Q_D_DEFAULT", "transition_schedule", "GameSolverError"]
