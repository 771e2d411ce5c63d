"""Human factors of the driver (the DriverPlayer's plain core beside the game; no FMI here).

The game gives the torque an engaged, ideal driver would apply, the feedback Nash torque
``T_N = -K_D(alpha) (x - x_ref)``. A driver coming back from automation is not that driver
(docs/model.md, "Human factors of the driver"). With ``e = x - x_ref``, the request at
``t_S`` and the hands-on factor ``m(t)``::

    m(t)   = 0 before t_S + t_react, then rising linearly to 1 over T_ready
    u(t)   = -m(t) K_D(alpha(t)) e(t - tau_delay)            intended torque (perception delay)
    z      : T_nm z' = u - z                                  neuromuscular lag (exact ZOH step)
    n      : dn = -n/noise_tc dt + noise_sd sqrt(2/noise_tc) dW   motor noise (Ornstein-Uhlenbeck)
    T_D(t) = clip(z(t) + m(t) n(t), -T_max, T_max)

Each stage is the identity when its parameter is 0 (``T_nm = 0``: ``z = u``; ``noise_sd = 0``:
no noise; ``tau_delay = 0``: the current error), and a driver with ``t_react = T_ready = 0`` is
in the loop all along (``m = 1``, also before ``t_S``): the defaults give today's ideal
driver, ``T_D = T_N`` bit for bit.

On the time grid ``t_k`` the lag and the noise are advanced exactly for a step ``h``:
``z_{k+1} = a z_k + (1 - a) u_k`` with ``a = exp(-h/T_nm)`` (``u`` held over the step), and
``n_{k+1} = b n_k + noise_sd sqrt(1 - b^2) w_k`` with ``b = exp(-h/noise_tc)`` and
``w_k ~ N(0, 1)`` (white noise of sd ``noise_sd`` when ``noise_tc = 0``); ``n_0 = noise_sd w_0``
(stationary from the start). The delayed error is interpolated linearly between the recorded
grid points, which is exact when ``tau_delay`` is a multiple of the step; before the first
point the error is taken as constant.

The normal draws ``w_k`` come from a counter-based generator (:func:`normal`): the ``k``-th
draw of seed ``s`` is a pure function of ``(s, k)``, so the generator's whole state is the
integer ``k``. All the state (:meth:`HumanDriver.state`) is plain floats, ints and numpy
arrays, so a copy or serialisation of the FMU instance carries it.
"""
from __future__ import annotations

import math

import attrs
import numpy as np

from fmus.common.errors import ParameterError

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
SEED_MAX = 10**9  #: the largest seed (a round bound, well inside an FMI Integer)


def _splitmix64(x: int) -> int:
    """The output function of SplitMix64 (Steele, Lea and Flood, OOPSLA 2014)."""
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9 & _MASK
    x = (x ^ (x >> 27)) * 0x94D049BB133111EB & _MASK
    return x ^ (x >> 31)


def normal(seed: int, k: int) -> float:
    """The ``k``-th standard normal draw of ``seed``: Box-Muller on the two SplitMix64 outputs
    ``2k`` and ``2k + 1`` of the stream started at ``seed`` (counter based: no hidden state)."""
    base = (seed * 0xD1B54A32D192ED03) & _MASK  # seeds far apart in the sequence
    u1 = ((_splitmix64((base + (2 * k + 1) * _GOLDEN) & _MASK) >> 11) + 1) * 2.0**-53  # (0, 1]
    u2 = (_splitmix64((base + (2 * k + 2) * _GOLDEN) & _MASK) >> 11) * 2.0**-53  # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def _in(lo: float, hi: float, unit: str):
    def check(name, value):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(name, value, "must be a finite number")
        if not lo <= value <= hi:
            raise ParameterError(name, value, f"must be in [{lo:g}, {hi:g}] {unit}")
    return check


def _positive_to(hi: float, unit: str):
    def check(name, value):
        _in(0.0, hi, unit)(name, value)
        if value == 0.0:
            raise ParameterError(name, value, f"must be > 0 {unit}")
    return check


def _seed(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= SEED_MAX:
        raise ParameterError(name, value, f"must be an integer in [0, {SEED_MAX}]")


#: name -> (default, unit, description, check, kind): the FMU's parameters (one place)
FIELDS = {
    "t_react": (0.0, "s", "reaction time: no driver torque before t_S + t_react (takeover time after "
                          "the request at t_S); 0 with T_ready = 0: in the loop throughout", _in(0.0, 60.0, "s"), "Real"),
    "T_ready": (0.0, "s", "after reacting, the driver's torque authority m ramps from 0 to 1 over T_ready",
                _in(0.0, 60.0, "s"), "Real"),
    "tau_delay": (0.0, "s", "perception delay: the driver acts on the state and reference of tau_delay ago",
                  _in(0.0, 2.0, "s"), "Real"),
    "T_nm": (0.0, "s", "neuromuscular lag: time constant of the first-order lag on the driver's torque "
                       "(0: none)", _in(0.0, 10.0, "s"), "Real"),
    "noise_sd": (0.0, "N.m", "motor noise: standard deviation of the coloured Gaussian noise on the torque",
                 _in(0.0, 100.0, "N.m"), "Real"),
    "noise_tc": (0.0, "s", "motor noise: correlation time of the Ornstein-Uhlenbeck noise (0: white)",
                 _in(0.0, 60.0, "s"), "Real"),
    "noise_seed": (0, None, "motor noise: seed of the reproducible generator", _seed, "Integer"),
    "T_max": (1000.0, "N.m", "the most torque the driver applies (saturation); the default binds only where "
                          "the communication step samples the steering loop unstably (a warning says so)",
              _positive_to(1.0e4, "N.m"), "Real"),
}


@attrs.frozen(kw_only=True)
class HumanParams:
    """The human factors (defaults: the ideal driver) and the takeover request ``t_S`` [s]."""

    t_react: float = 0.0
    T_ready: float = 0.0
    tau_delay: float = 0.0
    T_nm: float = 0.0
    noise_sd: float = 0.0
    noise_tc: float = 0.0
    noise_seed: int = 0
    T_max: float = 1000.0
    t_S: float = 3.0

    def validate(self) -> "HumanParams":
        for name, (_, _, _, check, _) in FIELDS.items():
            check(name, getattr(self, name))
        if not math.isfinite(self.t_S):
            raise ParameterError("t_S", self.t_S, "must be a finite number")
        return self

    @property
    def in_the_loop(self) -> bool:
        """Whether the driver steers from the start (no reaction time, no readiness ramp)."""
        return self.t_react == 0.0 and self.T_ready == 0.0

    @property
    def stateless(self) -> bool:
        """No delay, no lag, no noise: ``T_D(t)`` depends on the inputs at ``t`` alone."""
        return self.tau_delay == 0.0 and self.T_nm == 0.0 and self.noise_sd == 0.0


class HumanDriver:
    """The state and the law of the human factors; the game's gain comes from outside.

    Per communication point ``t``: :meth:`torque` (no side effect) gives ``T_D(t)`` from the
    current error ``e`` and the driver's Nash gain ``K``; :meth:`advance` then commits the
    point (records ``e``, steps the lag and the noise over ``h``).
    """

    def __init__(self, params: HumanParams = HumanParams()):
        self.params = p = params.validate()
        self.stateless = p.stateless
        self.ideal = p.stateless and p.in_the_loop  # T_D = the Nash torque (saturated)
        self.seed = int(p.noise_seed)
        # the state: plain numbers and arrays
        self.hist_t = np.empty(0)  # times of the recorded errors [s]
        self.hist_e = np.empty((0, 6))  # the recorded errors x - x_ref
        self.z = 0.0  # the lag's state [N m]
        self.draws = 0  # how many normal draws the noise has used
        self.n = self._draw() * p.noise_sd if p.noise_sd > 0.0 else 0.0  # the noise [N m]

    def _draw(self) -> float:
        w = normal(self.seed, self.draws)
        self.draws += 1
        return w

    # ------------------------------------------------------------------ the law
    def hands_on(self, t: float) -> float:
        """``m(t)`` in [0, 1]: the driver's torque authority after the request."""
        p = self.params
        if p.in_the_loop:
            return 1.0
        late = t - (p.t_S + p.t_react)
        if late < 0.0:
            return 0.0
        return 1.0 if p.T_ready == 0.0 or late >= p.T_ready else late / p.T_ready

    def perceived(self, t: float, e: np.ndarray) -> np.ndarray:
        """The error the driver perceives at ``t``: ``e(t - tau_delay)``; ``e`` is ``e(t)``."""
        tau = self.params.tau_delay
        if tau == 0.0:
            return e
        s = t - tau
        times = self.hist_t
        i = int(np.searchsorted(times, s, side="right")) - 1  # last record at or before s
        if i < 0:  # before the first record: the first one (or the current error)
            return self.hist_e[0] if len(times) else e
        t0, e0 = times[i], self.hist_e[i]
        t1, e1 = (times[i + 1], self.hist_e[i + 1]) if i + 1 < len(times) else (t, e)
        if t1 <= t0:
            return e0
        w = (s - t0) / (t1 - t0)
        if w <= 1e-9:  # on a grid point (to rounding of the times): exact
            return e0
        if w >= 1.0 - 1e-9:
            return e1
        return (1.0 - w) * e0 + w * e1

    def intended(self, t: float, e: np.ndarray, K: np.ndarray, nash=None) -> float:
        """``u(t)``: the Nash torque on the perceived error, times the hands-on factor
        (``nash``, if given, is ``-K e`` already computed)."""
        u = nash if nash is not None and self.params.tau_delay == 0.0 else -float(K @ self.perceived(t, e))
        m = self.hands_on(t)
        return u if m == 1.0 else m * u

    def saturate(self, T: float) -> float:
        return min(max(T, -self.params.T_max), self.params.T_max)

    def torque(self, t: float, e: np.ndarray, K: np.ndarray, nash=None) -> float:
        """``T_D(t)`` [N m] for the current error ``e`` and the Nash gain ``K`` (no side effect)."""
        p = self.params
        T = self.z if p.T_nm > 0.0 else self.intended(t, e, K, nash)
        if p.noise_sd > 0.0:
            T = T + self.hands_on(t) * self.n
        return self.saturate(T)

    # ------------------------------------------------------------------ the state
    def advance(self, t: float, h: float, e: np.ndarray, K: np.ndarray) -> None:
        """Commit the point ``t`` (error ``e``, gain ``K``) and step the state over ``h``."""
        p = self.params
        u = self.intended(t, e, K) if p.T_nm > 0.0 else 0.0
        if p.tau_delay > 0.0:
            times = np.append(self.hist_t, t)
            errors = np.vstack((self.hist_e, e))
            # keep the last record at or before the earliest time still to be looked up
            first = max(int(np.searchsorted(times, t + h - p.tau_delay, side="right")) - 1, 0)
            self.hist_t, self.hist_e = times[first:], errors[first:]
        if p.T_nm > 0.0:
            a = math.exp(-h / p.T_nm)
            self.z = a * self.z + (1.0 - a) * u
        if p.noise_sd > 0.0:
            b = math.exp(-h / p.noise_tc) if p.noise_tc > 0.0 else 0.0
            self.n = b * self.n + p.noise_sd * math.sqrt(1.0 - b * b) * self._draw()

    def state(self) -> dict:
        """The whole state as named plain values (floats, ints, arrays)."""
        return {"hist_t": self.hist_t.copy(), "hist_e": self.hist_e.copy(), "z": self.z,
                "draws": self.draws, "n": self.n}

    def set_state(self, state: dict) -> None:
        self.hist_t = np.array(state["hist_t"], dtype=float)
        self.hist_e = np.array(state["hist_e"], dtype=float).reshape(-1, 6)
        self.z, self.draws, self.n = float(state["z"]), int(state["draws"]), float(state["n"])


__all__ = ["FIELDS", "HumanDriver", "HumanParams", "normal", "SEED_MAX"]
