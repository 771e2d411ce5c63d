"""Issue 8, item 7 and issue 19: random valid parameters and weights within the documented
ranges. Every draw is a valid driver and ADAS tuning, so every run must finish with finite
results: an error of any kind (a solver error included) is a failure of the test, reported
with the parameters drawn. The share of finite runs is printed and asserted (all of them)
by the last test. The one exception is a game without a solution (the infinite horizon with
the lateral position unweighted by a player: nowhere stabilisable if neither weights it, else
not at the end where that player has full authority, by the test's own criterion): it may
fail, with a one-line error naming those weights. Runs never hang (pytest-timeout per draw).
The draws come from a fixed seed (:class:`Draws`): the same in any run, each draw its own test
(``test_in_process_runs_finish_finite[draw7]`` reruns one alone).
Finite is not all: an in-process run whose steering loop the 10 ms step samples stably never
drives the driver's torque to its saturation; one it samples unstably (a strong player on
the fast steering modes, about 2 % of such draws; the players warn) is counted and printed.

Most examples run the paper's Algorithm 1 in process (``takeover.engine.reference``, the same cores as
the FMUs, fast); a few go through the five FMUs (``takeover.engine.run.Runner``, one reused runner)."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from reliability_tally import tally

VEHICLE = {"M": 1600.0, "Jz": 1800.0, "lf": 0.9, "lr": 1.7, "Cf": 45_000.0, "Cr": 75_000.0, "i_s": 16.0,
           "Js": 0.04, "Cs": 1.1, "Ds": 0.3}
#: the draws' seed, fixed: draw ``i`` of a test is the same in any run (alone, in the whole
#: suite, on any machine), and its test id (``draw7``) reruns it alone
SEED = 2026


def _count(name: str, default: int) -> int:
    text = os.environ.get(name, "")
    if not text:
        return default
    if not text.isdigit() or int(text) < 1:
        raise pytest.UsageError(f"{name}={text!r}: a whole number of draws, 1 or more")
    return int(text)


#: draws in process and through the FMUs; more with e.g. ``TAKEOVER_PROPERTY_DRAWS=225``
N_IN_PROCESS, N_FMU = _count("TAKEOVER_PROPERTY_DRAWS", 25), _count("TAKEOVER_PROPERTY_FMU_DRAWS", 8)


class Draws:
    """Numbers in ranges from a seeded numpy generator, with the ends of each range drawn more
    often than their share (one time in ten), as a property-testing tool draws them: the ends
    of the documented ranges are where a model breaks first."""

    def __init__(self, *key: int):
        self.rng = np.random.default_rng([SEED, *key])

    def real(self, lo: float, hi: float) -> float:
        u = self.rng.random()
        return lo if u < 0.05 else hi if u < 0.1 else float(self.rng.uniform(lo, hi))

    def integer(self, lo: int, hi: int) -> int:
        return int(self.rng.integers(lo, hi + 1))

    def weight(self, hi: float = 50.0) -> float:
        """0 half of the time (a state the player ignores); else in [0, hi], one time in ten
        a tiny one (1e-300 ... 1e-3: nonzero, and far below every other weight)."""
        u = self.rng.random()
        if u < 0.5:
            return 0.0
        return float(10.0 ** self.rng.uniform(-300.0, -3.0)) if u < 0.55 else self.real(0.0, hi)


def parameters(d: Draws) -> dict:
    """Overrides within the documented ranges (docs/reliability.md): vehicle data around the
    defaults, weights >= 0, R > 0, t_S < t_E, any strategy, maneuver LC or DLC, any solver."""
    ov = {name: default * d.real(0.0 if name in ("Cs", "Ds") else 0.5, 2.0) for name, default in VEHICLE.items()}
    ov["v"] = d.real(10.0, 50.0)
    for player in "AD":
        for state in ("beta", "psi_dot", "psi", "y", "delta", "delta_dot"):
            ov[f"Q_{player}_{state}"] = d.weight()
        ov[f"R_{player}"] = d.real(0.05, 20.0)
    ov["T_horizon"] = d.real(0.3, 3.0)
    ov["solver"] = d.integer(0, 2)
    t_S = d.real(0.0, 2.0)
    ov["t_S"], ov["t_E"] = t_S, t_S + d.real(0.1, 4.0)
    # the scheduled horizon (solver 2) needs a transition known in advance: strategies 0-4
    ov["strategy"] = d.integer(0, 4 if ov["solver"] == 2 else 5)
    ov["k"] = d.real(0.1, 30.0)
    ov["lambda"] = d.real(1.01, 10.0)
    ov["Arbiter.k1"] = d.real(-3.0, 3.0)
    ov["Arbiter.k2"] = d.real(-3.0, 3.0)
    ov["Track.maneuver"] = d.integer(0, 1)
    return ov


OUTCOMES = {"drawn": 0, "finite": 0, "no solution": 0, "unstable when sampled": 0}
FINITE_BY_SOLVER = {0: 0, 1: 0, 2: 0}  # finished finite, per solver mode (0 receding, 1 infinite, 2 scheduled)


def _unweighted_y(ov: dict) -> list:
    """The players (of "A", "D") whose weight on the lateral position is 0 or negligible."""
    q = [v for k, v in ov.items() if k.startswith("Q_")]
    return [p for p in "AD" if ov[f"Q_{p}_y"] <= 1e-9 * max(max(q), 1e-300)]


def _without_solution(ov: dict) -> bool:
    """The test's own criterion for a game that may lack a solution: the infinite horizon
    with the lateral position unweighted by a player (y's integrator is then seen by nobody
    where that player has full authority: everywhere if neither weights it, else at alpha = 0
    for the ADAS or 1 for the driver, an end whose limit the map may resolve, or not)."""
    return ov["solver"] == 1 and bool(_unweighted_y(ov))


def _names_the_bad_weights(message: str, ov: dict) -> bool:
    """One line naming the y weight of every player that leaves it out (both if neither weights it)."""
    missing = _unweighted_y(ov)
    named = [p for p in "AD" if f"Q_{p}_max[y]" in message]
    return "\n" not in message.strip() and bool(named) and set(named) <= set(missing) and \
        (len(missing) < 2 or len(named) == 2)


_CACHE: dict = {}


def _system():
    if "system" not in _CACHE:
        from takeover.engine.system import load_system
        _CACHE["system"] = load_system()
    return _CACHE["system"]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("i", range(N_IN_PROCESS), ids=lambda i: f"draw{i}")
def test_in_process_runs_finish_finite(fmus, i):
    ov = parameters(Draws(0, i))
    from takeover.engine.reference import Algorithm1, component_values
    OUTCOMES["drawn"] += 1
    try:
        alg = Algorithm1(component_values(_system(), ov))
        out = alg.simulate(250, 0.01)
    except Exception as e:  # only a game without a solution may fail, naming its weights
        if _without_solution(ov) and type(e).__name__ == "GameSolverError" and _names_the_bad_weights(str(e), ov):
            OUTCOMES["no solution"] += 1
            return
        pytest.fail(f"{type(e).__name__}: {e} for {ov}")
    bad = [c for c, v in out.items() if not np.all(np.isfinite(v))]
    assert not bad, f"non-finite {bad} for {ov}"
    # finite is not enough: a loop the 10 ms step samples unstably (the players warn) runs at
    # the driver's saturation; one it samples stably never gets there (fmus/common/sampled.py)
    if not alg.driver.sampled_loop(0.01).stable:
        OUTCOMES["unstable when sampled"] += 1
    else:
        peak = float(np.abs(out["DriverPlayer.T_D"]).max())
        assert peak < alg.human.T_max, f"the driver's torque reached its saturation ({peak:g} N m) for {ov}"
    OUTCOMES["finite"] += 1
    FINITE_BY_SOLVER[ov["solver"]] += 1
    tally("7 random valid parameter sets (in process): finite")


@pytest.fixture(scope="module")
def _runner(fmus):
    from takeover.engine.run import Runner
    _CACHE["runner"] = r = Runner()
    yield r
    _CACHE.pop("runner")
    r.close()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("i", range(N_FMU), ids=lambda i: f"draw{i}")
def test_fmu_runs_finish_finite(_runner, i):
    ov = parameters(Draws(1, i))
    runner = _CACHE["runner"]
    OUTCOMES["drawn"] += 1
    result = runner.run(ov, stop_time=2.0)
    if not result.ok and _without_solution(ov) and _names_the_bad_weights(str(result.failure), ov):
        OUTCOMES["no solution"] += 1
        return
    assert result.ok, f"{result.failure} for {ov}"
    data = result.record.data[: result.record.n]
    assert result.record.n == 201 and np.all(np.isfinite(data)), ov
    assert result.metrics is not None and math.isfinite(result.metrics["E"])
    OUTCOMES["finite"] += 1
    FINITE_BY_SOLVER[ov["solver"]] += 1
    tally("7 random valid parameter sets (FMUs): finite")


#: the draws of the two tests above
N_DRAWS = N_IN_PROCESS + N_FMU


def test_share_of_finite_runs_is_all_of_them():
    """Run after the two property tests (file order): every draw finished finite."""
    solvable = OUTCOMES["drawn"] - OUTCOMES["no solution"]
    share = OUTCOMES["finite"] / max(solvable, 1)
    print(f"\nrandom valid parameter sets: {OUTCOMES['finite']} of {solvable} games with a solution "
          f"finite (share {share:.2f}); {OUTCOMES['no solution']} of {OUTCOMES['drawn']} draws have none "
          f"(infinite horizon, y unweighted where a player has full authority) and failed naming those "
          f"weights; finite by "
          f"solver: receding {FINITE_BY_SOLVER[0]}, infinite {FINITE_BY_SOLVER[1]}, scheduled {FINITE_BY_SOLVER[2]}; "
          f"{OUTCOMES['unstable when sampled']} of the in-process runs with a steering loop the 10 ms step "
          f"samples unstably (warned; the others never saturate the driver's torque)")
    assert OUTCOMES["drawn"] == N_DRAWS, f"{OUTCOMES['drawn']} draws ran, {N_DRAWS} expected (run the whole file)"
    assert solvable > 0 and share == 1.0
    if N_IN_PROCESS >= 25:  # every solver mode was drawn (the default draws and more)
        assert all(FINITE_BY_SOLVER.values()), FINITE_BY_SOLVER
