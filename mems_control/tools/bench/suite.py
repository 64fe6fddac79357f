"""Every section of `mems bench` in one run, with the machine it ran on."""
import os
import platform

import numpy as np

from mems_control.tools.bench.lockstep import bench_lockstep_core, bench_lockstep_ros
from mems_control.tools.bench.numerics import (bench_compiled, bench_controller_tick,
                                               bench_kf_step, benchmark_riccati)
from mems_control.tools.bench.problems import closed_loop_trajectory
from mems_control.tools.bench.realtime import REALTIME_RATES, bench_realtime, bench_soak
from mems_control.tools.bench.targets import targets


def machine_info():
    """Describe the machine, its load and the versions the figures are measured with."""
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
              repeats=5, sweep=True, fleet=False, pause=None):
    """Run every section; return the JSON-able result (with `targets`).

    The 1 kHz EventsExecutor run, the one the targets judge, is repeated `repeats` times of
    10 s (its in-time fraction varies from run to run on a shared machine): the targets take
    the median run and the worst. `pause` (seconds, every): the soak's processes stand still
    together that often (`pauses.ProcessPauser`).
    """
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
    from mems_control.ros.messaging_floor import bench_messaging_floor
    floor_steps = 2000 if quick else 20000
    res['lockstep']['floor'] = bench_messaging_floor(floor_steps, collector=True)
    res['lockstep']['floor_loop_only'] = bench_messaging_floor(floor_steps, collector=False)
    res['realtime'] = []
    if realtime:
        for rate in (rates[:1] if quick else rates):
            for ex in (('events',) if quick else ('events', baseline_executor)):
                judged = rate == 1000.0 and ex == 'events'   # the runs the targets judge
                runs = repeats if judged else 1
                secs = seconds or (1.5 if quick else (10.0 if judged else 6.0))
                for i in range(runs):
                    log(f'realtime, 3 processes, {rate:g} Hz, {ex} executor'
                        + (f' (run {i + 1} of {runs})' if runs > 1 else '') + ' ...')
                    res['realtime'].append(bench_realtime(rate, secs, ex, reliable,
                                                          qos_depth, domain=domain))
    if soak:
        log(f'soak: {soak:g} s at 1 kHz ...')
        res['soak'] = bench_soak(soak, reliable=reliable, qos_depth=qos_depth, domain=domain,
                                 kill_estimator=True, pause=pause)
    if fleet:       # --fleet: the scaling on one host ...
        from mems_control.tools.bench.fleet import bench_fleet
        res['fleet'] = bench_fleet(quick=quick, reliable=reliable, qos_depth=qos_depth,
                                   domain=domain, log=log)
        # ... and the loops across hosts (two network namespaces; skipped where not root)
        from mems_control.tools.bench.hosts import bench_hosts
        res['hosts'] = bench_hosts(seconds=seconds or (1.5 if quick else 6.0),
                                   lockstep_duration=0.5 if quick else 2.0, domain=domain,
                                   log=log, reliable=reliable, qos_depth=qos_depth)
    if sweep:
        from mems_control.tools.bench.sweep import bench_sweep
        res['sweep'] = bench_sweep(quick=quick, log=log)
    res['targets'] = targets(res)
    return res
