"""Joint state–parameter and state–disturbance estimation on the Van der Pol–Duffing MEMS.

The parts against independent references: ∂f/∂θ and the augmented Jacobian against central
finite differences, the augmented RK4 fast path against the generic RK4 of its right-hand
side, the filter with its extra states frozen against the plain H∞ KF (6.124)–(6.125), the
controller with the nominal θ in its estimate against the nominal controller; then the
estimates against the plant's true values, and the loop against the robustness bounds.
"""
import numpy as np
import pytest

from mems_control.config.estimator import estimator_from_values, update_filter
from mems_control.config.factories import loop_objects, loop_values
from mems_control.config.schema import ConfigError
from mems_control.loop.closed_loop import run_loop
from mems_control.loop.metrics import run_metrics, steady_limit_ticks
from mems_control.numerics.controllers.hinf import HInfController
from mems_control.numerics.estimators.augmented import (
    AugmentedModel, model_of_estimate)
from mems_control.numerics.estimators.ekf import FilterpyEKF
from mems_control.numerics.estimators.hinf_kf import HInfinityKalmanFilter
from mems_control.numerics.setpoints import FlatSetpoint, Reference
from mems_control.tools.session import prepare_params
from mems_sim.integrate import rk4_integrate
from mems_sim.models import make_model
from mems_sim.models.vdp_duffing import PARAMETER_NAMES
from mems_sim.simulator import PlantSimulator

ALL = ('gamma1', 'gamma2', 'Omega', 'k', 'delta')
NOMINAL = {'gamma1': 0.5, 'gamma2': 0.3, 'Omega': 1.1, 'k': 0.8, 'delta': 0.8}
rng = np.random.default_rng(7)


def fd_jacobian(fun, z, h=1e-6):
    """Central differences of fun at z, column by column."""
    z = np.asarray(z, dtype=float)
    cols = []
    for j in range(z.size):
        e = np.zeros_like(z)
        e[j] = h
        cols.append((fun(z + e) - fun(z - e)) / (2 * h))
    return np.array(cols).T


def test_parameter_jacobian_matches_finite_differences():
    model = make_model('vdp_duffing', {})
    for _ in range(5):
        x = rng.uniform(-1.5, 1.5, 4)
        theta0 = np.array(model.theta()) * rng.uniform(0.8, 1.2, 5)
        fd = fd_jacobian(lambda th: model.with_theta(th).drift(x), theta0)
        np.testing.assert_allclose(model.parameter_jacobian(x), fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize('extra', [PARAMETER_NAMES, ('d2', 'd4'), ('Omega2', 'd4', 'k')])
def test_augmented_jacobian_matches_finite_differences(extra):
    aug = AugmentedModel(make_model('vdp_duffing', {}), extra)
    for _ in range(5):
        z = np.concatenate([rng.uniform(-1.5, 1.5, 4),
                            aug.initial_extra() * rng.uniform(0.8, 1.2, len(extra))
                            + rng.uniform(-0.1, 0.1, len(extra))])
        fd = fd_jacobian(lambda zz: aug.rhs(0.3, zz, 0.0), z)
        np.testing.assert_allclose(aug.jacobian(z), fd, rtol=0, atol=1e-8)


def test_augmented_rk4_fast_path_equals_the_generic_rk4():
    aug = AugmentedModel(make_model('vdp_duffing', {}), PARAMETER_NAMES + ('d2', 'd4'))
    z = np.concatenate([[0.7, -0.2, 0.4, 0.3], [0.6, 1.5, 0.9, 0.25, 0.7, 0.05, -0.1]])
    fast = np.array(aug.rk4_period(0.2, z, 1.3, 0.01, 10))
    _, ref, reason = rk4_integrate(aug.rhs, 0.2, z, 1.3, 0.01, 10)
    assert reason is None
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(fast[4:], z[4:])      # the extra states are constants


def test_filter_with_frozen_extra_states_is_the_hinf_kf():
    """P0, Q of the extra states ~0 and θ at the plant's: x̂ equals the plain filter to 1e-12."""
    model = make_model('vdp_duffing', {})
    aug = AugmentedModel(model, PARAMETER_NAMES + ('d2',))
    ne = aug.n - 4
    Q, R, W, P0 = 1e-6 * np.eye(4), 1e-4 * np.eye(2), np.eye(4), np.eye(4)
    plain = HInfinityKalmanFilter(model, ('x1', 'x3'), 0.01, Q, R, W, 0.01, P0)

    def big(m, v):
        return np.block([[m, np.zeros((4, ne))], [np.zeros((ne, 4)), v * np.eye(ne)]])

    joint = HInfinityKalmanFilter(aug, ('x1', 'x3'), 0.01, big(Q, 1e-40), R, big(W, 1.0),
                                  0.01, big(P0, 1e-40),
                                  x0=np.concatenate([np.zeros(4), aug.initial_extra()]))
    t, x = 0.0, np.array([1.0, 0.0, 0.5, 0.0])
    worst = 0.0
    for k in range(600):
        u = 2.0 * np.sin(0.3 * t)
        y = None if k % 17 == 5 else x[[0, 2]] + rng.normal(0, 0.01, 2)
        a, b = plain.step(t, y, u), joint.step(t, y, u)
        worst = max(worst, float(np.max(np.abs(a - b[:4]))))
        _, x, _ = rk4_integrate(model.rhs, t, x, u, 0.01, 10)
        t += 0.01
    assert worst <= 1e-12, worst
    np.testing.assert_allclose(joint.x[4:], aug.initial_extra(), rtol=0, atol=1e-12)


def test_joint_filter_at_theta0_matches_filterpy_ekf():
    """θ = 0 on z = (x, θ): the H∞ KF and filterpy's EKF agree (≤ 1e-8 over 300 ticks).

    The plant has Ω × 1.2, so the parameter states move.
    """
    truth = make_model('vdp_duffing', {'Omega': 1.32})
    aug = AugmentedModel(make_model('vdp_duffing', {}), PARAMETER_NAMES)
    sim = PlantSimulator(truth, (1, 0, 0.5, 0), 0.01, 10, ('x1', 'x3'), 0.01, 0.01, seed=5)
    kw = dict(Q=np.diag([1e-8] * 4 + [1e-6] * 5), R=1e-4, P0=np.diag([1.0] * 4 + [1e-2] * 5),
              x0=np.concatenate([np.zeros(4), aug.initial_extra()]))
    a = HInfinityKalmanFilter(aug, ('x1', 'x3'), 0.01, theta=0.0, **kw)
    b = FilterpyEKF(aug, ('x1', 'x3'), 0.01, **kw)
    u_prev = 0.0
    for _ in range(300):
        t, y = sim.t, sim.measure()
        xa, xb = a.step(t, y, u_prev), b.step(t, y, u_prev)
        assert np.max(np.abs(xa - xb)) <= 1e-8
        u_prev = 2.0 * np.sin(0.7 * t)
        sim.step(u_prev)
    assert np.max(np.abs(a.x[4:] - aug.initial_extra())) > 1e-3     # θ̂ moved


def test_controller_with_the_nominal_estimate_is_the_nominal_controller():
    model = make_model('vdp_duffing', {})
    ref = Reference('sines', amplitudes=[0.8], frequencies=[0.5])
    names = PARAMETER_NAMES + ('d2', 'd4')
    nominal = HInfController(model, FlatSetpoint(model, ref), rho=10.0)
    joint = HInfController(model, FlatSetpoint(model, ref), rho=10.0, estimated=names)
    extra = np.concatenate([model.theta(), [0.0, 0.0]])
    for k in range(50):
        x = np.array([0.8, 0.1, 1.2, -0.3]) * np.cos(0.05 * k)
        u0 = nominal.compute(0.1 * k, x)
        u1 = joint.compute(0.1 * k, np.concatenate([x, extra]))
        assert abs(u0 - u1) <= 1e-9 * max(1.0, abs(u0)), (k, u0, u1)
        np.testing.assert_allclose(joint.last_setpoint, nominal.last_setpoint, atol=1e-12)


def test_model_of_estimate_applies_forces_and_projects_theta():
    model = make_model('vdp_duffing', {})
    est, d2, d4 = model_of_estimate(model, ('k', 'd2', 'Omega2'), [0.01, 0.3, 1.5])
    assert (d2, d4) == (0.3, 0.0)
    assert est.params.k == pytest.approx(0.4)          # projected onto [k/2, 2k]
    assert est.params.Omega ** 2 == pytest.approx(1.5)
    y = [0.3, 0.2, -0.1, 0.05, 0.01]
    # the flat setpoint with d2: x3 balances the force, ẋ2 = f2(x_d) + d2 = ÿ
    x_d = est.flat_to_state(y, d2)
    assert est.drift(np.append(x_d[:3], 0.0))[1] + d2 == pytest.approx(y[2], abs=1e-12)


def loop(overrides=(), duration=40.0, scenario='vdp_duffing'):
    """(metrics, run_loop arrays, estimator, controller) of the scenario, offline."""
    params = prepare_params(scenario, duration=duration, overrides=overrides)
    sim, est, ctrl, steps = loop_objects(params)
    out = run_loop(sim, est, ctrl, steps)
    metrics = run_metrics(sim.model.state_names, out['t'], out['x'], out['x_hat'], out['x_d'],
                          out['u'], ctrl.infeasible_ticks, u_max=ctrl.u_max)
    return metrics, out, est, ctrl


def plant(factor, names=ALL):
    return [f'plant.{nm}={NOMINAL[nm] * factor!r}' for nm in names]


def test_omega_estimate_converges_to_the_plant_value():
    """Plant Ω × 1.2: the Ω² estimate within 3 % of the plant's Ω² over t ∈ [20, 40]."""
    _, out, est, _ = loop(plant(1.2, ['Omega']))
    truth = (1.2 * NOMINAL['Omega']) ** 2
    late = out['t'] >= 20.0
    om2 = out['x_hat_extra'][late, est.model.extra.index('Omega2')]
    assert np.max(np.abs(om2 / truth - 1.0)) <= 0.03, (om2.min(), om2.max(), truth)
    # the parameters the plant keeps stay near their (true) nominal values
    for name, j in (('gamma1', 0), ('k', 2), ('delta', 4)):
        v = out['x_hat_extra'][late, est.model.extra.index(name)]
        true = make_model('vdp_duffing', {}).theta()[j]
        assert np.max(np.abs(v / true - 1.0)) <= 0.05, (name, v.min(), v.max(), true)


def test_force_estimate_converges_to_a_constant_bias():
    """A constant force 0.2 on x2' and −0.3 on x4' (the plant's bias), force_Q = 1e-5.

    Over t ∈ [10, 20]: the mean of each estimate within 0.01 of the bias, every tick within
    0.05 (the plant's random force σ_w = 0.01 per period moves the estimate too).
    """
    over = ['plant.disturbance_bias=[0.0, 0.2, 0.0, -0.3]', 'estimator.estimated=d2, d4',
            'controller.estimated=d2, d4', 'estimator.force_Q=1e-5']
    metrics, out, est, _ = loop(over, duration=20.0)
    d = out['x_hat_extra'][out['t'] >= 10.0]
    for j, truth in enumerate((0.2, -0.3)):
        assert abs(d[:, j].mean() - truth) <= 0.01, (j, d[:, j].mean())
        assert np.max(np.abs(d[:, j] - truth)) <= 0.05, (j, d[:, j].min(), d[:, j].max())
    assert metrics['rms_tracking_error']['x1'] <= 0.01, metrics['rms_tracking_error']


CORNERS = {
    'nominal': [],
    'Omega x0.8': plant(0.8, ['Omega']),
    'Omega x1.2': plant(1.2, ['Omega']),
    'k x0.8': plant(0.8, ['k']),
    'all x0.8': plant(0.8),
    'all x1.2': plant(1.2),
}


@pytest.mark.parametrize('corner', list(CORNERS))
def test_robust_at_the_corners(corner):
    """Half the issue's bounds (x1 ≤ 0.02, x2 ≤ 0.05); no steady tick at the limit; feasible."""
    metrics, out, _, ctrl = loop(CORNERS[corner], duration=30.0)
    rms = metrics['rms_tracking_error']
    bound = 0.003 if corner == 'nominal' else 0.01
    assert rms['x1'] <= bound and rms['x2'] <= 0.025, rms
    assert metrics['steady_limit_ticks'] == 0
    assert ctrl.infeasible_ticks == 0


def test_chapter_design_is_kept_and_fails_off_nominal():
    """The chapter's scenario: nominal as today (x1 ≤ 0.003), Ω × 1.2 far off (x1 > 0.1)."""
    nominal, _, est, ctrl = loop(scenario='vdp_duffing_chapter')
    assert est.model.n == 4 and ctrl.estimated == () and ctrl.rho == 6.0
    assert nominal['rms_tracking_error']['x1'] <= 0.003
    off, _, _, _ = loop(plant(1.2, ['Omega']), scenario='vdp_duffing_chapter', duration=20.0)
    assert off['rms_tracking_error']['x1'] > 0.1


def test_sensor_noise_sets_the_filter_R_and_the_command_stays_unsaturated():
    params_over = ['plant.sigma_v=0.05', 'estimator.sigma_v=0.05']
    metrics, out, est, ctrl = loop(params_over + plant(1.2, ['Omega']), duration=30.0)
    np.testing.assert_array_equal(est.R, 0.05 ** 2 * np.eye(2))
    assert ctrl.saturated_ticks == 0 and ctrl.infeasible_ticks == 0
    assert metrics['rms_tracking_error']['x1'] <= 0.01, metrics['rms_tracking_error']


@pytest.mark.parametrize('value', ['Omega', 'x1', 'k, k'])
def test_bad_estimated_names_are_refused(value):
    over = [f'{node}.estimated={value}' for node in ('estimator', 'controller')]
    params = prepare_params('vdp_duffing', duration=1.0, overrides=over)
    with pytest.raises(ConfigError, match='estimated'):
        loop_objects(params)


@pytest.mark.parametrize('controller', ['Omega2, k', '', 'k, Omega2'])
def test_controller_must_take_the_estimate_entries_the_estimator_publishes(controller):
    """Through the topics a reader takes exactly the names published: refused up front."""
    over = ['estimator.estimated=Omega2, k', f'controller.estimated={controller!r}']
    params = prepare_params('vdp_duffing', duration=1.0, overrides=over)
    if controller == 'Omega2, k':
        loop_objects(params)
        return
    with pytest.raises(ConfigError, match=r"must be the estimate's extra entries"):
        loop_objects(params)


def test_steady_limit_ticks_counts_the_second_half_at_the_limit():
    t = np.arange(10) * 0.5                        # second half: t ≥ 2.25, ticks 5..9
    u = np.array([50, -50, 1, 2, 3, 49.9, -50, 50, 50 * (1 - 1e-12), 0.0])
    assert steady_limit_ticks(u, t, 50.0) == 3     # ticks 6, 7, 8; 0..1 are before the half
    m = run_metrics(('a',), t, np.zeros((10, 1)), np.zeros((10, 1)), np.zeros((10, 1)), u,
                    u_max=50.0)
    assert m['steady_limit_ticks'] == 3
    assert 'steady_limit_ticks' not in run_metrics(('a',), t, np.zeros((10, 1)),
                                                   np.zeros((10, 1)), np.zeros((10, 1)), u)


def test_runtime_update_of_the_joint_filter():
    """A θ and a Q change apply to the 9-state filter; a bad Q is refused, nothing applied."""
    params = prepare_params('vdp_duffing', duration=1.0)
    v = loop_values(params)['estimator']
    est = estimator_from_values('vdp_duffing', v)
    update_filter(est, 'vdp_duffing', {**v, 'theta': 0.02, 'estimated_Q': 1e-5})
    assert est.theta == 0.02 and est.model.n == 9
    np.testing.assert_array_equal(np.diag(est.Q), [1e-6] * 4 + [1e-5] * 5)
    with pytest.raises(ValueError, match='Q'):
        update_filter(est, 'vdp_duffing', {**v, 'theta': 0.03, 'Q': [1.0, -1.0, 1.0, 1.0]})
    assert est.theta == 0.02
