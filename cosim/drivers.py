"""Drivers: a driver is a set of maximal weights ``Q_D_max`` (and ``R_D``), known to both
players (cooperative information, SPEC.md section 4), so a driver is a set of parameter
overrides of the DriverPlayer *and* the AdasPlayer.

    load_driver("default") -> {"DriverPlayer.Q_D_psi": 20.0, "AdasPlayer.Q_D_psi": 20.0, ...}

Hook for the driver panel: a JSON file ``cosim/systems/takeover/drivers.json`` (if present)
maps driver names to their weights, ``{"name": {"Q_D_y": 4.0, "Q_D_psi": 20.0, ...}}``
(state names as in the FMUs; missing weights are 0, ``R_D`` defaults to 1). Other sources
can be added to :data:`DRIVER_FILES`.
"""
from __future__ import annotations

import json
from pathlib import Path

from fmus.common.vehicle_data import STATE_NAMES

PLAYERS = ("DriverPlayer", "AdasPlayer")
#: the default driver: the players' default Q_D_max (fmus/common/player.py, Q_D_DEFAULT)
BUILTIN = {"default": {"Q_D_psi": 20.0, "Q_D_y": 4.0}}
DRIVER_FILES = [Path(__file__).resolve().parent / "systems" / "takeover" / "drivers.json"]


class DriverError(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


def drivers() -> dict[str, dict[str, float]]:
    """Every known driver: name -> weights (``Q_D_<state>``, ``R_D``)."""
    out = dict(BUILTIN)
    for f in DRIVER_FILES:
        if f.is_file():
            data = json.loads(f.read_text())
            out.update(data.get("drivers", data) if isinstance(data, dict) else {})
    return out


def load_driver(name: str) -> dict[str, float]:
    """The parameter overrides (``component.name -> value``) of driver ``name``."""
    known = drivers()
    if name not in known:
        raise DriverError(f"unknown driver {name!r}; known: {', '.join(sorted(known))}")
    weights = {f"Q_D_{s}": 0.0 for s in STATE_NAMES}
    weights["R_D"] = 1.0
    for k, v in known[name].items():
        if k not in weights:
            raise DriverError(f"driver {name!r}: unknown weight {k!r} (use Q_D_<state> or R_D)")
        weights[k] = float(v)
    return {f"{p}.{k}": v for p in PLAYERS for k, v in weights.items()}
