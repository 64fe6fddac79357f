"""Parameter types as ROS declares them: a double takes no integer, the command line converts.

Every loop parameter has one kind wherever it is declared and a default of that kind's Python
type (rclpy takes the declared type from it); a parameter file's integer for a double is
refused with the name and the fix, in the offline path as in the nodes; `mems run --set`
gives a typed value the parameter's type; numbers are read from a file as rcl reads them;
the sampling is read-only in the plant as in the estimator.
"""
import pytest
import yaml

from mems_control.config import controller as cn, estimator as en
from mems_control.config.factories import all_specs, loop_parameter_specs, loop_values
from mems_control.config.files import (ParamsLoader, load_params_file, load_scenario,
                                       scenario_names)
from mems_control.config.plant import plant_params
from mems_control.config.schema import ConfigError, Param, resolve_values
from mems_control.tools.session import apply_overrides, prepare_params
from mems_sim.models import MODELS

PY_TYPES = {'float': float, 'int': int, 'bool': bool, 'str': str}


def test_each_name_has_one_kind_and_a_default_of_that_type():
    kinds = {}
    for p in all_specs():
        kinds.setdefault(p.name, set()).add(p.kind)
        if p.kind in PY_TYPES:
            assert type(p.default) is PY_TYPES[p.kind], (p.name, p.default)
        else:       # a non-empty list: rclpy infers an array type from its elements
            item = float if p.kind == 'float_list' else str
            assert p.default and all(type(v) is item for v in p.default), (p.name, p.default)
        p.check_type(p.default)
    assert {name: k for name, k in kinds.items() if len(k) > 1} == {}
    assert {name: p.kind for name, p in loop_parameter_specs().items()} == {
        name: k.pop() for name, k in kinds.items()}


def test_an_integer_for_a_double_is_refused_with_the_fix():
    rho = Param('rho', 6.0, 'ρ', lo=0.0, lo_open=True)
    Q = Param('Q', [1.0], 'Q', 'float_list')
    with pytest.raises(ValueError, match=r'rho is a double parameter, got the integer 7: '
                                         r'write 7\.0'):
        rho.check_type(7)
    with pytest.raises(ValueError, match=r'Q is a double array parameter, got integers in '
                                         r'\[1, 2\.5\]: write \[1\.0, 2\.5\]'):
        Q.check_type([1, 2.5])
    rho.check_type(7.0)
    Q.check_type([1.0, 2.5])
    Param('n', 3, 'n', 'int').check_type(3)
    assert rho.coerce(7) == 7.0        # coerce itself widens: a value already typed by rclpy


def test_a_file_integer_for_a_double_is_refused_offline_as_the_node_refuses_it():
    specs = cn.controller_params('vdp_duffing')
    with pytest.raises(ConfigError, match=r"node 'controller': rho is a double parameter, got "
                                          r'the integer 7: write 7\.0'):
        resolve_values(specs, {'rho': 7}, 'controller')
    params = load_scenario('vdp_duffing')
    params['controller']['ros__parameters']['Q'] = [1, 1, 1, 1]
    with pytest.raises(ConfigError, match='Q is a double array parameter'):
        loop_values(params)
    params['controller']['ros__parameters']['Q'] = [1.0, 1.0, 1.0, 1.0]
    params['plant']['ros__parameters']['substeps'] = 10      # an int parameter: fine
    loop_values(params)


@pytest.mark.parametrize('scenario', scenario_names())
def test_every_scenario_file_has_the_declared_types(scenario):
    """Every value of a shipped file has its parameter's ROS type (a double written 1.0)."""
    from mems_control.config.files import resolve_scenario
    specs = loop_parameter_specs()
    data = load_params_file(resolve_scenario(scenario))
    from mems_control.config.schema import flatten
    checked = 0
    for section in data.values():
        for name, value in flatten(section['ros__parameters']).items():
            if name in specs:
                specs[name].check_type(value)
                checked += 1
    assert checked > 0
    loop_values(load_scenario(scenario))


def test_set_on_the_command_line_gives_the_parameter_its_type():
    params = prepare_params('vdp_duffing', 1.0, overrides=[
        'controller.rho=7', 'estimator.Q=[1e-5, 1, 2.0, 3]', 'estimator.theta=0',
        'plant.substeps=20', 'controller.reference.amplitudes=[1]'])
    v = loop_values(params)
    assert v['controller']['rho'] == 7.0 and type(v['controller']['rho']) is float
    rho = params['controller']['ros__parameters']['rho']
    assert type(rho) is float          # what params.yaml gives the node: a double
    assert v['estimator']['Q'] == [1e-5, 1.0, 2.0, 3.0]
    assert all(type(q) is float for q in params['estimator']['ros__parameters']['Q'])
    assert type(params['estimator']['ros__parameters']['theta']) is float
    assert params['plant']['ros__parameters']['substeps'] == 20        # an int stays an int
    assert params['controller']['ros__parameters']['reference']['amplitudes'] == [1.0]
    for bad, words in (('controller.rho=abc', "rho must be a number, got 'abc'"),
                       ('controller.Q=[1, x, 1, 1]', "Q must be a number, got 'x'"),
                       ('plant.substeps=2.5', 'substeps must be an integer')):
        params = load_scenario('vdp_duffing')
        apply_overrides(params, [bad])
        with pytest.raises(ConfigError, match=words):
            loop_values(params)


def test_a_file_is_read_with_numbers_as_rcl_reads_them(tmp_path):
    text = 'a:\n  ros__parameters:\n    x: 1e-5\n    y: [1E+3, -2e-1]\n    n: 7\n    s: x1\n'
    assert yaml.safe_load(text)['a']['ros__parameters']['x'] == '1e-5'    # YAML 1.1: a string
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    assert load_params_file(str(path))['a']['ros__parameters'] == {
        'x': 1e-5, 'y': [1000.0, -0.2], 'n': 7, 's': 'x1'}
    assert yaml.load('v: 10', Loader=ParamsLoader) == {'v': 10}


def test_the_sampling_is_read_only_in_the_plant_as_in_the_estimator():
    """The estimator propagates its own Ts: the plant's cannot change under it at runtime."""
    for model_name in MODELS:
        specs = {p.name: p for p in plant_params(model_name)}
        assert specs['dt'].read_only and specs['substeps'].read_only
    est = {p.name: p for p in en.estimator_params('vdp_duffing', 'hinf_kf')}
    assert est['dt'].read_only and est['substeps'].read_only
