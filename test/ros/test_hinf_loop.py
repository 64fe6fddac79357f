"""Closed loop of the Van der Pol–Duffing MEMS: H-infinity control with the H-infinity KF.

Acceptance figures of the H-infinity issue (lockstep, fixed seed, vdp_duffing.yaml): RMS
tracking error over the second half x1 ≤ 0.02, x2 ≤ 0.03, x3 ≤ 0.03, x4 ≤ 0.06; RMS
estimation error of x2, x4 ≤ 0.02; carrier mode x1 ≤ 0.1, no NaN, infeasible ticks counted.
"""
import math
import signal
import time

import numpy as np
import pytest

from mems_control.tools.session import LoopSession, prepare_params, run_closed_loop
from mems_control.loop.closed_loop import run_loop
from mems_control.config.factories import loop_objects
from mems_control.config.files import config_dir
from mems_control.loop.metrics import run_metrics

#: the plant waits this long for a lockstep command: on a loaded machine a stall of a node is
#: then no miss (a miss holds the last command, and the run is no longer the loop's)
PATIENT = 'plant.lockstep_timeout=120'

TRACKING_BOUND = {'x1': 0.02, 'x2': 0.03, 'x3': 0.03, 'x4': 0.06}
ESTIMATION_BOUND = {'x2': 0.02, 'x4': 0.02}
SCENARIOS = [f'vdp_setpoint{i}' for i in range(1, 7)]


def core_loop(scenario='vdp_duffing', overrides=(), duration=None):
    """Run the same loop as `mems run` without ROS: the composition root's objects.

    vdp_duffing's default estimates the model parameters with the state: the estimate
    carries them as extra entries, which the controller takes into its model.
    """
    params = prepare_params(scenario, duration, overrides=overrides)
    sim, est, ctrl, steps = loop_objects(params)
    out = run_loop(sim, est, ctrl, steps)
    metrics = run_metrics(sim.model.state_names, out['t'], out['x'], out['x_hat'], out['x_d'],
                          out['u'], ctrl.infeasible_ticks)
    return metrics, out, ctrl


def assert_acceptance(metrics):
    for nm, bound in TRACKING_BOUND.items():
        assert metrics['rms_tracking_error'][nm] <= bound, (nm, metrics['rms_tracking_error'])
    for nm, bound in ESTIMATION_BOUND.items():
        assert metrics['rms_estimation_error'][nm] <= bound, (nm, metrics['rms_estimation_error'])


def test_core_loop_meets_acceptance_in_voltage_mode():
    metrics, out, ctrl = core_loop()
    assert_acceptance(metrics)
    assert metrics['infeasible_ticks'] == 0
    assert metrics['finite']


def test_without_feedforward_a_moving_reference_leaves_a_larger_error():
    with_ff, _, _ = core_loop()
    without, _, _ = core_loop(overrides=['controller.feedforward=false'])
    assert without['rms_tracking_error']['x1'] > 3 * with_ff['rms_tracking_error']['x1']


def test_lqr_baseline_runs_and_differs_from_hinf():
    hinf, out_h, _ = core_loop(duration=10.0)
    lqr, out_l, ctrl = core_loop(overrides=['controller.method=lqr'], duration=10.0)
    assert ctrl.effective_rho == math.inf
    assert np.max(np.abs(out_h['u'] - out_l['u'])) > 1e-3   # ρ = 6 changes the gain
    assert lqr['finite']


def test_carrier_mode_stays_bounded_and_counts_infeasible_ticks():
    metrics, out, ctrl = core_loop(overrides=['*.input_mode=carrier'])
    assert metrics['finite']
    assert metrics['rms_tracking_error']['x1'] <= 0.1, metrics['rms_tracking_error']
    # B(τ) = cos(ντ) e4 → 0 twice a period: there the Riccati equation is infeasible.
    assert metrics['infeasible_ticks'] > 0
    assert np.all(np.abs(out['u']) <= ctrl.u_max + 1e-12)
    t_bad = out['t'][1:]
    assert np.all(np.isfinite(out['u'])) and t_bad.size


@pytest.mark.parametrize('scenario', SCENARIOS)
@pytest.mark.parametrize('mode', ['voltage', 'carrier'])
def test_six_scenarios_run_to_completion(scenario, mode):
    metrics, out, _ = core_loop(scenario, overrides=[f'*.input_mode={mode}'])
    assert metrics['finite'] and metrics['ticks'] == 4000
    bound = 0.05 if mode == 'voltage' else 0.15
    assert metrics['rms_tracking_error']['x1'] <= bound, metrics['rms_tracking_error']


def test_ros_lockstep_run_meets_acceptance_and_equals_the_core_loop(tmp_path):
    """Through the topics, in one process: the same numbers as the loop without ROS."""
    params = prepare_params('vdp_duffing', overrides=[PATIENT])
    metrics, data = run_closed_loop(params, str(tmp_path), quiet=True, timeout=600)
    assert_acceptance(metrics)
    assert metrics['ticks'] == 4000 and metrics['infeasible_ticks'] == 0
    assert metrics['command_misses'] == 0 and metrics['rejected_inputs'] == 0
    assert (tmp_path / 'metrics.json').exists() and (tmp_path / 'params.yaml').exists()
    core, out, _ = core_loop()
    np.testing.assert_allclose(data['x'], out['x'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['x_hat'], out['x_hat'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['u'], out['u'], rtol=0, atol=1e-12)
    # the estimated parameters, the estimate's extra entries, at the end of the run
    diag = metrics['estimator_diagnostics']
    for j, name in enumerate(('gamma1', 'Omega2', 'k', 'gamma2', 'delta')):
        assert abs(diag[f'estimate_{name}'] - out['x_hat_extra'][-1, j]) <= 1e-12, name


def test_ros_lockstep_run_with_dropouts_equals_the_core_loop(tmp_path):
    """Lose samples (dropout 0.2, seed 1): the same trajectory as `run_loop` to 1e-12.

    In lockstep the plant waits for every sample, the estimator answers a lost one with its
    prediction (y = None) and the controller commands it, as `run_loop` does: no lockstep
    miss, no rejected input.
    """
    overrides = ['plant.dropout=0.2']
    params = prepare_params('vdp_duffing', duration=10.0, overrides=[*overrides, PATIENT])
    metrics, data = run_closed_loop(params, str(tmp_path), quiet=True, timeout=600,
                                    record=False)
    core, out, _ = core_loop(overrides=overrides, duration=10.0)
    assert metrics['ticks'] == out['t'].size == 1000
    assert metrics['command_misses'] == 0 and metrics['rejected_inputs'] == 0
    np.testing.assert_allclose(data['x'], out['x'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['x_hat'], out['x_hat'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data['u'], out['u'], rtol=0, atol=1e-12)
    skipped = metrics['estimator_diagnostics']['updates_skipped']
    assert 150 <= skipped <= 250, f'dropout 0.2 of 1000 samples lost {skipped}'


def _set_parameters(session, client_node, node, params, wall=10.0):
    from rcl_interfaces.srv import SetParameters
    cli = client_node.create_client(SetParameters, f'/{node}/set_parameters')
    session.spin_until(cli.service_is_ready, wall)
    req = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
    fut = cli.call_async(req)
    session.spin_until(fut.done, wall)
    client_node.destroy_client(cli)
    return fut.result().results


def test_runtime_parameter_changes_through_the_set_parameters_service(tmp_path):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    params = prepare_params('vdp_duffing', duration=20.0)
    holder = {}

    def client(context):
        holder['node'] = Node('param_client', context=context)
        return holder['node']

    with LoopSession(params, str(tmp_path / 'p.yaml'), extra_nodes=[client]) as s:
        s.start()
        s.spin_until(lambda: s.plant.sim.t >= 5.0, 120)
        cli = holder['node']
        ok = _set_parameters(s, cli, 'controller', [Parameter('rho', value=8.0)])
        assert ok[0].successful and s.controller.ctrl.rho == 8.0
        bound = s.controller.ctrl.rho_min().rho_min
        low = _set_parameters(s, cli, 'controller', [Parameter('rho', value=0.5 * bound)])
        assert not low[0].successful and 'rho_min' in low[0].reason
        neg = _set_parameters(s, cli, 'controller', [Parameter('rho', value=-1.0)])
        assert not neg[0].successful and neg[0].reason
        badq = _set_parameters(s, cli, 'controller', [Parameter('Q', value=[1.0, 2.0])])
        assert not badq[0].successful and 'Q' in badq[0].reason
        nonpd = _set_parameters(s, cli, 'controller',
                                [Parameter('Q', value=[1.0, 1.0, -1.0, 1.0])])
        assert not nonpd[0].successful and 'positive definite' in nonpd[0].reason
        theta = _set_parameters(s, cli, 'estimator', [Parameter('theta', value=1e6)])
        assert not theta[0].successful and 'theta' in theta[0].reason
        assert s.controller.ctrl.rho == 8.0 and s.estimator.est.theta == 0.01
        s.spin_until(lambda: s.plant.finished, 300)
        s.drain()
        metrics, _ = s.metrics()
    assert metrics['ticks'] == 2000
    assert metrics['rms_tracking_error']['x1'] <= TRACKING_BOUND['x1']


def test_three_processes_complete_a_short_scenario(tmp_path, node_processes, ros_args):
    """Plant, estimator and controller as separate processes on a private domain."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    params_file = f'{config_dir()}/vdp_duffing.yaml'
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = Node('listener', context=ctx)
    got = []
    # The listener is outside the lockstep gate: the loop runs as fast as its three nodes and a
    # listener that falls more than a keep-last history behind loses the oldest commands. Both
    # histories (the controller's writer, this reader) hold the whole run of 300 commands.
    node.create_subscription(JointState, 'voltage_command', lambda m: got.append(m), 1000)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        with node_processes as procs:
            for name in ('estimator', 'controller', 'plant'):
                # start_delay: time for this listener to discover the nodes before sample 0.
                # The 300 lockstep steps take well under a second now; when Fast DDS misses
                # the first burst of participant announcements the next comes ~3 s later:
                # wait past it.
                extra = ({'duration': 3.0, 'start_delay': 4.0} if name == 'plant' else
                         {'qos_depth': 1000} if name == 'controller' else {})
                procs.start(name, *ros_args(params_file, extra))
            t0 = time.monotonic()
            while procs['plant'].running and time.monotonic() - t0 < 90:
                ex.spin_once(timeout_sec=0.05)
            assert procs['plant'].poll() == 0, procs['plant'].describe()
            # the listener may still be behind: take what is queued up to the last command
            t0 = time.monotonic()
            while not (got and got[-1].header.stamp.nanosec == 990_000_000
                       and got[-1].header.stamp.sec == 2) and time.monotonic() - t0 < 30:
                ex.spin_once(timeout_sec=0.05)
            for name in ('estimator', 'controller'):
                procs[name].send_signal(signal.SIGINT)
            for name in ('estimator', 'controller'):
                procs[name].wait(timeout=20)
                procs[name].assert_clean_exit()
            assert 'simulation finished at t=3.0000' in procs['plant'].stderr()
        # The listener may miss the first commands while it discovers the others; once matched
        # it misses none: one command per sample, in order, to the last (t = 2.99).
        assert len(got) >= 200
        stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got])
        np.testing.assert_allclose(np.diff(stamps), 0.01, atol=1e-9)
        assert abs(stamps[-1] - 2.99) < 1e-9
        u = np.array([m.effort[0] for m in got])
        assert np.all(np.isfinite(u))
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
