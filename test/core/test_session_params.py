"""The run parameters `mems run` gives the nodes (`tools.session.prepare_params`)."""
import pytest

from mems_control.tools.session import NODES, prepare_params


@pytest.mark.parametrize('scenario', ['vdp_duffing', 'microactuator'])
def test_realtime_runs_put_every_node_on_wall_time(scenario):
    """In realtime the plant's clock is wall time: periodic work follows it in every node."""
    params = prepare_params(scenario, 1.0, realtime=True)
    assert params['plant']['ros__parameters']['mode'] == 'realtime'
    for node in NODES:
        assert params[node]['ros__parameters']['diagnostics_clock'] == 'wall', node


def test_lockstep_runs_keep_simulated_time_periods():
    """In lockstep the nodes keep 'auto' (simulated time): the same points on any machine."""
    params = prepare_params('vdp_duffing', 1.0)
    for node in NODES:
        assert 'diagnostics_clock' not in params[node]['ros__parameters'], node


def test_an_explicit_choice_is_kept():
    """A scenario's own diagnostics_clock is not overridden by the realtime default."""
    params = prepare_params('vdp_duffing', 1.0, realtime=True,
                            overrides=['controller.diagnostics_clock=sim'])
    assert params['controller']['ros__parameters']['diagnostics_clock'] == 'sim'
    assert params['estimator']['ros__parameters']['diagnostics_clock'] == 'wall'
