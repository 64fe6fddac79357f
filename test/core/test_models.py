"""Device models: Jacobians, flatness maps, actuator statics and normalization, parameters.

Parameter validation included. Pure numpy/scipy, no ROS.

Tolerances are stated next to each assert. "Relative" means |a − b| ≤ tol · max(1, |b|)
unless said otherwise.
"""
import cmath
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from mems_sim.models import (Microactuator, MicroactuatorParams, VdpDuffing, VdpDuffingParams,
                             make_model)
from mems_sim.models.microactuator import PhysicalActuator


def rel_err(a, b):
    """Return max |a − b| / max(1, max |b|)."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def fd_jacobian(f, x, h=1e-6):
    """Central finite differences; truncation O(h²) ≈ 1e-12, rounding ≈ eps·|f|/h ≈ 1e-9."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2.0 * h))
    return np.array(cols).T


# --------------------------------------------------------------------------------------------
# Jacobians
# --------------------------------------------------------------------------------------------

def random_vdp(rng):
    k = rng.uniform(0.2, 2.0) * rng.choice([-1, 1])
    p = VdpDuffingParams(gamma1=rng.uniform(0.1, 2.0), gamma2=rng.uniform(0.1, 2.0),
                         Omega=rng.uniform(0.5, 2.0), k=k, delta=rng.uniform(0.1, 2.0),
                         nu=rng.uniform(0.5, 2.0))
    return VdpDuffing(p)


def random_actuator(rng):
    return Microactuator(MicroactuatorParams(zeta=rng.uniform(0.0, 2.0),
                                             r_e=rng.uniform(0.2, 3.0)))


def test_vdp_jacobian_matches_finite_differences():
    rng = np.random.default_rng(11)
    for _ in range(50):
        model = random_vdp(rng)      # random parameters too: catches swapped γ1/γ2, Ω/k
        x = rng.uniform(-2.0, 2.0, 4)
        J = model.jacobian(x)
        J_fd = fd_jacobian(model.drift, x)
        assert J.shape == (4, 4)
        assert rel_err(J, J_fd) <= 1e-6, f'VdP Jacobian off at x={x}: {J} vs FD {J_fd} (tol 1e-6)'


def test_microactuator_jacobian_matches_finite_differences():
    rng = np.random.default_rng(12)
    for _ in range(50):
        model = random_actuator(rng)
        s = np.array([rng.uniform(0.0, 0.95), rng.uniform(-1.0, 1.0), rng.uniform(0.0, 2.0)])
        J = model.jacobian(s)
        J_fd = fd_jacobian(model.drift, s)
        assert J.shape == (3, 3)
        assert rel_err(J, J_fd) <= 1e-6, f'actuator Jacobian off at s={s}: {J} vs FD {J_fd}'


@pytest.mark.parametrize('mode', ['voltage', 'carrier'])
def test_vdp_input_matrix_is_du_of_rhs(mode):
    """B(τ) = ∂rhs/∂u; rhs is affine in u so the difference quotient is exact to 1e-12."""
    model = VdpDuffing(VdpDuffingParams(nu=1.7), input_mode=mode)
    rng = np.random.default_rng(13)
    for _ in range(20):
        t, x = rng.uniform(0, 10), rng.uniform(-2, 2, 4)
        B_num = model.rhs(t, x, 1.0) - model.rhs(t, x, 0.0)
        expect = 1.0 if mode == 'voltage' else math.cos(1.7 * t)
        assert np.allclose(model.input_matrix(t)[:, 0], B_num, rtol=0, atol=1e-12)
        assert abs(B_num[3] - expect) <= 1e-12, (mode, t, B_num)
        assert np.all(B_num[:3] == 0.0)


def test_microactuator_input_matrix_is_du_of_rhs():
    model = Microactuator(MicroactuatorParams(zeta=0.3, r_e=0.7))
    s = np.array([0.2, 0.1, 0.5])
    B_num = model.rhs(0.0, s, 1.0) - model.rhs(0.0, s, 0.0)
    assert np.allclose(model.input_matrix(0.0)[:, 0], B_num, rtol=0, atol=1e-12)
    assert abs(B_num[2] - 2.0 / (3.0 * 0.7)) <= 1e-12   # 2/(3 r_e), (6.7) corrected


# --------------------------------------------------------------------------------------------
# VdP–Duffing flatness (6.126–6.127)
# --------------------------------------------------------------------------------------------

VDP_SIG = ((0.8, 0.5), (0.3, 1.3))     # y(t) = Σ a sin(w t)


def vdp_flat(t, sig=VDP_SIG):
    """y, y', y'', y''', y'''' of Σ a sin(w t); works for complex t (complex-step)."""
    sin = cmath.sin if isinstance(t, complex) else math.sin
    cos = cmath.cos if isinstance(t, complex) else math.cos
    y = [0.0] * 5
    for a, w in sig:
        s, c = sin(w * t), cos(w * t)
        y[0] += a * s
        y[1] += a * w * c
        y[2] += -a * w ** 2 * s
        y[3] += -a * w ** 3 * c
        y[4] += a * w ** 4 * s
    return y


def complex_step(f, t, h=1e-30):
    """Return df/dt by the complex step Im f(t + ih)/h.

    No subtractive cancellation, error O(h²), i.e. exact to machine precision for the
    analytic maps used here.
    """
    return np.imag(f(complex(t, h))) / h


@pytest.mark.parametrize('mode', ['voltage', 'carrier'])
def test_vdp_flatness_round_trip_satisfies_model(mode):
    """x(t) = flat_to_state(y..y'''), u from flat_to_input: ẋ = rhs(t, x, u) row by row.

    Rows 1 and 2: d/dt x1 = y', d/dt x2 = y'' (analytic). Rows 3 and 4: d/dt x3 and d/dt x4
    by the complex-step derivative of flat_to_state(y(t)) (machine precision, independent of
    the hand-derived chain rule in the model). Tolerance 1e-9 relative.
    """
    p = VdpDuffingParams(gamma1=0.5, gamma2=0.3, Omega=1.1, k=0.8, delta=0.8, nu=1.0)
    model = VdpDuffing(p, input_mode=mode)
    checked = 0
    for t in np.linspace(0.0, 20.0, 201):
        y = vdp_flat(t)
        x = model.flat_to_state(y)
        bu = model.flat_to_input(y, t)
        b = model.input_gain(t)
        if abs(b) < 0.1:            # carrier zero crossings: u = bu/b is ill-conditioned
            continue
        u = bu / b
        f = model.rhs(t, x, u)
        dx3 = complex_step(lambda tc: model.flat_to_state(vdp_flat(tc))[2], t)
        dx4 = complex_step(lambda tc: model.flat_to_state(vdp_flat(tc))[3], t)
        assert x[0] == y[0] and x[1] == y[1]
        assert rel_err(f[0], y[1]) <= 1e-9, ('row 1', t)
        assert rel_err(f[1], y[2]) <= 1e-9, ('row 2: x2\' = y\'\'', t, f[1], y[2])
        assert rel_err(x[3], dx3) <= 1e-9, ('x4 = d/dt x3', t, x[3], dx3)
        assert rel_err(f[2], dx3) <= 1e-9, ('row 3', t)
        assert rel_err(model.flat_to_x4dot(y), dx4) <= 1e-9, ('flat_to_x4dot', t)
        assert rel_err(f[3], dx4) <= 1e-9, ('row 4: x4\' with u from (6.127)', t, f[3], dx4)
        checked += 1
    assert checked > 150


# --------------------------------------------------------------------------------------------
# Microactuator flatness (6.19–6.27)
# --------------------------------------------------------------------------------------------

ACT_SIG = (0.4, ((0.05, 0.7), (0.02, 1.3)))     # y = 0.4 + Σ a sin(w t), 0.33 ≤ y ≤ 0.47


def act_flat(t, sig=ACT_SIG):
    off, terms = sig
    y = [off, 0.0, 0.0, 0.0]
    for a, w in terms:
        s, c = math.sin(w * t), math.cos(w * t)
        y[0] += a * s
        y[1] += a * w * c
        y[2] += -a * w ** 2 * s
        y[3] += -a * w ** 3 * c
    return y


@pytest.mark.parametrize('zeta,r_e', [(1.0, 1.0), (0.3, 0.5), (0.0, 2.0)])
def test_microactuator_flatness_round_trip_satisfies_model(zeta, r_e):
    """Check q from (6.19) and u from (6.20) against the model.

    x' = v = y', v' = −2ζv − x + q²/3 = y'', q' from the model equals the analytic
    q' = 3 s'/(2q), s = y'' + 2ζy' + y (1e-9 rel).
    """
    model = Microactuator(MicroactuatorParams(zeta=zeta, r_e=r_e))
    for t in np.linspace(0.0, 20.0, 201):
        y = act_flat(t)
        s = y[2] + 2 * zeta * y[1] + y[0]
        assert s > 0.05, 'test signal must keep q > 0'
        st = model.flat_to_state(y)
        u = model.flat_to_input(y, t)
        f = model.rhs(t, st, u)
        q = math.sqrt(3 * s)
        dq = 3.0 * (y[3] + 2 * zeta * y[2] + y[1]) / (2.0 * q)
        assert rel_err(st, [y[0], y[1], q]) <= 1e-12
        assert rel_err(f[0], y[1]) <= 1e-9, ('x\' = v', t)
        assert rel_err(f[1], y[2]) <= 1e-9, ('v\' = −2ζv − x + q²/3 = y\'\'', t, f[1], y[2])
        assert rel_err(f[2], dq) <= 1e-9, ('q\' of the model vs analytic', t, f[2], dq)
        assert rel_err(model.state_to_flat(st), y[:3]) <= 1e-12, 'state_to_flat inverse'
        fy, gy = model.flat_fg(*y[:3])
        assert rel_err(fy + gy * u, y[3]) <= 1e-9, 'y\'\'\' = f + g u (6.25)'


def test_microactuator_flat_input_undefined_at_zero_charge():
    model = Microactuator()
    with pytest.raises(ValueError, match='q = 0'):
        model.flat_to_input([0.0, 0.0, 0.0, 0.1])


# --------------------------------------------------------------------------------------------
# Microactuator statics, pull-in, normalization (6.4), (6.6)
# --------------------------------------------------------------------------------------------

def test_static_voltage_peaks_at_pull_in():
    """u(x) = (3/2)√(3x)(1 − x): numeric maximum at x = 1/3 (±1e-6), u = 1 (±1e-10)."""
    res = minimize_scalar(lambda x: -Microactuator.static_voltage(x), bounds=(1e-9, 1 - 1e-9),
                          method='bounded', options={'xatol': 1e-10})
    assert abs(res.x - 1.0 / 3.0) <= 1e-6, res.x
    assert abs(-res.fun - 1.0) <= 1e-10, -res.fun


@pytest.mark.parametrize('zeta,r_e', [(1.0, 1.0), (0.2, 3.0)])
def test_static_voltage_is_an_equilibrium(zeta, r_e):
    model = Microactuator(MicroactuatorParams(zeta=zeta, r_e=r_e))
    for x in np.linspace(0.01, 0.99, 25):
        s = np.array([x, 0.0, math.sqrt(3 * x)])
        f = model.rhs(0.0, s, Microactuator.static_voltage(x))
        assert np.max(np.abs(f)) <= 1e-12, (x, f)
    # and off the equilibrium voltage it is not one (so the check above can fail)
    s = np.array([0.2, 0.0, math.sqrt(0.6)])
    assert abs(model.rhs(0.0, s, Microactuator.static_voltage(0.2) + 0.01)[2]) > 1e-3


# SI constants of a 100 µm × 100 µm plate, 2 µm gap: V_pi ≈ 5.2 V, r_e ≈ 1, ζ ≈ 0.5.
PHYS = dict(m=2e-9, b=4.5e-5, k_s=1.0, G0=2e-6, A=1e-8, eps=8.854e-12, R=1.0e9)


def test_pull_in_voltage_formula():
    """Check (6.4) against a numeric search over the physical static equilibria.

    At voltage V, k(G0 − G) = εA V²/(2G²) ⇒ V(G)² = 2k G²(G0 − G)/(εA); its maximum is V_pi
    at G = 2G0/3 (rel 1e-9 for V, 1e-5 for G), and PhysicalActuator.rhs vanishes there.
    """
    pa = PhysicalActuator(**PHYS)
    ea = pa.eps * pa.A

    def V_of_G(G):
        return math.sqrt(2.0 * pa.k_s * G * G * (pa.G0 - G) / ea)

    res = minimize_scalar(lambda g: -V_of_G(g * pa.G0), bounds=(1e-6, 1 - 1e-6),
                          method='bounded', options={'xatol': 1e-12})
    G_star, V_star = res.x * pa.G0, -res.fun
    assert abs(pa.V_pi - V_star) <= 1e-9 * V_star, (pa.V_pi, V_star)
    assert abs(G_star - 2 * pa.G0 / 3) <= 1e-5 * pa.G0
    assert abs(pa.V_pi - math.sqrt(8 * pa.k_s * pa.G0 ** 3 / (27 * ea))) <= 1e-12 * pa.V_pi
    G_pi = 2 * pa.G0 / 3
    Q = ea * pa.V_pi / G_pi
    assert abs(Q - pa.Q_pi) <= 1e-12 * pa.Q_pi, 'Q_pi = (3/2) C0 V_pi is the pull-in charge'
    d = pa.rhs(0.0, np.array([G_pi, 0.0, Q]), pa.V_pi)
    scale = np.array([pa.G0 * pa.omega0, pa.G0 * pa.omega0 ** 2, pa.Q_pi * pa.omega0])
    assert np.max(np.abs(d / scale)) <= 1e-9, d / scale
    tau, s, u = pa.to_normalized(0.0, G_pi, 0.0, Q, pa.V_pi)
    assert np.allclose(s, [1 / 3, 0.0, 1.0], rtol=0, atol=1e-12) and abs(u - 1) <= 1e-12


def test_physical_normalized_round_trip():
    pa = PhysicalActuator(**PHYS)
    rng = np.random.default_rng(21)
    for _ in range(20):
        t, G = rng.uniform(0, 1e-3), rng.uniform(0.1, 1.0) * pa.G0
        Gd, Q, V = rng.normal() * 1e-2, rng.uniform(0, 2) * pa.Q_pi, rng.uniform(0, 8)
        back = pa.to_physical(*pa.to_normalized(t, G, Gd, Q, V))
        assert np.allclose(back, (t, G, Gd, Q, V), rtol=1e-12, atol=0), back
        tau, s, u = rng.uniform(0, 50), rng.uniform(-1, 1, 3), rng.uniform(-2, 2)
        tau2, s2, u2 = pa.to_normalized(*pa.to_physical(tau, s, u))
        assert abs(tau2 - tau) <= 1e-12 * tau and abs(u2 - u) <= 1e-12
        assert np.allclose(s2, s, rtol=1e-12, atol=1e-15)
    # forward map by hand: x = 1 − G/G0, v = −Ġ/(G0 ω0), q = Q/Q_pi, u = V/V_pi, τ = ω0 t
    tau, s, u = pa.to_normalized(1e-5, 0.5 * pa.G0, -pa.G0 * pa.omega0, pa.Q_pi, 2 * pa.V_pi)
    assert np.allclose([tau, *s, u], [1e-5 * pa.omega0, 0.5, 1.0, 1.0, 2.0], rtol=1e-12)


def test_physical_and_normalized_trajectories_agree():
    """Check the physical (6.3)/(6.5) against the normalized (6.7) model.

    From corresponding initial conditions, voltage V(t) = V_pi·u(ω0 t): the same normalized
    trajectory to 1e-8 (solve_ivp rtol 1e-11).
    """
    pa = PhysicalActuator(**PHYS)
    model = Microactuator(pa.normalized())
    assert 0.3 < model.params.zeta < 0.7 and 0.5 < model.params.r_e < 2.0   # sane example

    def u_of(tau):
        return 0.6 + 0.3 * math.sin(0.8 * tau)

    w = pa.omega0
    s0_phys = np.array([0.9 * pa.G0, 0.05 * pa.G0 * w, 0.2 * pa.Q_pi])
    _, s0, _ = pa.to_normalized(0.0, *s0_phys, 0.0)
    taus = np.linspace(0.0, 30.0, 61)
    scale = np.array([pa.G0, pa.G0 * w, pa.Q_pi])
    phys = solve_ivp(lambda t, s: pa.rhs(t, s, pa.V_pi * u_of(w * t)), (0, taus[-1] / w),
                     s0_phys, method='DOP853', t_eval=taus / w, rtol=1e-11, atol=1e-14 * scale)
    norm = solve_ivp(lambda tau, s: model.rhs(tau, s, u_of(tau)), (0, taus[-1]), s0,
                     method='DOP853', t_eval=taus, rtol=1e-11, atol=1e-14)
    assert phys.success and norm.success
    phys_n = np.array([pa.to_normalized(t, *phys.y[:, i], 0.0)[1]
                       for i, t in enumerate(phys.t)])
    err = np.max(np.abs(phys_n - norm.y.T))
    assert err <= 1e-8, f'normalized trajectories differ by {err} (tol 1e-8)'
    assert np.ptp(norm.y[0]) > 0.1, 'the trajectory must actually move'


# --------------------------------------------------------------------------------------------
# Parameter validation
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('cls,kwargs,needle', [
    (VdpDuffingParams, {'k': 0.0}, 'k must be non-zero'),
    (VdpDuffingParams, {'gamma1': float('nan')}, 'gamma1 must be finite'),
    (VdpDuffingParams, {'delta': float('inf')}, 'delta must be finite'),
    (VdpDuffingParams, {'Omega': 'fast'}, 'Omega must be a number'),
    (MicroactuatorParams, {'r_e': 0.0}, 'r_e must be > 0'),
    (MicroactuatorParams, {'r_e': -1.0}, 'r_e must be > 0'),
    (MicroactuatorParams, {'zeta': -0.1}, 'zeta must be >= 0'),
    (MicroactuatorParams, {'zeta': float('nan')}, 'zeta must be finite'),
    (MicroactuatorParams, {'r_e': None}, 'r_e must be a number'),
])
def test_invalid_model_parameters(cls, kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        cls(**kwargs)


@pytest.mark.parametrize('name,values,needle', [
    ('vdp_duffing', {'kk': 1.0}, r"unknown VdpDuffingParams parameter\(s\) \['kk'\]"),
    ('microactuator', {'r': 1.0, 'zeta': 0.5}, r"\['r'\]; known: \['r_e', 'zeta'\]"),
    ('microactuator', {'zeta': -1.0}, 'zeta must be >= 0'),
    ('vdp_duffing', {'k': 0}, 'k must be non-zero'),
])
def test_from_dict_refuses_unknown_and_invalid(name, values, needle):
    with pytest.raises(ValueError, match=needle):
        make_model(name, values)


def test_make_model():
    with pytest.raises(ValueError, match=r"unknown model 'nosuch'.*microactuator.*vdp_duffing"):
        make_model('nosuch')
    with pytest.raises(ValueError, match='input_mode'):
        make_model('vdp_duffing', {}, input_mode='current')
    with pytest.raises(ValueError, match='voltage'):
        make_model('microactuator', {}, input_mode='carrier')
    m = make_model('vdp_duffing', {'k': 0.5, 'nu': 2.0}, input_mode='carrier')
    assert isinstance(m, VdpDuffing) and m.params.k == 0.5 and m.params.gamma1 == 0.5
    assert m.input_mode == 'carrier' and abs(m.input_gain(1.0) - math.cos(2.0)) <= 1e-15
    a = make_model('microactuator', {'r_e': 2.0})
    assert isinstance(a, Microactuator) and a.params == MicroactuatorParams(zeta=1.0, r_e=2.0)


@pytest.mark.parametrize('field,value', [('m', 0.0), ('k_s', -1.0), ('G0', float('nan')),
                                         ('R', 0.0), ('b', -1e-6)])
def test_invalid_physical_parameters(field, value):
    with pytest.raises(ValueError, match=field):
        PhysicalActuator(**{**PHYS, field: value})
    PhysicalActuator(**{**PHYS, 'b': 0.0})     # undamped is allowed
