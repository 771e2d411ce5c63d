"""The Track FMU alone, through fmpy, and its core, against analytic references and
numerical differentiation of y_ref."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fmus.common.errors import ParameterError
from fmus.track.reference import Reference, ReferenceParams, ramp, read_table
from harness import open_fmu

ROOT = Path(__file__).resolve().parents[2]
V = 120.0 / 3.6
H = 0.01
OUTPUTS = ("y_ref", "psi_ref", "psi_dot_ref")


@pytest.fixture(scope="module")
def track_fmu(built_fmus) -> Path:
    return built_fmus["Track"]


def run(track_fmu, n=1001, h=H, start_time=0.0, **params):
    """Outputs at t0 + k h, k = 0 .. n-1 (the first right after initialization)."""
    fmu = open_fmu(track_fmu, "track")
    try:
        fmu.initialize(start_time=start_time, **params)
        out = [fmu.get(*OUTPUTS)]
        for k in range(n - 1):
            fmu.slave.doStep(start_time + k * h, h)
            out.append(fmu.get(*OUTPUTS))
        assert fmu.errors() == []
    finally:
        fmu.close()
    t = start_time + np.arange(n) * h
    return t, np.array(out).T


# --- analytic references, written out here ----------------------------------------
def linear_ramps(t, ramps):
    """ramps: (t0, T, dy); y piecewise linear, ydot piecewise constant on [t0, t0 + T)."""
    y, yd = np.zeros_like(t), np.zeros_like(t)
    for t0, T, dy in ramps:
        y += dy * np.clip((t - t0) / T, 0.0, 1.0)
        yd += np.where((t >= t0) & (t < t0 + T), dy / T, 0.0)
    return y, yd, np.zeros_like(t)


def quintic_ramps(t, ramps):
    """Minimum jerk: y = dy (10 u^3 - 15 u^4 + 6 u^5), u = (t - t0)/T, with its derivatives."""
    y, yd, ydd = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for t0, T, dy in ramps:
        u = np.clip((t - t0) / T, 0.0, 1.0)
        y += dy * (10 * u**3 - 15 * u**4 + 6 * u**5)
        yd += dy * (30 * u**2 - 60 * u**3 + 30 * u**4) / T
        ydd += dy * (60 * u - 180 * u**2 + 120 * u**3) / T**2
    return y, yd, ydd


LC = [(3.0, 4.0, 3.75)]
DLC = [(3.0, 2.5, 3.5), (6.5, 2.5, -3.5)]


def test_fmpy_validate_reports_no_problem(track_fmu):
    assert validate_fmu(str(track_fmu)) == []


def test_interface(track_fmu):
    fmu = open_fmu(track_fmu, "track")
    try:
        var = fmu.var
        starts = {"t_start": 3.0, "lc_duration": 4.0, "lc_offset": 3.75, "dlc_offset": 3.5,
                  "dlc_duration": 2.5, "dlc_hold": 1.0, "v": V}
        units = {"t_start": "s", "lc_duration": "s", "lc_offset": "m", "dlc_offset": "m", "dlc_duration": "s",
                 "dlc_hold": "s", "v": "m/s", "y_ref": "m", "psi_ref": "rad", "psi_dot_ref": "rad/s"}
        for name, start in starts.items():
            assert float(var[name].start) == pytest.approx(start, rel=1e-15), name
        for name, unit in units.items():
            assert var[name].unit == unit, name
        for name in ("maneuver", "profile", "table_axis"):
            assert var[name].type == "Integer"
        assert var["table_file"].type == "String"
        # the default maneuver is the system's, the DLC (a Track run alone shows it)
        assert (var["maneuver"].start, var["profile"].start, var["table_axis"].start) == ("1", "-1", "0")
        assert all(v.description for v in fmu.md.modelVariables)
        assert [o.dependencies for o in fmu.md.outputs] == [[], [], []]
    finally:
        fmu.close()


@pytest.mark.parametrize("params, ramps, shape", [
    (dict(maneuver=0), LC, linear_ramps),  # LC default: linear
    (dict(maneuver=0, profile=1), LC, quintic_ramps),
    (dict(), DLC, quintic_ramps),  # the default maneuver, the DLC; its default profile: quintic
    (dict(maneuver=1, profile=0), DLC, linear_ramps),
    (dict(maneuver=1, t_start=1.5, dlc_offset=-2.0, dlc_duration=3.0, dlc_hold=0.5, v=25.0),
     [(1.5, 3.0, -2.0), (5.0, 3.0, 2.0)], quintic_ramps),
    (dict(maneuver=0, t_start=2.0, lc_duration=5.0, lc_offset=-3.0, v=20.0, profile=1), [(2.0, 5.0, -3.0)],
     quintic_ramps),
])
def test_outputs_match_the_analytic_path(track_fmu, params, ramps, shape):
    t, (y, psi, psi_dot) = run(track_fmu, **params)
    v = params.get("v", V)
    y0, yd0, ydd0 = shape(t, ramps)
    np.testing.assert_allclose(y, y0, atol=1e-12)
    np.testing.assert_allclose(psi, yd0 / v, atol=1e-13)
    np.testing.assert_allclose(psi_dot, ydd0 / v, atol=1e-13)
    assert y[-1] == pytest.approx(sum(dy for _, _, dy in ramps), abs=1e-12)


@pytest.mark.parametrize("params, ramps", [(dict(maneuver=0, profile=1), LC), (dict(maneuver=1), DLC)])
def test_quintic_outputs_are_the_numerical_derivatives_of_y_ref(track_fmu, params, ramps):
    t, (y, psi, psi_dot) = run(track_fmu, **params)
    # central differences on a 10 ms grid: error h^2/6 max|y'''| / v, a few 1e-6 rad
    np.testing.assert_allclose(np.gradient(y, t) / V, psi, atol=2e-5)
    # psi_dot is continuous but its slope (the jerk, 60 dy / T^3 at a ramp's ends) jumps at
    # the corners: there a central difference is off by up to h/2 * jerk / v
    corners = np.zeros_like(t, dtype=bool)
    jerk = 0.0
    for t0, T, dy in ramps:
        corners |= (np.abs(t - t0) < H / 2) | (np.abs(t - t0 - T) < H / 2)
        jerk = max(jerk, 60 * abs(dy) / T**3)
    d_psi = np.gradient(psi, t)
    np.testing.assert_allclose(d_psi[~corners], psi_dot[~corners], atol=2e-5)
    assert np.all(np.abs(d_psi[corners] - psi_dot[corners]) <= 0.5 * H * jerk / V * 1.001)
    # the DLC demands about 3.2 m/s^2 at most, within the model's 4 m/s^2
    assert np.max(np.abs(psi_dot)) * V < 4.0


def test_linear_profile_heading_and_corners(track_fmu):
    t, (y, psi, psi_dot) = run(track_fmu, maneuver=0)  # LC, linear
    slope = 3.75 / 4.0
    inside = (t > 3.0 + 1e-9) & (t < 7.0 - 1e-9)
    np.testing.assert_allclose(np.gradient(y, t)[inside][1:-1] / V, psi[inside][1:-1], atol=1e-12)
    assert psi[300] == pytest.approx(slope / V) and psi[299] == 0.0  # corners: half-open ramp [3, 7)
    assert psi[700] == 0.0 and psi[699] == pytest.approx(slope / V)
    assert np.all(psi_dot == 0.0)  # the Dirac impulses at the corners are not sampled


def test_outputs_are_valid_right_after_initialization(track_fmu):
    for t0 in (0.0, 3.0, 4.2, 6.5, 9.0):
        t, (y, psi, psi_dot) = run(track_fmu, n=1, start_time=t0, maneuver=1)
        ref = quintic_ramps(np.array([t0]), DLC)
        assert [y[0], psi[0], psi_dot[0]] == pytest.approx([ref[0][0], ref[1][0] / V, ref[2][0] / V], abs=1e-13)


# --- tables ----------------------------------------------------------------------
def test_shipped_table_pchip_and_spline(track_fmu):
    """tables/lc_quintic.csv samples the quintic LC every 0.25 s; both smooth interpolations
    go through the points and approach the analytic path."""
    y0, yd0, ydd0 = quintic_ramps(np.arange(1001) * H, LC)
    for profile, tol in ((-1, (2e-3, 2e-3, 4e-2)), (2, (1e-4, 5e-5, 1e-3))):
        t, (y, psi, psi_dot) = run(track_fmu, maneuver=2, profile=profile, table_file="tables/lc_quintic.csv")
        knots = np.arange(0, 1001, 25)
        np.testing.assert_allclose(y[knots], y0[knots], atol=1e-8)  # the points themselves (9 digits)
        np.testing.assert_allclose(y, y0, atol=tol[0])
        np.testing.assert_allclose(psi, yd0 / V, atol=tol[1])
        np.testing.assert_allclose(psi_dot, ydd0 / V, atol=tol[2])
        # kinematic consistency of the interpolant itself (PCHIP is only C1: its second
        # derivative jumps at the points, which costs the central difference there)
        np.testing.assert_allclose(np.gradient(y, t) / V, psi, atol=3e-5 if profile == 2 else 2e-4)


def test_table_in_distance_linear_from_the_working_directory(track_fmu, tmp_path, monkeypatch):
    (tmp_path / "path.csv").write_text("# distance [m], y_ref [m]\ns;y\n0;0\n40;0\n100;1.5\n160;1.5\n200;-0.5\n")
    monkeypatch.chdir(tmp_path)
    v = 20.0
    t, (y, psi, psi_dot) = run(track_fmu, n=1201, maneuver=2, profile=0, table_file="path.csv", table_axis=1, v=v)
    d = v * t
    np.testing.assert_allclose(y, np.interp(d, [0, 40, 100, 160, 200], [0, 0, 1.5, 1.5, -0.5]), atol=1e-12)
    # psi_ref = dy/dt / v = dy/dd: the slope of the table in distance
    slope = np.select([(d >= 40) & (d < 100), (d >= 160) & (d < 200)], [1.5 / 60, -2.0 / 40], 0.0)
    np.testing.assert_allclose(psi, slope, atol=1e-12)
    assert np.all(psi_dot == 0.0)
    assert y[-1] == pytest.approx(-0.5)  # held after the last point (t = 10 s)


def test_table_pchip_keeps_flat_stretches_flat(tmp_path):
    path = tmp_path / "cones.csv"
    path.write_text("t,y\n0,0\n3,0\n5,3.5\n6,3.5\n8,0\n10,0\n")
    ref = Reference(ReferenceParams(maneuver=2, table_file=str(path)))
    t = np.linspace(0, 10, 2001)
    y, psi, psi_dot = ref.at(t)
    assert np.all(y >= -1e-15) and np.all(y <= 3.5 + 1e-15)  # no overshoot
    flat = ((t <= 3) | ((t >= 5) & (t <= 6)) | (t >= 8))
    assert np.all(psi[flat] == pytest.approx(0.0, abs=1e-15))
    np.testing.assert_allclose(np.gradient(y, t)[1:-1] / V, psi[1:-1], atol=2e-4)


BAD_TABLES = [
    ("t,y\n0,0\n1,0.5\n1,1.0\n", 4, "not greater than 1 on line 3"),
    ("t,y\n0,0\n2,0.5\n1.5,1.0\n", 4, "strictly increasing"),
    ("# c\n0,0\n1,abc\n2,1\n", 3, "field 2 is not a number"),  # never the file's content
    ("0,0\n1,1,2\n", 2, "expected 2 fields"),
    ("0,0\n1\n", 2, "expected 2 fields"),
    ("0,0\n\n1,nan\n", 3, "finite"),
    ("t,y\nx,y\n0,0\n", 2, "is not a number"),
    ("0,0\n1,0\n2,0\n1.5,1\n", 4, "x = 1.5 is not greater than 2 on line 3"),  # the previous point, not the second
    ("y_ref\n0,0\n1,1\n", 1, "found 1"),  # a header has the two columns' names
    ("t,y,z\n0,0\n1,1\n", 1, "found 3"),
    ("0,0\nt,y\n1,1\n", 2, "field 1 is not a number"),  # a header only before the first point
]


@pytest.mark.parametrize("text, line, reason", BAD_TABLES)
def test_bad_table_names_the_file_and_the_line(tmp_path, text, line, reason):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ParameterError) as info:
        read_table(path)
    assert f"{path}, line {line}:" in str(info.value) and reason in str(info.value)
    assert info.value.value == str(path)  # the value is the file's name as given, else its path
    with pytest.raises(ParameterError) as info:
        read_table(path, "bad.csv")
    assert info.value.value == "bad.csv" and f"{path}, line {line}:" in str(info.value)


def test_too_short_or_missing_table(tmp_path):
    path = tmp_path / "one.csv"
    path.write_text("t,y\n0,1\n")
    with pytest.raises(ParameterError, match="at least 2 points"):
        read_table(path)
    path.write_text("t,y\n0,1\n2,3\n")  # two are enough
    x, y = read_table(path)
    assert x.tolist() == [0.0, 2.0] and y.tolist() == [1.0, 3.0]
    with pytest.raises(ParameterError, match="file not found"):
        Reference(ReferenceParams(maneuver=2, table_file="no/such/file.csv"))
    with pytest.raises(ParameterError, match="table_file = '' is invalid: is empty"):
        Reference(ReferenceParams(maneuver=2))
    with pytest.raises(ParameterError, match="table_file = '  ' is invalid: is empty"):
        Reference(ReferenceParams(maneuver=2, table_file="  "))


def test_unreadable_table_is_named(tmp_path):
    """A folder or a file that is not UTF-8: an error naming the file, not a crash."""
    latin = tmp_path / "latin.csv"
    latin.write_bytes(b"t,y\n0,0\n1,\xe9\n")
    for path, error in ((tmp_path, "IsADirectoryError"), (latin, "UnicodeDecodeError")):
        with pytest.raises(ParameterError, match=f"cannot be read \\({error}\\)") as info:
            read_table(path)
        assert info.value.name == "table_file"


def _init_errors(track_fmu, **params):
    fmu = open_fmu(track_fmu, "track")
    try:
        fmu.slave.setupExperiment(startTime=0.0)
        fmu.slave.enterInitializationMode()
        fmu.exit_initialization_despite_refusals(**params)
        with pytest.raises(Exception):
            fmu.slave.doStep(0.0, H)
        return [m for m in fmu.errors() if "initialization failed" in m]
    finally:
        fmu.close()


@pytest.mark.parametrize("text, line", [("t,y\n0,0\n2,1\n1,2\n", 4), ("0,0\n1,x\n", 2)])
def test_fmu_bad_table_fails_initialization(track_fmu, tmp_path, text, line):
    path = tmp_path / "bad_table.csv"
    path.write_text(text)
    failed = _init_errors(track_fmu, maneuver=2, table_file=str(path))
    assert failed and f"{path}, line {line}:" in failed[0] and "table_file" in failed[0], failed


@pytest.mark.parametrize("params, needle", [
    (dict(maneuver=3), "maneuver = 3"),
    (dict(profile=2), "profile = 2"),  # the spline is for tables only
    (dict(profile=5), "profile = 5"),
    (dict(lc_duration=0.0), "lc_duration = 0.0"),
    (dict(dlc_hold=-1.0), "dlc_hold = -1.0"),
    (dict(v=math.nan), "v = nan"),
    (dict(table_axis=2), "table_axis = 2"),
    (dict(maneuver=2, table_file="missing.csv"), "missing.csv"),
])
def test_fmu_bad_parameters_fail_initialization(track_fmu, params, needle):
    failed = _init_errors(track_fmu, **params)
    assert failed and needle in failed[0], failed


# --- the core's paths against the independent reference (kill the mutation run's survivors)
@pytest.mark.parametrize("maneuver, name", [(0, "LC"), (1, "DLC")])
def test_array_float_and_int_paths_are_the_independent_references(maneuver, name):
    """``Reference.at`` on the whole grid at once (the vectorised ``ramp``/``lateral`` path),
    one float at a time (the FMU's path) and at integer instants, against
    tests/independent_reference.py (LC linear, DLC quintic: the maneuvers' defaults)."""
    import independent_reference as ir
    ref = Reference(ReferenceParams(maneuver=maneuver))
    t = np.arange(1001) * H
    path = (lambda s: ir.lc_linear(s, V, **ir.LC_PATH)) if name == "LC" else \
        (lambda s: ir.dlc_quintic(s, V, **ir.DLC_PATH))
    want = np.array([path(s) for s in t]).T
    scale = np.abs(want).max(axis=1)[:, None]
    arrays = np.array(ref.at(t))
    floats = np.array([ref.at(float(s)) for s in t]).T
    assert np.all(np.abs(arrays - want) <= 1e-12 * scale) and np.all(np.abs(floats - want) <= 1e-12 * scale)
    assert np.abs(want[2]).max() > (0.05 if name == "DLC" else -1)  # the DLC's yaw rate is not trivial
    for s in (0, 4, 6, 9):  # an int takes the array path and still returns floats
        out = ref.at(s)
        assert all(type(v) is float for v in out) and out == pytest.approx(path(float(s)), abs=1e-12)


def test_reference_defaults_are_the_documented_ones():
    """docs/model.md section 6: LC from 3.0 s over 4.0 s by 3.75 m; DLC by 3.5 m over 2.5 s,
    hold 1.0 s; 120 km/h; the maneuver's default profile."""
    p = ReferenceParams()
    assert (p.maneuver, p.profile, p.t_start, p.lc_duration, p.lc_offset) == (0, -1, 3.0, 4.0, 3.75)
    assert (p.dlc_offset, p.dlc_duration, p.dlc_hold) == (3.5, 2.5, 1.0)
    assert p.v == pytest.approx(V, rel=1e-15) and (p.table_file, p.table_axis) == ("", 0)


def test_linear_table_core_slope_on_every_segment(tmp_path):
    """The core's linear table (array path): psi_ref is each segment's slope / v on [first point,
    last point): the first segment's at the first point itself, 0 at the last and before the first."""
    path = tmp_path / "zigzag.csv"
    path.write_text("0,0\n2,1\n3,-1\n5,0.5\n9,2.5\n")
    ref = Reference(ReferenceParams(maneuver=2, profile=0, table_file=str(path)))
    t = np.array([-1.0, 0.0, 1.0, 2.5, 4.0, 6.0, 9.0, 9.5])  # half-open, as the ramps: [0, 9) has a slope
    y, psi, psi_dot = ref.at(t)
    np.testing.assert_allclose(y, [0.0, 0.0, 0.5, 0.0, -0.25, 1.0, 2.5, 2.5], atol=1e-15)
    np.testing.assert_allclose(psi, np.array([0.0, 0.5, 0.5, -2.0, 0.75, 0.5, 0.0, 0.0]) / V, rtol=1e-14, atol=1e-18)
    assert np.all(psi_dot == 0.0)
    assert ref.at(1.0) == pytest.approx((0.5, 0.5 / V, 0.0), rel=1e-14)  # one float: the same table


@pytest.mark.parametrize("profile, tol", [(-1, (2e-3, 2e-3, 4e-2)), (2, (1e-4, 5e-5, 1e-3))])
def test_smooth_table_core_derivatives_approach_the_analytic_path(profile, tol):
    """The core (no FMU) on tables/lc_quintic.csv (the quintic LC every 0.25 s): y_ref, psi_ref
    and psi_dot_ref approach the analytic quintic LC (the independent reference's formula),
    within the FMU test's tolerances above."""
    import independent_reference as ir
    ref = Reference(ReferenceParams(maneuver=2, profile=profile, table_file="tables/lc_quintic.csv"))
    t = np.arange(1001) * H
    u = np.clip((t - 3.0) / 4.0, 0.0, 1.0)
    s, ds, dds = ir.quintic(u)
    inside = (t >= 3.0) & (t < 7.0)
    want = (3.75 * s, np.where(inside, 3.75 * ds / 4.0 / V, 0.0), np.where(inside, 3.75 * dds / 16.0 / V, 0.0))
    for got, w, tl in zip(ref.at(t), want, tol):
        np.testing.assert_allclose(got, w, atol=tl)
    if profile == 2:  # the C2 spline's yaw rate is held to 1e-3 of a 0.04 rad/s peak (PCHIP's only to 4e-2)
        assert np.abs(want[2]).max() > 10 * tol[2]


def test_distance_table_core(tmp_path):
    """The core (no FMU): a distance axis is converted with t = d / v."""
    path = tmp_path / "d.csv"
    path.write_text("0,0\n40,0\n100,1.5\n")
    v = 20.0
    ref = Reference(ReferenceParams(maneuver=2, profile=0, table_file=str(path), table_axis=1, v=v))
    t = np.array([1.0, 3.5, 4.0, 6.0])  # d = 20, 70, 80, 120 m
    y, psi, _ = ref.at(t)
    np.testing.assert_allclose(y, [0.0, 0.75, 1.0, 1.5], atol=1e-15)
    np.testing.assert_allclose(psi, [0.0, 1.5 / 60, 1.5 / 60, 0.0], atol=1e-15)  # dy/dd


@pytest.mark.parametrize("name", ["t_start", "lc_offset", "dlc_offset", "lc_duration", "dlc_duration", "v",
                                  "dlc_hold"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_refused(name, value):
    with pytest.raises(ParameterError) as info:
        ReferenceParams(**{name: value}).validate()
    assert info.value.name == name


def test_a_bool_is_not_a_number_of_the_path():
    for name in ("t_start", "lc_offset", "v", "dlc_hold"):
        with pytest.raises(ParameterError) as info:
            ReferenceParams(**{name: True}).validate()
        assert info.value.name == name


@pytest.mark.parametrize("name", ["lc_duration", "dlc_duration", "v"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_durations_and_speed_must_be_positive(name, value):
    with pytest.raises(ParameterError) as info:
        ReferenceParams(**{name: value}).validate()
    assert info.value.name == name
    ReferenceParams(**{name: 0.25}).validate()  # any positive value, not only those above 1


def test_the_hold_may_be_zero_not_negative():
    ReferenceParams(maneuver=1, dlc_hold=0.0).validate()
    with pytest.raises(ParameterError) as info:
        ReferenceParams(maneuver=1, dlc_hold=-1.0).validate()
    assert info.value.name == "dlc_hold"


def test_the_spline_is_for_tables_only():
    for maneuver in (0, 1):
        with pytest.raises(ParameterError, match="applies to the table") as info:
            ReferenceParams(maneuver=maneuver, profile=2).validate()
        assert info.value.name == "profile"
    ReferenceParams(maneuver=2, profile=2).validate()


def test_table_found_in_the_resources_folder(tmp_path):
    from fmus.track.reference import resolve_table
    (tmp_path / "mine.csv").write_text("0,0\n1,1\n")
    assert resolve_table("mine.csv", str(tmp_path)) == tmp_path / "mine.csv"
    # the Track's folder inside the resources (the FMU bundles it as resources/<package>/track)
    bundled = tmp_path / "fmus" / "track" / "tables" / "theirs.csv"
    bundled.parent.mkdir(parents=True)
    bundled.write_text("0,0\n1,1\n")
    assert resolve_table("tables/theirs.csv", str(tmp_path)) == bundled


def test_three_point_spline_is_the_natural_one(tmp_path):
    """With 3 points the spline profile is the natural cubic spline (not-a-knot would be the
    parabola through them): through (0, 0), (1, 1), (2, 0) it is 1.5 x - 0.5 x^3 on [0, 1]
    (second derivative 0 at the ends, -3 in the middle), 0.6875 at x = 0.5 (the parabola: 0.75)."""
    path = tmp_path / "three.csv"
    path.write_text("0,0\n1,1\n2,0\n")
    ref = Reference(ReferenceParams(maneuver=2, profile=2, table_file=str(path)))
    y, psi, psi_dot = ref.at(np.array([0.5, 1.0, 1.5]))
    assert y[0] == pytest.approx(0.6875, abs=1e-14) and psi[0] == pytest.approx((1.5 - 1.5 * 0.25) / V, rel=1e-12)
    assert psi_dot[1] == pytest.approx(-3.0 / V, rel=1e-12)
    # the last segment is the mirror image: y(1.5) = y(0.5), psi(1.5) = -psi(0.5)
    assert y[2] == pytest.approx(0.6875, abs=1e-14) and psi[2] == pytest.approx(-psi[0], rel=1e-12)


def test_ramp_refuses_an_unknown_profile():
    """``ramp`` takes the effective profile (0 linear, 1 quintic): the default (-1) and the
    spline (2) are resolved before it, so they are errors here, not a quintic by accident."""
    for bad in (-1, 2):
        with pytest.raises(ValueError, match=f"unknown profile {bad}"):
            ramp(bad, np.array([0.5]))


def test_four_point_spline_is_the_cubic_through_them(tmp_path):
    """Not-a-knot through 4 points of y = x^3 is that cubic itself (the natural spline would
    bend it straight at the ends): y, y' / v and y'' / v at 0.5 and 1.5 s."""
    path = tmp_path / "cubic.csv"
    path.write_text("0,0\n1,1\n2,8\n3,27\n")
    ref = Reference(ReferenceParams(maneuver=2, profile=2, table_file=str(path)))
    t = np.array([0.5, 1.5])
    y, psi, psi_dot = ref.at(t)
    np.testing.assert_allclose(y, t**3, rtol=1e-12)
    np.testing.assert_allclose(psi, 3 * t**2 / V, rtol=1e-12)
    np.testing.assert_allclose(psi_dot, 6 * t / V, rtol=1e-12)
