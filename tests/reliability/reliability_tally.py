"""The tally of the reliability suite: what each test tried and what was handled cleanly.

``tally(kind, tried, survived)`` counts; ``tests/reliability/conftest.py`` prints the totals
at the end of the session (and writes them to ``$TAKEOVER_RELIABILITY_TALLY`` as JSON)."""
from __future__ import annotations

from collections import Counter

TRIED: Counter = Counter()
SURVIVED: Counter = Counter()


def tally(kind: str, tried: int = 1, survived: int | None = None) -> None:
    """Count ``tried`` attempts of ``kind``; ``survived`` of them handled cleanly (default: all)."""
    TRIED[kind] += tried
    SURVIVED[kind] += tried if survived is None else survived
