"""Track FMU: the reference path; the FMI facade over :class:`fmus.track.reference.Reference`.

The outputs are the reference at the FMU's current time: the start time right after
initialization, then the end of the last doStep (kept on integer ticks, see
:class:`fmus.common.clock.TickClock`).
"""
from __future__ import annotations

from fmus.common.errors import ParameterError
from fmus.common.fmi import Slave, SlotRange, check_range
from fmus.common.clock import TickClock
from fmus.track.reference import (AXIS_MAPPING, MANEUVER_MAPPING, MANEUVERS, PROFILE_MAPPING, Reference,
                                  ReferenceParams)

OUTPUTS = ("y_ref", "psi_ref", "psi_dot_ref")  #: declared in this order, consecutively
_finite = check_range()
_positive = check_range(0.0, lo_open=True)
_non_negative = check_range(0.0)


def _one_of(allowed, mapping):
    def check(name, value):
        if isinstance(value, bool) or not isinstance(value, int) or value not in allowed:
            raise ParameterError(name, value, f"must be one of {mapping}")
    return check


def _string(name, value):
    if not isinstance(value, str):
        raise ParameterError(name, value, "must be a string (path of a CSV file)")


class Track(Slave):
    """Reference path: lane change, double lane change or a table (docs/model.md section 6)."""

    description = ("Reference path y_ref(t) with the kinematic heading psi_ref = ydot_ref/v and "
                   "yaw rate psi_dot_ref = yddot_ref/v: lane change, double lane change or a table.")

    _outputs_at = SlotRange(OUTPUTS)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = ReferenceParams()
        # the default maneuver is the system's (the .ssd's): the double lane change
        self.parameter("maneuver", MANEUVERS.index("DLC"), None, f"maneuver: {MANEUVER_MAPPING}",
                       check=_one_of((0, 1, 2), MANEUVER_MAPPING), kind="Integer", min=0, max=2)
        self.parameter("profile", d.profile, None, f"profile of the transitions: {PROFILE_MAPPING}",
                       check=_one_of((-1, 0, 1, 2), PROFILE_MAPPING), kind="Integer",
                       min=-1, max=2)
        self.parameter("t_start", d.t_start, "s", "start of the (first) lane change", check=_finite)
        self.parameter("lc_duration", d.lc_duration, "s", "LC: duration of the lane change; > 0", check=_positive)
        self.parameter("lc_offset", d.lc_offset, "m", "LC: lateral offset of the target lane", check=_finite)
        self.parameter("dlc_offset", d.dlc_offset, "m", "DLC: lateral offset (ISO 3888-1: 3.5 m)", check=_finite)
        self.parameter("dlc_duration", d.dlc_duration, "s", "DLC: duration of each of the two changes; > 0",
                       check=_positive)
        self.parameter("dlc_hold", d.dlc_hold, "s", "DLC: time spent in the other lane; >= 0", check=_non_negative)
        self.parameter("v", d.v, "m/s", "constant longitudinal speed (as the Vehicle's v); > 0", check=_positive)
        self.parameter("table_file", d.table_file, None,
                       "table: CSV file of points (x, y_ref); a relative path is looked up in the "
                       "FMU's resources, then the Track's folder (tables/...), then the working directory",
                       check=_string, kind="String")
        self.parameter("table_axis", d.table_axis, None, f"table: meaning of x, {AXIS_MAPPING}",
                       check=_one_of((0, 1), AXIS_MAPPING), kind="Integer", min=0, max=1)
        self.output("y_ref", "m", "reference lateral position")
        self.output("psi_ref", "rad", "reference yaw angle, ydot_ref / v")
        self.output("psi_dot_ref", "rad/s", "reference yaw rate, yddot_ref / v (0 on linear ramps)")
        self.clock = TickClock(0.0)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.clock.reset(start_time)

    def make_core(self) -> Reference:
        params = ReferenceParams(
            maneuver=int(self.maneuver), profile=int(self.profile), t_start=float(self.t_start),
            lc_duration=float(self.lc_duration), lc_offset=float(self.lc_offset),
            dlc_offset=float(self.dlc_offset), dlc_duration=float(self.dlc_duration),
            dlc_hold=float(self.dlc_hold), v=float(self.v), table_file=str(self.table_file),
            table_axis=int(self.table_axis))
        return Reference(params, resources=self.resources)

    def publish(self) -> None:
        lo, _ = self._outputs_at
        view = self._fmi_view
        view[lo], view[lo + 1], view[lo + 2] = self.core.at(self.clock.time)

    def step(self, t: float, h: float) -> None:
        self.clock.advance(t, h)
