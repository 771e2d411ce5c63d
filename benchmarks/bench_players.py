"""Benchmark of the game players: per-step cost of the fast path vs a straightforward solve.

    .venv/bin/python benchmarks/bench_players.py            # full run (about a minute)
    .venv/bin/python benchmarks/bench_players.py --quick    # fewer samples

Prints, in one run on this machine:
* the straightforward baseline: RK4 integration of the coupled Riccati equations in numpy,
  150 steps of 10 ms over the 1.5 s horizon, per solve (what a receding-horizon player
  would do at every 10 ms step);
* the fast path: one ``PlayerCore.torque`` call (gain for the current alpha + torque) with
  alpha and the state changing every call, and the same through the FMU with fmpy
  (setReal of the ten inputs + getReal of the torque + doStep), and those three calls
  through the raw fmi2 functions with the arrays prepared once (the FMU's own cost, without
  fmpy's Python layer);
* their ratio, and the one-off set-up cost of the gain map (at initialization);
* the largest relative gain error over a fine alpha grid against the exact solution
  (scipy solve_ivp, DOP853, rtol 1e-12), for the default weights and random user weights,
  for the fast path and for the RK4 baseline.
"""
from __future__ import annotations

import argparse
import ctypes
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fmus.common.gainmap import GainMap  # noqa: E402
from fmus.common.game import Game  # noqa: E402
from fmus.common.player import PlayerCore, Q_A_DEFAULT, Q_D_DEFAULT  # noqa: E402
from fmus.common.vehicle_data import VehicleParams  # noqa: E402

A, B = VehicleParams().matrices()
b = B[:, None]


def rk4_baseline(Q_A, Q_D, R_A=1.0, R_D=1.0, T=1.5, h=0.01):
    """The straightforward solve: classic RK4 on the coupled equations, backward, numpy."""
    F_A, F_D = b @ b.T / R_A, b @ b.T / R_D

    def f(P_A, P_D):  # -dP/dt
        return (A.T @ P_A + P_A @ A - P_A @ F_A @ P_A - P_A @ F_D @ P_D - P_D @ F_D @ P_A + Q_A,
                A.T @ P_D + P_D @ A - P_D @ F_D @ P_D - P_D @ F_A @ P_A - P_A @ F_A @ P_D + Q_D)

    P_A, P_D = np.zeros((6, 6)), np.zeros((6, 6))
    for _ in range(int(round(T / h))):
        k1 = f(P_A, P_D)
        k2 = f(P_A + 0.5 * h * k1[0], P_D + 0.5 * h * k1[1])
        k3 = f(P_A + 0.5 * h * k2[0], P_D + 0.5 * h * k2[1])
        k4 = f(P_A + h * k3[0], P_D + h * k3[1])
        P_A = P_A + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        P_D = P_D + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return (b.T @ P_A)[0] / R_A, (b.T @ P_D)[0] / R_D


def exact(Q_A, Q_D, R_A=1.0, R_D=1.0, T=1.5):
    """The reference: solve_ivp DOP853 rtol 1e-12 of the same equations."""
    F_A, F_D = b @ b.T / R_A, b @ b.T / R_D

    def f(t, y):
        P_A, P_D = y[:36].reshape(6, 6), y[36:].reshape(6, 6)
        dA = A.T @ P_A + P_A @ A - P_A @ F_A @ P_A - P_A @ F_D @ P_D - P_D @ F_D @ P_A + Q_A
        dD = A.T @ P_D + P_D @ A - P_D @ F_D @ P_D - P_D @ F_A @ P_A - P_A @ F_A @ P_D + Q_D
        return -np.concatenate((dA.ravel(), dD.ravel()))

    y = solve_ivp(f, (T, 0.0), np.zeros(72), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    return (b.T @ y[:36].reshape(6, 6))[0] / R_A, (b.T @ y[36:].reshape(6, 6))[0] / R_D


def rel(K, ref):
    s = np.abs(ref).max()
    return np.abs(K - ref).max() / s if s > 0 else np.abs(K).max()


def median_us(samples):
    return statistics.median(samples) * 1e6


def bench_core(n: int) -> tuple[float, float]:
    core = PlayerCore("D")
    rng = np.random.default_rng(0)
    xs = rng.normal(scale=0.05, size=(n, 6))
    x_ref = np.array([0.0, 0.001, 0.01, 1.0, 0.0, 0.0])
    alphas = rng.random(n)
    times = []
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        core.torque(0.01 * k, xs[k], x_ref, alphas[k])
        times.append(clock() - t0)
    return median_us(times), statistics.mean(times) * 1e6


def bench_fmu(n: int):
    try:
        sys.path.insert(0, str(ROOT / "build"))
        from build_fmus import build_all
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
    except ImportError as e:  # pragma: no cover
        return None, None, str(e)
    path = build_all(only=["driver_player"], quiet=True)[0]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    inputs = [vr[n] for n in ("beta", "psi_dot", "psi", "y", "delta", "delta_dot", "y_ref", "psi_ref",
                              "psi_dot_ref", "alpha")]
    out = [vr["T_D"]]
    rng = np.random.default_rng(1)
    values = np.column_stack((rng.normal(scale=0.05, size=(n, 9)), rng.random(n))).tolist()
    times = []
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        fmu.setReal(inputs, values[k])
        fmu.getReal(out)
        fmu.doStep(0.01 * k, 0.01)
        times.append(clock() - t0)
    # the same three calls through the raw fmi2 functions with the arrays prepared once (what a
    # C host, or the project's master, does): the FMU's own cost, without fmpy's Python layer
    dll, comp = fmu.dll, ctypes.c_void_p(fmu.component)
    set_real, get_real = (ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(f, ctypes.c_void_p).value)
                          for f in (dll.fmi2SetReal, dll.fmi2GetReal))
    do_step = dll.fmi2DoStep
    vr_in, vr_out = (ctypes.c_uint * len(inputs))(*inputs), (ctypes.c_uint * 1)(*out)
    n_in, n_out = ctypes.c_size_t(len(inputs)), ctypes.c_size_t(1)
    buf, res = (ctypes.c_double * len(inputs))(), (ctypes.c_double * 1)()
    raw, status = [], 0
    for k in range(n):
        buf[:] = values[k]
        t0 = clock()
        status |= set_real(comp, vr_in, n_in, buf) | get_real(comp, vr_out, n_out, res)
        status |= do_step(comp, 0.01 * (n + k), 0.01, 1)
        raw.append(clock() - t0)
    fmu.terminate()
    fmu.freeInstance()
    if status:
        return None, None, f"a raw fmi2 call returned status {status}"
    return median_us(times), median_us(raw), None


def accuracy(game_args, n_alpha: int, with_rk4: bool):
    Q_A, Q_D, R_A, R_D, T = game_args
    t0 = time.perf_counter()
    gm = GainMap(Game(A, B, B, Q_A, Q_D, R_A, R_D, T))
    build = time.perf_counter() - t0
    worst = worst_rk4 = 0.0
    for alpha in np.linspace(0.0, 1.0, n_alpha):
        ref = exact((1 - alpha) * Q_A, alpha * Q_D, R_A, R_D, T)
        fast = gm(alpha)
        worst = max(worst, rel(fast[0], ref[0]), rel(fast[1], ref[1]))
        if with_rk4:
            rk = rk4_baseline((1 - alpha) * Q_A, alpha * Q_D, R_A, R_D, T)
            worst_rk4 = max(worst_rk4, rel(rk[0], ref[0]), rel(rk[1], ref[1]))
    return worst, worst_rk4, build, gm


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer samples")
    args = parser.parse_args(argv)
    n_steps = 2000 if args.quick else 20000
    n_rk4 = 10 if args.quick else 40
    n_alpha = 21 if args.quick else 101

    Q_A, Q_D = np.diag(Q_A_DEFAULT), np.diag(Q_D_DEFAULT)
    print("Game players benchmark (default game: the model's Q_A_max, README driver Q_D_max, R = 1, T = 1.5 s)")
    times = []
    rng = np.random.default_rng(2)
    for _ in range(n_rk4):
        a = rng.random()
        t0 = time.perf_counter()
        rk4_baseline((1 - a) * Q_A, a * Q_D)
        times.append(time.perf_counter() - t0)
    base = median_us(times)
    print(f"  baseline, RK4 150 x 10 ms in numpy, per solve   : {base:10.1f} us (median of {n_rk4})")
    core_med, core_mean = bench_core(n_steps)
    print(f"  fast path, PlayerCore.torque per step          : {core_med:10.2f} us (median of {n_steps}; "
          f"mean {core_mean:.2f} us)")
    fmu_med, raw_med, why = bench_fmu(n_steps // 2)
    if fmu_med is not None:
        print(f"  fast path through the FMU (fmpy: setReal x10 + getReal + doStep): {fmu_med:.2f} us "
              f"(median of {n_steps // 2})")
        print(f"  the same calls, raw fmi2 functions (arrays prepared once, as a C host) : {raw_med:.2f} us")
    else:
        print(f"  FMU path skipped: {why}")
    print(f"  ratio baseline / fast path (core)              : {base / core_med:10.0f} x")
    if fmu_med is not None:
        print(f"  ratio baseline / fast path (through the FMU)   : {base / fmu_med:10.0f} x")

    print(f"Accuracy: max relative gain error vs solve_ivp DOP853 rtol 1e-12 over {n_alpha} alphas in [0, 1]")
    worst, worst_rk4, build, gm = accuracy((Q_A, Q_D, 1.0, 1.0, 1.5), n_alpha, True)
    print(f"  default weights : fast path {worst:.2e} (map: {gm.pieces} piece(s), degree {gm.degree}, "
          f"{gm.n_solves} exact solves, built in {build:.2f} s); RK4 baseline {worst_rk4:.2e}")
    rng = np.random.default_rng(7)
    for i in range(2 if args.quick else 4):
        qa = np.diag(rng.uniform(0, 10, 6) * (rng.random(6) < 0.6))
        qd = np.diag(rng.uniform(0, 30, 6) * (rng.random(6) < 0.6))
        R_A, R_D, T = rng.uniform(0.2, 5), rng.uniform(0.2, 5), rng.uniform(0.5, 3.0)
        worst, _, build, gm = accuracy((qa, qd, R_A, R_D, T), n_alpha // 2 + 1, False)
        print(f"  random weights {i}: fast path {worst:.2e} (Q_A diag {np.round(np.diag(qa), 2).tolist()}, "
              f"Q_D diag {np.round(np.diag(qd), 2).tolist()}, R_A {R_A:.2f}, R_D {R_D:.2f}, T {T:.2f} s; "
              f"{gm.pieces} piece(s), degree {gm.degree}, built in {build:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
