"""Scenario files as rcl reads them: wildcard and namespaced sections, overlays, refusals.

A section key is a node name or a pattern ('/*' one namespace token, '/**' any number); the
matching sections apply in the order of the file, a later one over an earlier one. A name
given only in a wildcard section is not refused by a node that does not declare it; the same
name in the node's own section is.
"""
import pytest

from mems_control.config.actuator_methods import shared_specs
from mems_control.config.factories import loop_parameter_names, loop_values
from mems_control.config.files import (load_scenario, node_parameters, node_section,
                                       scenario_names, set_parameter)
from mems_control.config.schema import ConfigError, refuse_unknown

MODEL_KEYS = ('model', 'input_mode', 'gamma1', 'gamma2', 'Omega', 'k', 'delta', 'nu')


def test_wildcards_and_namespaces_match_as_rcl_matches():
    params = {'/**': {'ros__parameters': {'a': 1, 'ref': {'x': 1, 'y': 2}}},
              'plant': {'ros__parameters': {'a': 2, 'ref': {'x': 5}}},
              '/dev1/plant': {'ros__parameters': {'b': 3}},
              '/**/estimator': {'ros__parameters': {'c': 4}},
              '/dev1/*': {'ros__parameters': {'d': 5}}}
    assert node_parameters(params, 'plant') == ({'a': 2, 'ref.x': 5, 'ref.y': 2},
                                                {'a', 'ref.x'})
    assert node_parameters(params, 'plant', '/dev1') == (
        {'a': 1, 'ref.x': 1, 'ref.y': 2, 'b': 3, 'd': 5}, {'b'})
    assert node_parameters(params, 'estimator', '/dev1/sub')[0] == {
        'a': 1, 'ref.x': 1, 'ref.y': 2, 'c': 4}
    assert node_parameters(params, 'controller', '/dev1/sub') == (
        {'a': 1, 'ref.x': 1, 'ref.y': 2}, set())
    assert node_section(params, 'plant') == {'a': 2, 'ref': {'x': 5, 'y': 2}}
    # file order decides, not the kind of key: a '/**' after the node's section wins
    late = {'plant': {'ros__parameters': {'a': 2}}, '/**': {'ros__parameters': {'a': 1}}}
    assert node_parameters(late, 'plant')[0] == {'a': 1}


def test_shared_model_parameters_reach_every_node_in_any_namespace():
    params = load_scenario('vdp_duffing')
    assert '/**' in params and 'gamma1' not in params['controller']['ros__parameters']
    shared = params['/**']['ros__parameters']
    for namespace in ('/', '/dev1'):      # a section `plant` is /plant's; `/**` everyone's
        v = loop_values(params, namespace)
        for node in ('plant', 'estimator', 'controller'):
            for key in MODEL_KEYS:
                assert v[node][key] == shared[key], (namespace, node, key)
    assert loop_values(params)['plant']['duration'] == 40.0
    assert loop_values(params, '/dev1')['plant']['duration'] == 0.0     # the default
    carrier = loop_values(load_scenario('vdp_carrier'))
    assert {carrier[n]['input_mode'] for n in carrier} == {'carrier'}


def test_a_wildcard_name_a_node_does_not_declare_is_not_refused_its_own_is():
    params = load_scenario('microactuator')
    params['/**']['ros__parameters']['zeta'] = 1.0      # the plant's: the others ignore it
    assert loop_values(params)['plant']['zeta'] == 1.0
    params['controller']['ros__parameters']['zeta'] = 1.0
    with pytest.raises(ConfigError, match="unknown parameter.*'controller': zeta"):
        loop_values(params)
    params = load_scenario('microactuator')
    params['/**']['ros__parameters']['no_such_gain'] = 1.0   # a typo under /** is ignored
    loop_values(params)
    params['plant']['ros__parameters']['no_such_gain'] = 1.0
    with pytest.raises(ConfigError, match="'plant': no_such_gain"):
        loop_values(params)


def test_ros_nodes_refuse_only_names_no_loop_node_has():
    names = loop_parameter_names()
    assert {'zeta', 'r_e', 'gamma1', 'staircase.levels', 'reference.kind', 'dt'} <= names
    refuse_unknown({'output'}, {'gamma1': 0.5, 'staircase.levels': [0.2]}, 'recorder',
                   shared=names)
    with pytest.raises(ConfigError, match='bogus'):
        refuse_unknown({'output'}, {'bogus': 1}, 'recorder', shared=names)


@pytest.mark.parametrize('scenario', scenario_names())
def test_every_scenario_resolves_and_the_actuator_nodes_agree(scenario):
    v = loop_values(load_scenario(scenario))
    assert {v[n]['model'] for n in v} == {v['plant']['model']}
    if v['plant']['model'] == 'microactuator':
        for p in shared_specs():
            assert v['estimator'][p.name] == v['controller'][p.name], p.name
        assert v['plant']['dt'] == 1e-3 and v['plant']['substeps'] == 2
        assert 'zeta' not in v['controller'] and 'r_e' not in v['estimator']


def test_a_set_value_reaches_its_node_whatever_the_order_of_the_sections():
    params = load_scenario('vdp_duffing')
    assert list(params)[-1] == '/**'       # last: a command-line -p (filed under /**) wins
    set_parameter(params, 'controller', 'model', 'microactuator')
    set_parameter(params, 'plant', 'duration', 3.0)
    assert node_parameters(params, 'controller')[0]['model'] == 'microactuator'
    assert node_parameters(params, 'estimator')[0]['model'] == 'vdp_duffing'
    assert node_parameters(params, 'plant')[0]['duration'] == 3.0
    assert list(params)[-1] == 'controller'
    set_parameter(params, 'controller', 'reference.offset', 0.5)
    assert params['controller']['ros__parameters']['reference']['offset'] == 0.5
