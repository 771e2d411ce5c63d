"""Transition functions: the driver's authority ``alpha(t)`` during the takeover (docs/model.md section 5).

Shared math: the Arbiter FMU computes ``alpha`` with it, and the game players use it to
schedule the weights over their preview horizon (``is_schedulable``).

``alpha`` is the **driver's** authority in ``[0, 1]`` (docs/model.md section 2): ``alpha = 0`` for
``t < t_S``, ``alpha = 1`` for ``t >= t_E``, for every strategy. Inside the window, with
``tau = (t - t_S) / (t_E - t_S)`` in ``[0, 1)``:

=========== ===== ============================================== ==========================
index       name  alpha(t), t_S <= t < t_E                       value just before t_E
=========== ===== ============================================== ==========================
0           step         1                                        1
1           linear       tau                                      -> 1 (continuous)
2           cooperative  0.5                                      0.5
3           sigmoid      1 / (1 + exp(-k (tau - 1/2)))             1/(1+e^(-k/2)) (0.9933)
4           exponential  1 - exp(-lam tau)                         1 - e^-lam     (0.9502)
5           adaptive     1 - min(0.5 + abs(k1 e_y + k2 e_psi), 1)   in [0, 0.5]
6           hysteretic   the adaptive one, hysteretic and rate-bound    1 (continuous)
7           readiness    follows the driver's measured engagement       1 (continuous)
=========== ===== ============================================== ==========================

The last two (beyond the paper; :class:`Transition`) have a memory, so they are not functions
of ``t`` and the errors alone. Both move ``alpha`` towards a target ``a*`` at most at
``rate`` [1/s] and never below the floor ``f(t) = 1 - rate (t_E - t)``, the latest start
from which ``rate`` still reaches 1 at ``t_E``::

    alpha_k = max(f(t_k), alpha_{k-1} + clip(a*_k - alpha_{k-1}, -rate h, rate h)),  alpha = 0 before t_S

so ``|alpha_k - alpha_{k-1}| <= rate h`` at every step, ``t_S`` and ``t_E`` included, and
``alpha = 1`` from ``t_E`` on (needs ``rate (t_E - t_S) >= 1``).

* hysteretic: ``a*`` is the adaptive value ``A(e)`` through a play operator of half-width
  ``band`` (``a*_k = clip(a*_{k-1}, A(e_k) - band, A(e_k) + band)``, ``a* = 0.5`` at the
  start): an error moving back and forth by less than ``2 band`` in A does not move alpha.
* readiness: ``a* = alpha_0 + (1 - alpha_0) g`` with the driver's engagement
  ``g = clip(S_DN / (S_NN + T_eps^2), 0, 1)``, where ``S_DN`` and ``S_NN`` are ``T_D T_D_nash``
  and ``T_D_nash^2`` through a first-order filter of time constant ``T_g`` (the least-squares
  gain with which the measured torque follows the engaged driver's torque). The filters
  take the torques at ``t_k`` when the step from ``t_k`` is taken, so ``alpha_k`` depends on
  the torques before ``t_k`` only (no algebraic loop: the torques depend on alpha).

The sigmoid is the correction of the paper's misprint (docs/model.md section 10) (which fell with time and mixed
seconds with a ratio). The sigmoid and the exponential do not reach 1 at ``t_E``, and the
cooperative and adaptive ones stay at or below 0.5: alpha **jumps** to 1 at ``t_E`` (docs/model.md
says so for the exponential: "reaches 1 - e^-lambda at t_E"). Likewise every strategy but
the linear one jumps at ``t_S`` (sigmoid from 0 to 1/(1+e^(k/2)) = 0.0067 with k = 10).
``e_y = y - y_ref`` [m], ``e_psi = psi - psi_ref`` [rad] (docs/model.md section 2).

Parameter rules (:meth:`TransitionParams.validate`), decided here:

* ``strategy`` is an index into :data:`STRATEGIES` (0 ... 5) or one of its names;
* ``t_S``, ``t_E`` finite with ``t_E > t_S``;
* ``k``, ``lam``, ``k1``, ``k2`` finite for every strategy (a NaN is an error even where the
  strategy ignores it); in addition ``k > 0`` for the sigmoid (``k <= 0`` is constant or
  falling) and ``lam > 1`` for the exponential (docs/model.md: "lambda > 1"). ``k1`` and ``k2`` may
  have any sign (only ``abs(k1 e_y + k2 e_psi)`` matters, so a sign can weigh a heading
  error against a position error);
* ``rate`` in (0, 1000] 1/s, ``band`` in [0, 0.5], ``alpha_0`` in [0, 1], ``T_g`` in (0, 60] s,
  ``T_eps`` in (0, 100] N m for every strategy; in addition ``rate (t_E - t_S) >= 1`` for the
  hysteretic and readiness strategies (else the bounded rate cannot reach 1 by ``t_E``).
"""
from __future__ import annotations

import math
from typing import Union

import attrs
import numpy as np

from .errors import ParameterError

#: The strategies; the FMI Integer parameter ``strategy`` is an index into this tuple.
STRATEGIES = ("step", "linear", "cooperative", "sigmoid", "exponential", "adaptive", "hysteretic",
              "readiness")
STEP, LINEAR, COOPERATIVE, SIGMOID, EXPONENTIAL, ADAPTIVE, HYSTERETIC, READINESS = range(len(STRATEGIES))
#: the paper's six (its comparison); the others are beyond the paper
PAPER_STRATEGIES = STRATEGIES[:HYSTERETIC]
#: the strategies with a memory (:class:`Transition`)
STATEFUL = (HYSTERETIC, READINESS)

#: The documented mapping, for error messages and docs: "0 step, 1 linear, ...".
STRATEGY_MAPPING = ", ".join(f"{i} {name}" for i, name in enumerate(STRATEGIES))

Strategy = Union[int, str]


def strategy_index(strategy: Strategy) -> int:
    """The index of ``strategy`` (an index or a name); ParameterError if unknown."""
    if isinstance(strategy, str):
        if strategy in STRATEGIES:
            return STRATEGIES.index(strategy)
    elif isinstance(strategy, (int, np.integer)) and not isinstance(strategy, bool):
        if 0 <= int(strategy) < len(STRATEGIES):
            return int(strategy)
    raise ParameterError("strategy", strategy, f"unknown strategy; must be one of {STRATEGY_MAPPING}")


def is_schedulable(strategy: Strategy) -> bool:
    """Whether alpha is a function of time alone (known in advance over a preview horizon).

    False for the adaptive strategy, whose alpha depends on the tracking errors, and for the
    hysteretic and readiness ones (errors, the driver's torques).
    """
    return strategy_index(strategy) not in (ADAPTIVE, HYSTERETIC, READINESS)


def _finite(name: str, value) -> None:
    if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool) \
            or not math.isfinite(value):
        raise ParameterError(name, value, "must be a finite number")


@attrs.frozen
class TransitionParams:
    """Strategy and parameters of a transition (defaults: docs/model.md section 5)."""

    strategy: Strategy = attrs.field()  #: index into STRATEGIES or its name
    t_S: float = 3.0  #: start of the takeover window [s]
    t_E: float = 8.0  #: end of the takeover window [s]
    k: float = 10.0  #: steepness of the sigmoid [1]
    lam: float = 3.0  #: rate of the exponential ("lambda") [1]
    k1: float = 0.5  #: adaptive: weight of the lateral error e_y [1/m]
    k2: float = 2.0  #: adaptive: weight of the heading error e_psi [1/rad]
    rate: float = 0.5  #: hysteretic, readiness: bound on |d alpha/dt| [1/s]
    band: float = 0.05  #: hysteretic: half-width of the play operator [1]
    alpha_0: float = 0.2  #: readiness: authority of a driver not (yet) engaged [1]
    T_g: float = 0.5  #: readiness: time constant of the engagement filter [s]
    T_eps: float = 0.1  #: readiness: torque below which the engagement is not measured [N m]

    @property
    def index(self) -> int:
        return strategy_index(self.strategy)

    @property
    def name(self) -> str:
        return STRATEGIES[self.index]

    def validate(self) -> "TransitionParams":
        """Raise :class:`ParameterError` naming the first invalid parameter; return self."""
        index = strategy_index(self.strategy)
        for name in ("t_S", "t_E", "k", "lam", "k1", "k2"):
            _finite("lambda" if name == "lam" else name, getattr(self, name))
        if not self.t_E > self.t_S:
            raise ParameterError("t_E", self.t_E, f"must be > t_S = {self.t_S!r} s "
                                                  "(the takeover window [t_S, t_E] would be empty)")
        if index == SIGMOID and not self.k > 0.0:
            raise ParameterError("k", self.k, "must be > 0 for the sigmoid strategy (else alpha does not rise)")
        if index == EXPONENTIAL and not self.lam > 1.0:
            raise ParameterError("lambda", self.lam, "must be > 1 for the exponential strategy (docs/model.md section 5)")
        for name, lo, hi, lo_open, unit in LIMITS:
            value = getattr(self, name)
            _finite(name, value)
            if (value <= lo if lo_open else value < lo) or value > hi:
                raise ParameterError(name, value, f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}".rstrip())
        if index in STATEFUL and self.rate * (self.t_E - self.t_S) < 1.0:
            raise ParameterError("rate", self.rate, f"must be >= 1/(t_E - t_S) = {1.0 / (self.t_E - self.t_S):.6g} "
                                 f"1/s for the {STRATEGIES[index]} strategy (else alpha cannot reach 1 by t_E)")
        return self

    def alpha(self, t: float, e_y: float = 0.0, e_psi: float = 0.0) -> float:
        return alpha_of(self, t, e_y, e_psi)


#: (name, lo, hi, lo open, unit) of the parameters of the strategies beyond the paper
LIMITS = (("rate", 0.0, 1000.0, True, "1/s"), ("band", 0.0, 0.5, False, ""), ("alpha_0", 0.0, 1.0, False, ""),
          ("T_g", 0.0, 60.0, True, "s"), ("T_eps", 0.0, 100.0, True, "N m"))


def _logistic(z: float) -> float:
    """1 / (1 + exp(-z)) without overflow for large |z|."""
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    ez = math.exp(z)
    return ez / (1.0 + ez)


def alpha_of(params: TransitionParams, t: float, e_y: float = 0.0, e_psi: float = 0.0) -> float:
    """The driver's authority at time ``t`` [s] given the tracking errors (adaptive only).

    ``params`` is assumed valid (call :meth:`TransitionParams.validate` once beforehand).
    The hysteretic and readiness strategies have a memory: use :class:`Transition`.
    """
    if params.index in STATEFUL:
        raise ParameterError("strategy", params.strategy, "has a memory: use fmus.common.transition.Transition",
                             kind="argument")
    if t < params.t_S:
        return 0.0
    if t >= params.t_E:
        return 1.0
    index = params.index
    tau = (t - params.t_S) / (params.t_E - params.t_S)
    if index == STEP:
        return 1.0
    if index == LINEAR:
        return tau
    if index == COOPERATIVE:
        return 0.5
    if index == SIGMOID:
        return _logistic(params.k * (tau - 0.5))
    if index == EXPONENTIAL:
        return -math.expm1(-params.lam * tau)
    # ADAPTIVE
    return 1.0 - min(0.5 + abs(params.k1 * e_y + params.k2 * e_psi), 1.0)


def alpha_array(params: TransitionParams, t, e_y=0.0, e_psi=0.0) -> np.ndarray:
    """:func:`alpha_of` vectorised: ``t``, ``e_y``, ``e_psi`` broadcast against each other."""
    t = np.asarray(t, float)
    if not (np.ndim(e_y) == 0 and np.ndim(e_psi) == 0):  # scalar errors broadcast in the formulas
        t, e_y, e_psi = np.broadcast_arrays(t, np.asarray(e_y, float), np.asarray(e_psi, float))
    index = params.index
    if index in STATEFUL:
        raise ParameterError("strategy", params.strategy, "has a memory: use fmus.common.transition.Transition",
                             kind="argument")
    tau = (t - params.t_S) / (params.t_E - params.t_S)
    if index == STEP:
        inside = np.ones_like(tau)
    elif index == LINEAR:
        inside = tau
    elif index == COOPERATIVE:
        inside = np.full_like(tau, 0.5)
    elif index == SIGMOID:
        z = params.k * (tau - 0.5)
        with np.errstate(over="ignore"):
            inside = np.where(z >= 0.0, 1.0 / (1.0 + np.exp(-np.abs(z))),
                              np.exp(-np.abs(z)) / (1.0 + np.exp(-np.abs(z))))
    elif index == EXPONENTIAL:
        inside = -np.expm1(-params.lam * tau)
    else:
        inside = 1.0 - np.minimum(0.5 + np.abs(params.k1 * e_y + params.k2 * e_psi), 1.0)
    return np.where(t < params.t_S, 0.0, np.where(t >= params.t_E, 1.0, inside))


def adaptive_value(params: TransitionParams, e_y: float, e_psi: float) -> float:
    """The adaptive strategy's authority inside the window, ``1 - min(0.5 + |k1 e_y + k2 e_psi|, 1)``."""
    return 1.0 - min(0.5 + abs(params.k1 * e_y + params.k2 * e_psi), 1.0)


class Transition:
    """``alpha`` of any strategy, with the memory of the hysteretic and readiness ones.

    Per communication point ``t``: :meth:`alpha` (no side effect) from the memory and the
    current errors; :meth:`advance` commits the point and takes the driver's torques at ``t``
    over the step ``h``. The memory is four floats (:attr:`state`). For the paper's six
    strategies :meth:`alpha` is :func:`alpha_of` and :meth:`advance` does nothing.
    """

    __slots__ = ("params", "index", "last_t", "last_alpha", "held", "S_DN", "S_NN")

    def __init__(self, params: TransitionParams):
        self.params = params.validate()
        self.index = params.index
        self.last_t = -math.inf  # time of the last committed point [s]
        self.last_alpha = 0.0  # its alpha
        self.held = 0.5  # hysteretic: the play operator's output (the adaptive value without error)
        self.S_DN = 0.0  # readiness: filtered T_D T_D_nash [N^2 m^2]
        self.S_NN = 0.0  # readiness: filtered T_D_nash^2 [N^2 m^2]

    def engagement(self) -> float:
        """``g`` in [0, 1]: how far the measured torque follows the engaged driver's."""
        return min(max(self.S_DN / (self.S_NN + self.params.T_eps ** 2), 0.0), 1.0)

    def _held(self, e_y: float, e_psi: float) -> float:
        a = adaptive_value(self.params, e_y, e_psi)
        return min(max(self.held, a - self.params.band), a + self.params.band)

    def alpha(self, t: float, e_y: float = 0.0, e_psi: float = 0.0) -> float:
        p = self.params
        if self.index not in STATEFUL:
            return alpha_of(p, t, e_y, e_psi)
        if t < p.t_S:
            return 0.0
        if t >= p.t_E:
            return 1.0
        target = self._held(e_y, e_psi) if self.index == HYSTERETIC else \
            p.alpha_0 + (1.0 - p.alpha_0) * self.engagement()
        step = p.rate * (t - self.last_t)  # inf before the first point: no bound yet (alpha is 0 then)
        moved = self.last_alpha + min(max(target - self.last_alpha, -step), step)
        return min(max(moved, 1.0 - p.rate * (p.t_E - t), 0.0), 1.0)

    def advance(self, t: float, h: float, e_y: float = 0.0, e_psi: float = 0.0,
                T_D: float = 0.0, T_D_nash: float = 0.0) -> None:
        """Commit the point ``t`` (its errors; the driver's torques at ``t``, held over ``h``)."""
        if self.index not in STATEFUL:
            return
        alpha = self.alpha(t, e_y, e_psi)
        held = self._held(e_y, e_psi) if self.index == HYSTERETIC and self.params.t_S <= t else self.held
        if self.index == READINESS and h > 0.0:
            c = -math.expm1(-h / self.params.T_g)
            self.S_DN += c * (T_D * T_D_nash - self.S_DN)
            self.S_NN += c * (T_D_nash * T_D_nash - self.S_NN)
        self.last_t, self.last_alpha, self.held = t, alpha, held

    @property
    def state(self) -> tuple:
        return (self.last_t, self.last_alpha, self.held, self.S_DN, self.S_NN)

    def __getstate__(self):
        return (self.params, self.state)

    def __setstate__(self, state):
        params, (self.last_t, self.last_alpha, self.held, self.S_DN, self.S_NN) = state
        self.params, self.index = params, params.index
