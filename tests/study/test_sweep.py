"""Sweeps: a small sweep on a real Dask scheduler and worker (separate processes, loopback),
equal to the same runs made one by one; resume; the report from its results."""
from __future__ import annotations


import numpy as np
import pytest

from dask_processes import dask_processes as start_dask
from takeover.engine.system import apply_overrides, load_system
from takeover.study.sweep import Store, Sweep, SweepError, chunks, execute, parse_grid, read_table, effective_key, run_key, run_sweep

SMALL = dict(strategies=("step", "adaptive"), maneuvers=("DLC",), drivers=("d01", "d10"))


@pytest.fixture(scope="module")
def dask_processes(fmus_built, tmp_path_factory):
    """``dask scheduler`` and one ``dask worker`` as separate processes on 127.0.0.1."""
    with start_dask(tmp_path_factory.mktemp("dask"), 1) as address:
        yield address


def test_sweep_spec_keys_and_grid():
    runs = Sweep().runs()
    assert len(runs) == 120 and len({r.key for r in runs}) == 120
    assert Sweep().runs()[7].key == runs[7].key  # deterministic
    r = runs[0]
    system = load_system()  # the key is of the parameters the run really has (issue 13, item 8)
    assert r.key == effective_key(apply_overrides(system, r.overrides), "gauss-seidel", None,
                                  system.fingerprint(), r.driver)
    grid = parse_grid(["Arbiter.k1=0.25,0.5", "t_E=7,8"])
    assert grid == {"Arbiter.k1": [0.25, 0.5], "t_E": [7, 8]}
    assert len(Sweep(**SMALL, grid=grid).runs()) == 16


def test_chunks_hold_each_run_once_one_driver_and_maneuver_each():
    runs = Sweep().runs()
    for size in (1, 4, 6, 50):
        groups = chunks(runs, size)
        flat = [r.key for g in groups for r in g]
        assert sorted(flat) == sorted(r.key for r in runs) and len(flat) == len(set(flat))
        assert all(1 <= len(g) <= size for g in groups)
        assert all(len({(r.driver, r.maneuver) for r in g}) == 1 for g in groups)
    assert len(chunks(runs, 6)) == 20  # 10 drivers x 2 maneuvers, 6 strategies each


def test_a_wrong_grid_name_or_value_is_one_error_before_any_run():
    with pytest.raises(SweepError, match="Arbiter has no parameter 'nope'"):
        Sweep(**SMALL, grid={"Arbiter.nope": [1, 2]}).runs()
    with pytest.raises(SweepError, match="Arbiter.k1: 'a' is not a valid Real"):
        Sweep(**SMALL, grid={"Arbiter.k1": ["a", "2"]}).runs()


def test_stored_results_are_not_reused_across_builds_or_systems():
    """The run key holds the system's fingerprint: another FMU build (GUID) or another
    parameter value in the .ssd/.ssv gives other keys, so a resumed sweep recomputes."""
    system = load_system()
    base = system.fingerprint()
    assert load_system().fingerprint() == base
    system.components["Vehicle"].parameters["M"].value = 1700.0
    assert system.fingerprint() != base
    system = load_system()
    system.components["Track"].model_description.guid = "another-build"
    assert system.fingerprint() != base
    overrides = Sweep().runs()[0].overrides
    assert run_key(overrides, fingerprint=base) != run_key(overrides, fingerprint=system.fingerprint())


@pytest.mark.slow
def test_sweep_on_separate_dask_processes_equals_runs_one_by_one(dask_processes, tmp_path):
    from takeover.engine.run import Runner

    sweep = Sweep(**SMALL)
    out = run_sweep(sweep, tmp_path, scheduler=dask_processes, progress=False)
    assert out.ran == 4 and out.skipped == 0 and not out.errors
    assert len(out.worker_rss_mb) == 1
    table = read_table(tmp_path / "table.csv")
    assert [r["key"] for r in table] == [s.key for s in sweep.runs()]
    with Runner() as runner:
        for spec, row in zip(sweep.runs(), table):
            m = runner.run(spec.overrides).metrics
            assert row["ok"]
            for name in ("E", "e_y", "e_psi", "beta", "T_D", "max_abs_e_y"):
                assert row[name] == m[name], name
            assert (row["T_D_min"], row["T_D_max"]) == tuple(m["T_D_range"])
            assert (row["T_A_min"], row["T_A_max"]) == tuple(m["T_A_range"])
    # resume: a second sweep into the same folder runs nothing
    again = run_sweep(sweep, tmp_path, scheduler=dask_processes, progress=False)
    assert again.ran == 0 and again.skipped == 4
    # a bigger sweep into the same folder runs only the new runs
    more = run_sweep(Sweep(strategies=("step", "adaptive", "cooperative"), maneuvers=("DLC",),
                           drivers=("d01", "d10")), tmp_path, scheduler=dask_processes, progress=False)
    assert more.ran == 2 and more.skipped == 4


def test_execute_in_process_and_report(fmus_built, tmp_path):
    """The worker function without Dask, the store, and the report from a tiny table."""
    from takeover.study.report import make_report

    store = Store(tmp_path)
    rows = []
    for spec in Sweep(strategies=("step", "cooperative", "adaptive"), maneuvers=("LC", "DLC"),
                      drivers=("d03", "d05")).runs():
        res = execute(spec.as_task())
        store.put(spec.key, res["row"], res["traces"])
        rows.append(res["row"])
    from takeover.study.sweep import write_table
    write_table(rows, tmp_path / "table.csv")
    rep = make_report(tmp_path)
    for name in ("report.md", "summary.csv", "summary.md", "cumulative_error.png", "torques_LC.png",
                 "torques_DLC.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    text = (tmp_path / "report.md").read_text()
    assert "10.64" in text and "adaptive below cooperative" in text
    # every figure the report links to was made
    import re
    for link in re.findall(r"!\[[^]]*\]\(([^)]+)\)", text):
        assert (tmp_path / link).is_file(), link
    for r in rep["summary"]:
        assert 0 <= r["n_E_mean"] <= 4
    # the verdicts recomputed from the runs themselves: for how many drivers each strategy's
    # raw error is below the other's, and the report's median paired difference
    E = {(r["maneuver"], r["strategy"], r["driver"]): r["E"] for r in rows}
    for claim in rep["claims"]:
        if claim.metric != "raw" or " below " not in claim.claim:
            continue
        better, worse = claim.claim.split(" below ")
        drivers = sorted({d for (m, s, d) in E if m == claim.maneuver})
        gain = [(E[claim.maneuver, worse, d] - E[claim.maneuver, better, d]) / abs(E[claim.maneuver, worse, d])
                for d in drivers]  # positive where the claim holds
        assert claim.n == len(drivers) and claim.holds_for == sum(x > 0 for x in gain), claim
        assert claim.median == pytest.approx(float(np.median(gain)), rel=1e-9, abs=1e-12), claim


def test_a_row_carries_the_runs_warning(fmus_built, tmp_path):
    """A sweep over R_D with a heavy weight on the wheel's rate: the strong arm's run (R_D = 0.3,
    a steering loop the 10 ms step samples unstably, tests/fmus/test_sampled.py) keeps both
    players' warning in its row, through the table and back; the light arm's row has none."""
    from takeover.study.sweep import write_table

    sweep = Sweep(strategies=("step",), maneuvers=("LC",), drivers=("d03",),
                  grid={"Q_D_delta_dot": [50.0], "R_D": [0.3, 1.0]})
    rows = [execute(spec.as_task())["row"] for spec in sweep.runs()]
    by_R = {row["R_D"]: row for row in rows}
    assert by_R[0.3]["ok"] and by_R[1.0]["ok"]
    assert by_R[0.3]["warning"].count("is unstable") == 2 and "R_D = 0.3" in by_R[0.3]["warning"]
    assert by_R[0.3]["T_D_max"] == 1000.0  # the run at the driver's saturation
    assert by_R[1.0]["warning"] == ""
    back = {row["R_D"]: row for row in read_table(write_table(rows, tmp_path / "table.csv"))}
    assert back[0.3]["warning"] == by_R[0.3]["warning"] and back[1.0]["warning"] == ""
