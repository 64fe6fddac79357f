"""`config.files.node_parameters` gives each node what rclpy gives it from the same file.

Wildcard (`/**`, `/dev1/*`, `/**/plant`), namespaced and plain sections, in an order where a
later wildcard overrides an earlier node section, for nodes in three namespaces.
"""
import pytest
import rclpy
import yaml
from rclpy.node import Node

from mems_control.config.files import node_parameters

PARAMS = {
    'plant': {'ros__parameters': {'a': 2, 'ref': {'x': 5.0}}},
    '/**': {'ros__parameters': {'a': 1, 'ref': {'x': 1.0, 'y': 2.0}, 'names': ['u', 'v']}},
    '/dev1/plant': {'ros__parameters': {'b': 3}},
    '/**/estimator': {'ros__parameters': {'c': 4, 'a': 7}},
    '/dev1/*': {'ros__parameters': {'d': 5}},
}
RCLPY_OWN = ('use_sim_time', 'start_type_description_service')


@pytest.mark.parametrize('namespace', ['/', '/dev1', '/dev1/sub'])
@pytest.mark.parametrize('node', ['plant', 'estimator', 'controller'])
def test_node_parameters_are_what_rclpy_gives_the_node(tmp_path, namespace, node):
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(PARAMS, sort_keys=False))
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    try:
        nd = Node(node, namespace=namespace, context=context,
                  automatically_declare_parameters_from_overrides=True)
        got = {name: prm.value for name, prm in nd.get_parameters_by_prefix('').items()
               if name not in RCLPY_OWN}
        nd.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    got = {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in got.items()}
    assert got == node_parameters(PARAMS, node, namespace)[0]
