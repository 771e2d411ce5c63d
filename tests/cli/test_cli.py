"""The command line, in child processes: runs for each maneuver and strategy, one-line errors,
and a failing FMU that is named, with everything recorded until then still written."""
import json

import numpy as np
import pytest

from mockfmu import ROOT, run_cli
from takeover.engine.recorder import read_csv


@pytest.mark.parametrize("maneuver,strategy", [("LC", "step"), ("DLC", "adaptive"), ("LC", "sigmoid")])
def test_run_writes_results(tmp_path, fmus_built, maneuver, strategy):
    p = run_cli("run", "--maneuver", maneuver, "--strategy", strategy, "--out", tmp_path)
    assert p.returncode == 0, p.stderr
    assert "E (total)" in p.stdout and "T_D range" in p.stdout and "] N m" in p.stdout
    data = read_csv(tmp_path / "results.csv")
    assert list(data)[0] == "time" and len(data["time"]) == 1001 and data["time"][-1] == 10.0
    summary = json.loads((tmp_path / "results.json").read_text())
    assert summary["status"] == "ok" and summary["metrics"]["E"] > 0
    assert summary["parameters"]["Track"]["maneuver"] == {"LC": 0, "DLC": 1}[maneuver]


def test_a_run_and_a_sweep_say_when_the_step_samples_the_loop_unstably(tmp_path, fmus_built):
    """A strong arm on the wheel's rate (tests/fmus/test_sampled.py): the run completes (exit 0)
    and says so on stderr, once per player, as does results.json; a sweep over R_D counts its
    warned runs on stderr and leaves the light arm's row without one."""
    stiff = ("--set", "Q_D_delta_dot=50", "--set", "R_D=0.3")
    p = run_cli("run", *stiff, "--out", tmp_path / "run")
    assert p.returncode == 0, p.stderr
    warned = [line for line in p.stderr.splitlines() if line.startswith("takeover: warning: ")]
    assert [w.split(": ")[2] for w in warned] == ["AdasPlayer", "DriverPlayer"], p.stderr
    assert all("6.34 ms or less" in w for w in warned)
    summary = json.loads((tmp_path / "run" / "results.json").read_text())
    assert summary["status"] == "ok" and len(summary["warnings"]) == 2
    p = run_cli("sweep", "--out", tmp_path / "sweep", "--strategy", "step", "--maneuver", "LC", "--driver", "d03",
                "--grid", "Q_D_delta_dot=50", "--grid", "R_D=0.3,1", "--workers", "1", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "1 of the runs with a warning (column 'warning' of the table)" in p.stderr, p.stderr
    from takeover.study.sweep import read_table
    rows = {r["R_D"]: r for r in read_table(tmp_path / "sweep" / "table.csv")}
    assert "is unstable" in rows[0.3]["warning"] and rows[1.0]["warning"] == ""


@pytest.mark.parametrize("args,message", [
    (["run", "--set", "Vehicle.mass=1"], "Vehicle has no parameter 'mass'"),
    (["run", "--set", "Car.M=1"], "unknown component 'Car'"),
    (["run", "--strategy", "smooth"], "unknown strategy 'smooth'"),
    (["run", "--driver", "nobody"], "unknown driver 'nobody'"),
    (["run", "--system", "no/such/SystemStructure.ssd"], "file not found"),
])
def test_errors_are_one_line(fmus_built, args, message):
    p = run_cli(*args, "--no-write")
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_malformed_and_missing_fmu(tmp_path, fmus_built):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "SystemStructure.ssd").write_text("<ssd:SystemStructureDescription")
    p = run_cli("info", bad)
    assert p.returncode == 2 and "malformed XML" in p.stderr and "Traceback" not in p.stderr
    text = (ROOT / "takeover/systems/takeover/SystemStructure.ssd").read_text().replace(
        'source="resources/Arbiter.fmu"', 'source="resources/Referee.fmu"')
    for ssv in (ROOT / "takeover/systems/takeover").glob("*.ssv"):
        (tmp_path / ssv.name).write_text(ssv.read_text())
    (tmp_path / "SystemStructure.ssd").write_text(text)
    p = run_cli("run", "--system", tmp_path / "SystemStructure.ssd", "--no-write")
    assert p.returncode == 2 and "Referee.fmu not found" in p.stderr and "build_fmus.py" in p.stderr


def test_info(fmus_built):
    p = run_cli("info")
    assert p.returncode == 0
    assert "connections (28)" in p.stdout and "Arbiter.alpha" in p.stdout and "vehicle.ssv" in p.stdout


@pytest.mark.parametrize("fault,expect", [
    ("fail_at=0.5", "fmi2DoStep"),           # an error status (the step raised in the FMU)
    ("nan_at=0.5", "non-finite"),            # a NaN output
    ("raise_at=0.5", "DriverPlayer"),        # an exception in the output getter
])
def test_failing_fmu_is_named_and_results_written(tmp_path, mock_dir, fault, expect):
    out = tmp_path / "out"
    p = run_cli("run", "--system", mock_dir / "SystemStructure.ssd", "--driver", "none-needed-here",
                "--no-write")  # the mock players have no Q_D_*: the driver must be refused clearly
    assert p.returncode == 2 and "Traceback" not in p.stderr
    p = run_cli("run", "--system", mock_dir / "SystemStructure.ssd", "--set", f"DriverPlayer.{fault}",
                "--set", "Track.maneuver=1", "--out", out, *_no_driver())
    assert p.returncode == 1, p.stdout + p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert "DriverPlayer failed at t = 0.5" in line and expect in line, line
    data = read_csv(out / "results.csv")
    assert 0.4 <= data["time"][-1] <= 0.5 and np.all(np.isfinite(data["Vehicle.y"]))
    summary = json.loads((out / "results.json").read_text())
    assert summary["status"] == "failed" and summary["failure"]["component"] == "DriverPlayer"


def _no_driver():
    return ["--driver", "none"]
