"""RK4 over one control period on scalars, per model: the fast path of `integrate_period`.

Each kernel is the generic numpy RK4 (`mems_sim.integrate.rk4_integrate` on the model's
`rhs`, + d) unrolled on floats: the same operations in the same order, so the result is
bit-identical to it, compiled by numba (`mems_sim.jit`) or run as plain Python
(`kernel.py_func`, ~10× slower). `x ** 3.0` is libm's pow, as numpy's power is. A kernel
returns the state and ok = False when a sub-step is not finite (or, with `contact`, reaches
x ≥ 1): the caller then redoes the period on the generic path, which reports the event.
"""
import math

from mems_sim.jit import kernel

_F = 'float64'
_VDP_SIG = (f'Tuple(({_F}, {_F}, {_F}, {_F}, boolean))({_F}, {_F}, {_F}, {_F}, {_F}, {_F}, '
            f'{_F}, int64, boolean, {_F}, {_F}, {_F}, {_F}, {_F}, {_F}, {_F}, {_F}, {_F}, '
            f'boolean, {_F})')
_ACT_SIG = (f'Tuple(({_F}, {_F}, {_F}, boolean))({_F}, {_F}, {_F}, {_F}, int64, boolean, '
            f'{_F}, {_F}, {_F}, {_F}, {_F}, {_F}, boolean)')


@kernel(_VDP_SIG)
def vdp_duffing_rk4(t, x1, x2, x3, x4, u, dt, substeps, has_d, d1, d2, d3, d4,
                    ng1, om2, kc, ng2, dl, carrier, nu):
    """`substeps` RK4 steps of (6.82)–(6.83), corrected (+ d), over dt from (x1..x4).

    ng1 = −γ1, om2 = Ω², kc = k, ng2 = −γ2, dl = δ; b(τ) = cos(ν τ) if `carrier`, else 1.
    Returns (x1, x2, x3, x4, ok).
    """
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    bu1 = bu2 = bu4 = u          # b(τ)·u: 1.0 * u == u in voltage mode
    for i in range(substeps):
        ti = t + i * h
        if carrier:
            bu1 = math.cos(nu * ti) * u
            bu2 = math.cos(nu * (ti + 0.5 * h)) * u
            bu4 = math.cos(nu * (ti + h)) * u
        # k1
        a1 = x2
        a2 = ng1 * (x1 * x1 - 1.0) * x2 - om2 * x1 + kc * (x3 - x1)
        a3 = x4
        a4 = ng2 * x4 - dl * x3 ** 3.0 + kc * (x1 - x3) + bu1
        if has_d:
            a1 += d1; a2 += d2; a3 += d3; a4 += d4      # noqa: E702
        # k2 at x + (h/2) k1
        y1, y2, y3, y4 = x1 + hh * a1, x2 + hh * a2, x3 + hh * a3, x4 + hh * a4
        b1 = y2
        b2 = ng1 * (y1 * y1 - 1.0) * y2 - om2 * y1 + kc * (y3 - y1)
        b3 = y4
        b4 = ng2 * y4 - dl * y3 ** 3.0 + kc * (y1 - y3) + bu2
        if has_d:
            b1 += d1; b2 += d2; b3 += d3; b4 += d4      # noqa: E702
        # k3 at x + (h/2) k2
        y1, y2, y3, y4 = x1 + hh * b1, x2 + hh * b2, x3 + hh * b3, x4 + hh * b4
        c1 = y2
        c2 = ng1 * (y1 * y1 - 1.0) * y2 - om2 * y1 + kc * (y3 - y1)
        c3 = y4
        c4 = ng2 * y4 - dl * y3 ** 3.0 + kc * (y1 - y3) + bu2
        if has_d:
            c1 += d1; c2 += d2; c3 += d3; c4 += d4      # noqa: E702
        # k4 at x + h k3
        y1, y2, y3, y4 = x1 + h * c1, x2 + h * c2, x3 + h * c3, x4 + h * c4
        e1 = y2
        e2 = ng1 * (y1 * y1 - 1.0) * y2 - om2 * y1 + kc * (y3 - y1)
        e3 = y4
        e4 = ng2 * y4 - dl * y3 ** 3.0 + kc * (y1 - y3) + bu4
        if has_d:
            e1 += d1; e2 += d2; e3 += d3; e4 += d4      # noqa: E702
        x1 = x1 + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
        x2 = x2 + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
        x3 = x3 + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + e3)
        x4 = x4 + h6 * (a4 + 2.0 * b4 + 2.0 * c4 + e4)
        s = x1 + x2 + x3 + x4
        if s - s != 0.0:          # inf or nan (or an overflowing sum): generic path
            return x1, x2, x3, x4, False
    return x1, x2, x3, x4, True


@kernel(_ACT_SIG)
def microactuator_rk4(x, v, q, dt, substeps, has_d, d1, d2, d3, m2z, r_e, bu, contact):
    """`substeps` RK4 steps of the corrected (6.7) (+ d) over dt from (x, v, q).

    m2z = −2ζ, bu = 2u/(3 r_e). Returns (x, v, q, ok); ok is False on a non-finite sub-step
    or, with `contact`, at x ≥ 1.
    """
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        a1 = v
        a2 = m2z * v - x + q * q / 3.0
        a3 = -q * (1.0 - x) / r_e + bu
        if has_d:
            a1 += d1; a2 += d2; a3 += d3                # noqa: E702
        y1, y2, y3 = x + hh * a1, v + hh * a2, q + hh * a3
        b1 = y2
        b2 = m2z * y2 - y1 + y3 * y3 / 3.0
        b3 = -y3 * (1.0 - y1) / r_e + bu
        if has_d:
            b1 += d1; b2 += d2; b3 += d3                # noqa: E702
        y1, y2, y3 = x + hh * b1, v + hh * b2, q + hh * b3
        c1 = y2
        c2 = m2z * y2 - y1 + y3 * y3 / 3.0
        c3 = -y3 * (1.0 - y1) / r_e + bu
        if has_d:
            c1 += d1; c2 += d2; c3 += d3                # noqa: E702
        y1, y2, y3 = x + h * c1, v + h * c2, q + h * c3
        e1 = y2
        e2 = m2z * y2 - y1 + y3 * y3 / 3.0
        e3 = -y3 * (1.0 - y1) / r_e + bu
        if has_d:
            e1 += d1; e2 += d2; e3 += d3                # noqa: E702
        x = x + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
        v = v + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
        q = q + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + e3)
        sm = x + v + q
        if sm - sm != 0.0 or (contact and x >= 1.0):
            return x, v, q, False
    return x, v, q, True
