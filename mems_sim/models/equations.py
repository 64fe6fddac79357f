"""The device models' equations, each written once as scalar functions numba compiles.

Per model: f(x, bu, c), the drift with the input term bu added to the driven row, as a
tuple; the input term bu(τ, u, c); ∂f/∂x(x, c) as a row-major tuple; the coefficients c
from the parameters. x is a tuple or an array (a state, or states as the columns of an
(n, N) array). The numpy paths of the model classes call these functions' plain Python
bodies (`.py_func`); `rk4_period` derives each model's compiled RK4 kernel from them.

Van der Pol–Duffing, normalized time τ, (6.81)–(6.85)::

    x1' = x2
    x2' = −γ1 (x1² − 1) x2 − Ω² x1 + k (x3 − x1)            Ω = ω2/ω1
    x3' = x4
    x4' = −γ2 x4 − δ x3³ + k (x1 − x3) + b(τ) u              b = 1, or cos(ν τ), ν = ω_d/ω1

Microactuator, normalized with (6.6), τ = ω0 t, (6.7)–(6.9)::

    x' = v
    v' = −2ζ v − x + q²/3
    q' = −(1/r_e) q (1 − x) + (2/(3 r_e)) u                  plate contact at x → 1

Corrections to the chapter, stated once: (6.81) damps z1 with γ1 and couples z2 with
k(z1 − z2); (6.82)–(6.84) need k(x3 − x1) and δ x3³ (the chapter: k(x2 − x1), δ x3², which
the flatness relation (6.126) contradicts); in (6.89) ∂f2/∂x3 = k, ∂f4/∂x3 = −3δ x3² − k,
∂f4/∂x4 = −γ2. (6.7) drops the minus sign of q(1 − x)/r_e and (6.9) writes q²/2 for q²/3
(pull-in is then at u = 1, x = 1/3). r_e is the chapter's r = ω0 C0 R.

All of it lives in this one file because numba's cache checks the defining file only:
a compiled RK4 kernel is stale unless its parts' source is that file too.
"""
import math
from typing import Callable, NamedTuple

from mems_sim.jit import compose, kernel

_STATE = {3: 'UniTuple(float64, 3)', 4: 'UniTuple(float64, 4)'}


# ---------------------------------------------------------------- Van der Pol–Duffing
def vdp_duffing_coefficients(p, input_mode):
    """Return c = (−γ1, Ω², k, −γ2, δ, carrier, ν) from `VdpDuffingParams`, input mode."""
    return (-p.gamma1, p.Omega ** 2, p.k, -p.gamma2, p.delta, input_mode != 'voltage', p.nu)


_VDP_C = 'Tuple((float64, float64, float64, float64, float64, boolean, float64))'


@kernel()
def vdp_duffing_f(x, bu, c):
    """ẋ = f(x) + bu of (6.82), corrected; bu = b(τ) u drives x4."""
    x1, x2, x3, x4 = x
    ng1, om2, kc, ng2, dl, _, _ = c
    return (x2,
            ng1 * (x1 * x1 - 1.0) * x2 - om2 * x1 + kc * (x3 - x1),
            x4,
            ng2 * x4 - dl * x3 ** 3.0 + kc * (x1 - x3) + bu)


@kernel()
def vdp_duffing_input(t, u, c):
    """b(τ) u, g(x) u of (6.84): u ('voltage') or cos(ν τ) u ('carrier', (6.81))."""
    return math.cos(c[6] * t) * u if c[5] else u


@kernel()
def vdp_duffing_dfdx(x, c):
    """∇ₓf (6.89), corrected, rows flattened."""
    x1, x2, x3, _ = x
    ng1, om2, kc, ng2, dl, _, _ = c
    return (0.0, 1.0, 0.0, 0.0,
            2.0 * ng1 * x1 * x2 - om2 - kc, ng1 * (x1 * x1 - 1.0), kc, 0.0,
            0.0, 0.0, 0.0, 1.0,
            kc, 0.0, -3.0 * dl * x3 * x3 - kc, ng2)


@kernel()
def no_contact(x):
    """Return False: the oscillators have no stop event."""
    return False


# ---------------------------------------------------------------- microactuator
def microactuator_coefficients(p):
    """Return c = (−2ζ, r_e) from `MicroactuatorParams`."""
    return (-2.0 * p.zeta, p.r_e)


_ACT_C = 'UniTuple(float64, 2)'


@kernel()
def microactuator_f(x, bu, c):
    """ẋ = f(x) + bu of (6.7)–(6.9), corrected; bu = 2u/(3 r_e) drives q."""
    xd, v, q = x
    m2z, r_e = c
    return v, m2z * v - xd + q * q / 3.0, -q * (1.0 - xd) / r_e + bu


@kernel()
def microactuator_input(t, u, c):
    """g(x) u of (6.9): 2u/(3 r_e)."""
    return 2.0 * u / (3.0 * c[1])


@kernel()
def microactuator_dfdx(x, c):
    """∂f/∂x of (6.9), corrected, rows flattened."""
    xd, _, q = x
    m2z, r_e = c
    return (0.0, 1.0, 0.0,
            -1.0, m2z, 2.0 * q / 3.0,
            q / r_e, 0.0, -(1.0 - xd) / r_e)


@kernel()
def microactuator_contact(x):
    """Plate contact: the normalized deflection x reached 1 (G = 0)."""
    return x[0] >= 1.0


# ---------------------------------------------------------------- RK4 over one period
@kernel()
def _load3(a):
    return float(a[0]), float(a[1]), float(a[2])


@kernel()
def _load4(a):
    return float(a[0]), float(a[1]), float(a[2]), float(a[3])


@kernel()
def _axpy3(x, a, k):
    return x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2]


@kernel()
def _axpy4(x, a, k):
    return x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2], x[3] + a * k[3]


@kernel()
def _add3(k, d):
    return k[0] + d[0], k[1] + d[1], k[2] + d[2]


@kernel()
def _add4(k, d):
    return k[0] + d[0], k[1] + d[1], k[2] + d[2], k[3] + d[3]


@kernel()
def _combine3(x, h6, a, b, c, e):
    return (x[0] + h6 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + e[0]),
            x[1] + h6 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + e[1]),
            x[2] + h6 * (a[2] + 2.0 * b[2] + 2.0 * c[2] + e[2]))


@kernel()
def _combine4(x, h6, a, b, c, e):
    return (x[0] + h6 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + e[0]),
            x[1] + h6 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + e[1]),
            x[2] + h6 * (a[2] + 2.0 * b[2] + 2.0 * c[2] + e[2]),
            x[3] + h6 * (a[3] + 2.0 * b[3] + 2.0 * c[3] + e[3]))


@kernel()
def _finite(x):
    for v in x:
        if v - v != 0.0:        # inf or nan
            return False
    return True


_TUPLE_OPS = {3: {'load': _load3, 'axpy': _axpy3, 'add': _add3, 'combine': _combine3},
              4: {'load': _load4, 'axpy': _axpy4, 'add': _add4, 'combine': _combine4}}


def _rk4_period(t, x, u, dt, substeps, d, has_d, c, contact):
    """`substeps` classical RK4 steps of ẋ = rhs(x, input_term(τ, u, c), c) (+ d) over dt.

    u is held; `rhs`, `input_term`, `stop` and the tuple operations are bound by
    `rk4_period`; x and d (arrays) are read as float tuples. The operations and their order
    are those of `mems_sim.integrate.rk4_integrate` on the model's numpy `rhs` (+ d), so the
    result is bit-identical to it. Returns (x, ok); ok is False at the first sub-step that
    is not finite or, with `contact`, where `stop(x)` holds: the caller then redoes the
    period on the generic path, which reports the event.
    """
    x = load(x)                                       # noqa: F821
    d = load(d)                                       # noqa: F821
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    for i in range(substeps):
        ti = t + i * h
        b1 = input_term(ti, u, c)                     # noqa: F821 (bound by rk4_period)
        b2 = input_term(ti + hh, u, c)                # noqa: F821
        b4 = input_term(ti + h, u, c)                 # noqa: F821
        k1 = rhs(x, b1, c)                            # noqa: F821
        if has_d:
            k1 = add(k1, d)                           # noqa: F821
        k2 = rhs(axpy(x, hh, k1), b2, c)              # noqa: F821
        if has_d:
            k2 = add(k2, d)                           # noqa: F821
        k3 = rhs(axpy(x, hh, k2), b2, c)              # noqa: F821
        if has_d:
            k3 = add(k3, d)                           # noqa: F821
        k4 = rhs(axpy(x, h, k3), b4, c)               # noqa: F821
        if has_d:
            k4 = add(k4, d)                           # noqa: F821
        x = combine(x, h6, k1, k2, k3, k4)            # noqa: F821
        if not _finite(x) or (contact and stop(x)):   # noqa: F821
            return x, False
    return x, True


def rk4_period(name, n, rhs, input_term, coefficient_type, stop=no_contact):
    """Build the RK4-period kernel `name` of an n-state model from its rhs and input term.

    Called as kernel(t, x, u, dt, substeps, d, has_d, c, contact) with x and d float arrays
    of n (arrays: the cheapest arguments to pass) and c the model's coefficients
    (`coefficient_type`, a numba type string); returns (x as a tuple, ok).
    """
    s, a = _STATE[n], 'float64[:]'
    signature = (f'Tuple(({s}, boolean))(float64, {a}, float64, float64, int64, {a}, boolean, '
                 f'{coefficient_type}, boolean)')
    return compose(_rk4_period, name, signature, rhs=rhs, input_term=input_term, stop=stop,
                   _finite=_finite, **_TUPLE_OPS[n])


vdp_duffing_rk4 = rk4_period('vdp_duffing_rk4', 4, vdp_duffing_f, vdp_duffing_input, _VDP_C)
microactuator_rk4 = rk4_period('microactuator_rk4', 3, microactuator_f, microactuator_input,
                               _ACT_C, stop=microactuator_contact)


class ModelEquations(NamedTuple):
    """One model's scalar functions; the input term bu is added to row `input_row` of f."""

    f: Callable
    input_term: Callable
    dfdx: Callable
    rk4: Callable
    input_row: int


VDP_DUFFING = ModelEquations(vdp_duffing_f, vdp_duffing_input, vdp_duffing_dfdx,
                             vdp_duffing_rk4, input_row=3)
MICROACTUATOR = ModelEquations(microactuator_f, microactuator_input, microactuator_dfdx,
                               microactuator_rk4, input_row=2)
