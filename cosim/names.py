"""The names users give strategies and maneuvers on the command line and in sweeps.

One parser each, so ``run``, ``sweep`` and the study accept the same spellings: a name
(any case) or its index, as the FMUs number them (``fmus/common/transition.py``,
``fmus/track/reference.py``)."""
from __future__ import annotations

from fmus.common.transition import STRATEGIES
from fmus.track.reference import MANEUVERS


def _parse(kind: str, value, names) -> int:
    text = str(value).strip()
    if text.isdigit() and int(text) < len(names):
        return int(text)
    lowered = [n.lower() for n in names]
    if text.lower() in lowered:
        return lowered.index(text.lower())
    raise ValueError(f"unknown {kind} {value!r}; one of {', '.join(names)} (or 0-{len(names) - 1})")


def strategy_index(value) -> int:
    """``"adaptive"``, ``"Adaptive"``, ``"5"`` or ``5`` -> 5; ValueError naming the choices."""
    return _parse("strategy", value, STRATEGIES)


def maneuver_index(value, names=MANEUVERS) -> int:
    """``"DLC"``, ``"dlc"``, ``"1"`` or ``1`` -> 1 (an index into ``MANEUVERS``)."""
    index = _parse("maneuver", value, names)
    return MANEUVERS.index(names[index])
