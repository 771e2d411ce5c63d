"""libcosim (libcosimpy) loads our .ssp, and its fixed-step (Jacobi) trajectories equal our
master's Jacobi ordering to 1e-9 at every tick (libcosim runs in a child process)."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libcosimpy")
from harness import SCHEDULED, case_ssp  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.parametrize("case", ["system", "scheduled"])
def test_libcosim_equals_our_jacobi(runner, tmp_path, case):
    """The system as it is, and with both players on the scheduled horizon (their verified maps
    built in libcosim's process for its experiment)."""
    ssp, overrides = case_ssp(case, tmp_path)
    out = tmp_path / "libcosim.npz"
    subprocess.run([sys.executable, str(ROOT / "tests" / "libcosim_child.py"), str(ssp), "1000", str(out)],
                   check=True, timeout=300, capture_output=True)
    lc = np.load(out)
    ours = runner.run(overrides, ordering="jacobi")
    assert ours.ok
    compared = 0
    for col in ours.record.columns:
        steps = lc[col + "#step"]
        assert len(steps) >= 1000 and steps[0] == 0
        np.testing.assert_allclose(ours.record[col][steps], lc[col], rtol=0, atol=1e-9, err_msg=col)
        compared += 1
    assert compared == len(ours.record.columns) >= 15
    assert np.max(np.abs(lc["Vehicle.y"])) > 1.0
    if case == "scheduled":  # libcosim ran the scheduled players: not the receding ones of the same transition
        receding = runner.run({"strategy": SCHEDULED["strategy"]}, ordering="jacobi")
        steps = lc["DriverPlayer.T_D_nash#step"]
        assert np.abs(lc["DriverPlayer.T_D_nash"] - receding.record["DriverPlayer.T_D_nash"][steps]).max() > 0.1
