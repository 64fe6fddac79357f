"""`mems run --offline`: the nodes' objects from their declared values, the loop without ROS.

Its run must be the lockstep run through the topics, value for value (both devices, with
dropouts); parameter files are checked as the nodes check them.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from mems_control.tools.session import prepare_params, run_closed_loop
from mems_control.config.factories import loop_objects, loop_values
from mems_control.tools.offline import run_offline
from mems_control.config.schema import ConfigError

#: the plant waits this long for a lockstep command: on a loaded machine a stall of a node is
#: then no miss (a miss holds the last command, and the run is no longer the loop's)
PATIENT = 'plant.lockstep_timeout=120'

ARRAYS = ('t', 'x', 'x_hat', 'x_d', 'u')


@pytest.mark.parametrize('scenario,duration,overrides', [
    ('vdp_duffing', 5.0, ['plant.dropout=0.2', 'controller.slew_rate=40.0']),
    ('microactuator', 2.0, ['plant.dropout=0.2'])])
def test_offline_run_equals_the_lockstep_run_through_the_topics(tmp_path, scenario, duration,
                                                                overrides, ros_domain):
    """Through the topics on the session's private domain (`ros_domain`): nothing else there."""
    params = prepare_params(scenario, duration, overrides=[*overrides, PATIENT])
    ros, ros_data = run_closed_loop(params, str(tmp_path), quiet=True, timeout=300,
                                    record=False)
    off, off_data = run_offline(prepare_params(scenario, duration, overrides=overrides))
    assert off['ticks'] == ros['ticks'] == round(duration / loop_values(params)['plant']['dt'])
    for key in ARRAYS:
        np.testing.assert_allclose(off_data[key], ros_data[key], rtol=0, atol=1e-12,
                                   err_msg=key)
    for key in ('rms_tracking_error', 'rms_estimation_error'):
        for name, value in ros[key].items():
            assert off[key][name] == pytest.approx(value, rel=0, abs=1e-12), (key, name)
    assert off['mode'] == 'offline' and off['stop_reason'] == 'duration'
    assert off['max_abs_voltage'] == pytest.approx(ros['max_abs_voltage'], abs=1e-12)
    assert off['infeasible_ticks'] == ros['infeasible_ticks']


def test_offline_objects_take_the_declared_defaults_and_the_scenario_values():
    params = prepare_params('vdp_duffing', 3.0, overrides=['controller.rho=7.5',
                                                           'estimator.theta=0.0'])
    sim, est, ctrl, steps = loop_objects(params)
    assert steps == 300 and ctrl.rho == 7.5 and est.theta == 0.0
    assert ctrl.slew.rate == 0.0                          # a declared default, not in the YAML
    assert list(sim.measured) == ['x1', 'x3']


@pytest.mark.parametrize('override,words', [
    ('controller.no_such_gain=1.0', 'unknown parameter(s) for node \'controller\': no_such'),
    ('estimator.theta=-1.0', 'theta must be >= 0'),
    ('plant.dt="fast"', 'dt must be a number'),
    ('controller.reference.kind=sawtooth', "reference.kind must be one of"),
    ('controller.method=adaptive_fuzzy', 'does not apply to model'),
    ('estimator.method=flatness_observer', 'is for the microactuator model'),
    ('estimator.method=particle', 'unknown estimator method'),
    ('controller.model=microactuator', "has model 'microactuator'"),
    ('*.model=gyroscope', "unknown model 'gyroscope'")])
def test_offline_refuses_what_the_nodes_refuse(override, words):
    """Parameters, methods and models the nodes refuse: a ConfigError with the reason."""
    params = prepare_params('vdp_duffing', 1.0, overrides=[override])
    with pytest.raises(ConfigError) as info:
        loop_objects(params)
    assert words in str(info.value)


def test_mems_run_offline_writes_metrics_and_refuses_realtime(tmp_path):
    out = tmp_path / 'run'
    cmd = [sys.executable, '-m', 'mems_control.tools.cli.main', 'run', 'vdp_duffing', '--offline',
           '--duration', '2', '--out', str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['ticks'] == 200 and metrics['mode'] == 'offline'
    assert (out / 'params.yaml').exists() and not (out / 'bag').exists()
    assert 'mode: offline' in done.stdout
    bad = subprocess.run(cmd + ['--realtime'], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and 'cannot be --realtime' in bad.stderr
