"""Every path of each device model against the one definition in `mems_sim.models.equations`.

For both models at seeded random states and parameters (the oscillators in both input
modes), tolerances stated:
* numpy `rhs` = the scalar f(x, bu, c) run as plain Python = compiled: bit-identical; the
  vectorized `rhs` (states as columns) = per state within 1e-14·max(1, |x|³) (numpy's
  array power may be a SIMD pow, a last-bit difference);
* the RK4 period kernel, compiled and plain = `rk4_integrate` on the numpy rhs (+ d):
  bit-identical; = an independent `solve_ivp` (DOP853, rtol 1e-12, atol 1e-14) of the
  equations as written in the docstrings within 5e-10 absolute (RK4, h = 2.5e-3 over 0.5
  time units: error ~h⁴, measured ≤ 7e-11);
* ∂f/∂x = central differences of the numpy rhs within 1e-6·max(1, |J|) (h = 1e-6:
  truncation ~1e-12, rounding ~1e-10); the scalar ∂f/∂x compiled = plain, bit-identical;
  the corrected rows of (6.89) written out here within 1e-15·max(1, |J|);
* B = g(τ): rhs(u = 1) − rhs(u = 0) within 1e-12 (rhs is affine in u).
Compiled comparisons are skipped where numba is not importable.
"""
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mems_sim import jit
from mems_sim.integrate import rk4_integrate
from mems_sim.models import (Microactuator, MicroactuatorParams, VdpDuffing,
                             VdpDuffingParams)

CASES = ['vdp_duffing-voltage', 'vdp_duffing-carrier', 'microactuator']
needs_numba = pytest.mark.skipif(not jit.AVAILABLE, reason='numba not importable here')


def random_model(case, rng):
    """Return a model of `case` with random parameters (swapped parameters would show)."""
    if case == 'microactuator':
        return Microactuator(MicroactuatorParams(zeta=rng.uniform(0.0, 2.0),
                                                 r_e=rng.uniform(0.2, 3.0)))
    p = VdpDuffingParams(gamma1=rng.uniform(0.1, 2.0), gamma2=rng.uniform(0.1, 2.0),
                         Omega=rng.uniform(0.5, 2.0),
                         k=rng.uniform(0.2, 2.0) * rng.choice([-1.0, 1.0]),
                         delta=rng.uniform(0.1, 2.0), nu=rng.uniform(0.5, 2.0))
    return VdpDuffing(p, input_mode=case.split('-')[1])


def random_state(model, rng):
    if model.n == 3:       # away from contact over the RK4 test's horizon
        return np.array([rng.uniform(0.0, 0.6), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 1.0)])
    return rng.uniform(-2.0, 2.0, 4)


def scalar_rhs(model, f, term, t, x, u):
    c = model.coefficients()
    return np.array(f(tuple(x.tolist()), term(float(t), float(u), c), c))


@pytest.mark.parametrize('case', CASES)
def test_numpy_rhs_is_the_scalar_rhs_plain_and_compiled(case):
    rng = np.random.default_rng(21)
    for _ in range(200):
        model = random_model(case, rng)
        e = model.equations
        t, x, u = rng.uniform(0.0, 50.0), random_state(model, rng), rng.uniform(-3.0, 3.0)
        ref = model.rhs(t, x, u)
        assert ref.shape == (model.n,)
        assert np.array_equal(scalar_rhs(model, e.f.py_func, e.input_term.py_func, t, x, u), ref)
        if jit.AVAILABLE:
            assert np.array_equal(scalar_rhs(model, e.f, e.input_term, t, x, u), ref)


@pytest.mark.parametrize('case', CASES)
def test_vectorized_rhs_equals_the_rhs_per_state(case):
    rng = np.random.default_rng(22)
    model = random_model(case, rng)
    X = np.column_stack([random_state(model, rng) for _ in range(500)])
    t, u = 1.3, 0.7
    F = model.rhs(t, X, u)
    assert F.shape == X.shape
    for j in range(X.shape[1]):
        scale = max(1.0, float(np.max(np.abs(X[:, j]))) ** 3)
        assert np.max(np.abs(F[:, j] - model.rhs(t, X[:, j], u))) <= 1e-14 * scale


def generic_period(model, t, x, u, dt, substeps, d):
    def rhs(t_, x_, u_):
        return model.rhs(t_, x_, u_) + d
    return rk4_integrate(rhs, t, x, u, dt, substeps)


@pytest.mark.parametrize('case', CASES)
def test_rk4_kernel_is_the_generic_rk4_on_the_rhs(case):
    rng = np.random.default_rng(23)
    paths = [True, False] if jit.AVAILABLE else [True]        # reference (plain) / compiled
    for i in range(200):
        model = random_model(case, rng)
        t, x, u = rng.uniform(0.0, 50.0), random_state(model, rng), rng.uniform(-3.0, 3.0)
        d = rng.normal(0.0, 0.2, model.n) if i % 2 else None
        dt, substeps = float(rng.choice([0.01, 0.05])), int(rng.integers(1, 12))
        _, ref, reason = generic_period(model, t, x, u, dt, substeps,
                                        np.zeros(model.n) if d is None else d)
        assert reason is None
        for plain in paths:
            with jit.reference_path(plain):
                got = model.rk4_period(t, x, u, dt, substeps, d)
            assert np.array_equal(np.array(got), ref), (case, plain, got, ref)


@pytest.mark.parametrize('case', CASES)
def test_rk4_kernel_matches_an_independent_integration(case):
    rng = np.random.default_rng(24)
    for i in range(20):
        model = random_model(case, rng)
        t0, x, u = rng.uniform(0.0, 10.0), random_state(model, rng), rng.uniform(-1.5, 1.5)
        if model.n == 3:
            u = abs(u)
        d = rng.normal(0.0, 0.1, model.n)
        b = (lambda t: math.cos(model.params.nu * t)) if case.endswith('carrier') else \
            (lambda t: 1.0)
        row = 3 if model.n == 4 else 2
        gain = 1.0 if model.n == 4 else 2.0 / (3.0 * model.params.r_e)

        def f(t, s):            # the equations as the docstrings write them, not the kernels
            if model.n == 4:
                p = model.params
                x1, x2, x3, x4 = s
                dx = [x2, -p.gamma1 * (x1 ** 2 - 1) * x2 - p.Omega ** 2 * x1 + p.k * (x3 - x1),
                      x4, -p.gamma2 * x4 - p.delta * x3 ** 3 + p.k * (x1 - x3)]
            else:
                p = model.params
                xd, v, q = s
                dx = [v, -2 * p.zeta * v - xd + q ** 2 / 3, -q * (1 - xd) / p.r_e]
            dx[row] += gain * b(t) * u
            return np.array(dx) + d

        T = 0.5
        ref = solve_ivp(f, (t0, t0 + T), x, method='DOP853', rtol=1e-12, atol=1e-14).y[:, -1]
        for plain in ([True, False] if jit.AVAILABLE else [True]):
            with jit.reference_path(plain):
                got = np.array(model.rk4_period(t0, x, u, T, 200, d))
            err = float(np.max(np.abs(got - ref)))
            assert err <= 5e-10, (case, x, err)


def fd_jacobian(model, x, h=1e-6):
    return np.column_stack([(model.rhs(0.0, x + h * e, 0.0) - model.rhs(0.0, x - h * e, 0.0))
                            / (2.0 * h) for e in np.eye(model.n)])


def corrected_rows(model, x):
    """∂f/∂x as the corrected (6.89) and (6.9) write it, entry by entry."""
    p = model.params
    if model.n == 4:
        x1, x2, x3, _ = x
        return np.array([
            [0, 1, 0, 0],
            [-2 * p.gamma1 * x1 * x2 - p.Omega ** 2 - p.k, -p.gamma1 * (x1 ** 2 - 1), p.k, 0],
            [0, 0, 0, 1],
            [p.k, 0, -3 * p.delta * x3 ** 2 - p.k, -p.gamma2]])
    xd, _, q = x
    return np.array([[0, 1, 0], [-1, -2 * p.zeta, 2 * q / 3], [q / p.r_e, 0, -(1 - xd) / p.r_e]])


@pytest.mark.parametrize('case', CASES)
def test_jacobian_is_df_dx(case):
    rng = np.random.default_rng(25)
    for _ in range(100):
        model = random_model(case, rng)
        x = random_state(model, rng)
        J = model.jacobian(x)
        scale = max(1.0, float(np.max(np.abs(J))))
        assert J.shape == (model.n, model.n)
        assert np.max(np.abs(J - fd_jacobian(model, x))) <= 1e-6 * scale
        assert np.max(np.abs(J - corrected_rows(model, x))) <= 1e-15 * scale
        dfdx = model.equations.dfdx
        assert np.array_equal(
            np.reshape(dfdx.py_func(tuple(x.tolist()), model.coefficients()), J.shape), J)
        if jit.AVAILABLE:
            assert np.array_equal(
                np.reshape(dfdx(tuple(x.tolist()), model.coefficients()), J.shape), J)


@pytest.mark.parametrize('case', CASES)
def test_input_matrix_is_df_du(case):
    rng = np.random.default_rng(26)
    for _ in range(50):
        model = random_model(case, rng)
        t, x = rng.uniform(0.0, 20.0), random_state(model, rng)
        B = model.input_matrix(t)
        assert B.shape == (model.n, 1)
        assert np.max(np.abs(B[:, 0] - (model.rhs(t, x, 1.0) - model.rhs(t, x, 0.0)))) <= 1e-12


@needs_numba
def test_a_process_start_loads_the_rk4_kernels_from_the_cache():
    """The compiled kernels' cache keys are stable: a new process loads, not compiles."""
    from mems_sim.models import equations
    jit.load_kernels()                    # compiled and cached by now
    assert isinstance(equations.vdp_duffing_rk4, jit.Kernel)
    code = ('import mems_sim.models.equations as e; '
            'print([dict(k.compiled().stats.cache_hits) != {} for k in (e.vdp_duffing_rk4, '
            'e.microactuator_rk4)])')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.strip()
    assert out == '[True, True]', out


@needs_numba
def test_importing_the_kernels_or_the_configuration_loads_no_numba():
    """Importing loads no numba: a kernel's first call or a build does."""
    code = ('import sys, mems_control.config.factories, mems_control.tools.cli.run; '
            'a = "numba" in sys.modules; '
            'import mems_sim.models.equations as e, numpy as np; '
            'x, ok = e.microactuator_rk4(0.0, np.array([0.2, 0.0, 0.5]), 0.5, 1e-3, 1, '
            'np.zeros(3), False, (1.0, 1.0), False); '
            'print(a, "numba" in sys.modules, ok)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.split() == ['False', 'True', 'True'], out.stderr[-2000:]
