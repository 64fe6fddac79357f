"""The estimator's parameter schema per method and the estimator built from its values.

Weights and covariances are lists of n diagonal or n² row-major entries, shaped and checked
by the filters' `numerics.weights.weight_matrix`.
"""
import numpy as np

from mems_control.config import actuator_methods
from mems_control.config.models import loop_io_specs, model_from_values, model_param_specs
from mems_control.config.schema import ConfigError, Param
from mems_control.numerics.estimators import ESTIMATORS, make_estimator
from mems_control.numerics.estimators.augmented import AugmentedModel, is_force
from mems_control.numerics.weights import weight_matrix
from mems_sim.jit import load_kernels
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
        Param('sigma_v', 0.0, "The sensor noise σ_v: when > 0, R = σ_v² I (the plant's "
              'sigma_v, given once to both in a scenario\'s /** section); 0: R as given.',
              lo=0.0),
        *augmentation_params(model_name),
    ]


def augmentation_params(model_name):
    """Return the joint estimation's parameters (`numerics.estimators.augmented`)."""
    if model_name != 'vdp_duffing':
        return []
    return [
        Param('estimated', '', 'Extra states estimated with x, comma-separated, published as '
              'extra entries of state_estimate: model parameters gamma1, Omega2 (Ω²), k, '
              'gamma2, delta (constant) and model-error forces d2, d4 on the force rows x2\', '
              "x4\' (random walks); '' for none. The controller's `estimated` takes them into "
              'its model.', 'str', read_only=True),
        Param('estimated_Q', 1e-6, 'Process noise variance of an estimated parameter.',
              lo=0.0),
        Param('estimated_P0', 1e-2, 'Initial variance of an estimated parameter.', lo=0.0,
              lo_open=True, read_only=True),
        Param('force_Q', 1e-2, 'Process noise variance of an estimated force (random walk).',
              lo=0.0),
        Param('force_P0', 1.0, 'Initial variance of an estimated force.', lo=0.0,
              lo_open=True, read_only=True),
    ]


def extra_names(text):
    """Return the names of a comma-separated `estimated` value ('' → ())."""
    return tuple(name.strip() for name in str(text).split(',') if name.strip())


def augmented_filter_values(model, v):
    """Return (model, Q, R, W, P0, x0) of the filter: augmented when `estimated` is set.

    Q, W, P0 of the state as given (n diagonal or n² entries), block diagonal with the extra
    states' (`estimated_Q`/`estimated_P0` per parameter, `force_Q`/`force_P0` per force, W 1);
    x0 gets the model's θ and zero forces. R = σ_v² I when `sigma_v` > 0.
    """
    R = v['R'] if not v.get('sigma_v') else [v['sigma_v'] ** 2] * len(v['measured'])
    extra = extra_names(v.get('estimated', ''))
    if not extra:
        return model, v['Q'], R, v['W'], v['P0'], v['initial_estimate']
    aug = AugmentedModel(model, extra)
    n = model.n
    diag = {'Q': [v['force_Q'] if is_force(e) else v['estimated_Q'] for e in extra],
            'P0': [v['force_P0'] if is_force(e) else v['estimated_P0'] for e in extra],
            'W': [1.0] * len(extra)}
    full = {}
    for key in ('Q', 'W', 'P0'):
        m = np.zeros((aug.n, aug.n))
        m[:n, :n] = weight_matrix(key, v[key], n)
        m[n:, n:] = np.diag(diag[key])
        full[key] = m
    x0 = np.concatenate([np.asarray(v['initial_estimate'], dtype=float), aug.initial_extra()])
    return aug, full['Q'], R, full['W'], full['P0'], x0


def update_filter(est, model_name, v):
    """Apply the estimator values `v` to a running H∞ KF or EKF; ValueError to refuse.

    Q, R, W and θ are checked first (nothing is applied on a refusal); the model, Q, R, W
    and θ are then replaced, augmented as at start-up (`augmented_filter_values`).
    """
    model, Q, R, W, _, _ = augmented_filter_values(model_from_values(model_name, v), v)
    n, m = model.n, len(v['measured'])
    Q, R, W = weight_matrix('Q', Q, n), weight_matrix('R', R, m), weight_matrix('W', W, n)
    for name, value in (('Q', Q), ('R', R), ('W', W)):
        check = getattr(est, f'check_{name}', None)
        if check is not None:
            ok, reason = check(value)
            if not ok:
                raise ValueError(reason)
    ok, reason = est.check_theta(v['theta'])
    if not ok:
        raise ValueError(reason)
    est.model = model
    est.set_Q(Q)
    est.set_R(R)
    if hasattr(est, 'set_W'):
        est.set_W(W)
    est.set_theta(v['theta'])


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

    The node builds it so at start-up, and so does `mems run --offline`; then the compiled
    kernels are loaded (`load_kernels`), so that no tick pays it.
    """
    if v['method'] not in FILTERS:
        est = actuator_methods.build_observer(v)
    else:
        model, Q, R, W, P0, x0 = augmented_filter_values(model_from_values(model_name, v), v)
        est = make_estimator(
            v['method'], model, tuple(v['measured']), v['dt'], Q=Q, R=R, W=W,
            theta=v['theta'], P0=P0, x0=x0, substeps=v['substeps'])
    load_kernels()
    return est
