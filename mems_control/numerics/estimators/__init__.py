"""State estimators (no rclpy): H∞ Kalman filter (6.124)–(6.125), EKF, flatness observer.

`make_estimator(method, model, measured, Ts, **params)` builds one by the name used in the
YAML files / the estimator node's `method` parameter. Every estimator follows the protocol of
`mems_control.loop.closed_loop`: ``step(t, y, u_prev) -> x_hat`` and ``diagnostics() -> dict``.
"""


def _hinf_kf():
    from mems_control.numerics.estimators.hinf_kf import HInfinityKalmanFilter
    return HInfinityKalmanFilter


def _ekf():
    from mems_control.numerics.estimators.ekf import FilterpyEKF
    return FilterpyEKF


def _flatness_observer():
    # The observer (6.43)–(6.44) needs the controller's reference and gains, not a model:
    # `FlatnessObserver(**params)` (reference, K, K_o, zeta_hat, z0).
    from mems_control.numerics.estimators.flatness_observer import FlatnessObserver
    return lambda model, measured, Ts, **params: FlatnessObserver(**params)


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
