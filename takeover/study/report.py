"""The study's report: comparison table, bar chart, torque plots, Markdown beside the paper.

From a sweep's results folder (``table.csv`` and ``runs/``, :mod:`takeover.study.sweep`):

* ``summary.csv`` / ``summary.md``: per maneuver and strategy, the mean and standard
  deviation over drivers of the **normalised** cumulative error (docs/model.md section 7: for each
  driver and maneuver every term is divided by its largest value over the strategies, so
  each term is in [0, 1] and the total in [0, 4]), its four terms, the raw error and the
  driver's torque range;
* ``cumulative_error.png``: the paper's Fig. "Cumulative error with different transitions"
  (bars: mean over drivers, error bars: standard deviation over drivers);
* ``torques_LC.png``, ``torques_DLC.png``: driver and ADAS torque of one driver per strategy;
* ``report.md``: the paper's claims tested over the drivers (:mod:`takeover.study.claims`:
  how many drivers each holds for, a paired Wilcoxon test, the median paired difference with
  a bootstrap interval, on the raw and the normalised error; torque ranges inside the
  takeover window and over the whole run).

A sweep over a parameter grid gets one figure set per grid point, its file names and
titles labelled with the point's values (``cumulative_error_Arbiter.k1=0.5.png``).

The standard deviation is the sample one (ddof = 1) over the drivers.
"""
from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from fmus.common.transition import STRATEGIES

from ..engine.metrics import TERMS, normalise
from . import claims as _claims
from . import profiles as _profiles
from .sweep import ID_COLUMNS, METRIC_COLUMNS, TAIL_COLUMNS, Store, read_table

MANEUVER_ORDER = ("LC", "DLC")
#: docs/model.md section 7: the paper's headline figures
PAPER = {
    "dlc_coop_vs_step": 10.64,   # % below step
    "dlc_adaptive_vs_coop": 14.44,  # % further below
    "T_D_range": {("LC", "step"): (-2.0, 1.9), ("LC", "adaptive"): (-0.9, 0.9),
                  ("DLC", "step"): (-3.2, 2.1), ("DLC", "adaptive"): (-1.8, 1.0)},
}


class ReportError(ValueError):
    pass


def _grid_columns(rows) -> list[str]:
    skip = set(ID_COLUMNS) | set(METRIC_COLUMNS) | set(TAIL_COLUMNS)
    return [k for k in rows[0] if k not in skip] if rows else []


def normalised_rows(rows: Sequence[dict]) -> list[dict]:
    """Each ok row with ``n_<term>`` and ``n_E``: normalised across the strategies of its
    (maneuver, driver, grid point)."""
    grid = _grid_columns(rows)
    groups: dict = defaultdict(dict)
    for r in rows:
        if r.get("ok", True):
            groups[(r["maneuver"], r["driver"], *[r[g] for g in grid])][r["strategy"]] = r
    out = []
    for group in groups.values():
        norm = normalise({s: {t: r[t] for t in TERMS} for s, r in group.items()})
        for s, r in group.items():
            out.append({**r, **{f"n_{t}": norm[s][t] for t in TERMS}, "n_E": norm[s]["E"]})
    return out


def summary(rows: Sequence[dict]) -> list[dict]:
    """Per (maneuver, grid point, strategy): mean and std over drivers."""
    grid = _grid_columns(rows)
    nrows = normalised_rows(rows)
    groups: dict = defaultdict(list)
    for r in nrows:
        groups[(r["maneuver"], tuple(r[g] for g in grid), r["strategy"])].append(r)

    def order(key):
        m, g, s = key
        return (MANEUVER_ORDER.index(m) if m in MANEUVER_ORDER else 9, g, STRATEGIES.index(s))

    out = []
    for key in sorted(groups, key=order):
        m, g, s = key
        rs = groups[key]
        row = {"maneuver": m, **dict(zip(grid, g)), "strategy": s, "n_drivers": len(rs)}
        for name in ["n_E"] + [f"n_{t}" for t in TERMS] + ["E"]:
            v = np.array([r[name] for r in rs], float)
            row[f"{name}_mean"] = float(v.mean())
            row[f"{name}_std"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
        row["T_D_min_mean"] = float(np.mean([r["T_D_min"] for r in rs]))
        row["T_D_max_mean"] = float(np.mean([r["T_D_max"] for r in rs]))
        row["T_D_min"] = float(min(r["T_D_min"] for r in rs))
        row["T_D_max"] = float(max(r["T_D_max"] for r in rs))
        out.append(row)
    # change against step, per maneuver and grid point
    step = {(r["maneuver"], tuple(r[g] for g in grid)): r for r in out if r["strategy"] == "step"}
    for r in out:
        ref = step.get((r["maneuver"], tuple(r[g] for g in grid)))
        r["vs_step_pct"] = 100.0 * (r["n_E_mean"] / ref["n_E_mean"] - 1.0) if ref else float("nan")
    return out


def _write_csv(path: Path, rows: Sequence[dict]) -> Path:
    cols = list(rows[0]) if rows else []
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def markdown_table(summ: Sequence[dict], grid: Sequence[str] = ()) -> str:
    head = (["maneuver"] + list(grid) + ["strategy", "drivers", "E norm (mean ± sd)", "vs step",
            "e_y", "e_psi", "beta", "T_D", "E raw (mean)", "T_D range (mean min, max)"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in summ:
        cells = [r["maneuver"], *[str(r[g]) for g in grid], r["strategy"], str(r["n_drivers"]),
                 f"{r['n_E_mean']:.3f} ± {r['n_E_std']:.3f}",
                 "—" if r["strategy"] == "step" else f"{r['vs_step_pct']:+.1f} %",
                 *[f"{r[f'n_{t}_mean']:.3f}" for t in TERMS], f"{r['E_mean']:.3f}",
                 f"[{r['T_D_min_mean']:.2f}, {r['T_D_max_mean']:.2f}]"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bar_chart(summ: Sequence[dict], path: Path, label: str = "") -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mans = [m for m in MANEUVER_ORDER if any(r["maneuver"] == m for r in summ)]
    strategies = [s for s in STRATEGIES if any(r["strategy"] == s for r in summ)]
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    width = 0.8 / max(len(mans), 1)
    x = np.arange(len(strategies))
    for i, m in enumerate(mans):
        by = {r["strategy"]: r for r in summ if r["maneuver"] == m}
        means = [by[s]["n_E_mean"] if s in by else np.nan for s in strategies]
        sds = [by[s]["n_E_std"] if s in by else 0 for s in strategies]
        ax.bar(x + (i - (len(mans) - 1) / 2) * width, means, width, yerr=sds, capsize=3,
               label={"LC": "lane change", "DLC": "double lane change"}.get(m, m))
    ax.set_xticks(x, strategies)
    ax.set_ylabel("normalised cumulative error (0 ... 4)")
    ax.set_title("Cumulative error with different transitions (mean ± sd over drivers)"
                 + (f"\n{label}" if label else ""), fontsize=10)
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def torque_plot(store: Store, rows: Sequence[dict], driver: str, maneuver: str, path: Path,
                window: tuple[float, float], label: str = "") -> Optional[Path]:
    """Driver and ADAS torque of one driver, one panel per strategy run (no empty panels)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sel = {r["strategy"]: r for r in rows if r["driver"] == driver and r["maneuver"] == maneuver}
    strategies = [s for s in STRATEGIES if s in sel]
    if not strategies:
        return None
    cols = min(3, len(strategies))
    nrows = -(-len(strategies) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.7 * cols, 2.75 * nrows + 0.4), sharex=True,
                             sharey=True, squeeze=False)
    for ax, s in zip(axes.ravel(), strategies):
        tr = store.traces(sel[s]["key"])
        ax.plot(tr["time"], tr["DriverPlayer.T_D"], label="driver T_D")
        ax.plot(tr["time"], tr["AdasPlayer.T_A"], label="ADAS T_A")
        ax.axvspan(*window, color="0.9", zorder=0)
        ax.set_title(s)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(strategies):]:
        ax.remove()
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("torque [N m]")
    axes.ravel()[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"Steering torques, driver {driver}, {maneuver} (grey: takeover window)"
                 + (f"; {label}" if label else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------ grid points
def grid_points(rows: Sequence[dict]) -> list[dict]:
    """The distinct grid points of the rows (``[{}]`` without a grid), in order of first run."""
    grid = _grid_columns(rows)
    points = list(dict.fromkeys(tuple(r[g] for g in grid) for r in rows))
    return [dict(zip(grid, p)) for p in points]


def _label(point: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in point.items())


def _suffix(point: dict) -> str:
    return "".join(f"_{k}={v}" for k, v in point.items()).replace("/", "-")


def _takeover_window(point: dict) -> tuple[float, float]:
    """``(t_S, t_E)`` of a grid point: the grid's value where it sets them, else the system's."""
    from ..engine.system import load_system

    values = {}
    for name in ("t_S", "t_E"):
        for key, v in point.items():
            if key == name or key.endswith("." + name):
                values[name] = float(v)
    if len(values) < 2:
        params = load_system().components["Arbiter"].parameters
        for name in ("t_S", "t_E"):
            values.setdefault(name, float(params[name].value))
    return values["t_S"], values["t_E"]


def _window_range(store: Store, window: tuple[float, float]):
    """row -> (min, max) of the driver's torque for t_S <= t < t_E, from the stored traces."""
    def of(row):
        tr = store.traces(row["key"])
        inside = (tr["time"] >= window[0]) & (tr["time"] < window[1])
        T_D = tr["DriverPlayer.T_D"][inside]
        return (float(T_D.min()), float(T_D.max())) if T_D.size else (0.0, 0.0)
    return of


def make_report(out, driver: Optional[str] = None, rows: Optional[list] = None) -> dict:
    """Write the table, figures and report.md into ``out`` (a sweep's results folder)."""
    out = Path(out)
    rows = read_table(out / "table.csv") if rows is None else rows
    rows = [r for r in rows if r.get("ok", True)]
    if not rows:
        raise ReportError(f"{out}: no finished runs to report on (run the sweep first)")
    drivers = list(dict.fromkeys(r["driver"] for r in rows))
    if driver is None:
        driver = "d03" if "d03" in drivers else drivers[0]
    elif driver not in drivers:
        raise ReportError(f"driver {driver!r} is not in the results ({', '.join(drivers)})")
    store = Store(out)
    grid = _grid_columns(rows)
    summ = summary(rows)
    _write_csv(out / "summary.csv", summ)
    table_md = markdown_table(summ, grid)
    (out / "summary.md").write_text(table_md + "\n")

    figs: dict = {}
    all_claims: list = []
    sections = []
    nrows = normalised_rows(rows)
    for point in grid_points(rows):
        at = [r for r in nrows if all(r[g] == v for g, v in point.items())]
        label, suffix = _label(point), _suffix(point)
        window = _takeover_window(point)
        mans = [m for m in MANEUVER_ORDER if any(r["maneuver"] == m for r in at)]
        made = {"bar": bar_chart(summary(at), out / f"cumulative_error{suffix}.png", label)}
        for m in mans:
            p = torque_plot(store, at, driver, m, out / f"torques_{m}{suffix}.png", window, label)
            if p:
                made[m] = p
        figs.update({(k if not point else f"{k}{suffix}"): v for k, v in made.items()})
        found = (_claims.error_claims(at, mans)
                 + _claims.torque_claims(at, mans, _window_range(store, window)))
        all_claims.extend(found)
        sentences = _claims.disagreements(found)
        pictures = [f"![Cumulative error with different transitions{': ' + label if label else ''}]"
                    f"({made['bar'].name})"]
        if any(m in made for m in mans):
            pictures.append(f"Steering torques of driver {driver} (driver `T_D` and ADAS `T_A`, per strategy):")
            pictures += [f"![{m}]({made[m].name})" for m in mans if m in made]
        sections.append("\n".join([
            f"## {'Grid point ' + label if label else 'The paper' + chr(39) + 's claims, tested over the drivers'}",
            "",
            f"Takeover window [{window[0]:g}, {window[1]:g}] s. A claim is *supported* when the one-sided "
            f"Wilcoxon signed-rank test over the drivers gives p < {_claims.ALPHA}; the difference is "
            "relative to the strategy the claim says is worse (positive: the claim holds).",
            "",
            _claims.markdown(found),
            "",
            *(["**Raw and normalised disagree.** " + " ".join(sentences), ""] if sentences else []),
            *pictures,
        ]))
    if _profiles.profiles_of(rows):  # the study over human-factor profiles
        ptable = _profiles.profile_table(rows)
        figs["profiles"] = _profiles.profile_figure(ptable, out / "cumulative_error_profiles.png")
        (out / "profiles.md").write_text(_profiles.profile_markdown(ptable) + "\n")
        sections.insert(0, "\n".join([
            "## Drivers out of the loop: the human-factor profiles",
            "",
            "The same drivers with the profiles of `takeover/study/data/profiles.csv` (docs/drivers.md): "
            "reaction time, readiness ramp, perception delay, neuromuscular lag, motor noise. Across "
            "profiles the raw error is compared (the normalised one is normalised within a profile); "
            "each profile's paired tests are in its section below.",
            "",
            _profiles.profile_markdown(ptable),
            "",
            "![Cumulative error per strategy over the profiles](cumulative_error_profiles.png)",
        ]))
    n_dr = len(drivers)
    text = f"""# Takeover study: transition strategies compared

{len(rows)} runs: {len(set(r['strategy'] for r in rows))} strategies x {len(set(r['maneuver'] for r in rows))} maneuvers x {n_dr} drivers{' x grid ' + ', '.join(grid) if grid else ''}
(synthetic driver panel, `takeover/study/data/drivers.csv`; the paper's drivers are not public, docs/model.md section 8).
Metric: the cumulative error of docs/model.md section 7, `E = sum (e_y^2 + e_psi^2 + beta^2 + T_D^2) dt` over
the whole 10 s run; each term normalised by its largest value over the strategies for the same
driver and maneuver (so E is in [0, 4]), then mean ± sample standard deviation over the drivers.
"vs step" is the change of the mean normalised error against the step transition.

{table_md}

{chr(10).join(sections)}

Exact agreement with the paper is not expected: its drivers are human and fitted from simulator
data, ours are synthetic game players; the claims are directions, tested over our drivers.
Files: `table.csv` (one row per run, every metric), `summary.csv`, this report and the PNG figures.
"""
    (out / "report.md").write_text(text)
    return {"summary": summ, "claims": all_claims, "driver": driver, "report": out / "report.md",
            "figures": figs}


__all__ = ["make_report", "summary", "normalised_rows", "markdown_table", "grid_points", "ReportError", "PAPER"]
