"""`ros2 param load` of a `ros2 param dump` during a lockstep run does not disturb the loop.

ros2cli's `load` reads the file and sends all of a node's parameters in one SetParameters
request (`AsyncParameterClient.load_parameter_file`), which rclpy hands to the node's callback
one parameter at a time. Mid-run, each loop node's parameters are dumped as `ros2 param dump`
writes them (listed and read through the parameter services, nested by their dots) and loaded
back the same way: every parameter is accepted at its current value except the read-only ones,
which rclpy refuses as for any node; nothing is rebuilt (the same model, setpoint, weights and
filter objects), no ρ_min is bisected, no safe state is entered, the plant never holds, and
the run's samples and metrics equal those of the same run without the load, exactly.
"""
import pytest
import yaml

from mems_control.numerics.controllers.hinf import HInfController
from mems_control.tools.session import LoopSession, prepare_params

pytestmark = pytest.mark.ros
DURATION, LOAD_AT = 4.0, 2.0
NODES = ('plant', 'estimator', 'controller')
# wall-clock quantities: not part of the comparison
WALL_KEYS = {'wall_time_s', 'steps_per_second', 'solve_time_us', 'step_time_us'}


def dump_and_load(session, client, node, path):
    """Dump `/node` as `ros2 param dump` does, load it back as `ros2 param load`.

    Returns [(name, successful, reason)].
    """
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient
    cli = AsyncParameterClient(client, f'/{node}')
    session.spin_until(cli.services_are_ready, 30)
    listed = cli.list_parameters()
    session.spin_until(listed.done, 30)
    names = sorted(listed.result().result.names)
    got = cli.get_parameters(names)
    session.spin_until(got.done, 30)
    section = {}
    for name, value in zip(names, got.result().values):
        *parents, leaf = name.split('.')
        d = section
        for part in parents:
            d = d.setdefault(part, {})
        d[leaf] = parameter_value_to_python(value)
    path.write_text(yaml.dump({f'/{node}': {'ros__parameters': section}}))
    loaded = cli.load_parameter_file(str(path))
    session.spin_until(loaded.done, 30)
    results = loaded.result().results
    assert len(results) == len(names)
    return [(n, r.successful, r.reason) for n, r in zip(names, results)]


def objects(s):
    c, e = s.controller.ctrl, s.estimator.est
    return [s.plant.sim, s.plant.sim.model, e, e.model, c, c.model, c.setpoint, c.Q]


def without_wall(value):
    if isinstance(value, dict):
        return {k: without_wall(v) for k, v in value.items() if k not in WALL_KEYS}
    return value


def run(tmp_path, load, monkeypatch=None):
    from rclpy.node import Node
    params = prepare_params('vdp_duffing', duration=DURATION,
                            overrides=['controller.rho_min_period=0.0'])
    holder = {}

    def client(context):
        holder['node'] = Node('param_loader', context=context)
        return holder['node']

    report = {}
    with LoopSession(params, str(tmp_path / f'p{load}.yaml'), extra_nodes=[client]) as s:
        holds = []
        plant_changed = s.plant._holding_changed
        s.plant._holding_changed = lambda: (holds.append(s.plant.pacing.holding),
                                            plant_changed())
        s.start()
        if load:
            s.spin_until(lambda: s.plant.sim.t >= LOAD_AT, 300)
            before = objects(s)
            refused_before = {n: getattr(s, n).params.refused for n in NODES}
            calls = []
            real = HInfController.rho_min
            monkeypatch.setattr(HInfController, 'rho_min',
                                lambda *a, **k: calls.append(1) or real(*a, **k))
            for node in NODES:
                report[node] = dump_and_load(s, holder['node'], node, tmp_path / f'{node}.yaml')
            monkeypatch.setattr(HInfController, 'rho_min', real)
            report['t_after'] = s.plant.sim.t
            report['rebuilt'] = [a is not b for a, b in zip(objects(s), before)]
            report['rho_min_calls'] = len(calls)
            report['refused'] = {n: getattr(s, n).params.refused - refused_before[n]
                                 for n in NODES}
        s.spin_until(lambda: s.plant.finished, 600)
        s.drain()
        metrics, data = s.metrics()
        report.update(holds=holds, misses=s.plant.misses,
                      safe_entries=s.controller.watchdog.entries,
                      degraded=s.estimator.degraded)
    return metrics, data, report


def test_loading_a_dump_mid_run_leaves_the_loop_undisturbed(tmp_path, monkeypatch):
    metrics, data, report = run(tmp_path, True, monkeypatch)
    for node in NODES:
        rows = report[node]
        assert len(rows) > 10, node
        for name, ok, reason in rows:
            read_only = 'read-only' in reason
            assert ok != read_only, (node, name, reason)
        assert report['refused'][node] == sum(not ok for _, ok, _ in rows)
    assert len(report['controller']) >= 33
    assert report['t_after'] < DURATION               # the load happened mid-run
    assert report['rebuilt'] == [False] * 8           # same objects: nothing rebuilt
    assert report['rho_min_calls'] == 0
    assert report['holds'] == [] and report['misses'] == 0
    assert report['safe_entries'] == 0 and not report['degraded']
    base_metrics, base_data, base = run(tmp_path, False)
    assert base['safe_entries'] == 0 and base['holds'] == []
    for key in ('t', 'x', 'x_hat', 'x_d', 'u'):
        assert (data[key] == base_data[key]).all(), key        # exactly: the same run
    assert without_wall(metrics) == without_wall(base_metrics)
