#!/usr/bin/env python3
"""Benchmark PerTickRiccatiSolver vs scipy.linalg.solve_continuous_are on (6.111).

Problems: Jacobians of the Van der Pol-Duffing model along an open-loop RK4
trajectory sampled at the controller tick (1 kHz), B = [0,0,0,1]^T, Q = I,
r = 0.01, rho = 6.  Calls are interleaved (order alternating) in one process.
No rclpy.  Usage: python scripts/bench_riccati.py [--n 2000] [--seed 1]
(seed 1 stays feasible for rho = 6; seed 0 crosses rho_min > 6 for a while)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import scipy.linalg as sla

try:
    from mems_control.riccati import PerTickRiccatiSolver, hinf_G, riccati_residual, solve_hinf_care
except ImportError:  # running from a source checkout
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from mems_control.riccati import PerTickRiccatiSolver, hinf_G, riccati_residual, solve_hinf_care

VDP = dict(g1=0.5, g2=0.3, Om=1.1, k=0.8, dl=0.8)


def vdp_duffing_rhs(x, g1=0.5, g2=0.3, Om=1.1, k=0.8, dl=0.8):
    """Open-loop coupled Van der Pol-Duffing model."""
    x1, x2, x3, x4 = x
    return np.array([
        x2,
        -g1 * (x1 * x1 - 1.0) * x2 - Om * Om * x1 + k * (x3 - x1),
        x4,
        -g2 * x4 - dl * x3 ** 3 + k * (x1 - x3),
    ])


def vdp_duffing_jacobian(x, g1=0.5, g2=0.3, Om=1.1, k=0.8, dl=0.8):
    """Jacobian A(x) used by the per-tick (6.111) solve."""
    x1, x2, x3, _ = x
    return np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-2.0 * g1 * x1 * x2 - Om * Om - k, -g1 * (x1 * x1 - 1.0), k, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [k, 0.0, -3.0 * dl * x3 * x3 - k, -g2],
    ])


def simulate_states(n, dt=1e-3, seed=0, x0=None):
    """RK4 open-loop trajectory, n states spaced dt."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 1.5, 4) if x0 is None else np.asarray(x0, float)
    out = np.empty((n, 4))
    for i in range(n):
        out[i] = x
        k1 = vdp_duffing_rhs(x)
        k2 = vdp_duffing_rhs(x + 0.5 * dt * k1)
        k3 = vdp_duffing_rhs(x + 0.5 * dt * k2)
        k4 = vdp_duffing_rhs(x + dt * k3)
        x = x + (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


def _scipy(A, Baug, Q, R):
    try:
        return sla.solve_continuous_are(A, Baug, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None  # e.g. Hamiltonian eigenvalues on the imaginary axis (infeasible tick)


def _stats(us):
    us = np.asarray(us)
    return float(np.median(us)), float(np.percentile(us, 99))


def benchmark_riccati(n_problems=2000, seed=1, dt=1e-3, r=0.01, rho=6.0, warmup=20,
                      include_robust=True):
    """Time PerTickRiccatiSolver.solve vs scipy solve_continuous_are (interleaved).

    Returns a dict with per-method median/p99 in microseconds, the speed-up
    ratio (scipy median / per-tick median), max relative residual of the
    per-tick P, max relative disagreement vs scipy (where scipy's P is a valid
    PSD stabilizing solution) and the solver counters.
    """
    states = simulate_states(n_problems + warmup, dt=dt, seed=seed)
    n = 4
    B = np.array([[0.0], [0.0], [0.0], [1.0]])
    Q = np.eye(n)
    Baug = np.hstack([B, np.eye(n)])
    R = np.diag([r / 2.0] + [-rho * rho] * n)
    G = hinf_G(B, r, rho)
    solver = PerTickRiccatiSolver()
    t_sp, t_fast, t_rob = [], [], []
    max_res = 0.0
    max_dis = 0.0
    n_cmp = 0
    n_ok = 0
    n_sp_raised = 0
    pc = time.perf_counter_ns
    for i, x in enumerate(states):
        A = vdp_duffing_jacobian(x)
        if i % 2 == 0:
            t0 = pc(); Ps = _scipy(A, Baug, Q, R); t1 = pc()
            sol = solver.solve(A, B, Q, r, rho); t2 = pc()
            dsp, dfa = t1 - t0, t2 - t1
        else:
            t0 = pc(); sol = solver.solve(A, B, Q, r, rho); t1 = pc()
            Ps = _scipy(A, Baug, Q, R); t2 = pc()
            dfa, dsp = t1 - t0, t2 - t1
        if include_robust:
            t0 = pc(); rob = solve_hinf_care(A, B, Q, r, rho); t1 = pc()
        if i < warmup:
            continue
        t_sp.append(dsp / 1e3)
        t_fast.append(dfa / 1e3)
        if include_robust:
            t_rob.append((t1 - t0) / 1e3)
        if Ps is None:
            n_sp_raised += 1
        if sol.ok:
            n_ok += 1
            max_res = max(max_res, riccati_residual(A, sol.P, Q, G))
            sp_valid = (Ps is not None and np.all(np.isfinite(Ps)) and np.linalg.eigvalsh(0.5 * (Ps + Ps.T))[0] >= -1e-9
                        and np.max(np.linalg.eigvals(A - G @ Ps).real) < 0)
            if sp_valid:
                n_cmp += 1
                max_dis = max(max_dis, float(np.linalg.norm(sol.P - Ps) / np.linalg.norm(Ps)))
    sp_med, sp_p99 = _stats(t_sp)
    fa_med, fa_p99 = _stats(t_fast)
    out = {
        "n_problems": n_problems,
        "seed": seed,
        "scipy_median_us": sp_med,
        "scipy_p99_us": sp_p99,
        "pertick_median_us": fa_med,
        "pertick_p99_us": fa_p99,
        "ratio_median": sp_med / fa_med,
        "ratio_p99": sp_p99 / fa_p99,
        "max_rel_residual": max_res,
        "max_rel_disagreement": max_dis,
        "n_ok": n_ok,
        "n_compared": n_cmp,
        "n_scipy_raised": n_sp_raised,
        "counters": dict(calls=solver.calls, fast_ok=solver.fast_ok, fallbacks=solver.fallbacks,
                         failures=solver.failures, newton_steps=solver.newton_steps,
                         schur_solves=solver.schur_solves),
    }
    if include_robust:
        out["robust_median_us"], out["robust_p99_us"] = _stats(t_rob)
    return out


def format_table(res) -> str:
    rows = [("scipy solve_continuous_are", res["scipy_median_us"], res["scipy_p99_us"], 1.0)]
    if "robust_median_us" in res:
        rows.append(("solve_hinf_care (scipy+verify)", res["robust_median_us"], res["robust_p99_us"],
                     res["scipy_median_us"] / res["robust_median_us"]))
    rows.append(("PerTickRiccatiSolver.solve", res["pertick_median_us"], res["pertick_p99_us"],
                 res["ratio_median"]))
    lines = [f"{'method':<32}{'median us':>11}{'p99 us':>11}{'speed-up':>10}"]
    lines += [f"{name:<32}{med:>11.1f}{p99:>11.1f}{ratio:>9.1f}x" for name, med, p99, ratio in rows]
    c = res["counters"]
    lines.append(f"problems {res['n_problems']} (seed {res['seed']}), ok {res['n_ok']}, "
                 f"compared {res['n_compared']}, scipy raised {res['n_scipy_raised']}")
    lines.append(f"max rel residual {res['max_rel_residual']:.2e}   "
                 f"max rel disagreement vs scipy {res['max_rel_disagreement']:.2e}")
    lines.append("counters: " + ", ".join(f"{k}={v}" for k, v in c.items()))
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-robust", action="store_true")
    a = ap.parse_args(argv)
    res = benchmark_riccati(n_problems=a.n, seed=a.seed, include_robust=not a.no_robust)
    print(format_table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
