"""The paper's Algorithm 1 in process, without FMI: the reference the co-simulation is checked
against, and the "no FMI" figure of the benchmark.

The same plain cores as the FMUs (``VehicleModel``, ``Reference.at``, ``Transition``,
``PlayerCore.torque``, ``HumanDriver``), called in the order of Algorithm 1: at ``t_k`` the
reference, alpha from ``x_k``, the reference (and the memory of the hysteretic and readiness
strategies), both torques from ``x_k``, the reference and alpha; then the memories take the
point ``t_k`` (the readiness transition the driver's torques at ``t_k``) and the exact ZOH step
of the vehicle over ``[t_k, t_k+1)`` with the torques held.

Parameters are read from the system description (each FMU's modelDescription start values,
then the .ssd/.ssv values, then the overrides), and mapped onto the cores' parameter classes
here, independently of the FMU facades.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

from fmus.common.player import PlayerCore, PlayerParams
from fmus.common.transition import LIMITS, Transition, TransitionParams
from fmus.common.vehicle_data import STATE_NAMES, VehicleParams
from fmus.driver_player.human import FIELDS as HUMAN_FIELDS, HumanDriver, HumanParams
from fmus.track.reference import Reference, ReferenceParams
from fmus.vehicle.model import VehicleModel

from .system import System, apply_overrides

#: record columns, named as the co-simulation's
COLUMNS = (["Track.y_ref", "Track.psi_ref", "Track.psi_dot_ref", "Arbiter.alpha", "AdasPlayer.T_A",
            "DriverPlayer.T_D", "DriverPlayer.T_D_nash"] + [f"Vehicle.{s}" for s in STATE_NAMES])


def component_values(system: System, overrides: Optional[dict[str, Any]] = None) -> dict[str, dict[str, Any]]:
    """Every parameter of every component: FMU start values < system values < overrides."""
    params = apply_overrides(system, overrides or {})
    out: dict[str, dict[str, Any]] = {}
    for name, comp in system.components.items():
        values: dict[str, Any] = {}
        for v in comp.model_description.modelVariables:
            if v.causality == "parameter" and v.start is not None:
                values[v.name] = {"Real": float, "Integer": int}.get(v.type, str)(v.start)
        values.update({p.name: p.value for p in params[name].values()})
        out[name] = values
    return out


def _vehicle(p: dict) -> VehicleParams:
    return VehicleParams(**{n: float(p[n]) for n in VehicleParams.FIELDS})


def _player(p: dict) -> tuple[PlayerParams, Optional[TransitionParams]]:
    vec = lambda prefix: tuple(float(p[f"{prefix}_{s}"]) for s in STATE_NAMES)  # noqa: E731
    params = PlayerParams(vehicle=_vehicle(p), Q_A_max=vec("Q_A"), R_A=float(p["R_A"]), Q_D_max=vec("Q_D"),
                          R_D=float(p["R_D"]), S_A_max=vec("S_A") if "S_A_y" in p else (0.0,) * 6,
                          S_D_max=vec("S_D") if "S_D_y" in p else (0.0,) * 6,
                          T_horizon=float(p["T_horizon"]), solver=int(p["solver"]))
    transition = None
    if params.solver == 2:
        transition = TransitionParams(strategy=int(p["strategy"]), t_S=float(p["t_S"]), t_E=float(p["t_E"]),
                                      k=float(p["k"]), lam=float(p["lambda"]))
    return params, transition


class Algorithm1:
    """The in-process simulation; build once (gain maps, matrices), :meth:`simulate` per run."""

    def __init__(self, values: dict[str, dict[str, Any]]):
        v, tr, ar = values["Vehicle"], values["Track"], values["Arbiter"]
        self.vehicle_params = _vehicle(v)
        self.x0 = np.array([float(v[f"{s}0"]) for s in STATE_NAMES])
        self.reference = Reference(ReferenceParams(**{k: (int(tr[k]) if k in ("maneuver", "profile", "table_axis")
                                                          else str(tr[k]) if k == "table_file" else float(tr[k]))
                                                      for k in attrs_fields(ReferenceParams) if k in tr}))
        self.transition = TransitionParams(strategy=int(ar["strategy"]), t_S=float(ar["t_S"]), t_E=float(ar["t_E"]),
                                           k=float(ar["k"]), lam=float(ar["lambda"]), k1=float(ar["k1"]),
                                           k2=float(ar["k2"]),
                                           **{n: float(ar[n]) for n, *_ in LIMITS}).validate()
        pa, ta = _player(values["AdasPlayer"])
        pd, td = _player(values["DriverPlayer"])
        # simulate's runs start at 0 (the FMUs' clock from 0); their stop is not known here
        self.adas = PlayerCore("A", pa, transition=ta, span=(0.0, None))
        self.driver = PlayerCore("D", pd, transition=td, span=(0.0, None))
        dr = values["DriverPlayer"]
        self.human = HumanParams(**{n: (int if HUMAN_FIELDS[n][4] == "Integer" else float)(dr[n])
                                    for n in HUMAN_FIELDS}, t_S=float(dr["t_S"])).validate()

    def simulate(self, n_steps: int, h: float) -> dict[str, np.ndarray]:
        """``n_steps`` steps of ``h``; rows ``t_0 ... t_N`` (the last row without a step)."""
        vehicle = VehicleModel(self.vehicle_params, self.x0)
        at, adas, driver = self.reference.at, self.adas, self.driver
        trans, human = Transition(self.transition), HumanDriver(self.human)
        rows = np.empty((n_steps + 1, len(COLUMNS)))
        x_ref = np.zeros(6)
        for k in range(n_steps + 1):
            t = k * h  # the FMUs' clock: start + n h
            y_ref, psi_ref, psi_dot_ref = at(t)
            x = vehicle.x
            e_y, e_psi = x[3] - y_ref, x[2] - psi_ref
            alpha = trans.alpha(t, e_y, e_psi)
            x_ref[1], x_ref[2], x_ref[3] = psi_dot_ref, psi_ref, y_ref
            T_A = adas.torque(t, x, x_ref, alpha)
            T_N = driver.torque(t, x, x_ref, alpha)
            T_D = human.saturate(T_N) if human.ideal else human.torque(t, x - x_ref, driver.gain(t, alpha), T_N)
            rows[k, :7] = (y_ref, psi_ref, psi_dot_ref, alpha, T_A, T_D, T_N)
            rows[k, 7:] = x
            if k < n_steps:
                trans.advance(t, h, e_y, e_psi, T_D, T_N)
                if not human.stateless:
                    human.advance(t, h, x - x_ref, driver.gain(t, alpha))
                vehicle.step(h, T_D, T_A)
        out = {"time": np.arange(n_steps + 1) * h}
        out.update({c: rows[:, i] for i, c in enumerate(COLUMNS)})
        return out


def attrs_fields(cls) -> list[str]:
    import attrs
    return [f.name for f in attrs.fields(cls)]


def simulate(system: System, overrides: Optional[dict[str, Any]] = None, stop_time: Optional[float] = None
             ) -> dict[str, np.ndarray]:
    """Algorithm 1 for ``system`` with ``overrides``, over the system's experiment."""
    if not system.validated:
        system.validate()
    stop = (system.stop_time or 10.0) if stop_time is None else stop_time
    n = int(round((stop - system.start_time) * 1e9 / system.step_ns))
    return Algorithm1(component_values(system, overrides)).simulate(n, system.step_ns / 1e9)
