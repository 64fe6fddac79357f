"""What every node of the loop shares: model parameters, stamp gate, rejections, diagnostics."""
import dataclasses

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node

from mems_control.params import ConfigError, Param, ParameterSet
from mems_control.ros_io import (InputRejected, RejectionLog, diagnostic_status, loop_qos,
                                 ns_to_stamp)
from mems_sim.models import MODELS, make_model


def model_param_specs(model_name, with_physics=True):
    """Specs of `model`, `input_mode` and (optionally) the model's own parameters."""
    defaults = MODELS[model_name]().params
    specs = [
        Param('model', model_name, 'Device model.', 'str', choices=tuple(MODELS), read_only=True),
        Param('input_mode', 'voltage', "'voltage': the command is the input of x4'; 'carrier': "
              'the applied voltage is u·cos(ν τ) (6.81).', 'str',
              choices=('voltage', 'carrier'), read_only=True),
    ]
    if with_physics:
        specs += [Param(f.name, float(getattr(defaults, f.name)),
                        f'{model_name} model parameter {f.name} (normalized units).')
                  for f in dataclasses.fields(defaults)]
    return specs


def loop_io_specs():
    """QoS and diagnostics parameters every loop node has."""
    return [
        Param('reliable', True, 'Reliable QoS on the loop topics (else best effort).', 'bool',
              read_only=True),
        Param('qos_depth', 10, 'History depth (keep last) of the loop topics.', 'int', lo=1,
              hi=100000, read_only=True),
        Param('diagnostics_period', 1.0, 'Wall seconds between /diagnostics messages.',
              lo=0.01, hi=3600.0, read_only=True),
    ]


def model_from_values(model_name, values):
    """The model built from a candidate parameter dict (ValueError when invalid)."""
    fields = [f.name for f in dataclasses.fields(MODELS[model_name]().params)]
    return make_model(model_name, {k: values[k] for k in fields if k in values},
                      input_mode=values.get('input_mode', 'voltage'))


class LoopNode(Node):
    """Base of the plant, estimator and controller nodes."""

    component = 'node'

    def __init__(self, node_name, default_model='vdp_duffing', **kwargs):
        super().__init__(node_name, **kwargs)
        model_name = self.override('model', default_model)
        if model_name not in MODELS:
            raise ConfigError(f'unknown model {model_name!r}: expected one of {sorted(MODELS)}')
        self.model_name = model_name
        self.rejections = RejectionLog(self.get_logger())
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.last_stamp_ns = -1
        self.finished = False

    def override(self, name, default):
        """A value given in the parameter file (before it is declared)."""
        prm = (getattr(self, '_parameter_overrides', {}) or {}).get(name)
        return default if prm is None else prm.value

    def declare_params(self, specs, apply):
        self.params = ParameterSet(self, specs, apply)
        v = self.params.values
        self.qos = loop_qos(v.get('reliable', True), v.get('qos_depth', 10))
        return v

    def check_stamp(self, stamp_ns, newest_ns=None):
        """Refuse a stamp not newer than the last accepted one (stale, duplicate, reordered)."""
        last = self.last_stamp_ns if newest_ns is None else newest_ns
        if stamp_ns == last:
            raise InputRejected('duplicate', f'stamp {stamp_ns} already processed')
        if stamp_ns < last:
            raise InputRejected('stale', f'stamp {stamp_ns} older than {last}')

    def diagnostic_values(self):
        """(level, message, values) of this node's /diagnostics status."""
        raise NotImplementedError

    def publish_diagnostics(self):
        level, message, values = self.diagnostic_values()
        values = dict(values)
        values['rejected_inputs'] = self.rejections.total
        values.update({f'rejected.{k}': c for k, c in self.rejections.counts.items()})
        values['parameter_refusals'] = self.params.refused
        arr = DiagnosticArray()
        arr.header.stamp = ns_to_stamp(max(self.last_stamp_ns, 0))
        arr.status = [diagnostic_status(f'{self.get_fully_qualified_name()}: {self.component}',
                                        self.model_name, values, level, message)]
        self.pub_diag.publish(arr)


OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
