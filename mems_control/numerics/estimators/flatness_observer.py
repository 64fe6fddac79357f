"""State observer in the flat (Brunovsky) coordinates of the microactuator, (6.43)–(6.44).

Flat output y = x (6.19): z = (z1, z2, z3) = (y, ẏ, ÿ) obeys the chain of integrators
(6.28)–(6.29) ż = A z + B y‴, y_meas = Cᵀ z, with y‴ = f + g u unknown (6.25). Only the
deflection is measured. The chapter's observer (6.43) is written for the estimated tracking
error ê = ẑ − z_d,

    ê' = A ê − B Kᵀ ê + K_o (e1 − Cᵀ ê),        ê1 = Cᵀ ê           (6.43)–(6.44)

with e1 = y − y_d the measured output error. Adding ż_d = A z_d + B y_d‴ gives the same
observer in flat coordinates, the form implemented here:

    ẑ' = A ẑ + B v + K_o (y − ẑ1),    v = y_d‴ − Kᵀ(ẑ − z_d) [+ u_c]

where v is the nominal chain input that the controller (6.39) imposes when f̂ + ĝu equals the
true f + gu. The observer therefore needs the same reference (z_d, y_d‴) and the same gain K as
the controller: it owns its own `ReferenceFilter` built from the same reference parameters
(two instances give bit-identical references, see `mems_control.numerics.reference_filter`), and K
comes from the same configuration (`gains.K_poles`). It does not use the applied voltage or any
plant parameter: u enters the flat chain through the unknown g(x) (6.27). `u_prev` of the
estimator protocol is accepted and ignored. The chapter leaves u_c out of (6.43), so by
default it is omitted (the observation error (6.45) is then driven by u_c + w); `step(...,
u_c=...)` adds it when a caller has it.

Discretization (exact): the measurement is sampled and held between samples (zero-order hold:
the value received at t_k acts over [t_k, t_{k+1}]), the staircase is constant between its
switch times, so observer and reference filter together form a linear time-invariant system
with constant inputs on every piece; it is propagated with the matrix exponential of the joint
system (`_disc`), split at switch times like the reference filter itself. At each
sample the innovation ẽ1 = y_k − ẑ1(t_k) is recorded before it is used: it is the only
measurable component of the observation error ẽ = z − ẑ, which the controller's u_a and the
adaptation laws need (6.62), (6.66)–(6.67). A missing sample (y None) or a non-finite one
(rejected, counted) gives ẽ1 = 0 and open-loop prediction over the next period.

Output (estimator protocol): x̂ = [ẑ1, ẑ2, q̂]. The charge follows from the flatness map
(6.19), q = sqrt(3(ÿ + 2ζẏ + y)), which needs ζ; the model is unknown, so the observer takes
a *nominal* ζ̂ (`zeta_hat`, default 1.0) used for this report only (the controller works on ẑ
and never uses q̂ or ζ̂). In steady state (ẏ = ÿ = 0) q̂ = sqrt(3ẑ1) does not depend on ζ̂; in
transients q̂ is biased by 6(ζ − ζ̂)ẑ2 under the root. The square root is taken of the
positive part (q ≥ 0 for u ≥ 0).

For the controller the full flat estimate is exposed as `z_hat` and `innovation`, and as the
5-vector `estimate_vector()` with names `ESTIMATE_NAMES` = (x, v, q, y_ddot, e1_tilde): the
layout of the `state_estimate` message that lets a separate controller process run on the
estimate message alone (x v q first, so generic consumers still find the state variables).
"""
import math

import numpy as np
import scipy.linalg

from mems_control.numerics.reference_filter import ReferenceFilter

# Brunovsky matrices of the third-order flat chain (6.28)-(6.29), (6.38).
A_CHAIN = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
B_CHAIN = np.array([0.0, 0.0, 1.0])
C_CHAIN = np.array([1.0, 0.0, 0.0])

STATE_NAMES = ('x', 'v', 'q')
ESTIMATE_NAMES = ('x', 'v', 'q', 'y_ddot', 'e1_tilde')


def _char_poly(poles):
    poles = np.asarray(poles, dtype=complex).ravel()
    if poles.size != 3:
        raise ValueError(f'need 3 poles for the third-order flat chain, got {poles.size}')
    if not np.all(np.isfinite(poles)) or np.any(poles.real >= 0.0):
        raise ValueError(f'poles must be finite with negative real part, got {poles.tolist()}')
    c = np.poly(poles)
    if np.max(np.abs(c.imag)) > 1e-9 * max(1.0, np.max(np.abs(c.real))):
        raise ValueError('complex poles must come in conjugate pairs')
    return c.real                               # [1, a1, a2, a3]


def feedback_gain(poles):
    """Return K = [k1, k2, k3] with eig(A − B Kᵀ) = poles (6.31).

    Kᵀ e = k1 e + k2 ė + k3 ë, so e‴ + k3 ë + k2 ė + k1 e = 0 is Hurwitz.
    """
    c = _char_poly(poles)
    return np.array([c[3], c[2], c[1]])


def observer_gain(poles):
    """K_o = [l1, l2, l3] with eig(A − K_o Cᵀ) = poles (char. poly s³ + l1 s² + l2 s + l3)."""
    c = _char_poly(poles)
    return np.array([c[1], c[2], c[3]])


def _vector3(name, value):
    v = np.asarray(value, dtype=float).ravel()
    if v.size != 3 or not np.all(np.isfinite(v)):
        raise ValueError(f'{name} must be 3 finite values, got {np.asarray(value).tolist()}')
    return v


def charge_from_flat(z, zeta_hat):
    """q̂ = sqrt(3 max(0, ÿ + 2ζ̂ẏ + y)), (6.19) with a nominal damping ratio."""
    s = z[2] + 2.0 * zeta_hat * z[1] + z[0]
    return math.sqrt(3.0 * s) if s > 0.0 else 0.0


def flat_from_state(x_hat, zeta_hat):
    """Inverse map [x, v, q] → (y, ẏ, ÿ) with ÿ = −2ζ̂v − x + q²/3 (6.21), nominal ζ̂."""
    x, v, q = x_hat
    return np.array([x, v, -2.0 * zeta_hat * v - x + q * q / 3.0])


class FlatnessObserver:
    """Observer (6.43)–(6.44) in flat coordinates; estimator protocol `step(t, y, u_prev)`.

    Parameters: `reference` — this observer's own ReferenceFilter (same parameters as the
    controller's, a separate instance); `K` — the controller's state-feedback gain (see
    `feedback_gain`); `K_o` — the observer gain (`observer_gain`); `zeta_hat` — nominal ζ for
    reporting q̂ only; `z0` — initial flat estimate (default [y_0, 0, 0] from the first
    sample, i.e. at rest).
    """

    def __init__(self, reference, K, K_o, zeta_hat=1.0, z0=None):
        if not isinstance(reference, ReferenceFilter):
            raise TypeError('reference must be a ReferenceFilter (its own instance)')
        self.reference = reference
        self.K = self.K_o = None
        self.set_params(K=K, K_o=K_o, zeta_hat=zeta_hat)
        self.z0 = None if z0 is None else _vector3('z0', z0)
        self.reset()

    def set_params(self, K=None, K_o=None, zeta_hat=None):
        """Validate and set K, K_o, ζ̂ (all or nothing; None keeps the current value).

        K must stay equal to the controller's (the node layer sets both from `gains.*`).
        """
        K = self.K if K is None else _vector3('K', K)
        K_o = self.K_o if K_o is None else _vector3('K_o', K_o)
        if np.any(np.linalg.eigvals(A_CHAIN - np.outer(K_o, C_CHAIN)).real >= 0.0):
            raise ValueError('K_o does not make A − K_o Cᵀ Hurwitz')
        if np.any(np.linalg.eigvals(A_CHAIN - np.outer(B_CHAIN, K)).real >= 0.0):
            raise ValueError('K does not make A − B Kᵀ Hurwitz')
        zh = getattr(self, 'zeta_hat', 1.0) if zeta_hat is None else float(zeta_hat)
        if not (math.isfinite(zh) and zh >= 0.0):
            raise ValueError(f'zeta_hat must be finite and >= 0, got {zeta_hat}')
        self.K, self.K_o, self.zeta_hat = K, K_o, zh
        self._cache = {}

    def reset(self):
        """Reset the state; the own reference filter restarts too (t0 = next sample time)."""
        self.reference.restart()
        self.t = None
        self.z_hat = np.zeros(3) if self.z0 is None else self.z0.copy()
        self.innovation = 0.0
        self.measured = False
        self.rejected_inputs = 0
        self.missing_samples = 0
        self._y_held = None
        self._uc_held = 0.0
        self.x_hat = self._state()

    # -- equations ---------------------------------------------------------------------------
    def _disc(self, delta, inject):
        """Discretize exactly over Δ the joint linear system X = [ẑ; s], inputs held.

        s is the reference filter state, the inputs w = [r, u_c, y]:

            ẑ' = (A − BKᵀ − K_oCᵀ) ẑ + B (a_rᵀ + Kᵀ) s + B ω³ r + B u_c + K_o y
            s' = A_r s + b_r r

        (y_d‴ = a_rᵀ s + ω³ r, z_d = s); without a sample (inject False) the K_o terms drop.
        Returns the rows of ẑ: (Φ_z (3×6), Γ_z (3×3)).
        """
        key = (round(delta, 12), inject, self.reference.bandwidth)
        hit = self._cache.get(key)
        if hit is None:
            ref = self.reference
            a_r, w3 = ref.A[2], ref.b[2]
            F = A_CHAIN - np.outer(B_CHAIN, self.K)
            if inject:
                F = F - np.outer(self.K_o, C_CHAIN)
            M = np.zeros((9, 9))
            M[:3, :3] = F
            M[:3, 3:6] = np.outer(B_CHAIN, a_r + self.K)
            M[3:6, 3:6] = ref.A
            M[:3, 6] = B_CHAIN * w3
            M[3:6, 6] = ref.b
            M[:3, 7] = B_CHAIN
            if inject:
                M[:3, 8] = self.K_o
            E = scipy.linalg.expm(M * delta)
            hit = (E[:3, :6].copy(), E[:3, 6:9].copy())
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = hit
        return hit

    def _propagate(self, t_a, t_b):
        ref = self.reference
        y, u_c = self._y_held, self._uc_held
        inject = y is not None
        w_y = y if inject else 0.0
        X = np.concatenate([self.z_hat, ref.state])
        for delta, r in ref.segments(t_a, t_b):
            Phi, Gam = self._disc(delta, inject)
            zn = Phi @ X + Gam @ np.array([r, u_c, w_y])
            ref.advance_to(ref.t + delta)
            X = np.concatenate([zn, ref.state])
        ref.advance_to(t_b)
        z = X[:3]
        if np.all(np.isfinite(z)):
            self.z_hat = z

    def _state(self):
        z = self.z_hat
        return np.array([z[0], z[1], charge_from_flat(z, self.zeta_hat)])

    # -- protocol ----------------------------------------------------------------------------
    def step(self, t, y, u_prev=None, u_c=None):
        """Advance to sample time t, take the sample y and return x̂ = [ẑ1, ẑ2, q̂].

        `y` is an array of 1, or None. `u_prev` is ignored (see the module docstring); `u_c`
        optionally adds the controller's robust term to the chain input over the next period.
        """
        t = float(t)
        y_val = None
        if y is not None:
            arr = np.asarray(y, dtype=float).ravel()
            if arr.size >= 1 and math.isfinite(arr[0]):
                y_val = float(arr[0])
            else:
                self.rejected_inputs += 1
        if y_val is None:
            self.missing_samples += 1
        if self.t is not None and t < self.t - 1e-12:
            raise ValueError(f'observer time went backwards ({t} < {self.t}); call reset()')
        if self.t is None:
            if self.z0 is None and y_val is not None:
                self.z_hat = np.array([y_val, 0.0, 0.0])
            self.reference.advance_to(t)
        elif t > self.t:
            self._propagate(self.t, t)
        self.t = t
        self.measured = y_val is not None
        self.innovation = (y_val - self.z_hat[0]) if y_val is not None else 0.0
        self._y_held = y_val
        uc = 0.0 if u_c is None else float(u_c)
        self._uc_held = uc if math.isfinite(uc) else 0.0
        self.x_hat = self._state()
        return self.x_hat.copy()

    def estimate_vector(self):
        """[x̂, v̂, q̂, ÿ̂, ẽ1] in the order of ESTIMATE_NAMES (the state_estimate layout)."""
        return np.array([self.x_hat[0], self.x_hat[1], self.x_hat[2], self.z_hat[2],
                         self.innovation])

    def diagnostics(self):
        return {'z_hat': self.z_hat.tolist(), 'innovation': float(self.innovation),
                'measured': bool(self.measured), 'rejected_inputs': int(self.rejected_inputs),
                'missing_samples': int(self.missing_samples), 'zeta_hat': self.zeta_hat}
