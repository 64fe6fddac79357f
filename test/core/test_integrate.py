"""Fixed-step RK4, the noise model and PlantSimulator. No ROS.

Tolerances are stated next to each assert.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mems_sim.integrate import NoiseModel, rk4_integrate, rk4_step
from mems_sim.models import Microactuator, VdpDuffing, VdpDuffingParams
from mems_sim.simulator import PlantSimulator


# --------------------------------------------------------------------------------------------
# RK4
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('mode', ['voltage', 'carrier'])
def test_rk4_order_four_on_vdp_duffing(mode):
    """Check the global error at τ = 4 against solve_ivp (DOP853, rtol 1e-12, atol 1e-14).

    Halving h divides it by ≈ 16, observed order log2(e_h / e_{h/2}) in [3.7, 4.3]. The
    carrier mode makes the rhs time-dependent, which checks the t + h/2 stage times.
    """
    model = VdpDuffing(VdpDuffingParams(nu=1.3), input_mode=mode)
    x0 = np.array([1.0, 0.0, 0.5, 0.0])
    u, T = 0.7, 4.0
    ref = solve_ivp(lambda t, x: model.rhs(t, x, u), (0.0, T), x0, method='DOP853',
                    rtol=1e-12, atol=1e-14).y[:, -1]
    errors = []
    for n in (20, 40, 80, 160):                   # h = 0.2 … 0.025
        t_end, x, reason = rk4_integrate(model.rhs, 0.0, x0, u, T, n)
        assert reason is None and abs(t_end - T) <= 1e-12
        errors.append(np.max(np.abs(x - ref)))
    assert errors[-1] > 1e-11, f'reference not fine enough to see the RK4 error: {errors}'
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    assert all(3.7 <= p <= 4.3 for p in orders), f'RK4 orders {orders}, errors {errors}'


def test_rk4_step_exact_for_cubic_in_time():
    """RK4 integrates ẋ = p(t), a cubic polynomial, exactly (Simpson): ≤ 1e-14."""
    def rhs(t, x, u):
        return np.array([u * t ** 3 - 2 * t ** 2 + t - 1.0])

    x = rk4_step(rhs, 0.5, np.array([2.0]), 3.0, 0.25)

    def F(t):
        return 3.0 * t ** 4 / 4 - 2 * t ** 3 / 3 + t ** 2 / 2 - t

    assert abs(x[0] - (2.0 + F(0.75) - F(0.5))) <= 1e-14


def test_rk4_integrate_stop_and_non_finite():
    """Check that stop(x) ends at the first sub-step where it holds.

    It returns that state and time; a non-finite sub-step returns the last finite state.
    """
    def rhs(t, x, u):
        return np.array([u])

    t, x, reason = rk4_integrate(rhs, 1.0, np.array([0.0]), 1.0, 1.0, 10, lambda s: s[0] >= 0.35)
    assert reason == 'contact' and abs(x[0] - 0.4) <= 1e-12 and abs(t - 1.4) <= 1e-12

    def bad(t, x, u):
        return np.array([math.inf if t >= 0.3 else 1.0])

    t, x, reason = rk4_integrate(bad, 0.0, np.array([0.0]), 0.0, 1.0, 10)
    assert reason == 'non_finite' and np.all(np.isfinite(x))
    assert abs(x[0] - 0.2) <= 1e-12 and abs(t - 0.2) <= 1e-12


# --------------------------------------------------------------------------------------------
# PlantSimulator: contact, non-finite
# --------------------------------------------------------------------------------------------

def test_microactuator_contact_is_detected_and_not_integrated_through():
    """Drive x to 1 with u = 3 (three times pull-in).

    step returns 'contact', the state is finite with 1 ≤ x ≤ 1 + |v|·h (one sub-step's
    overshoot), later steps return 'contact' and change nothing.
    """
    sim = PlantSimulator(Microactuator(), [0.0, 0.0, 0.0], dt=0.05, substeps=10)
    reason, k = None, 0
    xs = []
    while reason is None and k < 10000:
        x_before = sim.x.copy()
        reason = sim.step(3.0)
        xs.append(sim.x[0])
        k += 1
    assert reason == 'contact', f'no contact after {k} steps (x = {sim.x})'
    assert k > 5, 'contact must take some time from rest'
    assert max(xs[:-1]) < 1.0
    x = sim.x.copy()
    h = sim.dt / sim.substeps
    assert np.all(np.isfinite(x))
    assert 1.0 <= x[0] <= 1.0 + abs(x[1]) * h * 1.5 + 1e-12, f'x at contact {x}'
    assert sim.stopped == 'contact'
    # stop_time is the contact sub-step's time t_k + j·h, j in 1..substeps (1e-12)
    j = (sim.stop_time - sim.t) / h
    assert 0.5 < j < sim.substeps + 0.5 and abs(j - round(j)) <= 1e-9, (sim.stop_time, sim.t)
    # and x is the state at that time: re-integrating the period's first j sub-steps gives it
    _, x_j, _ = rk4_integrate(sim.model.rhs, sim.t, x_before, 3.0, round(j) * h, round(j))
    assert np.allclose(x_j, x, rtol=0, atol=1e-12), (x_j, x)
    t_ns, samples = sim.t_ns, sim.k
    for _ in range(5):
        assert sim.step(3.0) == 'contact'
    assert np.array_equal(sim.x, x) and sim.t_ns == t_ns and sim.k == samples


def test_initial_contact_refused():
    with pytest.raises(ValueError, match='contact'):
        PlantSimulator(Microactuator(), [1.0, 0.0, 0.0], dt=0.01)


class InfModel:
    """A model whose rhs becomes inf after t = 0.15."""

    name = 'inf'
    state_names = ('a', 'b')
    default_measured = ('a',)
    n = 2

    def rhs(self, t, x, u):
        return np.array([1.0, math.inf if t > 0.15 else 0.0])


def test_non_finite_rhs_is_detected():
    sim = PlantSimulator(InfModel(), [0.0, 0.0], dt=0.1, substeps=4)
    assert sim.step(0.0) is None
    assert sim.step(0.0) == 'non_finite'
    assert sim.stopped == 'non_finite' and np.all(np.isfinite(sim.x))
    assert abs(sim.x[0] - 0.15) <= 1e-12, 'last finite sub-step kept'
    assert abs(sim.stop_time - 0.15) <= 1e-12, 'stop_time is the time of the state kept'
    assert sim.step(0.0) == 'non_finite' and abs(sim.x[0] - 0.15) <= 1e-12


@pytest.mark.parametrize('kwargs,needle', [
    ({'x0': [1.0, 0.0, 0.5]}, 'initial state'),
    ({'x0': [1.0, 0.0, math.nan, 0.0]}, 'initial state'),
    ({'dt': 0.0}, 'dt must be > 0'),
    ({'dt': -0.01}, 'dt must be > 0'),
    ({'substeps': 0}, 'substeps'),
    ({'measured': ['x5']}, 'measured'),
    ({'measured': ['x1', 'x1']}, 'measured'),
])
def test_simulator_argument_validation(kwargs, needle):
    args = {'x0': [1.0, 0.0, 0.5, 0.0], 'dt': 0.01, **kwargs}
    with pytest.raises(ValueError, match=needle):
        PlantSimulator(VdpDuffing(), **args)


# --------------------------------------------------------------------------------------------
# Noise, determinism, measured subset, dropout
# --------------------------------------------------------------------------------------------

def run(seed, n=300, sigma_w=0.05, sigma_v=0.02, dropout=0.2, **kw):
    sim = PlantSimulator(VdpDuffing(), [1.0, 0.0, 0.5, 0.0], 0.01, substeps=4,
                         sigma_w=sigma_w, sigma_v=sigma_v, dropout=dropout, seed=seed, **kw)
    ys, xs = [], []
    for k in range(n):
        y = sim.measure()
        ys.append(None if y is None else y.copy())
        xs.append(sim.x.copy())
        # feedback on the measurement so that noise enters the trajectory too
        u = 0.5 * math.sin(0.02 * k) - (0.0 if y is None else 0.3 * y[0])
        assert sim.step(u) is None
    return ys, np.array(xs)


def same_measurements(a, b):
    return all((p is None and q is None) or (p is not None and q is not None
                                             and np.array_equal(p, q)) for p, q in zip(a, b))


def test_same_seed_same_noise_and_trajectory():
    ys1, xs1 = run(seed=7)
    ys2, xs2 = run(seed=7)
    assert same_measurements(ys1, ys2), 'same seed: bit-identical measurements and dropouts'
    assert np.array_equal(xs1, xs2), 'same seed: bit-identical trajectory'
    ys3, xs3 = run(seed=8)
    assert not same_measurements(ys1, ys3)
    assert np.max(np.abs(xs1 - xs3)) > 1e-4, 'different seed: different trajectory'
    assert [y is None for y in ys1] != [y is None for y in ys3], 'different dropouts'
    n1 = NoiseModel(4, 2, 1.0, 1.0, 0.5, seed=3)
    n2 = NoiseModel(4, 2, 1.0, 1.0, 0.5, seed=3)
    for _ in range(50):
        (w1, v1, d1), (w2, v2, d2) = n1.draw(), n2.draw()
        assert np.array_equal(w1, w2) and np.array_equal(v1, v2) and d1 == d2


def test_measured_subset_and_order():
    sim = PlantSimulator(VdpDuffing(), [1.0, 0.1, 0.5, -0.2], 0.01)
    assert sim.measured == ('x1', 'x3')                 # the VdP default
    for _ in range(10):
        assert np.array_equal(sim.measure(), sim.x[[0, 2]])   # σ_v = 0: exact
        sim.step(0.3)
    sim = PlantSimulator(VdpDuffing(), [1.0, 0.1, 0.5, -0.2], 0.01, measured=['x4', 'x2'])
    assert np.array_equal(sim.measure(), [-0.2, 0.1])
    sim = PlantSimulator(Microactuator(), [0.1, 0.2, 0.3], 0.01)
    assert sim.measured == ('x',) and np.array_equal(sim.measure(), [0.1])


def test_dropout_fraction():
    """Check dropout 0.3 over 5000 samples: fraction within ±0.03 (≈ 4.6 binomial σ)."""
    sim = PlantSimulator(VdpDuffing(), [1.0, 0.0, 0.5, 0.0], 0.01, substeps=1, dropout=0.3,
                         seed=5)
    drops = 0
    for _ in range(5000):
        drops += sim.measure() is None
        sim.step(0.0)
    assert abs(drops / 5000 - 0.3) <= 0.03, drops / 5000
    sim = PlantSimulator(VdpDuffing(), [1.0, 0.0, 0.5, 0.0], 0.01, substeps=1, seed=5)
    assert all(sim.measure() is not None and sim.step(0.0) is None for _ in range(500))


def test_measurement_noise_std():
    """Check σ_v = 0.05 on the samples.

    Sample std of y − C x over 2 × 4000 values within 5 % (≈ 6 σ of the estimator), mean
    within 0.005; σ_w = 0 so the true state is noise-free.
    """
    sim = PlantSimulator(VdpDuffing(), [1.0, 0.0, 0.5, 0.0], 0.01, substeps=1, sigma_v=0.05,
                         seed=9)
    res = []
    for _ in range(4000):
        res.append(sim.measure() - sim.x[[0, 2]])
        sim.step(0.0)
    res = np.array(res)
    assert abs(res.std() / 0.05 - 1) <= 0.05, res.std()
    assert abs(res.mean()) <= 0.005, res.mean()
    assert abs(np.corrcoef(res[:, 0], res[:, 1])[0, 1]) < 0.1, 'independent channels'


class ZeroModel:
    """ẋ = 0: the state moves only by the disturbance, x_{k+1} − x_k = (w_k + bias)·dt."""

    name = 'zero'
    state_names = ('a', 'b', 'c')
    default_measured = ('a',)
    n = 3

    def rhs(self, t, x, u):
        return np.zeros(3)


def test_process_disturbance_std_and_bias():
    """Check σ_w = 0.2 with bias [0, 1, −2] on the state increments.

    Increments/dt have std 0.2 within 5 % and mean = bias within 0.02 (≈ 6 σ/√N); each
    component independent.
    """
    bias = np.array([0.0, 1.0, -2.0])
    sim = PlantSimulator(ZeroModel(), [0.0, 0.0, 0.0], 0.1, substeps=3, sigma_w=0.2, seed=4,
                         disturbance_bias=bias)
    xs = [sim.x.copy()]
    for _ in range(4000):
        sim.step(0.0)
        xs.append(sim.x.copy())
    inc = np.diff(np.array(xs), axis=0) / 0.1
    assert np.all(np.abs(inc.mean(axis=0) - bias) <= 0.02), inc.mean(axis=0)
    assert np.all(np.abs(inc.std(axis=0) / 0.2 - 1) <= 0.05), inc.std(axis=0)


def test_changing_levels_keeps_random_sequence():
    """Check that the noise model draws the same normals whatever the level.

    Raising σ_v from 0.1 to 0.3 at sample 100 scales the later noise by exactly 3 and keeps
    the dropout pattern.
    """
    def residuals(change):
        sim = PlantSimulator(VdpDuffing(), [1.0, 0.0, 0.5, 0.0], 0.01, substeps=1,
                             sigma_v=0.1, dropout=0.2, seed=2)
        out = []
        for k in range(300):
            if change and k == 100:
                sim.noise.sigma_v = 0.3
            y = sim.measure()
            out.append(None if y is None else y - sim.x[[0, 2]])
            sim.step(0.0)
        return out

    a, b = residuals(False), residuals(True)
    assert [r is None for r in a] == [r is None for r in b]
    # level applies from the next draw: sample 100 was drawn before the change
    for k, (ra, rb) in enumerate(zip(a, b)):
        if ra is None:
            continue
        factor = 3.0 if k > 100 else 1.0
        assert np.allclose(rb, factor * ra, rtol=1e-9, atol=1e-15), (k, ra, rb)


def test_sample_times_are_exact_integer_nanoseconds():
    sim = PlantSimulator(VdpDuffing(), [1.0, 0.0, 0.5, 0.0], 0.01, substeps=1)
    for _ in range(1000):
        sim.step(0.0)
    assert sim.t_ns == 1000 * 10_000_000 and sim.k == 1000
