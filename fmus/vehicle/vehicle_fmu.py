"""Vehicle FMU: the FMI facade over :class:`fmus.vehicle.model.VehicleModel`."""
from __future__ import annotations

import numpy as np

from fmus.common.clock import TickClock
from fmus.common.fmi import Slave, SlotRange, check_range
from fmus.common.vehicle_data import STATE_DESCRIPTIONS, STATE_NAMES, STATE_UNITS, VehicleParams, field_bound
from fmus.vehicle.model import VehicleModel


def _check_vehicle_datum(name, value):
    VehicleParams.FIELDS[name][2](name, value, VehicleParams.FIELDS[name][0])


_check_finite = check_range()  # initial states may take any finite value


class Vehicle(Slave):
    """Single-track vehicle with steering-wheel dynamics, exact zero-order-hold stepping."""

    description = ("Linear single-track vehicle model with steering-wheel dynamics at constant "
                   "speed; driver and ADAS torques on the steering wheel; exact ZOH stepping.")

    _states_at = SlotRange(STATE_NAMES)
    _s_a_y_at = SlotRange(("s", "a_y"))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = VehicleParams()
        for name, (unit, desc, _) in VehicleParams.FIELDS.items():
            lo, lo_open, words = field_bound(name)
            self.parameter(name, float(getattr(defaults, name)), unit, f"{desc}; {words}",
                           check=_check_vehicle_datum, min=lo, min_open=lo_open)
        for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS):
            self.parameter(f"{name}0", 0.0, unit, f"initial {desc}", check=_check_finite)
        self.input("T_D", 0.0, "N.m", "driver torque on the steering wheel")
        self.input("T_A", 0.0, "N.m", "ADAS torque on the steering wheel")
        for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS):
            self.output(name, unit, desc)
        self.output("s", "m", "longitudinal distance travelled, v t (small-angle model)")
        self.output("a_y", "m/s2", "lateral acceleration v (beta_dot + psi_dot)")
        self.clock = TickClock(0.0)
        self.core = None
        self.make_outputs_from(VehicleModel(defaults))

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.clock.reset(start_time)

    def make_core(self):
        params = VehicleParams(**{name: float(getattr(self, name)) for name in VehicleParams.FIELDS})
        x0 = np.array([getattr(self, f"{name}0") for name in STATE_NAMES], dtype=float)
        return VehicleModel(params, x0)

    def make_outputs_from(self, model: VehicleModel, s: float = 0.0) -> None:
        """The outputs of the state of ``model``, with the distance travelled ``s``."""
        lo, hi = self._states_at
        self._fmi_values[lo:hi] = model.x
        at, view = self._s_a_y_at[0], self._fmi_view
        view[at], view[at + 1] = s, model.lateral_acceleration()

    def publish(self) -> None:
        self.make_outputs_from(self.core, self.core.params.v * self.clock.time)

    def step(self, t: float, h: float) -> None:
        self.core.step(h, self.T_D, self.T_A)
        self.clock.advance(t, h)
