"""Issue 13, items 2-10: untrusted archives, temp folders, references, ranges, time grids,
signals, the sweep store, outputs, numerics. Each test names its item; every CLI case must
give one line on stderr, no traceback, and the exit status the issue asks for."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from reliability_tally import tally
from takeover import cli
from takeover.engine.system import SystemDescriptionError, check_archive, load_system, open_system

ROOT = Path(__file__).resolve().parents[2]
SYSTEM = ROOT / "takeover" / "systems" / "takeover"
OUT = ROOT / "build" / "out"


def _cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err, cap.err
    return code, cap.out, cap.err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def _child(*argv, env=None, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "takeover", *map(str, argv)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _env(tmp: Path, **extra) -> dict:
    env = dict(os.environ, TMPDIR=str(tmp), **extra)
    return env


def _ssp_with(path: Path, replace: dict[str, bytes] = {}, extra: dict[str, bytes] = {}) -> Path:
    with zipfile.ZipFile(OUT / "takeover.ssp") as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, replace.get(info.filename, src.read(info)))
        for name, data in extra.items():
            dst.writestr(name, data)
    return path


# ------------------------------------------------------------------ 2. zip bombs
def _fmu_with_zeros(path: Path, mb: int) -> Path:
    with zipfile.ZipFile(OUT / "Arbiter.fmu") as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr("resources/zeros.bin", bytes(mb * 2 ** 20))
    return path


def test_2_a_zip_bomb_is_refused_from_the_central_directory(tmp_path, monkeypatch):
    bomb = _fmu_with_zeros(tmp_path / "bomb.fmu", 20)  # 20 MB of zeros in about 20 KB
    with pytest.raises(SystemDescriptionError, match=r"zeros.bin' is compressed \d+:1, over the limit of 200:1"):
        check_archive(bomb)
    monkeypatch.setenv("TAKEOVER_ZIP_MAX_RATIO", "1e6")  # the user may raise the limit
    assert "resources/zeros.bin" in check_archive(bomb)
    monkeypatch.setenv("TAKEOVER_ZIP_MAX_MB", "10")
    with pytest.raises(SystemDescriptionError, match=r"would extract to 2\d MB, over the limit of 10 MB"):
        check_archive(bomb)
    monkeypatch.setenv("TAKEOVER_ZIP_MAX_MB", "512")
    monkeypatch.setenv("TAKEOVER_ZIP_MAX_MEMBERS", "5")
    with pytest.raises(SystemDescriptionError, match="members, over the limit of 5"):
        check_archive(bomb)
    tally("13.2 zip bombs (central directory)", 3)


def test_2_a_header_that_lies_stops_the_extraction_and_removes_it(tmp_path):
    from takeover.engine.archive import extract
    liar = _fmu_with_zeros(tmp_path / "liar.fmu", 3)
    data = bytearray(liar.read_bytes())
    # declare 1000 bytes for zeros.bin in its central-directory entry (the data holds 3 MB)
    at = data.rfind(b"resources/zeros.bin") - 46
    assert data[at:at + 4] == b"PK\x01\x02"
    data[at + 24:at + 28] = (1000).to_bytes(4, "little")
    liar.write_bytes(bytes(data))
    into = tmp_path / "into"
    with pytest.raises(SystemDescriptionError, match="liar.fmu"):
        extract(liar, into)
    assert not into.exists()
    tally("13.2 zip bombs (lying header)")


def test_2_an_ssp_bomb_and_a_corrupt_last_member_leave_nothing_in_the_temp_dir(tmp_path, capsys, monkeypatch):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    bomb = _ssp_with(tmp_path / "bomb.ssp", extra={"resources/zeros.bin": bytes(8 * 2 ** 20)})
    code, _, err = _cli(capsys, "info", bomb)
    assert code == 2 and "bomb.ssp" in _one_line(err) and "compressed" in err
    corrupt = _ssp_with(tmp_path / "corrupt.ssp", extra={"zz-last.bin": os.urandom(200_000)})
    data = bytearray(corrupt.read_bytes())
    at = data.rfind(b"zz-last.bin") + 2000  # inside the last member's data, in its local entry
    first = data.find(b"zz-last.bin")
    data[first + 1000:first + 1100] = bytes(100)
    corrupt.write_bytes(bytes(data))
    code, _, err = _cli(capsys, "info", corrupt)
    assert code == 2 and "corrupt.ssp" in _one_line(err), err
    assert list(tmp.iterdir()) == []
    assert at > 0
    tally("13.2 zip bombs (.ssp, partial extraction removed)", 2)


# ------------------------------------------------------------------ 3. temp folders
def test_3_info_and_run_on_an_ssp_leave_no_temp_folder(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    for argv in (["info", OUT / "takeover.ssp"],
                 ["run", "--system", OUT / "takeover.ssp", "--stop-time", "0.2", "--no-write", "--quiet"]):
        p = _child(*argv, env=_env(tmp))
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert list(tmp.iterdir()) == [], list(tmp.iterdir())
        tally("13.3 temp folders removed (exit)")


def test_3_the_next_start_removes_the_folders_a_sigkilled_run_left(tmp_path):
    """SIGKILL runs no code: the killed run's folders (named with its PID) stay until the next
    start of the command line, which removes them; folders of live processes, another name, a
    symbolic link and what it points to are left alone."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    p = _child("run", "--system", OUT / "takeover.ssp", "--stop-time", "3600", "--no-write", "--quiet",
               env=_env(tmp))
    deadline = time.time() + 60
    while time.time() < deadline and p.poll() is None and not any(tmp.glob(f"takeover-DriverPlayer.pid{p.pid}-*")):
        time.sleep(0.2)
    p.kill()
    p.communicate(timeout=60)
    left = sorted(tmp.glob(f"takeover-*.pid{p.pid}-*"))
    assert len(left) >= 2 and any(f.name.startswith("takeover-ssp.") for f in left), left  # the .ssp, FMUs
    live = tmp / f"takeover-ssp.pid{os.getpid()}-abcd1234"  # this test's own PID: alive
    other = tmp / "takeover-notes"
    target = tmp_path / "elsewhere"
    for folder in (live, other, target):
        folder.mkdir()
    link = tmp / f"takeover-ssp.pid{p.pid}-link0000"  # a dead PID, but a link
    link.symlink_to(target)
    q = _child("info", OUT / "takeover.ssp", env=_env(tmp))
    _, err = q.communicate(timeout=120)
    assert q.returncode == 0, err
    assert sorted(tmp.iterdir()) == sorted([live, other, link]), sorted(tmp.iterdir())
    assert target.is_dir()
    tally("13.3 temp folders of a SIGKILLed run removed at the next start", len(left))
    tally("13.3 temp folders of live processes, others, links kept", 3)


def test_3_messages_name_the_ssp_and_its_member_not_the_temp_path(tmp_path, capsys):
    broken = _ssp_with(tmp_path / "broken.ssp", replace={"SystemStructure.ssd": b"<ssd:System"})
    code, _, err = _cli(capsys, "info", broken)
    line = _one_line(err)
    assert code == 2 and f"{broken}!SystemStructure.ssd: malformed XML" in line and "takeover-ssp" not in line, line
    code, out, _ = _cli(capsys, "info", OUT / "takeover.ssp")
    assert code == 0 and f"{OUT / 'takeover.ssp'}!resources/Track.fmu" in out and "takeover-ssp" not in out
    tally("13.3 messages name the .ssp member")


# ------------------------------------------------------------------ 4. escaping references
def _copy(tmp: Path) -> Path:
    folder = tmp / "system"
    shutil.copytree(SYSTEM, folder)
    return folder


@pytest.mark.parametrize("old,new,what", [
    ('source="resources/Arbiter.fmu"', 'source="../../x.fmu"', "component source '../../x.fmu' points outside"),
    ('source="resources/Arbiter.fmu"', f'source="{OUT / "Arbiter.fmu"}"', "points outside"),
    ('source="transition.ssv"', 'source="../transition.ssv"', "ParameterBinding source '../transition.ssv' points outside"),
])
def test_4_references_out_of_the_system_folder_are_refused(tmp_path, old, new, what, monkeypatch):
    folder = _copy(tmp_path)
    (tmp_path / "transition.ssv").write_text((folder / "transition.ssv").read_text())
    ssd = folder / "SystemStructure.ssd"
    assert old in ssd.read_text()
    ssd.write_text(ssd.read_text().replace(old, new, 1))
    with pytest.raises(SystemDescriptionError, match=what):
        load_system(folder)
    monkeypatch.setenv("TAKEOVER_ALLOW_EXTERNAL_FILES", "1")  # allowed explicitly: read
    try:
        load_system(folder)
    except SystemDescriptionError as e:
        assert "points outside" not in str(e)
    tally("13.4 escaping references refused")


def test_4_an_ssd_in_an_ssp_cannot_load_an_fmu_from_outside(tmp_path, capsys):
    ssd = zipfile.ZipFile(OUT / "takeover.ssp").read("SystemStructure.ssd").decode()
    evil = ssd.replace('source="resources/Arbiter.fmu"', f'source="../../../..{OUT / "Arbiter.fmu"}"', 1)
    assert evil != ssd
    code, _, err = _cli(capsys, "info", _ssp_with(tmp_path / "evil.ssp", replace={"SystemStructure.ssd": evil.encode()}))
    assert code == 2 and "points outside" in _one_line(err) and "evil.ssp" in err
    tally("13.4 escaping references refused")


def test_4_a_table_file_outside_is_refused_and_no_content_is_echoed(tmp_path, capsys, monkeypatch):
    secret = tmp_path / "secret.txt"
    secret.write_text("root:x:0:0:the-secret-line\n")
    out = tmp_path / "r"
    code, _, err = _cli(capsys, "run", "--set", f"Track.table_file={secret}", "--set", "Track.maneuver=2",
                        "--out", out, "--quiet")
    assert code == 2 and "outside" in _one_line(err) and "the-secret-line" not in err
    monkeypatch.setenv("TAKEOVER_ALLOW_EXTERNAL_FILES", "1")
    code, _, err = _cli(capsys, "run", "--set", f"Track.table_file={secret}", "--set", "Track.maneuver=2",
                        "--out", out, "--quiet")
    assert code == 2 and "expected 2 fields" in err and "the-secret-line" not in err, err
    assert not (out / "results.json").exists()
    tally("13.4 file content never echoed", 2)


# ------------------------------------------------------------------ 5. ranges
@pytest.mark.parametrize("override,problem", [
    ("strategy=4294967296", "does not fit a 32-bit FMI Integer"),
    ("Track.maneuver=4294967296", "does not fit a 32-bit FMI Integer"),
    ("solver=7", "above the FMU's max"),
    ("M=1_600", "'1_600' is not a valid Real"),
    ("M=\u0661\u0666\u0660\u0660", "is not a valid Real"),  # Arabic-Indic digits
    ("Track.maneuver=\u0661", "is not a valid Integer"),
])
def test_5_set_values_are_checked_against_the_model_description(override, problem, capsys, tmp_path):
    code, _, err = _cli(capsys, "run", "--set", override, "--out", tmp_path / "r", "--quiet")
    assert code == 2 and problem in _one_line(err), err
    tally("13.5 ranges (--set)")


def test_5_the_same_check_for_the_grid_the_ssv_and_the_python_api(tmp_path):
    from takeover.engine.run import Runner
    from takeover.study.sweep import Sweep, SweepError, parse_grid
    with pytest.raises(SweepError, match="solver = 4294967296 does not fit a 32-bit"):
        Sweep(strategies=("step",), maneuvers=("LC",), drivers=("d01",),
              grid=parse_grid(["solver=4294967296"])).runs()
    system = load_system()
    from takeover.engine.system import apply_overrides
    for bad in ({"strategy": 2 ** 32}, {"Track.maneuver": 2.5}, {"Vehicle.M": True}, {"Arbiter.strategy": -1}):
        with pytest.raises(SystemDescriptionError):
            apply_overrides(system, bad)
    folder = _copy(tmp_path)
    ssv = folder / "vehicle.ssv"
    text = ssv.read_text()
    ssv.write_text(text.replace('value="1600.0"', 'value="1_600"'))
    with pytest.raises(SystemDescriptionError, match="'1_600' is not a valid Real"):
        load_system(folder)
    line = next(l for l in text.splitlines() if 'name="M"' in l)
    ssv.write_text(text.replace(line, line + "\n" + line.replace("1600.0", "1700.0")))
    with pytest.raises(SystemDescriptionError, match="parameter M is given twice"):
        load_system(folder)
    assert Runner  # the Runner goes through apply_overrides too (test_master)
    tally("13.5 ranges (grid, .ssv, API)", 7)


# ------------------------------------------------------------------ 6. time grids
@pytest.mark.parametrize("value,problem", [
    ("inf", "not a finite number"), ("nan", "not a finite number"), ("--", "expected one argument"),
    ("-1", "at least one step"), ("1e7", "over the limit"), ("abc", "not a number of seconds"),
])
def test_6_stop_time_is_one_line_naming_the_option(value, problem, capsys, tmp_path):
    arg = f"--stop-time={value}" if value == "--" else None
    argv = ["run", arg] if arg else ["run", "--stop-time", value]
    code, _, err = _cli(capsys, *argv, "--out", tmp_path / "r", "--quiet")
    line = _one_line(err)
    assert code == 2 and "--stop-time" in line and (problem in line or value == "--"), line
    tally("13.6 time grids (--stop-time)")


@pytest.mark.parametrize("attr,value,problem", [
    ("baseStepSize", "1e-12", "between 1e-9 s and 3600 s"),
    ("stopTime", "abc", "'abc' is not a valid Real"),
    ("stopTime", "0.001", "less than one step"),
    ("baseStepSize", "1e400", "between 1e-9 s and 3600 s"),
])
def test_6_default_experiment_is_checked(tmp_path, capsys, attr, value, problem):
    folder = _copy(tmp_path)
    ssd = folder / "SystemStructure.ssd"
    text = ssd.read_text()
    import re
    new = re.sub(rf'{attr}="[^"]*"', f'{attr}="{value}"', text, count=1)
    assert new != text
    ssd.write_text(new)
    code, _, err = _cli(capsys, "run", "--system", folder, "--no-write", "--quiet")
    line = _one_line(err)
    assert code == 2 and "SystemStructure.ssd" in line and problem in line, line
    tally("13.6 time grids (DefaultExperiment)")


def test_6_an_hour_fits_the_record_and_its_size_is_what_it_writes():
    from takeover.engine.run import time_grid
    system = load_system()
    assert time_grid(system, 3600.0) == (0, 360_000)
    with pytest.raises(SystemDescriptionError, match="over the limit of 2048 MB"):
        time_grid(system, 1e7)
    tally("13.6 time grids (long runs)")


# ------------------------------------------------------------------ 7. signals
@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_7_a_signal_stops_the_run_writes_what_it_has_and_exits_128_plus(tmp_path, sig, status):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "r"
    p = _child("run", "--stop-time", "3600", "--out", out, "--quiet", env=_env(tmp))  # a minute of stepping
    deadline = time.time() + 60
    while time.time() < deadline and p.poll() is None:
        time.sleep(0.5)
        # the FMUs are loaded once the extracted folders exist; give the run a moment after
        if any(tmp.glob("takeover-DriverPlayer.pid*")):
            time.sleep(3.0)
            break
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == status, err
    assert "Traceback" not in err and "Fatal" not in err and f"interrupted ({sig.name})" in err, err
    assert (out / "results.json").exists(), err
    summary = json.loads((out / "results.json").read_text())  # what was recorded (if the signal
    assert summary["status"] == "failed", err  # came while the FMUs loaded, no tick: an empty record)
    assert summary["failure"]["reason"].startswith(f"interrupted ({sig.name}")
    assert list(tmp.iterdir()) == [], list(tmp.iterdir())  # item 3: SIGTERM/Ctrl-C clean up too
    tally("13.7 signals: interrupted, partial results, 128+n")


# ------------------------------------------------------------------ 8. the sweep store
def _store_with_one(tmp_path):
    from takeover.study.sweep import Store
    store = Store(tmp_path, warn=WARNINGS.append)
    store.put("k1", {"key": "k1", "E": 1.5, "ok": True}, {"time": np.arange(3.0)})
    store.put("k2", {"key": "k2", "E": 2.5, "ok": True}, {"time": np.arange(4.0)})
    return store


WARNINGS: list = []


@pytest.mark.parametrize("damage", ["empty", "list", "edited", "truncated-npz", "wrong-key", "no-npz", "garbage"])
def test_8_a_damaged_stored_run_is_set_aside_with_a_warning_and_redone(tmp_path, damage):
    store = _store_with_one(tmp_path)
    assert store.done() == {"k1", "k2"}
    js, npz = store.runs / "k1.json", store.runs / "k1.npz"
    if damage == "empty":
        js.write_text("")
    elif damage == "list":
        js.write_text("[]")
    elif damage == "edited":
        js.write_text(js.read_text().replace("1.5", "0.5"))
    elif damage == "truncated-npz":
        npz.write_bytes(npz.read_bytes()[:50])
    elif damage == "wrong-key":
        shutil.copy(store.runs / "k2.json", js)
    elif damage == "no-npz":
        npz.unlink()
    else:
        js.write_bytes(os.urandom(64))
    WARNINGS.clear()
    assert store.done() == {"k2"}
    assert len(WARNINGS) == 1 and "k1" in WARNINGS[0] and "redone" in WARNINGS[0]
    assert not js.exists() and any((store.runs / "damaged").iterdir())
    store.put("k1", {"key": "k1", "E": 1.5, "ok": True}, {"time": np.arange(3.0)})  # redone
    assert store.done() == {"k1", "k2"} and store.row("k1")["E"] == 1.5
    tally("13.8 sweep store: damaged run set aside")


def test_8_the_key_is_of_what_runs_and_the_row_says_what_ran():
    from takeover.study.sweep import Sweep
    runs = Sweep(strategies=("step", "cooperative"), maneuvers=("LC",), drivers=("d01",),
                 grid={"strategy": [2]}).runs()
    assert len(runs) == 1 and runs[0].strategy == "cooperative" and runs[0].grid == {"strategy": 2}
    plain = Sweep(strategies=("cooperative",), maneuvers=("LC",), drivers=("d01",)).runs()
    assert plain[0].key == runs[0].key  # the same parameters: the same stored run, never another's
    tally("13.8 sweep store: effective keys")


# ------------------------------------------------------------------ 9. outputs
def test_9_a_bad_out_is_found_before_the_run(tmp_path, capsys):
    afile = tmp_path / "file"
    afile.write_text("x")
    for out, problem in ((afile, "exists and is not a folder"), (afile / "sub", "cannot write there")):
        t = time.perf_counter()
        code, stdout, err = _cli(capsys, "run", "--out", out, "--quiet")
        assert code == 2 and problem in _one_line(err) and "steps of" not in stdout, err
        assert time.perf_counter() - t < 20
        tally("13.9 outputs checked first")


def test_9_a_folder_held_by_a_live_run_is_refused(tmp_path, capsys):
    from takeover.engine.fileio import claim_folder
    with claim_folder(tmp_path / "r"):
        code, _, err = _cli(capsys, "run", "--out", tmp_path / "r", "--quiet", "--stop-time", "0.1")
        assert code == 2 and "another run is writing there" in _one_line(err)
    code, _, err = _cli(capsys, "run", "--out", tmp_path / "r", "--quiet", "--stop-time", "0.1")
    assert code == 0, err  # released
    tally("13.9 outputs locked")


def test_9_result_files_have_the_umask_permissions(tmp_path):
    out = tmp_path / "r"
    code = "import os, sys; os.umask(0o022); from takeover import cli; sys.exit(cli.main(sys.argv[1:]))"
    p = subprocess.run([sys.executable, "-c", code, "run", "--stop-time", "0.1", "--out", str(out), "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    for name in ("results.csv", "results.json"):
        assert (out / name).stat().st_mode & 0o777 == 0o644, name
    tally("13.9 outputs: umask permissions")


# ------------------------------------------------------------------ 10. numerics and resources
def test_10_infinite_metrics_are_a_failure(capsys, tmp_path):
    code, _, err = _cli(capsys, "run", "--set", "Vehicle.delta_dot0=1e200", "--out", tmp_path / "r",
                        "--quiet", "--stop-time", "0.5")
    assert code == 1 and "is not finite" in err, err
    assert json.loads((tmp_path / "r" / "results.json").read_text())["status"] == "failed"
    tally("13.10 non-finite metrics fail")


@pytest.mark.parametrize("override,name", [("v=1e6", "parameter v = 1000000.0"),
                                           ("Js=1e-9", "parameter Js = 1e-09")])
def test_10_stiff_vehicle_data_fails_fast_naming_the_parameter(override, name, capsys, tmp_path):
    t = time.perf_counter()
    code, _, err = _cli(capsys, "run", "--set", override, "--out", tmp_path / "r", "--quiet")
    assert code == 2 and name in err and "too stiff" in err, err
    assert time.perf_counter() - t < 30  # it used to take about 50 s and blame solver = 0
    tally("13.10 stiff data named at once")


def test_10_a_huge_grid_is_refused_before_it_is_built(monkeypatch):
    from takeover.study.sweep import Sweep, SweepError
    values = list(range(10 ** 6))
    t = time.perf_counter()
    with pytest.raises(SweepError, match="over the limit of 100000"):
        Sweep(grid={"Arbiter.k1": values, "Arbiter.k2": values}).runs()
    assert time.perf_counter() - t < 10
    monkeypatch.setenv("TAKEOVER_MAX_RUNS", "x")
    with pytest.raises(SweepError, match="TAKEOVER_MAX_RUNS"):
        Sweep(grid={"Arbiter.k1": [1]}).runs()
    tally("13.10 huge grid refused", 2)


def test_10_a_fifo_as_a_system_file_is_refused_not_waited_on(tmp_path, capsys):
    fifo = tmp_path / "SystemStructure.ssd"
    os.mkfifo(fifo)
    ssp = tmp_path / "x.ssp"
    os.mkfifo(ssp)
    for argv in (["info", fifo], ["info", ssp], ["run", "--system", tmp_path, "--no-write"]):
        code, _, err = _cli(capsys, *argv)
        assert code == 2 and "not a regular file" in _one_line(err), err
        tally("13.10 FIFO refused")
