"""Ecos (ecospy) loads our .ssp, applies its parameter values and runs the system's DLC: its
fixed-step trajectories equal our master's Jacobi ordering to 1e-9 at every tick (Ecos runs
in a child process, with LD_LIBRARY_PATH on the venv's lib/ for ecospy's libtbb.so.12).

What Ecos lets a caller observe of a direct-feedthrough output differs from libcosim's and
our recorder's sample: Ecos transfers the outputs to the inputs right after the step, and an
output read afterwards is evaluated on the new inputs (no hook reads it in between: a
listener's pre and post see the same). The players' torques (which depend on the inputs
only) are then our values one tick later; the Arbiter's alpha, and with the scheduled horizon
the players' torques, depend on their time too and are not compared as samples: what they did
is in the Vehicle's trajectory, compared at every tick."""
import os
import subprocess
import sys
from pathlib import Path

import importlib.util

import numpy as np
import pytest

if importlib.util.find_spec("ecospy") is None:  # (not imported here: it needs libtbb on the path)
    pytest.skip("ecospy is not installed (pip install ecospy tbb)", allow_module_level=True)
from harness import SCHEDULED, case_ssp  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
VENV_LIB = Path(sys.prefix) / "lib"  # where the tbb wheel puts libtbb.so.12


def ecos_env() -> dict:
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join(p for p in (str(VENV_LIB), env.get("LD_LIBRARY_PATH")) if p)
    return env


def run_ecos(ssp: Path, n: int, out: Path, mode: str = "record"):
    return subprocess.run([sys.executable, str(ROOT / "tests" / "ecos_child.py"), str(ssp), str(n), str(out), mode],
                          env=ecos_env(), timeout=300, capture_output=True, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["system", "scheduled"])
def test_ecos_equals_our_jacobi(runner, tmp_path, case):
    """The system as it is, and with both players on the scheduled horizon (their verified maps
    built in Ecos's process for its experiment)."""
    if not (VENV_LIB / "libtbb.so.12").exists():
        pytest.skip("libtbb.so.12 is not in the venv's lib/ (pip install tbb)")
    ssp, overrides = case_ssp(case, tmp_path)
    out = tmp_path / "ecos.npz"
    result = run_ecos(ssp, 1000, out)
    assert result.returncode == 0, result.stderr
    ec = np.load(out)
    ours = runner.run(overrides, ordering="jacobi")
    assert ours.ok
    states = [c for c in ours.record.columns if c.split(".")[0] in ("Vehicle", "Track") and c in ec.files]
    assert len(states) >= 9  # the six states and the three references
    for col in states:
        assert len(ec[col]) == 1001, col
        np.testing.assert_allclose(ours.record[col][:1001], ec[col], rtol=0, atol=1e-9, err_msg=col)
    # sampled after Ecos's transfer: one tick on (a scheduled player's torque depends on its time
    # too, as the Arbiter's alpha does: what it did is in the Vehicle's trajectory, compared above)
    for col in ("AdasPlayer.T_A", "DriverPlayer.T_D") if case == "system" else ():
        np.testing.assert_allclose(ours.record[col][1:1001], ec[col][:1000], rtol=0, atol=1e-9, err_msg=col)
        assert np.ptp(ec[col]) > 0.1, col  # the torques do move
    # the system's values, not the FMUs' defaults: the DLC (out by 3.5 m and back)
    assert np.max(ec["Track.y_ref"]) == pytest.approx(3.5) and abs(ec["Track.y_ref"][-1]) < 1e-9
    if case == "scheduled":  # Ecos ran the scheduled players: not the receding ones of the same transition
        receding = runner.run({"strategy": SCHEDULED["strategy"]}, ordering="jacobi")
        assert np.abs(ec["Vehicle.delta"] - receding.record["Vehicle.delta"][:1001]).max() > 1e-2
