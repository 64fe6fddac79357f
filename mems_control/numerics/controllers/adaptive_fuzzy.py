"""Flatness-based adaptive neurofuzzy output-feedback control of the microactuator (6.32)–(6.67).

Design: who computes what
-------------------------
The controller works entirely in the flat (Brunovsky) coordinates z = (y, ẏ, ÿ), y = x,
of y‴ = f(z) + g(z) u (6.25), with f and g unknown: it never reads the plant's ζ or r_e.
It consumes a *flat estimate*: ẑ = (ẑ1, ẑ2, ẑ3) and the measurable observation error
ẽ1 = y − ẑ1 (the innovation), both produced by `FlatnessObserver` (6.43)–(6.44), the single
place where the observer equations live. The observer owns its own reference filter and the
same gain K, so controller and observer agree on z_d, y_d‴ and ê = ẑ − z_d without exchanging
anything but the estimate. Three ways in, all ending in `compute_flat(t, z_hat, e1_tilde)`:

* `compute(t, est)` with the 5-vector `est` = [x̂, v̂, q̂, ÿ̂, ẽ1] of
  `flatness_observer.ESTIMATE_NAMES` (the `state_estimate` message of the estimator node:
  x v q plus y_ddot and e1_tilde). This keeps the controller node thin: it subscribes to the
  estimate only and never needs the raw measurement.
* `compute(t, x_hat)` with the 3-vector [x̂, v̂, q̂] after `attach(observer)` (in-process
  loops such as `closed_loop.run_loop`): ẑ and ẽ1 are read from the attached observer, which
  has just produced x_hat for the same tick.
* `compute(t, x_hat)` with a 3-vector and no observer: only if a nominal `zeta_hat` is given,
  ẑ3 = −2ζ̂v̂ − x̂ + q̂²/3 (6.21) and ẽ1 = 0 (u_a and adaptation inactive). A degraded mode for
  foreign estimators; ζ̂ is never used in the control law itself.

Control law (per tick t, sample period Δt)
------------------------------------------
    ê  = ẑ − z_d,   φ = φ(ẑ) (27 normalized Gaussian rules, `fuzzy.TSFuzzyBasis`)
    f̂  = θ_fᵀφ,     ĝ = max(θ_gᵀφ, g_min)                                          (6.48)
    u_a = −(1/r) |p_1n| ẽ1,  p_1n = (P2)_{1n}                                      (6.62)
    u_b = −[(P2B)ᵀ(P2B)]⁻¹ (P2B)ᵀ C K_oᵀ P1 ê      (off by default)                (6.63)
    u  = (1/ĝ)[y_d‴ − f̂ − Kᵀê + u_c],  u_c = u_a + u_b                            (6.39)
    θ̇_f = +γ1 |p_1n| ẽ1 φ,   θ̇_g = +γ2 |p_1n| ẽ1 φ u                      (6.66)–(6.67)

Additions (off in the chapter's form, on in the default, see "Robust form" below):

    u  ← u + u_s(y_d),   u_s(y) = (3/2)·sqrt(3y)·(1 − y)       (static_feedforward)
    θ̇_f ← (γ1 |p_1n| ẽ1 + γ_t e_y) φ_n − σ_f θ_f,   e_y = ẑ1 + ẽ1 − y_d   (gamma_t, sigma_f)
    φ_n = φ / ‖φ‖²  in both laws                                (normalized_laws)

with P1 from the Lyapunov equation (6.58) (A − BKᵀ)ᵀP1 + P1(A − BKᵀ) + Q1 = 0 and P2 from
the Riccati equation (6.59) (A − K_oCᵀ)ᵀP2 + P2(A − K_oCᵀ) − P2 B (2/r − 1/ρ²) Bᵀ P2 + Q2 = 0.
Both are solved from the current parameters (K, K_o, Q1, Q2, r, ρ) and re-solved whenever any
of them changes; since A, B, C are the constant Brunovsky matrices the solution does not depend
on the state, so "solving at every tick" (section 6.2.7) gives identical matrices and is done
only on a parameter change (`solve_each_tick=True` forces a solve per tick). P2 comes from
`mems_control.numerics.riccati.care.solve_hinf_care(A_o, B, Q2, r, ρ, L=B)` when that module
exists, else from scipy's CARE; either way the residual is checked (`_solve_p2`, the only call
site).

The weights are integrated with explicit Euler over the elapsed time Δt (the derivative of
tick k is applied at tick k+1), with the ball projection of (6.66)–(6.67) on θ_f and θ_g and
an element-wise floor θ_g ≥ g_min (then ĝ = θ_gᵀφ ≥ g_min since φ ≥ 0, Σφ = 1).

Robust form (the default: one configuration for ζ, r_e ∈ [0.1, 3])
-------------------------------------------------------------------
g = (4/(9 r_e)) q spans ~55× over the range and the g-law, driven by the small ẽ1, cannot find
it before the loop chatters. What does not depend on ζ, r_e is the static characteristic u_s;
so u_s(y_d) carries the level, ĝ is fixed (γ_g = 0) inside the window of gains for which the
loop linearized over the whole grid is stable (`loop.actuator_loop.linearized_closed_loop`),
and the γ_t term is integral action on e_y (the ẽ1 term reaches a constant model error only
through the observer's DC gain 1/l3). It is dropped while u is clipped at 0 and would push it
further down (conditional integration; at u_max all adaptation is frozen). The leak σ_f pulls
f̂ back to 0, its value at every equilibrium (u_s is exact there): without it the integral of
e_y over a transient must be paid back, and the lag of a start from rest (q = 0, g = 0) came
back as overshoot. docs/models.md 2.5.

Deviations from the chapter, and why
------------------------------------
1. Sign of Kᵀe: (6.34) has +Kᵀe, (6.35)/(6.39)-(6.40) −Kᵀê; the minus is right: it gives the
   Hurwitz tracking error dynamics e‴ + k3 ë + k2 ė + k1 e = 0 of (6.31).
2. Sign of the adaptation laws. With ẽ' = (A − K_oCᵀ)ẽ + B(u_c + w) and
   w = (f − f̂) + (g − ĝ)u (6.45), V̇ contains ẽᵀP2B w = −ẽᵀP2B(θ̃_fᵀφ + θ̃_gᵀφ u); it is
   cancelled by θ̇_f = +γ1 ẽᵀP2B φ, θ̇_g = +γ2 ẽᵀP2B φ u. The chapter's minus in (6.66)–(6.67)
   comes from its opposite sign convention for w in (6.51); (6.67) also writes u_c where the
   derivation (6.68) uses u: u is used.
3. Measurable form and the sign of p_1n: ẽᵀP2B is not measurable; as for u_a, only its
   first term p_1n ẽ1 is kept (the chapter's own step for (6.62)). The sign of p_1n is not
   fixed by (6.59): for the default gains (K, K_o poles at −4, −10, Q2 = I, r = 0.1, ρ = 1)
   p_1n = −1.91 (−0.84 for poles at −2, −5). The DC gain from w to ẽ1 is 1/l3 > 0 for every
   Hurwitz K_o (ẽ1(s) = w(s)/(s³ + l1 s² + l2 s + l3)), so u_c must have the sign of −ẽ1 to
   counter w, and the laws the sign of +ẽ1 to be a gradient on w. The chapter's
   u_a = −(1/r) p_1n ẽ1 is then +19 ẽ1, positive feedback on the observation error; its
   −γ p_1n ẽ1 φ laws happen to point the right way only because p_1n < 0. |p_1n| is used in
   u_a and in both laws, which fixes both signs whatever the sign of p_1n.
   `literal_signs=True` reproduces the chapter literally (signed p_1n, the minus of
   (6.66)–(6.67)); with the default gains it still runs (the flipped u_a acts on a small ẽ1)
   but it is not the law the Lyapunov argument supports.
4. u_b (6.63) is off by default (`use_ub`). u_b = −(P2B)_1 (K_oᵀP1 ê)/‖P2B‖²; with
   (P2B)_1 = p_1n < 0 this is +[567, 577, 36]·ê for the default gains ([143, 214, 28] for
   poles at −2, −5): positive feedback on the estimated tracking error, dominating −Kᵀê.
   Below the reference it pushes the command to 0 (with u ≥ 0 the plate then stays near
   rest: steady errors 0.2/0.5/0.7 on the staircase); with the sign-free command of the
   prototype it drove q negative, after which the true input gain (4/(9r_e))q changes sign
   and the plate went to contact. Here u ≥ 0 keeps q ≥ 0
   (q' = −q(1−x)/r_e + 2u/(3r_e)), so that sign change cannot occur.
5. Projection: on the ball boundary only the outward radial component is removed (the
   chapter's P{·}), rather than freezing θ̇ entirely as the text of (6.66)–(6.67) says.
6. Safety (not in the chapter): u is clipped to [0, u_max] and then slew-rate limited,
   |u_k − u_{k−1}| ≤ `slew_rate`·Δt (`command_guard.SlewRateLimit`, 0 = off, the default;
   the contact-guard cut bypasses it: a cut must be immediate); the command is cut to 0 and the
   adaptation frozen when the estimated or measured deflection reaches `contact_guard`
   (plate contact at x = 1); a non-finite estimate gives u = 0 (counted as a rejected
   input); ĝ ≥ g_min. Adaptation is also frozen while u is saturated at u_max (anti-windup of
   the f-law: the missing control effort is not an approximation error).
7. The Table 6.1 fuzzy partition is not in the text: centers/spreads are parameters.
8. last_setpoint's charge q_d is the equilibrium charge sqrt(3 y_d) of the filtered
   reference (exact once it has settled), or (6.19) with `zeta_hat` when one is given: the
   controller has no ζ. It is a reported quantity only.
"""
import math

import numpy as np
import scipy.linalg

from mems_control.numerics.controllers.command_guard import SlewRateLimit
from mems_control.numerics.controllers.fuzzy import TSFuzzyBasis, clip_to_ball, projected_step
from mems_control.numerics.estimators.flatness_observer import (
    A_CHAIN, B_CHAIN, C_CHAIN, ESTIMATE_NAMES, FlatnessObserver, flat_from_state)
from mems_control.numerics.reference_filter import ReferenceFilter
from mems_control.numerics.weights import weight_matrix

RESIDUAL_TOL = 1e-9
_GAINS = ('gamma_f', 'gamma_g', 'gamma_t', 'sigma_f')       # >= 0; the others in _POSITIVE > 0
_POSITIVE = ('r', 'rho', *_GAINS, 'm_theta_f', 'm_theta_g', 'g_min', 'u_max', 'max_adapt_dt')


def chain_weights(Q1, Q2):
    """Return the weights Q1 of (6.58) and Q2 of (6.59) as matrices of the chain's order."""
    n = B_CHAIN.size
    return weight_matrix('Q1', Q1, n), weight_matrix('Q2', Q2, n)


def static_voltage(y):
    """Return u_s(y) = (3/2)·sqrt(3y)·(1 − y), the voltage that holds the plate at rest at y.

    (6.7) at rest (v = 0, q' = 0, so q² = 3y and u = (3/2) q (1 − y)): the normalized static
    characteristic (6.6), the same for every ζ and r_e. y is taken in [0, 1].
    """
    y = min(max(float(y), 0.0), 1.0)
    return 1.5 * math.sqrt(3.0 * y) * (1.0 - y)


def care_residual(A, B, Q, P, r, rho):
    """‖AᵀP + PA + Q − P((2/r) − 1/ρ²)BBᵀP‖_max of (6.59) (B a vector)."""
    Bm = np.reshape(B, (-1, 1))
    c = 2.0 / r - 1.0 / rho ** 2
    R = A.T @ P + P @ A + Q - c * (P @ Bm) @ (Bm.T @ P)
    return float(np.max(np.abs(R)))


def solve_p1(K, Q1):
    """P1 of (6.58): (A − BKᵀ)ᵀP1 + P1(A − BKᵀ) + Q1 = 0; returns (P1, residual)."""
    Ac = A_CHAIN - np.outer(B_CHAIN, K)
    P1 = scipy.linalg.solve_continuous_lyapunov(Ac.T, -Q1)
    P1 = 0.5 * (P1 + P1.T)
    res = float(np.max(np.abs(Ac.T @ P1 + P1 @ Ac + Q1)))
    return P1, res


def _solve_p2(K_o, Q2, r, rho):
    """P2 of (6.59) with A_o = A − K_oCᵀ, B = L = the chain input vector.

    The one call site of the Riccati solver: `mems_control.numerics.riccati.care.solve_hinf_care`
    when the module is available (its AᵀP + PA + Q − P((2/r)BBᵀ − (1/ρ²)LLᵀ)P = 0 with L = B is
    exactly (6.59)), otherwise scipy's CARE with R = 1/(2/r − 1/ρ²) (needs 2/r > 1/ρ²). The
    residual is verified either way. Returns (P2, residual, solver name); raises ValueError if no
    symmetric positive-definite solution satisfies (6.59).
    """
    Ao = A_CHAIN - np.outer(K_o, C_CHAIN)
    Bm = B_CHAIN.reshape(-1, 1)
    P, solver, msg = None, None, ''
    try:
        from mems_control.numerics.riccati.care import solve_hinf_care  # noqa: WPS433 (optional)
    except ImportError:
        solve_hinf_care = None
    if solve_hinf_care is not None:
        try:
            res = solve_hinf_care(Ao, Bm, Q2, r, rho, L=Bm)
            if getattr(res, 'ok', False):
                P, solver = np.asarray(res.P, dtype=float), 'riccati.solve_hinf_care'
            else:
                msg = str(getattr(res, 'message', 'not ok'))
        except Exception as exc:                                 # pragma: no cover
            msg = f'{type(exc).__name__}: {exc}'
    if P is None:
        c = 2.0 / r - 1.0 / rho ** 2
        if not c > 0.0:
            raise ValueError(f'(6.59) needs 2/r > 1/rho^2 for the scipy fallback, got '
                             f'r={r}, rho={rho} {msg}')
        P = scipy.linalg.solve_continuous_are(Ao, Bm, Q2, np.array([[1.0 / c]]))
        solver = 'scipy.solve_continuous_are'
    P = 0.5 * (P + P.T)
    resid = care_residual(Ao, B_CHAIN, Q2, P, r, rho)
    scale = max(1.0, float(np.max(np.abs(P))) ** 2)
    if not (np.all(np.isfinite(P)) and resid <= RESIDUAL_TOL * scale
            and np.min(np.linalg.eigvalsh(P)) > 0.0):
        raise ValueError(f'(6.59) has no verified positive-definite solution for r={r}, '
                         f'rho={rho} (residual {resid:.3g}) {msg}')
    return P, resid, solver


class AdaptiveFuzzyController:
    """Adaptive neurofuzzy output-feedback controller (the law is in the module docstring).

    Protocol `compute(t, x_hat) -> u`, attribute `last_setpoint` ([x_d, v_d, q_d]). `reference`
    is the controller's own ReferenceFilter; `K`, `K_o` must equal the observer's (checked by
    `attach`). Node defaults: `mems_control.config.actuator_methods`.
    """

    def __init__(self, reference, K, K_o, r=0.1, rho=1.0, Q1=1.0, Q2=1.0,
                 centers=((0.0, 0.4, 0.8), (-0.5, 0.0, 0.5), (-0.5, 0.0, 0.5)),
                 spreads=(0.3, 0.4, 0.4), gamma_f=2000.0, gamma_g=200.0, theta_f0=0.0,
                 theta_g0=0.35, m_theta_f=50.0, m_theta_g=50.0, g_min=0.02, u_max=3.0,
                 contact_guard=0.95, use_ub=False, literal_signs=False,
                 freeze_on_saturation=True, zeta_hat=None, max_adapt_dt=0.1,
                 solve_each_tick=False, slew_rate=0.0, gamma_t=0.0, normalized_laws=False,
                 static_feedforward=False, sigma_f=0.0):
        if not isinstance(reference, ReferenceFilter):
            raise TypeError('reference must be a ReferenceFilter (its own instance)')
        self.reference = reference
        self.basis = TSFuzzyBasis(centers, spreads)
        if self.basis.n_inputs != 3:
            raise ValueError('the fuzzy basis must have 3 inputs (y, ẏ, ÿ)')
        self.observer = None
        self.slew = SlewRateLimit()
        self.set_params(K=K, K_o=K_o, r=r, rho=rho, Q1=Q1, Q2=Q2, gamma_f=gamma_f,
                        gamma_g=gamma_g, m_theta_f=m_theta_f, m_theta_g=m_theta_g,
                        g_min=g_min, u_max=u_max, contact_guard=contact_guard, use_ub=use_ub,
                        literal_signs=literal_signs,
                        freeze_on_saturation=freeze_on_saturation, zeta_hat=zeta_hat,
                        max_adapt_dt=max_adapt_dt, solve_each_tick=solve_each_tick,
                        slew_rate=slew_rate, gamma_t=gamma_t, normalized_laws=normalized_laws,
                        static_feedforward=static_feedforward, sigma_f=sigma_f)
        L = self.basis.n_rules
        self.theta_f0 = np.broadcast_to(np.asarray(theta_f0, dtype=float), (L,)).copy()
        self.theta_g0 = np.broadcast_to(np.asarray(theta_g0, dtype=float), (L,)).copy()
        if not (np.all(np.isfinite(self.theta_f0)) and np.all(np.isfinite(self.theta_g0))):
            raise ValueError('initial weights must be finite')
        self.reset()

    # -- parameters --------------------------------------------------------------------------
    def set_params(self, **kw):
        """Validate and set tunable parameters (all or nothing); re-solves P1, P2 if needed."""
        cur = dict(getattr(self, '_params', {}))
        unknown = sorted(set(kw) - set(cur)) if cur else []
        if unknown:
            raise ValueError(f'unknown controller parameter(s) {unknown}; known: {sorted(cur)}')
        cur.update(kw)
        K = np.asarray(cur['K'], dtype=float).ravel()
        K_o = np.asarray(cur['K_o'], dtype=float).ravel()
        if K.size != 3 or K_o.size != 3 or not (np.all(np.isfinite(K))
                                                and np.all(np.isfinite(K_o))):
            raise ValueError('K and K_o must be 3 finite values each')
        if np.any(np.linalg.eigvals(A_CHAIN - np.outer(B_CHAIN, K)).real >= 0.0):
            raise ValueError('K does not make A − BKᵀ Hurwitz')
        if np.any(np.linalg.eigvals(A_CHAIN - np.outer(K_o, C_CHAIN)).real >= 0.0):
            raise ValueError('K_o does not make A − K_oCᵀ Hurwitz')
        for name in _POSITIVE:
            v = float(cur[name])
            gamma = name in _GAINS
            if not (math.isfinite(v) and (v >= 0.0 if gamma else v > 0.0)):
                raise ValueError(f'{name} must be finite and {">=" if gamma else ">"} 0, '
                                 f'got {v}')
            cur[name] = v
        if not 0.0 < float(cur['contact_guard']) < 1.0:
            raise ValueError(f'contact_guard must be in (0, 1), got {cur["contact_guard"]}')
        if cur['m_theta_g'] <= cur['g_min'] * math.sqrt(self.basis.n_rules):
            raise ValueError('m_theta_g must exceed g_min·sqrt(rules) (floor and ball '
                             'must intersect)')
        if cur.get('zeta_hat') is not None:
            z = float(cur['zeta_hat'])
            if not (math.isfinite(z) and z >= 0.0):
                raise ValueError(f'zeta_hat must be finite and >= 0, got {z}')
        Q1, Q2 = chain_weights(cur['Q1'], cur['Q2'])
        slew_rate = SlewRateLimit.check_rate(cur['slew_rate'])
        key = (tuple(K), tuple(K_o), Q1.tobytes(), Q2.tobytes(), cur['r'], cur['rho'])
        if key != getattr(self, '_riccati_key', None):
            P1, res1 = solve_p1(K, Q1)
            P2, res2, solver = _solve_p2(K_o, Q2, cur['r'], cur['rho'])
            self.P1, self.P2 = P1, P2
            self.residuals = {'P1': res1, 'P2': res2}
            self.solver = solver
            self._riccati_key = key
        self._params = cur
        self.K, self.K_o = K, K_o
        self.Q1, self.Q2 = Q1, Q2
        for name in _POSITIVE:
            setattr(self, name, cur[name])
        self.normalized_laws = bool(cur['normalized_laws'])
        self.static_feedforward = bool(cur['static_feedforward'])
        self.contact_guard = float(cur['contact_guard'])
        self.slew.rate = slew_rate
        self.use_ub = bool(cur['use_ub'])
        self.literal_signs = bool(cur['literal_signs'])
        self.freeze_on_saturation = bool(cur['freeze_on_saturation'])
        self.solve_each_tick = bool(cur['solve_each_tick'])
        self.zeta_hat = None if cur.get('zeta_hat') is None else float(cur['zeta_hat'])
        P2B = self.P2 @ B_CHAIN
        self.p1n = float(self.P2[0, -1])
        self._ub_gain = -(P2B[0] / float(P2B @ P2B)) * (self.K_o @ self.P1)   # row on ê

    def reset(self):
        """Reset the weights and counters; the own reference filter restarts too."""
        self.reference.restart()
        self.theta_f = self.theta_f0.copy()
        self.theta_g = np.maximum(self.theta_g0, self.g_min)
        self._theta_dot = None
        self._t_last = None
        self.last_setpoint = np.full(3, np.nan)
        self.last_flat_setpoint = np.full(4, np.nan)
        self.last_u = 0.0
        self.slew.reset()
        self.counts = {'ticks': 0, 'rejected_inputs': 0, 'guard_cuts': 0, 'saturated': 0,
                       'projections_f': 0, 'projections_g': 0, 'g_floor': 0}
        self._diag = {}

    @property
    def command_range(self):
        """Return the command's limits (0, u_max)."""
        return (0.0, self.u_max)

    def _check_observer(self, observer):
        if not (np.allclose(observer.K, self.K) and np.allclose(observer.K_o, self.K_o)):
            raise ValueError('observer gains K, K_o differ from the controller\'s')

    def attach(self, observer):
        """Read ẑ and ẽ1 from an in-process FlatnessObserver (3-vector `compute`)."""
        if not isinstance(observer, FlatnessObserver):
            raise TypeError('observer must be a FlatnessObserver')
        self._check_observer(observer)
        self.observer = observer
        return self

    # -- helpers -----------------------------------------------------------------------------
    def _weights(self):
        """Return (weight of ẽ1 in u_a, weight of ẽ1 in the laws).

        Corrected: |p_1n| and |p_1n|; with the literal chapter signs: p_1n and −p_1n (deviation 3).
        """
        if self.literal_signs:
            return self.p1n, -self.p1n
        return abs(self.p1n), abs(self.p1n)

    def _apply_adaptation(self, t):
        if self._theta_dot is None or self._t_last is None:
            return
        dt = min(max(t - self._t_last, 0.0), self.max_adapt_dt)
        if dt <= 0.0:
            return
        df, dg = self._theta_dot
        self.theta_f, pf = projected_step(self.theta_f, df, dt, self.m_theta_f)
        th_g, pg = projected_step(self.theta_g, dg, dt, self.m_theta_g)
        floor = th_g < self.g_min
        if np.any(floor):
            self.counts['g_floor'] += 1
            for _ in range(3):       # alternate floor and ball (both convex, they intersect)
                th_g = np.maximum(th_g, self.g_min)
                th_g, c = clip_to_ball(th_g, self.m_theta_g)
                if not c:
                    break
            th_g = np.maximum(th_g, self.g_min)
        self.theta_g = th_g
        self.counts['projections_f'] += int(pf)
        self.counts['projections_g'] += int(pg)

    def _law_rates(self, phi, we1, e_y, u, sat_low):
        """Return (θ̇_f, θ̇_g) of (6.66)–(6.67), plus the tracking term and the leak of the f-law.

        θ̇_f = (γ_f w ẽ1 + γ_t e_y) φ_n − σ_f θ_f,  θ̇_g = γ_g w ẽ1 u φ_n, with φ_n = φ, or
        φ/‖φ‖² when `normalized_laws` (then ḟ̂ = θ̇_fᵀφ = γ_f w ẽ1 + γ_t e_y − σ_f f̂ whatever the
        rules' overlap). The tracking term is integral action on e_y = y − y_d; it is dropped
        while u is clipped at 0 and it would push u further down (conditional integration:
        anti-windup). σ_f is the σ-modification: a leak towards f̂ = 0, the value at rest of the
        robust form (u_s holds every equilibrium), which lets the lag of a transient go
        without an equal overshoot to pay it back.
        """
        phi_n = phi / float(phi @ phi) if self.normalized_laws else phi
        s_t = self.gamma_t * e_y
        if sat_low and s_t > 0.0:
            s_t = 0.0
        return ((self.gamma_f * we1 + s_t) * phi_n - self.sigma_f * self.theta_f,
                self.gamma_g * we1 * u * phi_n)

    def _setpoint_state(self, z_d):
        if self.zeta_hat is not None:
            s = z_d[2] + 2.0 * self.zeta_hat * z_d[1] + z_d[0]
        else:
            s = z_d[0]
        return np.array([z_d[0], z_d[1], math.sqrt(3.0 * s) if s > 0.0 else 0.0])

    # -- protocol ----------------------------------------------------------------------------
    def compute(self, t, x_hat):
        """Return the command u for the estimate `x_hat`: never NaN, always in [0, u_max].

        `x_hat` is the 5-vector of ESTIMATE_NAMES, or [x, v, q] with an attached observer (or a
        nominal zeta_hat).
        """
        est = np.asarray(x_hat, dtype=float).ravel()
        if est.size == len(ESTIMATE_NAMES):
            z = est[[0, 1, 3]]
            e1 = est[4]
            x_guard = est[0]
        elif est.size == 3:
            x_guard = est[0]
            if self.observer is not None:
                if not (np.array_equal(self.observer.K, self.K)
                        and np.array_equal(self.observer.K_o, self.K_o)):
                    self._check_observer(self.observer)       # raises on a real mismatch
                z = self.observer.z_hat.copy()
                e1 = self.observer.innovation
                if not np.all(np.isfinite(est)):
                    z = est                            # reject below
            elif self.zeta_hat is not None:
                q = est[2] if est[2] > 0.0 else 0.0
                z = flat_from_state([est[0], est[1], q], self.zeta_hat)
                e1 = 0.0
            else:
                raise ValueError('a 3-vector estimate needs an attached FlatnessObserver or a '
                                 'nominal zeta_hat; or pass the 5-vector ' + str(ESTIMATE_NAMES))
        else:
            raise ValueError(f'estimate must have 3 or {len(ESTIMATE_NAMES)} entries, got '
                             f'{est.size}')
        return self.compute_flat(t, z, e1, x_guard=x_guard)

    def compute_flat(self, t, z_hat, e1_tilde, x_guard=None):
        """Apply the control law to the flat estimate ẑ = (ŷ, ẏ̂, ÿ̂) and the innovation ẽ1."""
        t = float(t)
        self.counts['ticks'] += 1
        if self.solve_each_tick:
            self._riccati_key = None
            self.set_params()
        z = np.asarray(z_hat, dtype=float).ravel()
        try:
            e1 = float(e1_tilde)
        except (TypeError, ValueError):
            e1 = math.nan
        z_d, y_d3 = self.reference.advance_to(t)
        self.last_flat_setpoint = np.array([z_d[0], z_d[1], z_d[2], y_d3])
        self.last_setpoint = self._setpoint_state(z_d)
        # adaptation of the previous tick's derivative over the elapsed time
        self._apply_adaptation(t)
        self._t_last = t
        self._theta_dot = None
        finite = (z.size == 3 and math.isfinite(e1)
                  and all(math.isfinite(v) for v in z.tolist()))
        if x_guard is not None and not math.isfinite(float(x_guard)):
            finite = False
        if not finite:
            self.counts['rejected_inputs'] += 1
            return self._out(self._limit(t, 0.0), 'rejected_input')
        y_meas = z[0] + e1
        xg = max(z[0], y_meas, float(x_guard) if x_guard is not None else -np.inf)
        if xg >= self.contact_guard:
            self.counts['guard_cuts'] += 1
            self.slew.last = (t, 0.0)          # an immediate cut, not slew-limited
            return self._out(0.0, 'contact_guard')

        phi = self.basis(z)
        f_hat = float(self.theta_f @ phi)
        g_raw = float(self.theta_g @ phi)
        g_hat = max(g_raw, self.g_min)
        e_hat = z - z_d
        w_a, w = self._weights()
        u_a = -(1.0 / self.r) * w_a * e1
        u_b = float(self._ub_gain @ e_hat) if self.use_ub else 0.0
        u_c = u_a + u_b
        u_raw = (y_d3 - f_hat - float(self.K @ e_hat) + u_c) / g_hat
        if self.static_feedforward:
            u_raw += static_voltage(z_d[0])
        if not math.isfinite(u_raw):
            self.counts['rejected_inputs'] += 1
            return self._out(self._limit(t, 0.0), 'non_finite_command')
        u = min(max(u_raw, 0.0), self.u_max)
        sat_high = u_raw > self.u_max
        if u != u_raw:
            self.counts['saturated'] += 1
        u = self._limit(t, u)
        if not (sat_high and self.freeze_on_saturation):
            self._theta_dot = self._law_rates(phi, w * e1, y_meas - z_d[0], u,
                                              u_raw < 0.0 and self.freeze_on_saturation)
        self._diag = {'f_hat': f_hat, 'g_hat': g_hat, 'u_a': u_a, 'u_b': u_b, 'u_c': u_c,
                      'u_raw': u_raw, 'e1_tilde': e1, 'e_hat': e_hat.tolist()}
        return self._out(u, 'ok')

    def _limit(self, t, u):
        return self.slew.limit(t, u, 0.0, self.u_max)

    def external_command(self, t, u):
        """Apply a command the law did not compute (the node's safe state); return it limited.

        It goes through the same bounds [0, u_max] and slew limit and is recorded as the last
        output. No adaptation step spans the interval: the law was not in control.
        """
        self._theta_dot = None
        return self._out(self._limit(t, float(u)), 'external')

    def _out(self, u, status):
        u = float(u)
        if not (math.isfinite(u) and u >= 0.0):
            u = 0.0
        self.last_u = u
        self._diag['status'] = status
        return u

    def diagnostics(self):
        """Return the /diagnostics dict: weights, approximator outputs, u_c parts, counts."""
        d = {'theta_f_norm': float(np.linalg.norm(self.theta_f)),
             'theta_g_norm': float(np.linalg.norm(self.theta_g)),
             'theta_g_min': float(np.min(self.theta_g)),
             'p1n': self.p1n, 'solver': self.solver,
             'residual_P1': self.residuals['P1'], 'residual_P2': self.residuals['P2'],
             'u': self.last_u, 'slew_limited': self.slew.limited}
        d.update(self._diag)
        d.update(self.counts)
        return d

    @classmethod
    def from_config(cls, reference, K, K_o, cfg):
        """Build from a DEFAULTS-style dict (unknown keys refused with their names)."""
        import inspect
        names = set(inspect.signature(cls.__init__).parameters) - {'self', 'reference', 'K',
                                                                   'K_o'}
        unknown = sorted(set(cfg) - names)
        if unknown:
            raise ValueError(f'unknown controller parameter(s) {unknown}; known: '
                             f'{sorted(names)}')
        return cls(reference, K, K_o, **cfg)
