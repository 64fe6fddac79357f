"""Run metrics from per-tick arrays: RMS errors over the second half, etc."""
import numpy as np


def second_half_rms(err, t):
    """RMS of `err` (ticks × n) over the samples with t ≥ (t0 + t_end)/2, per column."""
    t = np.asarray(t, dtype=float)
    mask = t >= 0.5 * (t[0] + t[-1])
    e = np.asarray(err, dtype=float)[mask]
    return np.sqrt(np.nanmean(e * e, axis=0))


def run_metrics(names, t, x, x_hat, x_d, u, infeasible_ticks=0, rejected_inputs=0,
                contact=False, extra=None):
    """metrics.json content for one run; arrays are ticks × n (u: ticks)."""
    if len(t) == 0:
        raise ValueError('no ticks recorded: nothing to compute metrics from')
    track = second_half_rms(np.asarray(x) - np.asarray(x_d), t)
    est = second_half_rms(np.asarray(x) - np.asarray(x_hat), t)
    u = np.asarray(u, dtype=float)
    out = {
        'rms_tracking_error': {nm: float(v) for nm, v in zip(names, track)},
        'rms_estimation_error': {nm: float(v) for nm, v in zip(names, est)},
        'max_abs_voltage': float(np.nanmax(np.abs(u))) if u.size else 0.0,
        'ticks': int(len(t)),
        'duration': float(t[-1] - t[0]) if len(t) > 1 else 0.0,
        'infeasible_ticks': int(infeasible_ticks),
        'rejected_inputs': int(rejected_inputs),
        'contact': bool(contact),
        'finite': bool(np.all(np.isfinite(x)) and np.all(np.isfinite(u))),
    }
    if extra:
        out.update(extra)
    return out


def json_values(d):
    """Convert a diagnostics mapping for metrics.json.

    numpy scalars become Python numbers, anything that is not a number, string, bool or None
    its str.
    """
    out = {}
    for k, v in d.items():
        if hasattr(v, 'item'):
            v = v.item()
        out[k] = v if isinstance(v, (int, float, str, bool)) or v is None else str(v)
    return out
