"""Mutation run over the model cores with cosmic-ray (``make mutation``; not part of CI).

cosmic-ray mutates the files in place, so the run works on a copy of the tree in
``.mutation/tree`` (the tracked files and the built FMUs of build/out, whose model descriptions
give the system's start values): an interrupted run never leaves a mutant in the sources.
Every mutant runs a bounded set of fast tests with ``TAKEOVER_TEST_CORES_ONLY=1`` (tests that
need FMUs built from the mutated sources are skipped; the in-process Algorithm 1 is compared
with the independent reference instead); the sessions over riccati.py and dop853.py with
``TAKEOVER_KERNEL=python`` (:func:`kernel_setting`). Results: ``.mutation/<name>.sqlite`` and the report
``.mutation/<name>.txt`` (the surviving mutants with their diffs), and the score on stdout.

    .venv/bin/python build/mutation.py                 # the cores (vehicle, data, transition, track)
    .venv/bin/python build/mutation.py --riccati       # fmus/common/riccati.py (RICCATI_TESTS)
    .venv/bin/python build/mutation.py --sampled       # fmus/common/sampled.py (SAMPLED_TESTS)
    .venv/bin/python build/mutation.py --dop853        # fmus/common/dop853.py (DOP853_TESTS)
    .venv/bin/python build/mutation.py --gainmap       # fmus/common/gainmap.py (GAINMAP_TESTS)
    .venv/bin/python build/mutation.py --gainmap --lines 35-40,170-182  # only mutants on those lines
    .venv/bin/python build/mutation.py --kernel        # fmus/common/kernel.py (KERNEL_TESTS)
    .venv/bin/python build/mutation.py --report-only   # the reports of finished sessions
    .venv/bin/python build/mutation.py --resume        # go on with the pending mutants
    .venv/bin/python build/mutation.py --rerun-survivors  # new tests/ into the copy, survivors again
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / ".mutation"
TREE = WORK / "tree"
VENV_BIN = Path(sys.executable).parent
SOCKET = WORK / "pytest.sock"
#: third-party modules the mutation tests import, loaded once by the fork server (``serve``):
#: none of the project's, which a mutant may change
PRELOAD = ["numpy", "scipy.linalg", "scipy.integrate", "scipy.interpolate", "scipy.optimize", "attrs",
           "fmpy", "fmpy.fmi2", "fmpy.validation", "pytest", "_pytest.config", "_pytest.python",
           "_pytest.assertion.rewrite", "pytest_timeout", "pygments", "xml.etree.ElementTree", "unittest"]

CORES = ["fmus/vehicle/model.py", "fmus/common/vehicle_data.py", "fmus/common/transition.py",
         "fmus/track/reference.py"]
FAST_TESTS = ["tests/fmus/test_vehicle.py", "tests/fmus/test_transition.py", "tests/fmus/test_track.py",
              "tests/fmus/test_vehicle_data_pinned.py", "tests/engine/test_independent_reference.py",
              # the reference's own interpolation check exercises no product code
              "--deselect", "tests/engine/test_independent_reference.py::test_reference_gain_interpolation_over_alpha"]
#: The bounded operator set (to keep a run near an hour on one core): of the binary operators
#: only each one's natural counterpart (+ -, * /, ** *) instead of every other operator (12
#: mutants per operator, 2/3 of all); no identity comparisons (``is``) of numbers and no
#: ``~x`` / ``not x`` for ``-x``. Regular expressions matched at the operator's name's start.
EXCLUDED_OPERATORS = [
    r"core/ReplaceBinaryOperator_(?!Add_Sub$|Sub_Add$|Mul_Div$|Div_Mul$|Pow_Mul$)",
    r"core/ReplaceComparisonOperator_\w+_(Is|IsNot)$",
    r"core/ReplaceComparisonOperator_(Is|IsNot)_",
    r"core/ReplaceUnaryOperator_USub_(Invert|Not)$",
]
#: riccati.py's session: its function-by-function tests first (4 s, most mutants end there),
#: then the solvers against the independent references, without the PyDiffGame comparison over
#: random weights (2.4 s; the same games are checked against solve_ivp and the AREs' residual)
RICCATI_TESTS = ["tests/fmus/test_riccati_core.py", "tests/fmus/test_riccati.py",
                 "--deselect", "tests/fmus/test_riccati.py::test_coupled_random_weights_match_pydiffgame"
                 ] + FAST_TESTS[4:]
#: the sampled loop's check: its own tests (those that need built FMUs skip) and the vehicle's,
#: whose exact hold it holds
SAMPLED_TESTS = ["tests/fmus/test_sampled.py", "tests/fmus/test_vehicle.py"]
#: the integrator: its own tests first (2.5 s: the tableau against scipy's and the order
#: conditions, analytic solutions, scipy's DOP853's work and steps; most mutants end there), then
#: the Riccati solvers it integrates, against solve_ivp, scipy's CARE and analytic games (as in
#: RICCATI_TESTS, without the PyDiffGame comparison over random weights and without the
#: independent reference's runs)
DOP853_TESTS = ["tests/fmus/test_dop853.py"] + RICCATI_TESTS[:4]
#: the gain maps: the interpolation's against numpy's (0.8 s), their own (against solve_ivp and
#: scipy's CARE), then the players' (without the infinite game that has no solution at alpha = 0,
#: whose map takes 20 s to refine that end down to exact pieces): 5 s in all. Bounded: not the in-process Algorithm 1 of FAST_TESTS, which
#: plays the default game, whose map test_gainmap.py checks against solve_ivp. Still about two
#: hours for the 902 mutants on the shared machine (a map is built afresh in nearly every test;
#: docs/testing.md). A test is stopped after 30 s (pytest-timeout: a mutant that keeps refining a
#: map fails, instead of running to cosmic-ray's 300 s)
GAINMAP_TESTS = ["--timeout=30", "tests/fmus/test_chebyshev.py", "tests/fmus/test_gainmap.py",
                 "tests/fmus/test_player_core.py", "--deselect", "tests/fmus/test_player_core.py::test_infinite_game_without_a_solution_at_alpha_0_names_the_adas_weights"]
#: the compiled kernel's Python side (its schedule table, the call, its settings): its own tests
#: (against the Python integration and solve_ivp; the FMU's copy skips), then the scheduled map's
#: (1.5 s and 5 s; the C source itself is not mutated: cosmic-ray mutates Python)
KERNEL_TESTS = ["--timeout=30", "tests/fmus/test_kernel.py", "tests/fmus/test_gainmap.py"]
SESSIONS = {
    "cores": (CORES, FAST_TESTS),
    "riccati": (["fmus/common/riccati.py"], RICCATI_TESTS),
    "sampled": (["fmus/common/sampled.py"], SAMPLED_TESTS),
    "dop853": (["fmus/common/dop853.py"], DOP853_TESTS),
    "gainmap": (["fmus/common/gainmap.py", "fmus/common/chebyshev.py"], GAINMAP_TESTS),
    "kernel": (["fmus/common/kernel.py"], KERNEL_TESTS),
}


def copy_tree() -> None:
    """The tracked files (as in the work tree, uncommitted changes included) and build/out."""
    if TREE.exists():
        shutil.rmtree(TREE)
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        src = ROOT / rel
        if src.is_file():
            dst = TREE / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    if not (ROOT / "build" / "out" / "Vehicle.fmu").is_file():
        sys.exit("build/out has no FMUs: run `make fmus` first")
    shutil.copytree(ROOT / "build" / "out", TREE / "build" / "out")


def pytest_command(tests: list[str]) -> str:
    """One mutant's test run: stops at the first failure; without the hypothesis plugin, which
    none of the mutation tests uses and whose import is about 1 s of every mutant's run. The
    run is a fork of the server (``serve``), which has imported numpy, scipy, fmpy and pytest
    once: a mutant's run imports only the project's modules (about 1.5 s less a mutant)."""
    return (f"{VENV_BIN / 'python'} {Path(__file__).resolve()} --client -x -q -p no:cacheprovider "
            "-p no:randomly -p no:hypothesispytest " + " ".join(tests))


def client(args: list[str]) -> int:
    """Run ``pytest args`` in a fork of the server, in this working directory; its exit code."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.connect(str(SOCKET))
        sock.sendall(json.dumps({"cwd": os.getcwd(), "args": args}).encode())
        sock.shutdown(socket.SHUT_WR)
        answer = b"".join(iter(lambda: sock.recv(4096), b""))
    return int(answer or 3)


def serve() -> None:
    """The fork server: the third-party imports once, then per request a child that runs pytest
    (stdout and stderr to /dev/null) with the modules of the tree imported afresh from disk."""
    for name in PRELOAD:
        __import__(name)
    import pytest
    SOCKET.unlink(missing_ok=True)
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as server:
        server.bind(str(SOCKET))
        server.listen(1)
        while True:
            conn, _ = server.accept()
            with conn:
                request = json.loads(b"".join(iter(lambda: conn.recv(4096), b"")))
                pid = os.fork()
                if pid == 0:
                    code = 3
                    try:
                        os.chdir(request["cwd"])
                        sys.path[0] = request["cwd"]  # as `python -m pytest` there: the tree's
                        # modules before the editable install's (the work tree's)
                        null = os.open(os.devnull, os.O_WRONLY)
                        os.dup2(null, 1)
                        os.dup2(null, 2)
                        code = int(pytest.main(request["args"]))
                    finally:
                        os._exit(code)
                _, status = os.waitpid(pid, 0)
                with contextlib.suppress(OSError):
                    conn.sendall(str(os.waitstatus_to_exitcode(status) % 256).encode())


def kernel_setting(name: str) -> dict:
    """The sessions over the Python integration (riccati.py, dop853.py) integrate in Python
    (``TAKEOVER_KERNEL=python``): build/out holds the compiled kernel, which would otherwise
    integrate the scheduled horizon in place of the mutated code. The others run the kernel
    (the gain maps' session builds its maps 5-10 times faster with it)."""
    return {"TAKEOVER_KERNEL": "python"} if name in ("riccati", "dop853") else {}


@contextlib.contextmanager
def fork_server(name: str):
    """The server (``serve``) running in the tree, for the duration of the block."""
    SOCKET.unlink(missing_ok=True)
    env = {**os.environ, "TAKEOVER_TEST_CORES_ONLY": "1", "OPENBLAS_NUM_THREADS": "1", **kernel_setting(name)}
    proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--serve"], cwd=TREE, env=env)
    try:
        for _ in range(600):
            if SOCKET.exists() or proc.poll() is not None:
                break
            time.sleep(0.1)
        if not SOCKET.exists():
            sys.exit("the fork server did not start")
        yield
    finally:
        proc.terminate()
        proc.wait()
        SOCKET.unlink(missing_ok=True)


def config(name: str) -> Path:
    modules, tests = SESSIONS[name]
    test_command = pytest_command(tests)
    path = WORK / f"{name}.toml"
    path.write_text(
        "[cosmic-ray]\n"
        f"module-path = {modules!r}\n"
        "timeout = 300.0\n"
        "excluded-modules = []\n"
        f"test-command = {test_command!r}\n\n"
        "[cosmic-ray.distributor]\n"
        'name = "local"\n\n'
        "[cosmic-ray.filters.operators-filter]\n"
        f"exclude-operators = {EXCLUDED_OPERATORS!r}\n".replace("'", '"'))
    return path


def counts(session: Path) -> dict[str, int]:
    """Outcomes of a session's mutants: killed, survived, incompetent (e.g. an exception at
    import), pending."""
    con = sqlite3.connect(session)
    try:
        rows = con.execute("SELECT r.worker_outcome, r.test_outcome FROM work_items w LEFT JOIN "
                           "work_results r ON w.job_id = r.job_id").fetchall()
    finally:
        con.close()
    out = {"killed": 0, "survived": 0, "incompetent": 0, "pending": 0, "filtered": 0}
    for worker, outcome in rows:
        if str(worker).lower() == "skipped":
            key = "filtered"
        else:
            key = "pending" if outcome is None else str(outcome).lower()
        out[key] = out.get(key, 0) + 1
    return out


def report(name: str) -> None:
    session = WORK / f"{name}.sqlite"
    if not session.is_file():
        print(f"{name}: no session")
        return
    text = subprocess.run([str(VENV_BIN / "cr-report"), str(session), "--show-pending"],
                          capture_output=True, text=True).stdout
    (WORK / f"{name}.txt").write_text(text)
    c = counts(session)
    done = c["killed"] + c["survived"]
    score = c["killed"] / done if done else float("nan")
    print(f"{name}: {sum(c.values()) - c['filtered']} mutants: {c['killed']} killed, {c['survived']} survived, "
          f"{c['incompetent']} incompetent, {c['pending']} pending, {c['filtered']} filtered out "
          f"(operator set, or --lines); score {score:.1%} "
          f"(killed / (killed + survived)); report {WORK / (name + '.txt')}")


def snapshot(name: str) -> Path:
    """Where a session keeps its modules as they were when it started (``.mutation/<name>-sources``):
    its mutants are positions in those files, so a later change to them does not move them."""
    return WORK / f"{name}-sources"


def keep_sources(name: str) -> None:
    """The session's modules, as the copy holds them at its start, into :func:`snapshot`."""
    if snapshot(name).exists():
        shutil.rmtree(snapshot(name))
    for module in SESSIONS[name][0]:
        (snapshot(name) / module).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(TREE / module, snapshot(name) / module)


def restore(name: str) -> None:
    """The mutated modules of the copy as they were at the session's start (:func:`snapshot`;
    a session from before snapshots: as they are in the work tree)."""
    for module in SESSIONS[name][0]:
        kept = snapshot(name) / module
        shutil.copy2(kept if kept.is_file() else ROOT / module, TREE / module)


def rerun(name: str, cr: str, env: dict) -> None:
    """The session's surviving mutants again, with the current tests/ copied into the tree
    (``cosmic-ray mutate-and-test`` one by one; the session itself is left as it was): the
    score after the new tests, over the same mutants of the same sources (:func:`restore`)."""
    shutil.rmtree(TREE / "tests")
    shutil.copytree(ROOT / "tests", TREE / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    restore(name)  # an interrupted run may have left a mutant in the copy
    test_command = pytest_command(SESSIONS[name][1])
    con = sqlite3.connect(WORK / f"{name}.sqlite")
    survivors = con.execute(
        "SELECT s.module_path, s.operator_name, s.occurrence, s.start_pos_row, r.diff FROM mutation_specs s "
        "JOIN work_results r ON s.job_id = r.job_id WHERE lower(r.test_outcome) = 'survived' "
        "ORDER BY s.module_path, s.start_pos_row").fetchall()
    con.close()
    c = counts(WORK / f"{name}.sqlite")
    lines, still = [], 0
    for module, operator, occurrence, row, diff in survivors:
        out = subprocess.run([cr, "mutate-and-test", module, operator, str(occurrence), test_command],
                             cwd=TREE, env=env, capture_output=True, text=True)
        outcome = json.loads(out.stdout or "{}").get("test_outcome") or "error"  # e.g. not applicable
        still += outcome == "survived"
        change = " ".join(l.strip() for l in (diff or "").splitlines()
                          if l.startswith(("+", "-")) and not l.startswith(("+++", "---")))
        lines.append(f"{outcome:9} {module}:{row} {operator} | {change}")
    (WORK / f"{name}-rerun.txt").write_text("\n".join(lines) + "\n")
    done = c["killed"] + c["survived"]
    print("\n".join(lines))
    print(f"{name}: of {c['survived']} survivors {c['survived'] - still} now killed; score "
          f"{(done - still) / done:.1%} after (was {c['killed'] / done:.1%}) over the {done} mutants run")


def line_ranges(text: str) -> list[tuple[int, int]]:
    """``"35-40,170"`` -> ``[(35, 40), (170, 170)]``: 1-based line ranges, both ends included."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        if not (lo.isdigit() and (hi.isdigit() or not hi)) or int(hi or lo) < int(lo) or int(lo) < 1:
            raise argparse.ArgumentTypeError(f"{part!r}: a line range A-B (1 <= A <= B) or a line A")
        out.append((int(lo), int(hi or lo)))
    return out


def skip_other_lines(session: Path, ranges: list[tuple[int, int]]) -> None:
    """Mark the pending mutants that start outside ``ranges`` as skipped, as the operator filter
    marks its own (cosmic-ray's rows: 1-based lines)."""
    con = sqlite3.connect(session)
    try:
        rows = con.execute("SELECT m.job_id, m.start_pos_row FROM mutation_specs m LEFT JOIN work_results r "
                           "ON m.job_id = r.job_id WHERE r.job_id IS NULL").fetchall()
        other = [(job,) for job, row in rows if not any(lo <= row <= hi for lo, hi in ranges)]
        con.executemany("INSERT INTO work_results (worker_outcome, output, test_outcome, diff, job_id) "
                        "VALUES ('SKIPPED', 'outside --lines', NULL, NULL, ?)", other)
        con.commit()
    finally:
        con.close()
    print(f"--lines: {len(rows) - len(other)} of {len(rows)} mutants on the lines asked for", flush=True)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--client"]:
        return client(argv[1:])
    if argv[:1] == ["--serve"]:
        serve()
        return 0
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--riccati", action="store_true", help="mutate fmus/common/riccati.py instead of the cores")
    ap.add_argument("--sampled", action="store_true", help="mutate fmus/common/sampled.py instead of the cores")
    ap.add_argument("--dop853", action="store_true", help="mutate fmus/common/dop853.py instead of the cores")
    ap.add_argument("--gainmap", action="store_true", help="mutate fmus/common/gainmap.py instead of the cores")
    ap.add_argument("--kernel", action="store_true", help="mutate fmus/common/kernel.py instead of the cores")
    ap.add_argument("--lines", type=line_ranges, metavar="A-B,...",
                    help="a new session's mutants on these lines of the file only (e.g. a change's lines)")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--resume", action="store_true", help="run the pending mutants of the last session")
    ap.add_argument("--rerun-survivors", action="store_true",
                    help="copy tests/ into the tree again and run the surviving mutants with them")
    args = ap.parse_args(argv)
    name = next((n for n in ("riccati", "sampled", "dop853", "gainmap", "kernel") if getattr(args, n)), "cores")
    WORK.mkdir(exist_ok=True)
    env = {**os.environ, "TAKEOVER_TEST_CORES_ONLY": "1"}
    cr = str(VENV_BIN / "cosmic-ray")
    cfg, session = WORK / f"{name}.toml", WORK / f"{name}.sqlite"
    if args.rerun_survivors:
        with fork_server(name):
            rerun(name, cr, env)
        return 0
    if args.resume:
        restore(name)  # a stopped run leaves its mutant in the copy
        with fork_server(name):
            subprocess.run([cr, "exec", str(config(name)), str(session)], cwd=TREE, env=env, check=True)
    elif not args.report_only:
        copy_tree()
        keep_sources(name)
        cfg = config(name)
        session.unlink(missing_ok=True)
        subprocess.run([cr, "init", str(cfg), str(session)], cwd=TREE, env=env, check=True)
        subprocess.run([str(VENV_BIN / "cr-filter-operators"), str(session), str(cfg)], cwd=TREE, env=env,
                       check=True)
        if args.lines:
            skip_other_lines(session, args.lines)
        with fork_server(name):
            base = subprocess.run([cr, "baseline", str(cfg)], cwd=TREE, env=env)
            if base.returncode != 0:
                sys.exit("the baseline (unmutated) test run fails: fix the tests first")
            subprocess.run([cr, "exec", str(cfg), str(session)], cwd=TREE, env=env, check=True)
    report(name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
