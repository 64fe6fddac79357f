"""Parameters of a ROS node from the config schema (`config.schema.Param`).

`ParameterSet` declares a node's specs (description, type and range in the
`ParameterDescriptor`, read-only where a value fixes dimensions or a runtime change could not
be carried to every node), refuses unknown names in the parameter file, validates the initial
values as one batch (a `ConfigError` at start-up) and validates every later change before it
takes effect: the node's `apply(values)` builds its new objects from the candidate values and
raises ValueError to refuse; only when it returns are the values committed, so a batch is
applied whole or not at all and a refused change leaves the old values and the loop running.

Types are static (``dynamic_typing=False``, the descriptor's `type` set from the spec's kind):
a double parameter refuses an integer with rclpy's standard error (``ros2 param set
/controller rho 7`` -> "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.INTEGER'";
set ``7.0``), and a parameter never changes its type. An integer in the parameter file for a
double is refused at start-up with the name and the fix (`Param.check_type`), as rcl would
refuse it. A double is not widened from an integer silently: ROS's own tools (``ros2 param
dump``/``load``, launch files) always write a double as ``7.0``, and every node of the loop
then reads the same type from the same file.

One exception, for a double written in exponent form: rclpy's ``ros2 param load`` (and
``ros2 param set /estimator theta 1e-3``) parse values with PyYAML, which reads ``1e-06`` as
a string where rcl's parameter-file parser, and the ``--params-file`` that started the node,
read a double (ros2/rclpy#1672, ros2/ros2cli#834; ``ros2 param dump`` writes such values as
``1.0e-06``, which the load's ``str()`` turns back into ``1e-06``). A string that rcl would
read as a number is therefore taken as the double it means, for a double parameter only,
before rclpy's type check (a pre-set callback); any other string, and any integer, is refused.

A change that leaves every value as it is (``ros2 param load`` of a ``ros2 param dump``: one
`SetParameters` request whose parameters rclpy hands to the callback one at a time) is
accepted without calling `apply`: nothing is rebuilt, the loop is not disturbed. Read-only
parameters are refused by rclpy even at their current value ("Trying to set a read-only
parameter"), as for any ROS node.

The node is built with ``automatically_declare_parameters_from_overrides=True``: rclpy then
declares every name of the parameter file (and of ``parameter_overrides``) at once, which is
how the set sees them; each spec is declared again with its descriptor, the file's value
taking precedence over the default as for any declaration, and the other nodes' names that a
``/**`` section gives every node are undeclared.
"""
import math
from typing import Callable, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from mems_control.config.factories import loop_parameter_names
from mems_control.config.schema import ConfigError, Param, refuse_unknown


# declared by rclpy itself on every node
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')

# the ROS type of each schema kind
ROS_TYPES = {'float': ParameterType.PARAMETER_DOUBLE, 'int': ParameterType.PARAMETER_INTEGER,
             'bool': ParameterType.PARAMETER_BOOL, 'str': ParameterType.PARAMETER_STRING,
             'float_list': ParameterType.PARAMETER_DOUBLE_ARRAY,
             'str_list': ParameterType.PARAMETER_STRING_ARRAY}
# the string types in which rclpy's tools send a double written 1e-06 (see above)
TEXT_TYPES = {'float': (Parameter.Type.STRING,), 'float_list': (Parameter.Type.STRING_ARRAY,)}


def descriptor(param):
    """Return the ParameterDescriptor of a schema `Param`: description, type, read-only, range."""
    text = param.description
    if param.choices:
        text += f' One of: {", ".join(param.choices)}.'
    d = ParameterDescriptor(description=text, type=ROS_TYPES[param.kind],
                            read_only=param.read_only, dynamic_typing=False)
    if param.kind in ('float', 'int') and (param.lo is not None or param.hi is not None):
        # a one-sided bound is open on the other side; an open lower bound (lo < value)
        # shows as lo here and is refused by `coerce`
        if param.kind == 'int':
            big = 2 ** 63 - 1
            d.integer_range = [IntegerRange(
                from_value=-big if param.lo is None else int(param.lo),
                to_value=big if param.hi is None else int(param.hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if param.lo is None else float(param.lo),
                to_value=math.inf if param.hi is None else float(param.hi), step=0.0)]
    return d


class ParameterSet:
    """Declares `specs` on `node`; `values` holds the committed values by name."""

    def __init__(self, node, specs: Sequence[Param], apply: Callable[[dict], None]):
        self.node = node
        self.specs = {p.name: p for p in specs}
        self.apply = apply
        self._attempts = self._accepted = 0
        given = {name: prm for name, prm in node.get_parameters_by_prefix('').items()
                 if name not in RCLPY_PARAMETERS}
        refuse_unknown(self.specs, given, node.get_name(), shared=loop_parameter_names())
        for name in given.keys() - self.specs.keys():     # another node's, from a /** section
            node.undeclare_parameter(name)
        values = {}
        try:
            for p in specs:
                if p.name in given:       # our own check first: the clearer message
                    p.check_type(given[p.name].value)
                    p.coerce(given[p.name].value)
                    node.undeclare_parameter(p.name)
                # the default in its kind's Python type: rclpy takes the declared type from it
                values[p.name] = p.coerce(
                    node.declare_parameter(p.name, p.coerce(p.default), descriptor(p)).value)
            apply(values)
        except (ValueError, ParameterException) as exc:
            raise ConfigError(f'invalid parameter for node {node.get_name()!r}: {exc}') from None
        self.values = values
        node.add_on_set_parameters_callback(self._on_set)
        # every set attempt passes the pre-set callback, only an applied one the post-set one:
        # refusals by rclpy itself (read-only, undeclared, descriptor range) count as well
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_post_set_parameters_callback(self._count_applied)

    @property
    def refused(self):
        """Parameter changes refused so far, whatever refused them."""
        return self._attempts - self._accepted

    def _pre_set(self, params):
        """Count the attempt; give a double parameter the double its number text means."""
        self._attempts += 1
        return [self._as_double(prm) for prm in params]

    def _as_double(self, prm):
        spec = self.specs.get(prm.name)
        if spec is None or prm.type_ not in TEXT_TYPES.get(spec.kind, ()):
            return prm
        value = spec.convert(prm.value)
        if isinstance(value, float):
            return Parameter(prm.name, Parameter.Type.DOUBLE, value)
        if isinstance(value, list) and all(isinstance(v, float) for v in value):
            return Parameter(prm.name, Parameter.Type.DOUBLE_ARRAY, value)
        return prm

    def _count_applied(self, params):
        self._accepted += 1

    def _on_set(self, params):
        candidate = dict(self.values)
        try:
            for prm in params:
                spec = self.specs.get(prm.name)
                if spec is None:
                    if prm.name == 'use_sim_time':
                        continue
                    raise ValueError(f'unknown parameter {prm.name!r}')
                candidate[prm.name] = spec.coerce(prm.value)
            if candidate != self.values:      # an unchanged value rebuilds nothing
                self.apply(candidate)
        except ValueError as exc:
            self.node.get_logger().warning(f'parameter change refused: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        self.values = candidate
        return SetParametersResult(successful=True)
