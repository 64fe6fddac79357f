"""Parameters under load, and the audit of every node's parameter declarations.

Under load: a storm of valid and invalid `set_parameters` / `set_parameters_atomically`
service calls during a lockstep closed-loop run.

Storm: the VdP–Duffing default (config/vdp_duffing.yaml) runs 20 time units; every 0.25 time
units a client node sends one request drawn with a fixed seed from valid changes (ρ in
[7, 10], a positive diagonal Q, θ small, the plant's σ) and invalid ones (ρ ≤ 0, ρ below
ρ_min, NaN, wrong-size Q, Q not positive definite, dropout 1.5, a read-only parameter, an
undeclared name, a wrong type, an atomic batch of a valid and an invalid value). Every invalid
one is refused with a reason naming what is wrong and changes nothing (an atomic batch: none
of its members); every valid one is applied; each node's `parameter_refusals` equals the
refusals it was sent; the tracking stays within the acceptance bound (RMS x1 over the second
half ≤ 0.02, test_hinf_loop) and every command is finite.
"""
import math
import os
import tempfile

import numpy as np
import pytest

from mems_control.tools.session import LoopSession, prepare_params

TRACKING_BOUND_X1 = 0.02       # test_hinf_loop.TRACKING_BOUND['x1']


def _call(session, client, srv_type, name, request, wall=10.0):
    cli = client.create_client(srv_type, name)
    session.spin_until(cli.service_is_ready, wall)
    fut = cli.call_async(request)
    session.spin_until(fut.done, wall)
    client.destroy_client(cli)
    return fut.result()


def set_parameters(session, client, node, params, atomic=False):
    """[(successful, reason)] of one service call (one result for an atomic batch)."""
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    msgs = [p.to_parameter_msg() for p in params]
    if atomic:
        res = _call(session, client, SetParametersAtomically,
                    f'/{node}/set_parameters_atomically',
                    SetParametersAtomically.Request(parameters=msgs)).result
        return [(res.successful, res.reason)]
    res = _call(session, client, SetParameters, f'/{node}/set_parameters',
                SetParameters.Request(parameters=msgs)).results
    return [(r.successful, r.reason) for r in res]


def requests(session, rng):
    """Draw one request: (node, [Parameter], atomic, valid, words).

    The reason of a refusal must contain one of the words.
    """
    from rclpy.parameter import Parameter as P
    kind = rng.integers(0, 16)
    if kind == 0:
        return 'controller', [P('rho', value=float(rng.uniform(7.0, 10.0)))], False, True, ()
    if kind == 1:
        q = [float(v) for v in rng.uniform(0.8, 1.5, 4)]
        return 'controller', [P('Q', value=q)], False, True, ()
    if kind == 2:
        return 'estimator', [P('theta', value=float(rng.uniform(0.005, 0.015)))], False, \
            True, ()
    if kind == 3:
        name = ('sigma_v', 'sigma_w')[rng.integers(0, 2)]
        return 'plant', [P(name, value=float(rng.uniform(0.005, 0.015)))], False, True, ()
    if kind == 4:
        return 'controller', [P('rho', value=float(-rng.uniform(0.0, 5.0)))], False, False, \
            ('rho',)
    if kind == 5:
        low = 0.5 * session.controller.ctrl.rho_min().rho_min
        return 'controller', [P('rho', value=low)], False, False, ('rho_min',)
    if kind == 6:
        return 'controller', [P('rho', value=math.nan)], False, False, ('rho',)
    if kind == 7:
        return 'controller', [P('Q', value=[1.0, 2.0])], False, False, ('Q',)
    if kind == 8:
        return 'controller', [P('Q', value=[1.0, 1.0, -1.0, 1.0])], False, False, \
            ('positive definite',)
    if kind == 9:
        return 'plant', [P('dropout', value=1.5)], False, False, ('dropout',)
    if kind == 10:
        node, name, value = [('plant', 'seed', 5), ('controller', 'model', 'microactuator'),
                             ('estimator', 'dt', 0.02)][rng.integers(0, 3)]
        return node, [P(name, value=value)], False, False, ('read-only', name)
    if kind == 11:
        return 'controller', [P('bogus_gain', value=1.0)], False, False, ('undeclared',)
    if kind == 12:
        return 'controller', [P('rho', value='eight')], False, False, ('Wrong parameter type',)
    if kind == 13:
        return 'estimator', [P('theta', value=1e6)], False, False, ('theta',)
    if kind == 14:   # a valid ρ with a wrong-size Q, at once: neither applied
        return 'controller', [P('rho', value=9.5), P('Q', value=[1.0, 2.0])], True, False, \
            ('Q',)
    return 'plant', [P('sigma_v', value=0.012), P('dropout', value=2.0)], True, False, \
        ('dropout',)


def snapshot(session, node, names):
    nd = getattr(session, node)
    return {n: nd.get_parameter(n).value if nd.has_parameter(n) else None for n in names}


def same(a, b):
    return all((x == y) or (isinstance(x, float) and isinstance(y, float)
                            and math.isnan(x) and math.isnan(y))
               for x, y in zip(np.ravel([a]), np.ravel([b]))) and np.size(a) == np.size(b)


def test_parameter_storm_during_a_closed_loop_run(tmp_path):
    from rclpy.node import Node
    params = prepare_params('vdp_duffing', duration=20.0)
    holder = {}

    def client(context):
        holder['node'] = Node('storm_client', context=context)
        return holder['node']

    rng = np.random.default_rng(6)
    sent = {'plant': 0, 'estimator': 0, 'controller': 0}       # refusals sent per node
    kinds = {'valid': 0, 'invalid': 0}
    with LoopSession(params, str(tmp_path / 'p.yaml'), extra_nodes=[client]) as s:
        s.start()
        cli = holder['node']
        nodes = {'plant': s.plant, 'estimator': s.estimator, 'controller': s.controller}
        t_next = 1.0
        while True:
            s.spin_until(lambda: s.plant.finished or s.plant.sim.t >= t_next, 120)
            if s.plant.finished:
                break
            t_next += 0.25
            node, prm, atomic, valid, words = requests(s, rng)
            names = [p.name for p in prm]
            before = snapshot(s, node, names)
            committed = dict(nodes[node].params.values)
            results = set_parameters(s, cli, node, prm, atomic)
            after = snapshot(s, node, names)
            if valid:
                assert all(ok for ok, _ in results), (node, names, results)
                for p in prm:
                    assert same(after[p.name], p.value), (p.name, after[p.name], p.value)
                    assert same(nodes[node].params.values[p.name], p.value)
                kinds['valid'] += 1
                continue
            kinds['invalid'] += 1
            sent[node] += len(results)
            for ok, reason in results:
                assert not ok, (node, names, reason)
                assert len(reason) >= 10, (names, reason)
                assert any(w in reason for w in words), (names, reason, words)
            assert all(same(before[n], after[n]) for n in names), (before, after)
            assert nodes[node].params.values == committed, (node, names)
        s.drain()
        for name, nd in nodes.items():       # /diagnostics `parameter_refusals`
            published = []
            publish, nd.pub_diag.publish = nd.pub_diag.publish, published.append
            nd.publish_diagnostics()
            nd.pub_diag.publish = publish
            values = {kv.key: kv.value for kv in published[0].status[0].values}
            assert int(values['parameter_refusals']) == sent[name], (name, values, sent)
        metrics, data = s.metrics()
    assert kinds['valid'] >= 15 and kinds['invalid'] >= 25, kinds
    assert metrics['ticks'] == 2000
    assert np.all(np.isfinite(data['u']))
    assert metrics['rms_tracking_error']['x1'] <= TRACKING_BOUND_X1, metrics['rms_tracking_error']


# --------------------------------------------------------------------------------------------
# audit of the declarations
# --------------------------------------------------------------------------------------------

# numeric parameters without a range, and why: the model's own check validates them
# (`mems_sim.models.params`, e.g. k ≠ 0), or any real value is meaningful
UNBOUNDED = {'gamma1', 'gamma2', 'Omega', 'k', 'delta', 'nu', 'zeta', 'r_e',   # model checks
             'reference.offset', 'theta_f0'}                                   # any real
# parameters that fix dimensions or the structure built at start-up: read-only
READ_ONLY = {'model', 'input_mode', 'measured', 'initial_state', 'initial_estimate', 'P0',
             'qos_depth', 'reliable', 'K_poles', 'Ko_poles', 'fuzzy_centers', 'fuzzy_spreads',
             'topics', 'storage', 'output'}


def declared_nodes():
    """(label, node factory) of every node of both models and the recorder."""
    from rclpy.parameter import Parameter as P

    from mems_control.ros.controller_node import ControllerNode
    from mems_control.ros.estimator_node import EstimatorNode
    from mems_control.ros.recorder_node import RecorderNode
    from mems_control.ros.plant_node import PlantNode
    ma = [P('model', value='microactuator')]
    return [('plant', lambda c: PlantNode(context=c)),
            ('estimator', lambda c: EstimatorNode(context=c)),
            ('controller', lambda c: ControllerNode(context=c)),
            ('plant microactuator', lambda c: PlantNode(context=c, parameter_overrides=ma + [
                P('initial_state', value=[0.0, 0.0, 0.0])])),
            ('estimator microactuator', lambda c: EstimatorNode(
                context=c, parameter_overrides=ma + [P('method', value='flatness_observer'),
                                                     P('measured', value=['x'])])),
            ('controller microactuator', lambda c: ControllerNode(
                context=c, parameter_overrides=ma + [P('method', value='adaptive_fuzzy')])),
            ('recorder', lambda c: RecorderNode(context=c, parameter_overrides=[
                P('output', value=os.path.join(tempfile.mkdtemp(prefix='mems_audit_'), 'bag'))]))]


@pytest.mark.parametrize('label,factory', declared_nodes(), ids=[n for n, _ in declared_nodes()])
def test_every_parameter_is_declared_with_a_descriptor(label, factory):
    """Each declared parameter (as `ros2 param describe` shows it) has a description.

    Numeric ones have a range (or a reason in UNBOUNDED); dimension-fixing ones are
    read-only; undeclared names are refused.
    """
    import rclpy
    import rclpy.context
    from rcl_interfaces.msg import ParameterType
    from rclpy.exceptions import ParameterNotDeclaredException
    from rclpy.parameter import Parameter
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = factory(ctx)
        names = [n for n in node.get_parameters_by_prefix('') if n != 'use_sim_time']
        assert len(names) >= 6, names
        for name in names:
            d = node.describe_parameter(name)
            assert len(d.description.strip()) >= 8, (name, d.description)
            value = node.get_parameter(name).value
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                assert d.floating_point_range or d.integer_range or name in UNBOUNDED, name
            if name in READ_ONLY:
                assert d.read_only, name
            assert d.type in (ParameterType.PARAMETER_NOT_SET, node.get_parameter(
                name).type_.value) or d.dynamic_typing, name
        with pytest.raises(ParameterNotDeclaredException):
            node.set_parameters([Parameter('no_such_parameter', value=1.0)])
        assert node.params.refused == 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


# --------------------------------------------------------------------------------------------
# start-up with a bad parameter file, SIGINT: the executables the other tests do not cover
# --------------------------------------------------------------------------------------------

MODULES = {'estimator': 'mems_control.ros.estimator_node',
           'controller': 'mems_control.ros.controller_node',
           'recorder': 'mems_control.ros.recorder_node'}
BAD_FILES = {   # name: (file text, words the one error line must contain)
    'malformed': ('{node}: [unclosed\n', ['malformed YAML', 'line']),
    'incomplete': ('{node}:\n  model: vdp_duffing\n', ['ros__parameters']),
    'out_of_range': ('{node}:\n  ros__parameters:\n    {param}: -5\n', ['{param}']),
}
OUT_OF_RANGE = {'estimator': 'command_wait', 'controller': 'u_max', 'recorder': 'depth'}


@pytest.mark.parametrize('node', list(MODULES))
@pytest.mark.parametrize('case', list(BAD_FILES))
def test_a_bad_parameter_file_ends_with_one_clear_message(tmp_path, node, case, node_env):
    import subprocess
    import sys
    text, words = BAD_FILES[case]
    path = tmp_path / f'{case}.yaml'
    path.write_text(text.format(node=node, param=OUT_OF_RANGE[node]))
    p = subprocess.run([sys.executable, '-m', MODULES[node], '--ros-args', '--params-file',
                        str(path)], env=node_env, cwd=str(tmp_path),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode != 0 and 'Traceback' not in p.stderr, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith('error:')]
    assert len(lines) == 1, p.stderr
    for w in words:
        assert w.format(param=OUT_OF_RANGE[node]) in lines[0], (w, lines[0])


def test_sigint_ends_the_recorder_cleanly_under_the_events_executor(tmp_path, node_env):
    import signal
    import subprocess
    import sys
    import time
    proc = subprocess.Popen([sys.executable, '-m', MODULES['recorder'], '--executor', 'events',
                             '--ros-args', '-p', f'output:={tmp_path / "bag"}'],
                            env=node_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 30
        while not (tmp_path / 'bag').exists() and proc.poll() is None:
            assert time.monotonic() < end, 'the recorder never created its bag'
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0 and 'Traceback' not in err, (proc.returncode, err)
