"""Zero-order Takagi–Sugeno neurofuzzy approximator (6.47)–(6.49) and the norm-ball projection.

Rule l of the grid rule base reads (section 6.2.5.6, zero-order consequents)::

    R^l: IF z1 is A_1^l AND z2 is A_2^l AND ... AND z_n is A_n^l THEN ŷ^l = θ^l

with Gaussian memberships μ(z_i) = exp(−½((z_i − c)/σ)²). The output (6.47)–(6.48) is
ŷ = θᵀ φ(z), with the normalized firing strengths (the kernel functions of (6.48))

    φ^l(z) = Π_i μ_{A_i^l}(z_i) / Σ_l Π_i μ_{A_i^l}(z_i),      Σ_l φ^l = 1, φ^l ≥ 0.

With 3 sets per variable and the 3 flat variables (y, ẏ, ÿ) of the microactuator there are
3³ = 27 rules. The chapter's Table 6.1 (centers and spreads) is not in the text: the centers and
spreads are constructor parameters (defaults: `mems_control.config.actuator_methods`).

Numerics: the product of memberships is evaluated as a sum of exponents and normalized after
subtracting the largest exponent (log-sum-exp), so an input far outside the grid gives the
firing strength of the nearest rule instead of 0/0: φ is finite and sums to 1 for every
finite input. Non-finite inputs raise ValueError (the caller sanitizes first).

The projection (6.66)–(6.67) keeps the weight vector inside the ball ‖θ‖ ≤ m_θ: inside the ball
(or pointing inwards) the update is the plain gradient; on the boundary with an outward update
the radial component is removed, θ̇ − θθᵀθ̇/‖θ‖², which is the chapter's projection operator P{·}
(the chapter's text sets θ̇ = 0 on the boundary, which would freeze the tangential motion too).
After a discrete (Euler) step the vector is scaled back onto the ball if it left it by the
step's second-order term, so ‖θ‖ ≤ m_θ holds exactly at every sample.
"""
import itertools
import math

import numpy as np


class TSFuzzyBasis:
    """Grid of Gaussian fuzzy sets, one rule per combination of sets.

    `centers[i]` are the set centers of variable i, `spreads[i]` the spread σ of its sets (a
    scalar per variable, or one per set). Rules enumerate all combinations (itertools.product
    order, last variable fastest).
    """

    def __init__(self, centers, spreads):
        centers = [np.asarray(c, dtype=float).ravel() for c in centers]
        if not centers or any(c.size == 0 for c in centers):
            raise ValueError('centers must give at least one set per variable')
        if len(spreads) != len(centers):
            raise ValueError(f'spreads must have one entry per variable ({len(centers)}), '
                             f'got {len(spreads)}')
        sig = []
        for i, (c, s) in enumerate(zip(centers, spreads)):
            s = np.broadcast_to(np.asarray(s, dtype=float), c.shape).copy()
            if not (np.all(np.isfinite(s)) and np.all(s > 0.0)):
                raise ValueError(f'spreads of variable {i} must be finite and > 0, got {s}')
            if not np.all(np.isfinite(c)):
                raise ValueError(f'centers of variable {i} must be finite, got {c}')
            sig.append(s)
        self.centers = centers
        self.spreads = sig
        self.n_inputs = len(centers)
        index = np.array(list(itertools.product(*[range(c.size) for c in centers])), dtype=int)
        self.rule_index = index                          # rules × n_inputs: set of each variable
        self.n_rules = index.shape[0]

    def memberships(self, z):
        """Per-variable membership exponents −½((z_i − c)/σ)², list of arrays (one per input)."""
        z = np.asarray(z, dtype=float).ravel()
        if z.size != self.n_inputs:
            raise ValueError(f'expected {self.n_inputs} inputs, got {z.size}')
        zl = z.tolist()
        if not all(math.isfinite(v) for v in zl):
            raise ValueError(f'fuzzy basis input must be finite, got {zl}')
        return [-0.5 * ((zi - c) / s) ** 2 for zi, c, s in zip(zl, self.centers, self.spreads)]

    def __call__(self, z):
        """Return the normalized firing strengths φ(z) ∈ R^L (L = n_rules), φ ≥ 0, Σφ = 1 (6.48).

        The rule exponents are the outer sum of the per-variable exponents (the rule grid in
        `rule_index` order, last variable fastest).
        """
        logs = self.memberships(z)
        expo = logs[0]
        for lg in logs[1:]:
            expo = np.add.outer(expo, lg)
        expo = expo.ravel()
        w = np.exp(expo - expo.max())
        return w / w.sum()


class TSApproximator:
    """ŷ(z) = θᵀ φ(z) (6.48), zero-order Takagi–Sugeno network with weights θ ∈ R^L."""

    def __init__(self, basis, theta0=0.0):
        self.basis = basis
        self.theta = np.broadcast_to(np.asarray(theta0, dtype=float),
                                     (basis.n_rules,)).copy()

    def __call__(self, z, phi=None):
        if phi is None:
            phi = self.basis(z)
        return float(self.theta @ phi)


def project_ball(theta, theta_dot, bound):
    """Projection operator of (6.66)–(6.67) for ‖θ‖ ≤ bound: returns (θ̇_projected, active).

    Active when ‖θ‖ ≥ bound and the update points outwards (θᵀθ̇ > 0): the radial component
    θθᵀθ̇/‖θ‖² is removed.
    """
    theta = np.asarray(theta, dtype=float)
    theta_dot = np.asarray(theta_dot, dtype=float)
    nrm2 = float(theta @ theta)
    if nrm2 >= bound * bound and nrm2 > 0.0:
        radial = float(theta @ theta_dot)
        if radial > 0.0:
            return theta_dot - theta * (radial / nrm2), True
    return theta_dot, False


def clip_to_ball(theta, bound):
    """Scale θ back onto the ball ‖θ‖ ≤ bound (after a discrete step); returns (θ, clipped)."""
    theta = np.asarray(theta, dtype=float)
    nrm = math.sqrt(float(theta @ theta))
    if nrm > bound:
        return theta * (bound / nrm), True
    return theta, False


def projected_step(theta, theta_dot, dt, bound):
    """One Euler step θ + dt·P{θ̇} that ends inside ‖θ‖ ≤ bound; returns (θ, projected)."""
    td, active = project_ball(theta, theta_dot, bound)
    new, clipped = clip_to_ball(np.asarray(theta, dtype=float) + dt * td, bound)
    return new, bool(active or clipped)
