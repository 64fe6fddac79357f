"""Parameters every loop node shares: the device model, its physical parameters, loop QoS."""
import dataclasses

from mems_control.config.schema import Param
from mems_sim.models import MODELS, make_model


def model_param_specs(model_name, with_physics=True):
    """Return the specs of `model`, `input_mode` and (optionally) the model's parameters."""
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
    """Return the QoS and diagnostics parameters every loop node has."""
    return [
        Param('reliable', True, 'Reliable QoS on the loop topics (else best effort).', 'bool',
              read_only=True),
        Param('qos_depth', 10, 'History depth (keep last) of the loop topics.', 'int', lo=1,
              hi=100000, read_only=True),
        Param('diagnostics_period', 1.0, 'Seconds between /diagnostics messages: of '
              'simulated time (the sample stamps) in lockstep, wall seconds in realtime '
              '(diagnostics_clock).', lo=0.01, hi=3600.0, read_only=True),
        Param('diagnostics_clock', 'auto', 'Time base of the periodic /diagnostics and '
              "rho_min evaluations: 'sim' (simulated time: a lockstep run has the same "
              "points on any machine), 'wall', or 'auto' (the plant: sim in lockstep, wall "
              "in realtime; the estimator and controller: sim; set wall for a realtime run).",
              'str', choices=('auto', 'sim', 'wall'), read_only=True),
        Param('autostart', True, 'Lifecycle: configure and activate the node as it starts '
              "(false: configured, inactive until 'ros2 lifecycle set <node> activate'); the "
              'plant then starts the loop once its subscribers are matched.', 'bool',
              read_only=True),
    ]


def model_from_values(model_name, values):
    """Return the model built from a candidate parameter dict (ValueError when invalid)."""
    fields = [f.name for f in dataclasses.fields(MODELS[model_name]().params)]
    return make_model(model_name, {k: values[k] for k in fields if k in values},
                      input_mode=values.get('input_mode', 'voltage'))
