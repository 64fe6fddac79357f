"""Weight and covariance matrices: one shape and definiteness check for every one of them.

The H∞ controller's Q (6.111), the H∞ KF's Q, R, W, P0 (6.124–6.125), the EKF's Q, R and the
adaptive controller's Q1, Q2 (6.58–6.59) all pass through `weight_matrix`; so do the
parameter lists of the config layer (`config.schema.diag_or_full`).
"""
import numpy as np


def weight_matrix(name, value, n, allow_psd=False):
    """Return `value` as a symmetric positive definite n×n array, or raise ValueError.

    `allow_psd`: positive semi-definite suffices. The ValueError gives the reason.

    Accepts a scalar s (→ s·I), n diagonal entries, n² row-major entries or an n×n array.
    Symmetric to 1e-12 of its largest entry is required (an asymmetric weight is refused,
    not silently symmetrized); the result is symmetrized to the last bit.
    """
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be numeric, got {value!r}') from None
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    elif a.ndim == 1 and a.size == n:
        a = np.diag(a)
    elif a.ndim == 1 and a.size == n * n:
        a = a.reshape(n, n)
    if a.shape != (n, n):
        raise ValueError(f'{name} must be a scalar, {n} diagonal entries, {n * n} row-major '
                         f'entries or {n}x{n}, got shape {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} must be finite')
    scale = max(1.0, float(np.max(np.abs(a))))
    if np.max(np.abs(a - a.T)) > 1e-12 * scale:
        raise ValueError(f'{name} must be symmetric')
    a = 0.5 * (a + a.T)
    if allow_psd:
        if np.min(np.linalg.eigvalsh(a)) < -1e-12 * scale:
            raise ValueError(f'{name} must be positive semi-definite')
    else:
        try:
            np.linalg.cholesky(a)
        except np.linalg.LinAlgError:
            raise ValueError(f'{name} must be positive definite') from None
    return a
