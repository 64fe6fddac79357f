"""The estimator's parameter schema per method and the estimator built from its values.

Weights and covariances are lists of n diagonal or n² row-major entries, shaped and checked
by the filters' `numerics.weights.weight_matrix`.
"""
from mems_control.config import actuator_methods
from mems_control.config.models import loop_io_specs, model_from_values, model_param_specs
from mems_control.config.schema import ConfigError, Param
from mems_control.numerics.estimators import ESTIMATORS, make_estimator
from mems_sim.models import MODELS


FILTERS = ('hinf_kf', 'ekf')


def common_params(model_name, method):
    return [
        *model_param_specs(model_name, with_physics=method in FILTERS),
        Param('method', method, 'Estimation method.', 'str', choices=tuple(ESTIMATORS),
              read_only=True),
        Param('command_wait', 0.5, 'Wall seconds a measurement waits for its command.',
              lo=0.0, hi=60.0),
        Param('loss_wait', 0.002, 'Wall seconds a /clock tick waits for its measurement before '
              'the sample counts as lost (0: at once).', lo=0.0, hi=10.0, read_only=True),
        Param('max_predictions', 10, 'Consecutive missing samples answered by a published '
              'prediction; beyond them the estimator is degraded and publishes nothing.',
              'int', lo=0, hi=1_000_000),
        *loop_io_specs(),
    ]


def estimator_params(model_name, method='hinf_kf'):
    cls = MODELS[model_name]
    if method not in FILTERS:
        return [*common_params(model_name, method),
                Param('measured', list(cls.default_measured), 'Measured state variables.',
                      'str_list', read_only=True),
                *actuator_methods.observer_specs()]
    n, m = cls.n, len(cls.default_measured)
    x0 = [0.0] * n
    return [
        *common_params(model_name, method),
        Param('dt', 0.01, "Sampling period Ts (normalized time); equal to the plant's dt.",
              lo=0.0, lo_open=True, read_only=True),
        Param('substeps', 10, 'RK4 sub-steps of the state propagation per period.', 'int',
              lo=1, hi=100000, read_only=True),
        Param('measured', list(cls.default_measured), 'Measured state variables.', 'str_list',
              read_only=True),
        Param('initial_estimate', x0, 'Initial estimate x̂(0).', 'float_list', read_only=True),
        Param('P0', [1.0] * n, 'Initial covariance (n diagonal or n² entries).', 'float_list',
              read_only=True),
        Param('Q', [1e-4] * n, 'Process noise covariance Q (n diagonal or n² entries).',
              'float_list'),
        Param('R', [1e-4] * m, 'Measurement noise covariance R (m diagonal or m² entries).',
              'float_list'),
        Param('W', [1.0] * n, 'H-infinity weight W (6.124) (n diagonal or n² entries).',
              'float_list'),
        Param('theta', 0.0, 'H-infinity level θ (6.124); 0 is the Kalman filter.', lo=0.0),
    ]


DEFAULT_METHOD = 'hinf_kf'


def methods(model_name):
    """Return the estimation methods for `model_name` (the flatness observer: microactuator)."""
    return tuple(m for m in ESTIMATORS
                 if m in FILTERS or model_name == 'microactuator')


def check_method(model_name, method):
    """Return `method` if it is an estimator for `model_name`, else raise ConfigError."""
    if method not in ESTIMATORS:
        raise ConfigError(f'unknown estimator method {method!r}: expected one of '
                          f'{sorted(ESTIMATORS)}')
    if method not in methods(model_name):
        raise ConfigError(f'method {method} is for the microactuator model')
    return method


def estimator_from_values(model_name, v):
    """Return the estimator of a full set of estimator values (ValueError if invalid).

    The node builds it so at start-up, and so does `mems run --offline`.
    """
    if v['method'] not in FILTERS:
        return actuator_methods.build_observer(v)
    model = model_from_values(model_name, v)
    return make_estimator(
        v['method'], model, tuple(v['measured']), v['dt'], Q=v['Q'], R=v['R'], W=v['W'],
        theta=v['theta'], P0=v['P0'], x0=v['initial_estimate'], substeps=v['substeps'])
