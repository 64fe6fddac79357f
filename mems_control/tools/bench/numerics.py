"""The numerics against their baselines, interleaved on the same inputs.

* `benchmark_riccati`: the per-tick (6.111) solver against scipy's `solve_continuous_are`
  (µs per call, residual, P ≥ 0 verified, agreement with scipy);
* `bench_controller_tick`: the controller tick with the per-tick solver against the same tick
  solving with `solve_hinf_care`;
* `bench_kf_step`: one H∞ KF step (6.124–6.125), scalar RK4 against the numpy RK4 and
  filterpy's EKF;
* `bench_compiled`: each caller of a numba kernel against its plain numpy/Python path.
"""
import math
import time

import numpy as np

from mems_control.tools.bench.problems import simulate_states


def _stats_us(samples_ns):
    a = np.asarray(samples_ns, dtype=float) / 1e3
    if not a.size:
        return {'median_us': None, 'p99_us': None, 'n': 0}
    return {'median_us': float(np.median(a)), 'p99_us': float(np.percentile(a, 99)),
            'n': int(a.size)}


def _scipy_care(A, Baug, Q, R):
    import scipy.linalg as sla
    try:
        return sla.solve_continuous_are(A, Baug, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None  # e.g. Hamiltonian eigenvalues on the imaginary axis (infeasible tick)


def benchmark_riccati(n_problems=2000, seed=1, dt=1e-3, r=0.01, rho=6.0, warmup=20,
                      include_robust=True, states=None, Bs=None, Q=None):
    """Time PerTickRiccatiSolver.solve vs scipy solve_continuous_are on the same problems.

    Interleaved, the order alternating.

    Problems: A = Jacobian at each row of `states` (default: an open-loop RK4 trajectory at
    1/dt, `seed`), B = `Bs[i]` (default e4), Q (default I), r, ρ. Returns µs median/p99 per
    method, the speed-up (scipy median / per-tick median), the worst relative residual of the
    per-tick P, how many P were verified ≥ 0 (and the smallest eigenvalue), the worst
    relative disagreement with scipy where scipy's P is a valid PSD stabilizing solution,
    and the solver counters.
    """
    from mems_control.numerics.riccati.care import hinf_G, riccati_residual, solve_hinf_care
    from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver
    from mems_sim.models import make_model
    if states is None:
        states = simulate_states(n_problems + warmup, dt=dt, seed=seed)
    states = np.asarray(states, dtype=float)
    n_problems = len(states) - warmup
    n = 4
    e4 = np.array([[0.0], [0.0], [0.0], [1.0]])
    Q = np.eye(n) if Q is None else np.asarray(Q, dtype=float)
    jacobian = make_model('vdp_duffing').jacobian
    solver = PerTickRiccatiSolver()
    t_sp, t_fast, t_rob = [], [], []
    max_res, max_dis, min_eig = 0.0, 0.0, math.inf
    n_cmp = n_ok = n_psd = n_sp_raised = 0
    pc = time.perf_counter_ns
    for i, x in enumerate(states):
        A = jacobian(x)
        B = e4 if Bs is None else np.asarray(Bs[i], dtype=float).reshape(n, 1)
        Baug = np.hstack([B, np.eye(n)])
        R = np.diag([r / 2.0] + [-rho * rho] * n)
        if i % 2 == 0:
            t0 = pc(); Ps = _scipy_care(A, Baug, Q, R); t1 = pc()            # noqa: E702
            sol = solver.solve(A, B, Q, r, rho); t2 = pc()                    # noqa: E702
            dsp, dfa = t1 - t0, t2 - t1
        else:
            t0 = pc(); sol = solver.solve(A, B, Q, r, rho); t1 = pc()        # noqa: E702
            Ps = _scipy_care(A, Baug, Q, R); t2 = pc()                        # noqa: E702
            dfa, dsp = t1 - t0, t2 - t1
        if include_robust:
            t0 = pc(); solve_hinf_care(A, B, Q, r, rho); t1 = pc()           # noqa: E702
        if i < warmup:
            continue
        t_sp.append(dsp)
        t_fast.append(dfa)
        if include_robust:
            t_rob.append(t1 - t0)
        if Ps is None:
            n_sp_raised += 1
        if sol.ok:
            n_ok += 1
            G = hinf_G(B, r, rho)
            max_res = max(max_res, riccati_residual(A, sol.P, Q, G))
            w = float(np.linalg.eigvalsh(sol.P)[0])
            min_eig = min(min_eig, w)
            n_psd += bool(sol.psd and w >= -1e-9 * max(1.0, float(np.abs(sol.P).max())))
            sp_valid = (Ps is not None and np.all(np.isfinite(Ps))
                        and np.linalg.eigvalsh(0.5 * (Ps + Ps.T))[0] >= -1e-9
                        and np.max(np.linalg.eigvals(A - G @ Ps).real) < 0)
            if sp_valid:
                n_cmp += 1
                max_dis = max(max_dis, float(np.linalg.norm(sol.P - Ps) / np.linalg.norm(Ps)))
    sp, fa = _stats_us(t_sp), _stats_us(t_fast)
    out = {
        'n_problems': n_problems, 'seed': seed,
        'scipy_median_us': sp['median_us'], 'scipy_p99_us': sp['p99_us'],
        'pertick_median_us': fa['median_us'], 'pertick_p99_us': fa['p99_us'],
        'ratio_median': sp['median_us'] / fa['median_us'],
        'ratio_p99': sp['p99_us'] / fa['p99_us'],
        'max_rel_residual': max_res, 'max_rel_disagreement': max_dis,
        'n_ok': n_ok, 'n_psd_verified': n_psd,
        'min_eig_P': min_eig if n_ok else None,
        'n_compared': n_cmp, 'n_scipy_raised': n_sp_raised,
        'counters': dict(calls=solver.calls, fast_ok=solver.fast_ok, fallbacks=solver.fallbacks,
                         failures=solver.failures, newton_steps=solver.newton_steps,
                         schur_solves=solver.schur_solves),
    }
    if include_robust:
        rob = _stats_us(t_rob)
        out['robust_median_us'], out['robust_p99_us'] = rob['median_us'], rob['p99_us']
    return out


class ScipyTickSolver:
    """The baseline per-tick solve: scipy's CARE with the full verification.

    `solve_hinf_care` behind the solver protocol of `HInfController`.
    """

    fallbacks = 0

    def solve(self, A, B, Q, r, rho, L=None):
        from mems_control.numerics.riccati.care import solve_hinf_care
        return solve_hinf_care(A, B, Q, r, rho, L)


def bench_controller_tick(traj, n_ticks=None):
    """Time the controller tick, per-tick solver against scipy.

    The tick without the executor: setpoint, Jacobian, per-tick solve, gain (6.112), the
    command and setpoint JointState messages.
    """
    from mems_control.config.factories import loop_objects
    from mems_control.ros.ros_io import joint_state
    params = traj['params']
    fast = loop_objects(params)[2]
    base = loop_objects(params)[2]
    base.solver = ScipyTickSolver()
    names = fast.model.state_names
    t_all, xh = traj['t'], traj['x_hat']
    n = len(t_all) if n_ticks is None else min(n_ticks, len(t_all))
    pc = time.perf_counter_ns
    tf, tb, du = [], [], 0.0

    def tick(ctrl, t, x):
        t_ns = int(round(t * 1e9))
        u = ctrl.compute(t, x)
        joint_state(('voltage',), t_ns, effort=(u,))
        joint_state(names, t_ns, ctrl.last_setpoint)
        return u
    for i in range(n):
        t, x = float(t_all[i]), xh[i]
        if i % 2:
            t0 = pc(); uf = tick(fast, t, x); t1 = pc(); ub = tick(base, t, x); t2 = pc()  # noqa
            tf.append(t1 - t0)
            tb.append(t2 - t1)
        else:
            t0 = pc(); ub = tick(base, t, x); t1 = pc(); uf = tick(fast, t, x); t2 = pc()  # noqa
            tb.append(t1 - t0)
            tf.append(t2 - t1)
        du = max(du, abs(uf - ub))
    f, b = _stats_us(tf), _stats_us(tb)
    return {'ticks': n, 'pertick': f, 'scipy': b, 'ratio_median': b['median_us'] / f['median_us'],
            'max_abs_u_difference': du, 'infeasible_ticks': fast.infeasible_ticks}


def bench_kf_step(traj, n_steps=None):
    """Time one H∞ KF step (6.124–6.125), scalar RK4 against numpy RK4 and filterpy's EKF.

    The scalar-RK4 fast path and the generic numpy RK4 give the same numbers, bit for bit;
    interleaved, on the recorded measurements and commands of `traj`.
    """
    import mems_sim.integrate as integ
    from mems_control.numerics.estimators import make_estimator
    from mems_control.config.factories import loop_objects
    from mems_control.config.schema import diag_or_full
    params = traj['params']
    fast = loop_objects(params)[1]
    base = loop_objects(params)[1]
    e = params['estimator']['ros__parameters']
    # filterpy's EKF on the device's own states (the default filter also estimates the
    # model's parameters: `n_states`)
    model = getattr(base.model, 'base', base.model)
    n, m = model.n, len(e['measured'])
    ekf = make_estimator('ekf', model, tuple(e['measured']), e['dt'],
                         Q=diag_or_full('Q', e['Q'], n), R=diag_or_full('R', e['R'], m),
                         P0=diag_or_full('P0', e['P0'], n),
                         x0=e['initial_estimate'], substeps=e.get('substeps', 10))
    t_all, ys, us = traj['t'], traj['y'], traj['u']
    steps = len(t_all) if n_steps is None else min(n_steps, len(t_all))
    pc = time.perf_counter_ns
    tf, tb, te = [], [], []
    dx = 0.0
    keep = integ.FAST_PATH
    try:
        for i in range(steps):
            t, y, u = float(t_all[i]), ys[i], float(us[i - 1]) if i else 0.0
            integ.FAST_PATH = True
            t0 = pc(); xf = fast.step(t, y, u); t1 = pc()          # noqa: E702
            integ.FAST_PATH = False
            t2 = pc(); xb = base.step(t, y, u); t3 = pc()          # noqa: E702
            integ.FAST_PATH = keep
            t4 = pc(); ekf.step(t, y, u); t5 = pc()                # noqa: E702
            tf.append(t1 - t0)
            tb.append(t3 - t2)
            te.append(t5 - t4)
            dx = max(dx, float(np.max(np.abs(xf - xb))))
    finally:
        integ.FAST_PATH = keep
    f, b, k = _stats_us(tf), _stats_us(tb), _stats_us(te)
    return {'steps': steps, 'hinf_kf': f, 'hinf_kf_generic_rk4': b, 'ekf_filterpy': k,
            'ratio_median': b['median_us'] / f['median_us'],
            'max_abs_difference_fast_vs_generic': dx, 'theta': fast.theta,
            'n_states': int(fast.model.n), 'ekf_n_states': int(n)}


def bench_compiled(traj, n_ticks=None):
    """Time each compiled kernel's caller against the same call on the plain path.

    The plain path is numpy/LAPACK and Python floats (`jit.reference_path()`); interleaved
    along the recorded closed loop: the plant's RK4 period (`integrate_period` with the
    disturbance), the H∞ KF step, the per-tick Riccati solve and the controller's `compute`.
    µs median/p99 per side, the ratio of the medians, and the largest difference seen (x, x̂,
    P, u).
    """
    from mems_control.config.factories import loop_objects
    from mems_control.numerics.riccati.per_tick import PerTickRiccatiSolver
    from mems_sim import jit
    from mems_sim.integrate import integrate_period
    params = traj['params']
    p = params['plant']['ros__parameters']
    objs = [loop_objects(params) for _ in range(2)]          # [compiled, plain]
    solvers = [PerTickRiccatiSolver(), PerTickRiccatiSolver()]
    model = objs[0][0].model
    ctl = objs[0][2]
    d = np.array([0.01, -0.02, 0.005, 0.03])
    t_all, xs, xh, ys, us = traj['t'], traj['x'], traj['x_hat'], traj['y'], traj['u']
    n = len(t_all) if n_ticks is None else min(n_ticks, len(t_all))
    pc = time.perf_counter_ns
    names = ('plant_rk4_period', 'hinf_kf_step', 'riccati_solve', 'controller_compute')
    times = {k: ([], []) for k in names}
    diff = dict.fromkeys(names, 0.0)

    def timed(name, side, fn):
        with jit.reference_path(side == 1):
            t0 = pc()
            out = fn()
            times[name][side].append(pc() - t0)
        return out
    for i in range(n):
        t, u_prev = float(t_all[i]), float(us[i - 1]) if i else 0.0
        A, B = model.jacobian(xh[i]), model.input_matrix(t)
        res = {}
        for side in ((0, 1) if i % 2 else (1, 0)):
            sim, est, ctrl, _ = objs[side]
            res[side] = (
                timed('plant_rk4_period', side, lambda: integrate_period(
                    model, t, xs[i], float(us[i]), p['dt'], p.get('substeps', 10), d)[1]),
                timed('hinf_kf_step', side, lambda: est.step(t, ys[i], u_prev)),
                timed('riccati_solve', side, lambda: solvers[side].solve(
                    A, B, ctl.Q, ctl.r, ctl.effective_rho).P),
                timed('controller_compute', side, lambda: ctrl.compute(t, xh[i])))
        for name, a, b in zip(names, res[0], res[1]):
            if a is not None and b is not None:
                diff[name] = max(diff[name], float(np.max(np.abs(np.asarray(a) - b))))
    out = {'ticks': n, 'compiled_available': jit.AVAILABLE}
    for name in names:
        c, r = _stats_us(times[name][0]), _stats_us(times[name][1])
        out[name] = {'compiled': c, 'plain': r, 'ratio_median': r['median_us'] / c['median_us'],
                     'max_abs_difference': diff[name]}
    return out
