"""State estimators (no rclpy): H∞ Kalman filter (6.124)–(6.125), EKF, flatness observer.

`make_estimator(method, model, measured, Ts, **params)` builds one by the name used in the
YAML files / the estimator node's `method` parameter. Every estimator follows the protocol of
`mems_control.loop.closed_loop`: ``step(t, y, u_prev) -> x_hat`` and ``diagnostics() -> dict``.
"""
import importlib
import importlib.util


def _hinf_kf():
    from mems_control.numerics.estimators.hinf_kf import HInfinityKalmanFilter
    return HInfinityKalmanFilter


def _ekf():
    from mems_control.numerics.estimators.ekf import FilterpyEKF
    return FilterpyEKF


def _flatness_observer():
    # Written separately (mems_control/estimators/flatness_observer.py, (6.43)–(6.44)) and
    # imported lazily, only if the module exists. It needs the controller's reference and
    # gains, not a model: if the module defines `make_observer(model, measured, Ts, **params)`
    # that is used; otherwise `FlatnessObserver(**params)` (reference, K, K_o, zeta_hat, z0).
    name = 'mems_control.numerics.estimators.flatness_observer'
    if importlib.util.find_spec(name) is None:
        raise ValueError("method 'flatness_observer' is not available: "
                         f'module {name} is not installed')
    module = importlib.import_module(name)
    factory = getattr(module, 'make_observer', None)
    if factory is not None:
        return factory
    cls = getattr(module, 'FlatnessObserver', None)
    if cls is None:
        raise ValueError(f'{name} defines neither make_observer nor FlatnessObserver')
    return lambda model, measured, Ts, **params: cls(**params)


# method name -> function returning the class (lazy: nothing imported until used).
# Add new estimators here.
ESTIMATORS = {
    'hinf_kf': _hinf_kf,
    'ekf': _ekf,
    'flatness_observer': _flatness_observer,
}


def make_estimator(method, model, measured, Ts, **params):
    """Build estimator `method` ('hinf_kf' | 'ekf' | 'flatness_observer') for `model`.

    It measures the state names `measured`, sampled every `Ts`; `params` go to its constructor
    (for the filters: Q, R, W, theta, P0, x0, substeps, transition). ValueError if unknown.
    """
    try:
        factory = ESTIMATORS[method]
    except (KeyError, TypeError):
        raise ValueError(f'unknown estimator method {method!r}: expected one of '
                         f'{sorted(ESTIMATORS)}') from None
    return factory()(model, measured, Ts, **params)


__all__ = ['ESTIMATORS', 'make_estimator']
