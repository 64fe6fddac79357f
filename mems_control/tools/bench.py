"""`mems bench`: the loop's speed, each figure measured beside its baseline in the same run.

Sections (DESIGN.md §3.1, issue #7):

* ``riccati`` — the per-tick (6.111) solver (`PerTickRiccatiSolver`) against
  `scipy.linalg.solve_continuous_are` on the same sequence of problems, the Jacobians along a
  recorded closed-loop trajectory: µs per call (median, p99), relative residual, P ≥ 0
  verified, agreement with scipy;
* ``controller_tick`` — the whole controller tick (setpoint, Jacobian, solve, gain, command
  and setpoint messages) against the same tick solving with scipy (`solve_hinf_care`);
* ``kf_step`` — one H∞ KF step (6.124–6.125) with the scalar RK4 fast path against the
  generic numpy RK4 and filterpy's EKF;
* ``compiled`` — each caller of a numba kernel (`mems_sim.jit`) against the same call on
  its plain numpy/Python path: plant RK4 period, H∞ KF step, per-tick Riccati solve,
  controller compute;
* ``lockstep`` — closed-loop steps per second in one process: the offline loop (`mems run
  --offline`: compiled kernels against their plain path, and that against the generic numpy
  RK4); through the topics (`mems run`'s `LoopSession`, no recording) with the full
  computation against the same loop doing trivial work; and the messaging floor of those
  topics in plain rclpy (`bench_messaging_floor`), which with the offline compute bounds
  the rate through the topics;
* ``realtime`` — plant, estimator and controller as three processes, realtime plant at
  250/500/1000 Hz: achieved rate, ticks answered before the next tick, sense→actuate latency
  (the plant's `stats_file`), CPU and RSS per node; EventsExecutor against
  SingleThreadedExecutor; the 1 kHz EventsExecutor run `--repeats` times (median judged);
* ``soak`` (``--soak SECONDS``) — one long 1 kHz realtime run sampling RSS: growth per node.

Run as `mems bench [--json FILE] [--quick]` or `python -m mems_control.tools.bench`. Nothing here
asserts on time; `targets` in the JSON states each target of the issue and whether it is met.
"""
import argparse
import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402

TARGETS = {
    'riccati_speedup': 8.0,            # × scipy, median
    'riccati_residual': 1e-9,
    'lockstep_steps_per_s': 5000.0,
    'realtime_in_time': 0.99,          # at 1 kHz
    'realtime_p99_us': 1500.0,
}
REALTIME_RATES = (250.0, 500.0, 1000.0)
NODE_MODULES = {'plant': 'mems_control.ros.plant_node',
                'estimator': 'mems_control.ros.estimator_node',
                'controller': 'mems_control.ros.controller_node'}


def _stats_us(samples_ns):
    a = np.asarray(samples_ns, dtype=float) / 1e3
    if not a.size:
        return {'median_us': None, 'p99_us': None, 'n': 0}
    return {'median_us': float(np.median(a)), 'p99_us': float(np.percentile(a, 99)),
            'n': int(a.size)}


# ----------------------------------------------------------------------------- problems
def vdp_duffing_jacobian(x, g1=0.5, g2=0.3, Om=1.1, k=0.8, dl=0.8):
    """Jacobian A(x) of the coupled Van der Pol–Duffing model (6.89, corrected)."""
    x1, x2, x3, _ = x
    return np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-2.0 * g1 * x1 * x2 - Om * Om - k, -g1 * (x1 * x1 - 1.0), k, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [k, 0.0, -3.0 * dl * x3 * x3 - k, -g2],
    ])


def simulate_states(n, dt=1e-3, seed=0, x0=None):
    """Open-loop RK4 trajectory of the VdP–Duffing model: n states spaced dt."""
    from mems_sim.integrate import integrate_period
    from mems_sim.models import make_model
    model = make_model('vdp_duffing')
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 1.5, 4) if x0 is None else np.asarray(x0, float)
    out = np.empty((n, 4))
    for i in range(n):
        out[i] = x
        _, x, _ = integrate_period(model, 0.0, x, 0.0, dt, 1)
    return out


def closed_loop_trajectory(duration=40.0, scenario='vdp_duffing'):
    """The ROS-free closed loop of a scenario (what `mems run` computes): dict of arrays
    t, x, x_hat, x_d, u, the measurements y, and the objects' parameters."""
    params, (sim, est, ctrl, steps) = build_core(scenario, duration)
    from mems_control.loop.closed_loop import run_loop
    ys = []
    measure = sim.measure

    def recording_measure():
        y = measure()
        ys.append(None if y is None else y.copy())
        return y
    sim.measure = recording_measure
    out = run_loop(sim, est, ctrl, steps)
    out['y'] = ys
    out['params'] = params
    return out


def build_core(scenario='vdp_duffing', duration=None, overrides=()):
    """(merged params, (PlantSimulator, estimator, HInfController, steps)) of a scenario."""
    from mems_control.tools.cli.run import prepare_params
    from mems_control.tools.offline import loop_objects
    params = prepare_params(scenario, duration, overrides=overrides)
    return params, loop_objects(params)


# ----------------------------------------------------------------------------- riccati
def _scipy_care(A, Baug, Q, R):
    import scipy.linalg as sla
    try:
        return sla.solve_continuous_are(A, Baug, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None  # e.g. Hamiltonian eigenvalues on the imaginary axis (infeasible tick)


def benchmark_riccati(n_problems=2000, seed=1, dt=1e-3, r=0.01, rho=6.0, warmup=20,
                      include_robust=True, states=None, Bs=None, Q=None):
    """Time PerTickRiccatiSolver.solve vs scipy solve_continuous_are (interleaved, order
    alternating) on the same problems.

    Problems: A = Jacobian at each row of `states` (default: an open-loop RK4 trajectory at
    1/dt, `seed`), B = `Bs[i]` (default e4), Q (default I), r, ρ. Returns µs median/p99 per
    method, the speed-up (scipy median / per-tick median), the worst relative residual of the
    per-tick P, how many P were verified ≥ 0 (and the smallest eigenvalue), the worst
    relative disagreement with scipy where scipy's P is a valid PSD stabilizing solution,
    and the solver counters.
    """
    from mems_control.numerics.riccati import (PerTickRiccatiSolver, hinf_G, riccati_residual,
                                      solve_hinf_care)
    if states is None:
        states = simulate_states(n_problems + warmup, dt=dt, seed=seed)
    states = np.asarray(states, dtype=float)
    n_problems = len(states) - warmup
    n = 4
    e4 = np.array([[0.0], [0.0], [0.0], [1.0]])
    Q = np.eye(n) if Q is None else np.asarray(Q, dtype=float)
    solver = PerTickRiccatiSolver()
    t_sp, t_fast, t_rob = [], [], []
    max_res, max_dis, min_eig = 0.0, 0.0, math.inf
    n_cmp = n_ok = n_psd = n_sp_raised = 0
    pc = time.perf_counter_ns
    for i, x in enumerate(states):
        A = vdp_duffing_jacobian(x)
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


def format_riccati_table(res):
    """The Riccati section as text (also `scripts/bench_riccati.py`'s output)."""
    rows = [('scipy solve_continuous_are', res['scipy_median_us'], res['scipy_p99_us'], 1.0)]
    if 'robust_median_us' in res:
        rows.append(('solve_hinf_care (scipy+verify)', res['robust_median_us'],
                     res['robust_p99_us'], res['scipy_median_us'] / res['robust_median_us']))
    rows.append(('PerTickRiccatiSolver.solve', res['pertick_median_us'], res['pertick_p99_us'],
                 res['ratio_median']))
    lines = [f"{'method':<32}{'median us':>11}{'p99 us':>11}{'speed-up':>10}"]
    lines += [f'{name:<32}{med:>11.1f}{p99:>11.1f}{ratio:>9.1f}x'
              for name, med, p99, ratio in rows]
    c = res['counters']
    lines.append(f"problems {res['n_problems']}, ok {res['n_ok']}, P>=0 verified "
                 f"{res['n_psd_verified']}, compared {res['n_compared']}, scipy raised "
                 f"{res['n_scipy_raised']}")
    lines.append(f"max rel residual {res['max_rel_residual']:.2e}   "
                 f"max rel disagreement vs scipy {res['max_rel_disagreement']:.2e}")
    lines.append('counters: ' + ', '.join(f'{k}={v}' for k, v in c.items()))
    return '\n'.join(lines)


# ----------------------------------------------------------------------------- ticks
class ScipyTickSolver:
    """The baseline per-tick solve: scipy's CARE with the full verification
    (`solve_hinf_care`), the solver protocol of `HInfController`."""

    fallbacks = 0

    def solve(self, A, B, Q, r, rho, L=None):
        from mems_control.numerics.riccati import solve_hinf_care
        return solve_hinf_care(A, B, Q, r, rho, L)


def bench_controller_tick(traj, n_ticks=None):
    """The controller node's tick without the executor: setpoint, Jacobian, per-tick solve,
    gain (6.112), the command and setpoint JointState messages; per-tick solver vs scipy."""
    from mems_control.tools.offline import loop_objects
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
    """One H∞ KF step (6.124–6.125): the scalar-RK4 fast path against the generic numpy RK4
    (the same numbers, bit for bit) and filterpy's EKF, on the recorded measurements and
    commands of `traj`, interleaved."""
    import mems_sim.integrate as integ
    from mems_control.numerics.estimators import make_estimator
    from mems_control.tools.offline import loop_objects
    from mems_control.config.schema import diag_or_full
    params = traj['params']
    fast = loop_objects(params)[1]
    base = loop_objects(params)[1]
    e = params['estimator']['ros__parameters']
    n, m = 4, len(e['measured'])
    ekf = make_estimator('ekf', base.model, tuple(e['measured']), e['dt'],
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
            'max_abs_difference_fast_vs_generic': dx, 'theta': fast.theta}


def bench_lockstep_core(duration, fast=True, compiled=True):
    """ROS-free closed loop (`closed_loop.run_loop`) of vdp_duffing: steps per second;
    `fast` = the models' scalar RK4 (else the generic numpy RK4), `compiled` = the numba
    kernels (`mems_sim.jit`, else their plain path)."""
    import mems_sim.integrate as integ
    from mems_control.loop.closed_loop import run_loop
    from mems_sim import jit
    _, (sim, est, ctrl, steps) = build_core(duration=duration)
    keep = integ.FAST_PATH
    integ.FAST_PATH = fast
    try:
        with jit.reference_path(not compiled):
            t0 = time.perf_counter()
            out = run_loop(sim, est, ctrl, steps)
            wall = time.perf_counter() - t0
            used = jit.ENABLED
    finally:
        integ.FAST_PATH = keep
    return {'steps': int(len(out['t'])), 'wall_s': wall, 'steps_per_s': len(out['t']) / wall,
            'fast_path': fast, 'compiled': used}


def bench_compiled(traj, n_ticks=None):
    """Each compiled kernel's caller against the same call on the plain path (numpy/LAPACK
    and Python floats, `jit.reference_path()`), interleaved along the recorded closed loop:
    the plant's RK4 period (`integrate_period` with the disturbance), the H∞ KF step, the
    per-tick Riccati solve and the controller's `compute`. µs median/p99 per side, the ratio
    of the medians, and the largest difference seen (x, x̂, P, u)."""
    from mems_control.tools.offline import loop_objects
    from mems_control.numerics.riccati import PerTickRiccatiSolver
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


class _TrivialWork:
    """Replaces, on one LoopSession's objects, the plant step, the estimator step and the
    controller computation by (almost) nothing: the cost of the loop's messaging alone."""

    def __init__(self, session):
        sim, est, ctrl = session.plant.sim, session.estimator.est, session.controller.ctrl
        n = sim.model.n
        zeros = np.zeros(n)

        def step(u):
            sim.k += 1
            sim.t_ns += sim.dt_ns
            return None

        def compute(t, x_hat):
            ctrl.ticks += 1
            ctrl.last_setpoint = zeros
            return 0.0
        sim.step = step
        est.step = lambda t, y, u: zeros
        ctrl.compute = compute


def bench_lockstep_ros(duration, trivial=False, executor='events', loop='future'):
    """Lockstep through the topics in one process (`mems run` without recording): steps/s.

    `loop`: 'future' dispatches as `mems run` does (`LoopSession.run_until_finished`),
    'spin_once' in a Python `spin_once` loop (`LoopSession.spin_until`, the baseline)."""
    from mems_control.tools.cli.run import LoopSession, prepare_params
    params = prepare_params('vdp_duffing', duration)
    fd, path = tempfile.mkstemp(suffix='.yaml')
    os.close(fd)
    try:
        with LoopSession(params, path, executor) as session:
            if trivial:
                _TrivialWork(session)
            session.start()
            t0 = time.perf_counter()
            wall_limit = max(120.0, 50.0 * duration)
            if loop == 'future':
                session.run_until_finished(wall_limit)
            else:
                session.spin_until(lambda: session.plant.finished, wall_limit)
            wall = time.perf_counter() - t0
            steps = session.plant.sim.k
            lat = session.plant.latency.summary()
    finally:
        os.unlink(path)
    return {'steps': int(steps), 'wall_s': wall, 'steps_per_s': steps / wall,
            'trivial_work': trivial, 'executor': executor, 'loop': loop, 'latency': lat}


def bench_messaging_floor(steps=20000, collector=True, reliable=True, depth=10):
    """The loop's messaging alone, in plain rclpy: the topics, publications and deliveries of a
    lockstep step (plant: measurement, true_state, /clock; estimator: measurement, /clock,
    voltage_command in, state_estimate out; controller: state_estimate, /clock in,
    voltage_command, setpoint out; with `collector`: true_state, state_estimate, setpoint,
    voltage_command into a fourth node) with callbacks that only publish the next message
    (prebuilt CDR bytes), on one EventsExecutor as `mems run` dispatches. No node of ours
    can step faster through these topics; with the compute of the offline loop added, this
    bounds the lockstep rate through the topics from above."""
    import rclpy
    from rclpy.qos import QoSProfile
    from rclpy.task import Future
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from mems_control.ros import fast_io
    from mems_control.ros.runtime import close_ros, make_executor
    from mems_control.ros.ros_io import loop_qos
    qos = loop_qos(reliable, depth)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        names = ('plant', 'estimator', 'controller', 'collector')
        nodes = {n: rclpy.create_node(f'floor_{n}', context=ctx) for n in names}
        P, E, C, K = (nodes[n] for n in names)
        y, x = fast_io.writer(('x1', 'x3'))(0, [0.1, 0.2]), fast_io.writer(
            ('x1', 'x2', 'x3', 'x4'))(0, [0.1] * 4)
        u, clk = fast_io.writer(('voltage',), 'effort')(0, [0.5]), fast_io.encode_clock(0)
        pub = {t: fast_io.publish_function(nd.create_publisher(
                   JointState if t != '/clock' else Clock, t, qos))
               for nd, t in ((P, 'measurement'), (P, 'true_state'), (P, '/clock'),
                             (E, 'state_estimate'), (C, 'voltage_command'), (C, 'setpoint'))}
        done, count = Future(), [0]

        def sample():
            pub['measurement'](y)
            pub['true_state'](x)
            pub['/clock'](clk)

        def on_command(_):
            count[0] += 1
            if count[0] >= steps:
                if not done.done():
                    done.set_result(True)
                return
            sample()

        def on_estimate(_):
            pub['voltage_command'](u)
            pub['setpoint'](x)
        subs = [(P, JointState, 'voltage_command', on_command),
                (E, JointState, 'measurement', lambda _: pub['state_estimate'](x)),
                (E, JointState, 'voltage_command', lambda _: None),
                (E, Clock, '/clock', lambda _: None),
                (C, JointState, 'state_estimate', on_estimate),
                (C, Clock, '/clock', lambda _: None)]
        if collector:
            subs += [(K, JointState, t, lambda _: None) for t in (
                'true_state', 'state_estimate', 'setpoint', 'voltage_command')]
        for nd, kind, topic, cb in subs:
            nd.create_subscription(kind, topic, cb, QoSProfile(depth=1000) if nd is K else qos,
                                   raw=True)
        ex = make_executor('events', ctx)
        for nd in nodes.values():
            ex.add_node(nd)
        want = {'measurement': 1, 'state_estimate': 1 + collector, 'voltage_command':
                2 + collector, 'true_state': int(collector), 'setpoint': int(collector)}
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not all(
                P.count_subscribers(t) >= n for t, n in want.items()):
            ex.spin_once(timeout_sec=0.01)
        t0 = time.perf_counter()
        sample()
        while not done.done() and time.perf_counter() - t0 < 120.0:
            ex.spin_until_future_complete(done, timeout_sec=1.0)
        wall = time.perf_counter() - t0
        close_ros(ex, nodes.values(), ctx)
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
    return {'steps': count[0], 'wall_s': wall, 'steps_per_s': count[0] / wall,
            'collector': collector, 'us_per_step': wall / max(count[0], 1) * 1e6}


# ----------------------------------------------------------------------------- realtime
def _proc_sample(pid):
    """(cpu seconds, rss kB) of a live process from /proc, or None."""
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii') as fh:
            fields = fh.read().rsplit(')', 1)[1].split()
        with open(f'/proc/{pid}/status', encoding='ascii') as fh:
            rss = next(int(ln.split()[1]) for ln in fh if ln.startswith('VmRSS:'))
    except (OSError, StopIteration, IndexError, ValueError):
        return None
    tick = os.sysconf('SC_CLK_TCK')
    return (int(fields[11]) + int(fields[12])) / tick, rss


def _node_env(domain):
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['OPENBLAS_NUM_THREADS'] = '1'
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env['PYTHONPATH'] = here + os.pathsep + env.get('PYTHONPATH', '')
    return env


class DiagnosticsListener:
    """The newest /diagnostics values of each node (keyed by component: plant, estimator,
    controller), heard on ROS domain `domain` from this process."""

    def __init__(self, domain):
        import rclpy
        import rclpy.context
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=int(domain))
        self.node = rclpy.create_node('bench_diagnostics', context=self.ctx)
        self.latest = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.latest[status.name.rpartition(': ')[2]] = {
                kv.key: _diagnostic_value(kv.value) for kv in status.values}

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def close(self):
        from mems_control.ros.runtime import close_ros
        close_ros(self.executor, [self.node], self.ctx)


def _diagnostic_value(text):
    """A /diagnostics value string as the number or bool it was published from."""
    if text in ('True', 'False'):
        return text == 'True'
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def bench_realtime(rate, seconds, executor='events', reliable=False, qos_depth=1,
                   domain=None, sample_period=0.5, scenario='vdp_duffing', keep_series=False,
                   node_params=None, diagnostics=False):
    """Plant (realtime at `rate` Hz), estimator and controller as three processes.

    The plant's `stats_file` gives the achieved rate, the ticks answered before the next
    tick and the sense→actuate latency; /proc gives CPU (fraction of one core over the run)
    and RSS per node, sampled every `sample_period` s (rss_first/rss_last/rss_max). With
    `diagnostics`, the last /diagnostics values of each node (rejected inputs, ...) too.
    """
    from mems_control.config.files import resolve_scenario
    domain = 150 + os.getpid() % 50 if domain is None else int(domain)
    params_file = resolve_scenario(scenario)
    dt = 0.01
    duration = round(max(1, int(round(rate * seconds))) * dt, 9)
    env = _node_env(domain)
    tmp = tempfile.mkdtemp(prefix='mems_bench_')
    stats_path = os.path.join(tmp, 'plant_stats.json')
    common = ['-p', f'reliable:={"true" if reliable else "false"}', '-p', f'qos_depth:={qos_depth}']
    extra = {'plant': ['-p', 'mode:=realtime', '-p', f'rate:={float(rate)}', '-p',
                       f'duration:={duration}', '-p', f'stats_file:={stats_path}',
                       '-p', 'start_delay:=0.5'],
             'estimator': [], 'controller': []}
    for name, assignments in (node_params or {}).items():   # {'controller': ['rho:=8.0']}
        for item in assignments:
            extra[name] += ['-p', item]
    procs, samples = {}, {}
    listener = DiagnosticsListener(domain) if diagnostics else None
    wait = listener.spin_for if listener else time.sleep
    try:
        for name in ('controller', 'estimator', 'plant'):
            procs[name] = subprocess.Popen(
                [sys.executable, '-m', NODE_MODULES[name], '--executor', executor,
                 '--ros-args', '--params-file', params_file, *common, *extra[name]],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        limit = time.monotonic() + 60.0 + 3.0 * seconds
        while procs['plant'].poll() is None and time.monotonic() < limit:
            now = time.monotonic()
            for name, p in procs.items():
                s = _proc_sample(p.pid)
                if s is not None:
                    samples.setdefault(name, []).append((now, *s))
            wait(sample_period)
        plant_rc = procs['plant'].poll()
        for name in ('estimator', 'controller'):
            s = _proc_sample(procs[name].pid)
            if s is not None:
                samples.setdefault(name, []).append((time.monotonic(), *s))
        if listener:        # the plant's last status; one more (1 s period) from the others
            listener.spin_for(1.5)
    finally:
        if listener:
            listener.close()
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        errors = {}
        for name, p in procs.items():
            try:
                errors[name] = p.communicate(timeout=15)[1]
            except subprocess.TimeoutExpired:
                p.kill()
                errors[name] = p.communicate()[1]
    if plant_rc != 0 or not os.path.exists(stats_path):
        raise RuntimeError(f'realtime run at {rate} Hz failed (plant exit {plant_rc}): '
                           f'{(errors.get("plant") or "")[-500:]}')
    with open(stats_path, encoding='utf-8') as fh:
        stats = json.load(fh)
    os.unlink(stats_path)
    os.rmdir(tmp)
    nodes = {}
    for name, rows in samples.items():
        # CPU over the loop's run: from the first sample after the plant started (skip the
        # start-up imports) to the last one.
        rows = rows[2:] if len(rows) > 4 else rows
        (t0, c0, r0), (t1, c1, r1) = rows[0], rows[-1]
        nodes[name] = {'cpu_fraction': (c1 - c0) / (t1 - t0) if t1 > t0 else None,
                       'rss_first_kb': r0, 'rss_last_kb': r1,
                       'rss_max_kb': max(r for _, _, r in rows), 'samples': len(rows)}
        if keep_series:
            nodes[name]['rss_series_kb'] = [[round(t - t0, 2), r] for t, _, r in rows]
    if 'plant' in nodes:
        nodes['plant']['max_rss_kb_getrusage'] = stats.get('max_rss_kb')
    out = {'rate_hz': float(rate), 'seconds': seconds, 'executor': executor,
           'reliable': reliable, 'qos_depth': qos_depth,
           'achieved_rate_hz': stats['achieved_rate_hz'], 'ticks': stats['ticks'],
           'in_time_fraction': stats['in_time_fraction'],
           'command_misses': stats['command_misses'], 'latency': stats['latency'],
           'nodes': nodes}
    if listener:
        out['diagnostics'] = listener.latest
    return out


def bench_soak(seconds, rate=1000.0, executor='events', reliable=False, qos_depth=1,
               domain=None, sample_period=1.0):
    """One long realtime run; RSS per node sampled every `sample_period` s: growth after
    warm-up; the nodes' last /diagnostics (rejected inputs, safe-state entries, ...)."""
    res = bench_realtime(rate, seconds, executor, reliable, qos_depth, domain=domain,
                         sample_period=sample_period, keep_series=True, diagnostics=True)
    for node in res['nodes'].values():
        series = node['rss_series_kb']
        # warm-up: imports, first solves, DDS pools (~5-10 s); growth is counted after it
        warm = next((i for i, (t, _) in enumerate(series) if t >= min(30.0, 0.1 * seconds)),
                    0)
        t = np.array([p[0] for p in series[warm:]], dtype=float)
        r = np.array([p[1] for p in series[warm:]], dtype=float)
        node['rss_warm_kb'] = int(r[0]) if r.size else None
        node['rss_growth_kb'] = int(r[-1] - r[0]) if r.size else None
        node['rss_slope_kb_per_min'] = (float(np.polyfit(t, r, 1)[0] * 60.0)
                                        if r.size > 2 else None)
    return res


# ----------------------------------------------------------------------------- all
def machine_info():
    info = {'python': platform.python_version(), 'platform': platform.platform(),
            'cpus': os.cpu_count(), 'numpy': np.__version__}
    try:
        with open('/proc/cpuinfo', encoding='ascii', errors='replace') as fh:
            info['cpu'] = next((ln.split(':', 1)[1].strip() for ln in fh
                                if ln.startswith('model name')), platform.processor())
    except OSError:
        info['cpu'] = platform.processor()
    try:
        info['load_average'] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    import scipy
    info['scipy'] = scipy.__version__
    from mems_sim import jit
    info['numba'] = jit.version() if jit.AVAILABLE else 'off'
    try:
        from importlib.metadata import version
        info['rclpy'] = version('ros-jazzy-rclpy')
    except Exception:  # a Jazzy install: no distribution metadata
        info['rclpy'] = 'system'
    info['rmw'] = os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)')
    info['OPENBLAS_NUM_THREADS'] = os.environ.get('OPENBLAS_NUM_THREADS')
    return info


def run_bench(quick=False, realtime=True, rates=REALTIME_RATES, seconds=None, soak=0.0,
              baseline_executor='single', reliable=False, qos_depth=1, domain=None, log=None,
              repeats=3):
    """Every section; returns the JSON-able result (with `targets`). The 1 kHz EventsExecutor
    run, the one the targets judge, is repeated `repeats` times (its in-time fraction varies
    by a few tenths of a percent from run to run on a shared machine): the targets take the
    median run."""
    log = log or (lambda msg: None)
    res = {'quick': quick, 'machine': machine_info()}
    duration = 2.0 if quick else 40.0
    log('closed-loop trajectory (ROS-free) ...')
    traj = closed_loop_trajectory(duration)
    warm = 10 if quick else 20
    log('per-tick Riccati vs scipy ...')
    # the controller's own problems: Jacobians at x̂ along the recorded closed loop; B(τ) of
    # the input mode; Q, r, ρ of the scenario
    c = traj['params']['controller']['ros__parameters']
    states = traj['x_hat']
    from mems_sim.models import make_model
    model = make_model('vdp_duffing', input_mode=c.get('input_mode', 'voltage'))
    Bs = [model.input_matrix(t) for t in traj['t']]
    ric = benchmark_riccati(states=states, Bs=Bs, Q=np.diag(c['Q']), r=c['r'], rho=c['rho'],
                            warmup=warm, include_robust=True)
    ric['source'] = f'closed loop vdp_duffing, {len(states)} ticks of dt = 0.01'
    res['riccati'] = ric
    log('open-loop 1 kHz sequence ...')
    res['riccati_1khz'] = benchmark_riccati(n_problems=200 if quick else 2000, seed=1,
                                            include_robust=False, warmup=warm)
    res['riccati_1khz']['source'] = 'open loop, 1 kHz ticks (scripts/bench_riccati.py)'
    log('controller tick ...')
    res['controller_tick'] = bench_controller_tick(traj)
    log('H-infinity KF step ...')
    res['kf_step'] = bench_kf_step(traj)
    log('compiled kernels vs their plain path ...')
    res['compiled'] = bench_compiled(traj, 200 if quick else None)
    log('lockstep, ROS-free ...')
    core_d = 4.0 if quick else 40.0
    res['lockstep'] = {
        'core_fast': bench_lockstep_core(core_d, fast=True),
        'core_plain': bench_lockstep_core(core_d / 4.0, fast=True, compiled=False),
        'core_generic': bench_lockstep_core(1.0 if quick else 10.0, fast=False, compiled=False),
    }
    log('lockstep through the topics, one process ...')
    ros_d = 0.5 if quick else 10.0
    res['lockstep']['ros_full'] = bench_lockstep_ros(ros_d)
    res['lockstep']['ros_trivial'] = bench_lockstep_ros(ros_d, trivial=True)
    res['lockstep']['ros_full_spin_once'] = bench_lockstep_ros(ros_d, loop='spin_once')
    log('the messaging floor of those topics ...')
    floor_steps = 2000 if quick else 20000
    res['lockstep']['floor'] = bench_messaging_floor(floor_steps, collector=True)
    res['lockstep']['floor_loop_only'] = bench_messaging_floor(floor_steps, collector=False)
    res['realtime'] = []
    if realtime:
        secs = seconds or (1.5 if quick else 6.0)
        for rate in (rates[:1] if quick else rates):
            for ex in (('events',) if quick else ('events', baseline_executor)):
                runs = repeats if (rate == 1000.0 and ex == 'events') else 1
                for i in range(runs):
                    log(f'realtime, 3 processes, {rate:g} Hz, {ex} executor'
                        + (f' (run {i + 1} of {runs})' if runs > 1 else '') + ' ...')
                    res['realtime'].append(bench_realtime(rate, secs, ex, reliable,
                                                          qos_depth, domain=domain))
    if soak:
        log(f'soak: {soak:g} s at 1 kHz ...')
        res['soak'] = bench_soak(soak, reliable=reliable, qos_depth=qos_depth, domain=domain)
    res['targets'] = targets(res)
    return res


def median_realtime(runs, rate, executor):
    """The run of that rate and executor with the median in-time fraction (the lower middle
    one of an even number), or None."""
    same = sorted((r for r in runs if r['rate_hz'] == rate and r['executor'] == executor),
                  key=lambda r: r['in_time_fraction'] or 0.0)
    return same[(len(same) - 1) // 2] if same else None


def targets(res):
    """Each target of the issue: value, target, met."""
    out = {}
    ric = res['riccati']
    out['riccati_speedup'] = {'value': ric['ratio_median'], 'target': TARGETS['riccati_speedup'],
                              'met': ric['ratio_median'] >= TARGETS['riccati_speedup']}
    out['riccati_residual'] = {'value': ric['max_rel_residual'],
                               'target': TARGETS['riccati_residual'],
                               'met': ric['max_rel_residual'] <= TARGETS['riccati_residual']}
    out['riccati_psd'] = {'value': f"{ric['n_psd_verified']}/{ric['n_ok']}",
                          'target': 'all', 'met': ric['n_psd_verified'] == ric['n_ok']}
    ls = res['lockstep']
    core = ls['core_fast']['steps_per_s']
    ros = ls['ros_full']['steps_per_s']
    t = TARGETS['lockstep_steps_per_s']
    out['lockstep_offline_steps_per_s'] = {'value': core, 'target': t, 'met': core >= t}
    out['lockstep_topics_steps_per_s'] = {'value': ros, 'target': t, 'met': ros >= t}
    if 'floor' in ls:      # the floor's time per step plus the offline loop's: an upper bound
        bound = 1.0 / (1.0 / ls['floor']['steps_per_s'] + 1.0 / core)
        out['lockstep_topics_upper_bound'] = {'value': bound, 'target': t, 'met': bound >= t}
    rt = median_realtime(res.get('realtime', ()), 1000.0, 'events')
    if rt:
        r = rt
        p99 = r['latency']['p99_us']
        out['realtime_1khz_in_time'] = {'value': r['in_time_fraction'],
                                        'target': TARGETS['realtime_in_time'],
                                        'met': (r['in_time_fraction'] or 0) >=
                                        TARGETS['realtime_in_time']}
        out['realtime_1khz_p99_us'] = {'value': p99, 'target': TARGETS['realtime_p99_us'],
                                       'met': p99 is not None and p99 <= TARGETS['realtime_p99_us']}
    if 'soak' in res:
        growth = {k: v['rss_growth_kb'] for k, v in res['soak']['nodes'].items()}
        out['soak_rss_growth_kb'] = {'value': growth, 'target': '<= 1% of RSS',
                                     'met': all(g is not None and g <= 0.01 * v['rss_warm_kb']
                                                for g, v in zip(growth.values(),
                                                                res['soak']['nodes'].values()))}
    return out


def _f(v, fmt='.1f'):
    return '-' if v is None else format(v, fmt)


def format_table(res):
    """The benchmark as a plain-text table."""
    m = res['machine']
    lines = [f"machine: {m.get('cpu')}, {m['cpus']} cores, load {m.get('load_average')}; "
             f"Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, numba "
             f"{m.get('numba')}, rclpy "
             f"{m['rclpy']}, {m['rmw']}", '']
    ric = res['riccati']
    lines.append(f"per-tick Riccati (6.111), {ric['source']}")
    lines.append('  ' + format_riccati_table(ric).replace('\n', '\n  '))
    r1 = res['riccati_1khz']
    lines.append(f"  {r1['source']}: per-tick {r1['pertick_median_us']:.1f} us (p99 "
                 f"{r1['pertick_p99_us']:.1f}) vs scipy {r1['scipy_median_us']:.1f} us: "
                 f"{r1['ratio_median']:.1f}x, max residual {r1['max_rel_residual']:.1e}")
    lines.append('')
    lines.append(f"{'tick (median / p99 us)':<44}{'project':>18}{'baseline':>18}{'ratio':>8}")
    ct = res['controller_tick']
    lines.append(f"{'controller tick: per-tick solver | scipy':<44}"
                 f"{_f(ct['pertick']['median_us']):>9} /{_f(ct['pertick']['p99_us']):>7}"
                 f"{_f(ct['scipy']['median_us']):>9} /{_f(ct['scipy']['p99_us']):>7}"
                 f"{ct['ratio_median']:>7.1f}x")
    kf = res['kf_step']
    lines.append(f"{'H-inf KF step: scalar RK4 | numpy RK4':<44}"
                 f"{_f(kf['hinf_kf']['median_us']):>9} /{_f(kf['hinf_kf']['p99_us']):>7}"
                 f"{_f(kf['hinf_kf_generic_rk4']['median_us']):>9} /"
                 f"{_f(kf['hinf_kf_generic_rk4']['p99_us']):>7}{kf['ratio_median']:>7.1f}x")
    lines.append(f"{'  (filterpy EKF step, for reference)':<44}"
                 f"{_f(kf['ekf_filterpy']['median_us']):>9} /{_f(kf['ekf_filterpy']['p99_us']):>7}")
    lines.append(f"  max |x_hat fast - generic| {kf['max_abs_difference_fast_vs_generic']:.1e}, "
                 f"max |u per-tick - scipy| {ct['max_abs_u_difference']:.1e}")
    lines.append('')
    cp = res.get('compiled')
    if cp:
        lines.append('')
        lines.append(f"{'compiled (numba) | plain path (median / p99 us)':<44}"
                     f"{'compiled':>18}{'plain':>18}{'ratio':>8}  max |diff|")
        labels = {'plant_rk4_period': 'plant RK4 period (10 sub-steps)',
                  'hinf_kf_step': 'H-inf KF step (6.124-6.125)',
                  'riccati_solve': 'per-tick Riccati solve (6.111)',
                  'controller_compute': 'controller compute (Jacobian..u)'}
        for key, label in labels.items():
            v = cp[key]
            lines.append(f"{label:<44}{_f(v['compiled']['median_us']):>9} /"
                         f"{_f(v['compiled']['p99_us']):>7}{_f(v['plain']['median_us']):>9} /"
                         f"{_f(v['plain']['p99_us']):>7}{v['ratio_median']:>7.1f}x"
                         f"  {v['max_abs_difference']:.1e}")
        if not cp['compiled_available']:
            lines.append('  (numba not importable or MEMS_NUMBA=0: both columns are the plain path)')
    lines.append('')
    ls = res['lockstep']
    lines.append(f"{'lockstep, one process (steps/s)':<44}{'project':>18}{'baseline':>18}")
    lines.append(f"{'offline (mems run --offline): compiled | plain':<44}"
                 f"{ls['core_fast']['steps_per_s']:>18.0f}{ls['core_plain']['steps_per_s']:>18.0f}")
    lines.append(f"{'offline: plain | generic numpy RK4':<44}"
                 f"{ls['core_plain']['steps_per_s']:>18.0f}{ls['core_generic']['steps_per_s']:>18.0f}")
    lines.append(f"{'through the topics: full | trivial work':<44}"
                 f"{ls['ros_full']['steps_per_s']:>18.0f}{ls['ros_trivial']['steps_per_s']:>18.0f}")
    if 'ros_full_spin_once' in ls:
        lines.append(f"{'through the topics: future | spin_once loop':<44}"
                     f"{ls['ros_full']['steps_per_s']:>18.0f}"
                     f"{ls['ros_full_spin_once']['steps_per_s']:>18.0f}")
    if 'floor' in ls:
        lines.append(f"{'messaging floor, no work: mems run | 3 nodes':<44}"
                     f"{ls['floor']['steps_per_s']:>18.0f}"
                     f"{ls['floor_loop_only']['steps_per_s']:>18.0f}")
        bound = 1.0 / (1.0 / ls['floor']['steps_per_s'] + 1.0 / ls['core_fast']['steps_per_s'])
        lines.append(f"  floor {ls['floor']['us_per_step']:.0f} us + offline compute "
                     f"{1e6 / ls['core_fast']['steps_per_s']:.0f} us a step: at most "
                     f"{bound:.0f} steps/s through these topics")
    if res.get('realtime'):
        lines.append('')
        lines.append('realtime, three processes (qos: '
                     f"{'reliable' if res['realtime'][0]['reliable'] else 'best effort'}, depth "
                     f"{res['realtime'][0]['qos_depth']})")
        lines.append(f"{'rate':>6} {'executor':<8}{'achieved':>9}{'in time':>9}"
                     f"{'p50 us':>8}{'p99 us':>8}{'max us':>8}  "
                     f"{'CPU % plant/est/ctrl':<22}{'RSS MB plant/est/ctrl':<22}")
        for r in res['realtime']:
            nd, lat = r['nodes'], r['latency']
            cpu = '/'.join(_f(100 * (nd.get(k, {}).get('cpu_fraction') or 0), '.0f')
                           for k in ('plant', 'estimator', 'controller'))
            rss = '/'.join(_f(nd.get(k, {}).get('rss_max_kb', 0) / 1024, '.0f')
                           for k in ('plant', 'estimator', 'controller'))
            it = r['in_time_fraction']
            lines.append(f"{r['rate_hz']:>6.0f} {r['executor']:<8}"
                         f"{_f(r['achieved_rate_hz'], '.0f'):>9}"
                         f"{_f(None if it is None else 100 * it, '.1f'):>8}%"
                         f"{_f(lat['p50_us'], '.0f'):>8}{_f(lat['p99_us'], '.0f'):>8}"
                         f"{_f(lat['max_us'], '.0f'):>8}  {cpu:<22}{rss:<22}")
        same = [r for r in res['realtime'] if r['rate_hz'] == 1000.0
                and r['executor'] == 'events']
        if len(same) > 1:
            lines.append(f"  1000 Hz events, {len(same)} runs: in time "
                         + ' / '.join(_f(100 * (r['in_time_fraction'] or 0), '.2f')
                                      for r in same)
                         + ' %, p99 ' + ' / '.join(_f(r['latency']['p99_us'], '.0f')
                                                   for r in same)
                         + ' us (targets: the median run)')
    if 'soak' in res:
        lines.append('')
        lines.append(format_soak(res['soak']))
    lines.append('')
    lines.append('targets:')
    for name, t in res['targets'].items():
        v = t['value']
        vs = (f'{v:.4g}' if isinstance(v, float) else str(v))
        lines.append(f"  {name:<30}{vs:>14}  target {t['target']!s:<14} "
                     f"{'met' if t['met'] else 'NOT met'}")
    return '\n'.join(ln.rstrip() for ln in lines)


# counters of the nodes' /diagnostics shown beside the rejected inputs in the soak table
SOAK_COUNTS = ('safe_entries', 'clock_resets', 'predictions', 'missing_commands', 'failures',
               'infeasible_ticks', 'parameter_refusals')


def format_soak(s):
    """The soak run as text: rate, deadline misses, latency; per node RSS at the start, after
    the warm-up and at the end (growth counted after the warm-up) and the rejected inputs."""
    lat = s['latency']
    lines = [f"soak {s['seconds']:g} s at {s['rate_hz']:g} Hz, qos "
             f"{'reliable' if s['reliable'] else 'best effort'} depth {s['qos_depth']}: "
             f"{s['ticks']} ticks, achieved {_f(s['achieved_rate_hz'])} Hz, in time "
             f"{_f(None if s['in_time_fraction'] is None else 100 * s['in_time_fraction'])}% "
             f"({s['command_misses']} deadline misses); sense-to-actuate latency p50 "
             f"{_f(lat['p50_us'], '.0f')} us, p99 {_f(lat['p99_us'], '.0f')} us, max "
             f"{_f(lat['max_us'], '.0f')} us",
             f"  {'node':<11}{'RSS kB: start':>14}{'warm':>8}{'end':>8}{'growth':>8}"
             f"{'kB/min':>8}{'rejected':>10}  counts"]
    diags = s.get('diagnostics', {})
    for k in ('plant', 'estimator', 'controller'):
        v, d = s['nodes'].get(k), diags.get(k, {})
        if not v:
            continue
        counts = ', '.join(f'{key}={val}' for key, val in d.items()
                           if key.startswith('rejected.') or key in SOAK_COUNTS)
        lines.append(f"  {k:<11}{v['rss_first_kb']:>14}{_f(v['rss_warm_kb'], 'd'):>8}"
                     f"{v['rss_last_kb']:>8}{_f(v['rss_growth_kb'], 'd'):>8}"
                     f"{_f(v['rss_slope_kb_per_min'], '.0f'):>8}"
                     f"{d.get('rejected_inputs', '-'):>10}  {counts}")
    return '\n'.join(lines)


def add_arguments(parser):
    parser.add_argument('--json', metavar='FILE', help='write the results as JSON')
    parser.add_argument('--quick', action='store_true',
                        help='tiny sizes (a smoke test, ~30 s): not for the figures')
    parser.add_argument('--no-realtime', action='store_true',
                        help='skip the three-process realtime runs')
    parser.add_argument('--rates', type=float, nargs='+', default=list(REALTIME_RATES),
                        help='realtime plant rates in Hz (default 250 500 1000)')
    parser.add_argument('--seconds', type=float,
                        help='wall seconds per realtime run (default 6; quick 1.5)')
    parser.add_argument('--repeats', type=int, default=3,
                        help='runs of the 1 kHz EventsExecutor configuration (default 3; the '
                        'targets take the median run)')
    parser.add_argument('--soak', type=float, default=0.0, metavar='SECONDS',
                        help='also a long 1 kHz realtime run sampling RSS (e.g. 300)')
    parser.add_argument('--reliable', action='store_true',
                        help='realtime runs with reliable QoS (default best effort)')
    parser.add_argument('--qos-depth', type=int, default=1,
                        help='history depth of the loop topics in the realtime runs (default 1)')
    parser.add_argument('--baseline-executor', choices=('single',), default='single',
                        help='executor of the realtime baseline runs')
    parser.add_argument('--domain', type=int,
                        help='ROS_DOMAIN_ID of the realtime node processes (default: a '
                        'private one, 150 + pid %% 50)')
    return parser


def cmd_bench(args):
    def log(msg):
        print(msg, file=sys.stderr, flush=True)
    res = run_bench(quick=args.quick, realtime=not args.no_realtime, rates=tuple(args.rates),
                    seconds=args.seconds, soak=args.soak, reliable=args.reliable,
                    qos_depth=args.qos_depth, baseline_executor=args.baseline_executor,
                    domain=args.domain, log=log, repeats=max(1, args.repeats))
    print(format_table(res))
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(res, fh, indent=2, default=_json_default)
    return 0


def _json_default(o):
    if hasattr(o, 'item'):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def main(argv=None):
    parser = add_arguments(argparse.ArgumentParser(prog='mems bench', description=__doc__
                                                   .split('\n\n')[0]))
    return cmd_bench(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
