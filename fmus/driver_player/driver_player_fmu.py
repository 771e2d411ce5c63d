"""DriverPlayer FMU: the driver's torque ``T_D``; a thin facade over
:class:`fmus.common.player.PlayerCore` (the game, shared with the AdasPlayer through
:class:`fmus.common.player_fmu.PlayerSlave`) and :class:`fmus.driver_player.human.HumanDriver`
(reaction time, readiness ramp, perception delay, neuromuscular lag, motor noise, saturation).
With the human factors' defaults ``T_D`` is the ideal driver's Nash torque ``T_D_nash``."""
from __future__ import annotations

from fmus.common import player_fmu
from fmus.driver_player.human import FIELDS, SEED_MAX, HumanDriver, HumanParams


class DriverPlayer(player_fmu.PlayerSlave):
    """The driver player of the takeover game (docs/model.md sections 4 and 9), human or ideal."""

    STATE_KINDS = {"_point": (type(None), tuple)}

    description = ("Driver player of the two-player LQ takeover game: feedback Nash torque "
                   "T_D_nash = -K_D(alpha) (x - x_ref), re-solved for the current authority alpha, "
                   "and the torque T_D of a human driver applying it (reaction time, readiness, "
                   "perception delay, neuromuscular lag, motor noise, saturation).")
    ROLE, OUTPUT, WHO = "D", "T_D", "driver"
    T_S_DESCRIPTION = ("takeover request (the human factors' t_react counts from it) and, with "
                       "solver = 2, start of the scheduled takeover window")

    def __init__(self, **kwargs):
        # A function of this module keeps a reference to its globals (pythonfmu 0.7 releases
        # one per fmi2Instantiate; PlayerSlave.__init__ gives one back: see player_fmu).
        super().__init__(**kwargs)
        for name, (start, unit, desc, check, kind) in FIELDS.items():
            self.parameter(name, start, unit, desc, check=check, kind=kind,
                           **(dict(min=0, max=SEED_MAX) if kind == "Integer" else dict(min=0.0)))
        self.output("T_D_nash", "N.m", "the torque an engaged, ideal driver would apply now: the feedback "
                    "Nash torque -K_D(alpha) (x - x_ref) (T_D without the human factors)",
                    depends_on=player_fmu.INPUTS, getter=lambda: self._outputs()[1])
        self.human = None
        self._point = None  # (e, K) of the cached outputs

    def make_core(self):
        core = super().make_core()
        self.human = HumanDriver(HumanParams(**{name: getattr(self, name) for name in FIELDS},
                                             t_S=float(self.t_S)))
        return core

    def compute(self, e, alpha) -> tuple:
        t, core = self.clock.time, self.core
        if self.human.ideal:
            nash = core.torque_of_error(t, e, alpha)
            return self.human.saturate(nash), nash
        K = core.gain(t, alpha)
        nash = core.torque_of_error(t, e, alpha, gain=K)
        self._point = (e, K)  # for the step from t (valid while the outputs are cached)
        return self.human.torque(t, e, K, nash), nash

    def step(self, t: float, h: float) -> None:
        if not self.human.stateless:
            now = self.clock.time  # the time the outputs were given for (t, unless the host jumps)
            jumped = abs(t - now) > 1e-9 * max(1.0, abs(now))
            if self._fresh() and not jumped:
                e, K = self._point  # the inputs were checked when the outputs were computed
            else:
                e, alpha = self._inputs()  # a bad input fails the step before any change
                now = t if jumped else now
                K = self.core.gain(now, alpha)
            self.human.advance(now, h, e, K)
        super().step(t, h)
