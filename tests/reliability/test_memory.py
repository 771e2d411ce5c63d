"""Issue 13, item 10: no memory growth per FMU instantiate/free cycle beyond noise.

``benchmarks/bench_leak.py`` (the one place the cycles and the figures are made) runs in a
child process: for each of the five FMUs, 400 cycles of a fresh instance (instantiate, set up,
initialize, a step, terminate, free) and 400 state cycles on a live instance (a state taken,
serialised, deserialised, set, freed, and bytes that fmi2DeSerializeFMUstate refuses), each
after 200 warm-up cycles. The live memory measured (malloc's bytes in use, Python's allocated
blocks) moves by a few bytes and a fraction of a block per cycle; the bounds are well above
that and well below any real leak: a leaked instance (its Front struct alone is over 4 KB, a
facade hundreds of Python objects) or a leaked state (its tree of objects, its 1-2 KB of bytes).
The same run with a leak injected on purpose (2 KB and 16 objects per cycle) must exceed them.
The resident set also holds what the allocators keep for reuse (it rises over the first few
hundred cycles, then stays flat): it is bounded more loosely, below the 17 KB/cycle of the
issue and the 8.6 KB/cycle measured before."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from reliability_tally import tally

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "benchmarks" / "bench_leak.py"
FMUS = ("Vehicle", "Track", "Arbiter", "AdasPlayer", "DriverPlayer")
#: growth per cycle allowed [bytes of malloc in use, Python blocks, bytes of RSS]
MAX_MALLOC, MAX_BLOCKS, MAX_RSS = 256.0, 8.0, 4096.0


def _bench(*args: str) -> dict:
    p = subprocess.run([sys.executable, str(BENCH), *args, "--json"], cwd=ROOT, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _over(r: dict) -> list[str]:
    """The bounds a cycle's figures exceed."""
    out = []
    if r["malloc"] is not None and r["malloc"] > MAX_MALLOC:
        out.append(f"malloc {r['malloc']:+.0f} B/cycle")
    if r["blocks"] > MAX_BLOCKS:
        out.append(f"Python blocks {r['blocks']:+.1f}/cycle")
    if r["rss"] > MAX_RSS:
        out.append(f"RSS {r['rss'] / 1024:+.1f} KB/cycle")
    return out


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_10_no_growth_per_instantiate_free_or_state_cycle_for_every_fmu(built_fmus):
    results = _bench("400", "--warmup", "200")
    assert sorted(results) == sorted(FMUS)
    bad = {}
    for name, kinds in results.items():
        for kind, r in kinds.items():
            if _over(r):
                bad[f"{name} {kind}"] = _over(r)
            tally(f"memory: {kind} cycles of an FMU, growth bounded")
    assert not bad, bad


@pytest.mark.timeout(300)
def test_10_the_bounds_see_a_leak_injected_on_purpose(built_fmus):
    r = _bench("200", "--warmup", "50", "--fmu", "Arbiter", "--inject-leak")["Arbiter"]
    for kind in ("instance", "state"):
        over = _over(r[kind])
        assert any(o.startswith("Python blocks") for o in over), r
        if r[kind]["malloc"] is not None:
            assert any(o.startswith("malloc") for o in over), r
    tally("memory: an injected leak is seen", 2)
