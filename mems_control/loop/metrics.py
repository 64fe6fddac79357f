"""Run metrics from per-tick arrays: RMS errors over the second half, per-step figures, etc."""
import numpy as np

WINDOW = 'second half'      # the window of the run-wide RMS figures


def second_half_rms(err, t):
    """RMS of `err` (ticks × n) over the samples with t ≥ (t0 + t_end)/2, per column."""
    t = np.asarray(t, dtype=float)
    mask = t >= 0.5 * (t[0] + t[-1])
    e = np.asarray(err, dtype=float)[mask]
    return np.sqrt(np.nanmean(e * e, axis=0))


def staircase_of(controller):
    """Return the staircase spec of a controller's reference, None if it has no staircase.

    The spec is {'times', 'levels', 'end', 'y0'} of a `reference_filter.Staircase` of two or
    more levels (the microactuator's `staircase.*` values); `step_metrics` takes it.
    """
    ref = getattr(controller, 'reference', None)
    sched = getattr(ref, 'schedule', None)
    times, levels = getattr(sched, 'times', None), getattr(sched, 'levels', None)
    if times is None or levels is None or len(levels) < 2:
        return None
    spec = {'times': [float(v) for v in times], 'levels': [float(v) for v in levels],
            'end': float(sched.end_time), 'y0': float(getattr(ref, 'y0', 0.0))}
    if getattr(controller, 'command_range', None) is not None:
        spec['command_range'] = [float(v) for v in controller.command_range]
    return spec


def staircase_from_values(values):
    """Return the staircase spec of a node's `staircase.*` parameter values, else None."""
    levels, step = values.get('staircase.levels'), values.get('staircase.step_time')
    if not levels or len(levels) < 2 or not step:
        return None
    step = float(step)
    return {'times': [i * step for i in range(len(levels))],
            'levels': [float(v) for v in levels], 'end': len(levels) * step,
            'y0': float(values.get('staircase.y0') or 0.0)}


def step_metrics(t, y, y_d, staircase):
    """Return the per-step figures of an output y tracking a staircase, one dict per step.

    Step i spans [times[i], times[i+1]) (the last until `end`). `steady_rms`: RMS of y − y_d
    over the second half of the step (NaN if the run did not get there); with
    Δ = level − previous level (`y0` before the first step), `overshoot_abs` =
    max(0, max sign(Δ)(y − level)) over the step and `overshoot` = overshoot_abs / |Δ|
    (0 when Δ = 0); `complete`: the run reached the step's last sample.
    """
    t = np.asarray(t, dtype=float)
    y, y_d = np.asarray(y, dtype=float), np.asarray(y_d, dtype=float)
    times, levels = list(staircase['times']), list(staircase['levels'])
    ends = times[1:] + [staircase['end']]
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    eps = 1e-9
    steps, prev = [], float(staircase.get('y0', 0.0))
    for t0, t1, lev in zip(times, ends, levels):
        m_all = (t >= t0 - eps) & (t < t1 - eps)
        m_ss = (t >= t0 + 0.5 * (t1 - t0) - eps) & (t < t1 - eps)
        delta = lev - prev
        rec = {'level': float(lev), 'start': float(t0), 'end': float(t1),
               'complete': bool(m_ss.any() and t[-1] >= t1 - dt - 1e-6)}
        e = y[m_ss] - y_d[m_ss]
        rec['steady_rms'] = float(np.sqrt(np.mean(e * e))) if e.size else float('nan')
        if m_all.any() and delta != 0.0:
            sgn = 1.0 if delta > 0.0 else -1.0
            exc = max(0.0, float(np.max(sgn * (y[m_all] - lev))))
            rec['overshoot_abs'], rec['overshoot'] = exc, exc / abs(delta)
        else:
            rec['overshoot_abs'] = rec['overshoot'] = 0.0
        steps.append(rec)
        prev = lev
    return steps


def steady_limit_ticks(u, t, u_max):
    """Ticks of the second half with the command at its limit, |u| ≥ u_max (1e-9 relative)."""
    t = np.asarray(t, dtype=float)
    u = np.abs(np.asarray(u, dtype=float)[t >= 0.5 * (t[0] + t[-1])])
    return int(np.count_nonzero(u >= u_max * (1.0 - 1e-9)))


def staircase_summary(t, x, x_hat, u, names, steps, staircase):
    """Return the worst figures of a staircase run (the 'staircase' entry of metrics.json).

    `steps` is `step_metrics`' list. The steady window is the union of the second halves of
    the steps: `worst_steady_rms` and `worst_overshoot` (the largest over the steps),
    `steady_estimation_rms` (RMS of x − x̂ per state over that window), and with the
    spec's `command_range` [lo, hi] `steady_limit_fraction`: the share of its ticks with the
    command at a limit (u ≤ lo or u ≥ hi, 1e-9 relative).
    """
    t = np.asarray(t, dtype=float)
    ends = list(staircase['times'][1:]) + [staircase['end']]
    steady = np.zeros(t.shape, dtype=bool)
    for t0, t1 in zip(staircase['times'], ends):
        steady |= (t >= t0 + 0.5 * (t1 - t0) - 1e-9) & (t < t1 - 1e-9)
    rms = [s['steady_rms'] for s in steps if np.isfinite(s['steady_rms'])]
    err = (np.asarray(x, dtype=float) - np.asarray(x_hat, dtype=float))[steady]
    out = {'worst_steady_rms': max(rms) if rms else float('nan'),
           'worst_overshoot': max((s['overshoot'] for s in steps), default=0.0),
           'steady_estimation_rms': {nm: float(np.sqrt(np.mean(err[:, i] ** 2)))
                                     if err.size else float('nan')
                                     for i, nm in enumerate(names)}}
    if staircase.get('command_range') is not None:
        lo, hi = staircase['command_range']
        us = np.asarray(u, dtype=float)[steady]
        at = (us <= lo + 1e-9 * abs(hi - lo)) | (us >= hi - 1e-9 * abs(hi - lo))
        out['steady_limit_fraction'] = float(np.mean(at)) if us.size else float('nan')
    return out


def run_metrics(names, t, x, x_hat, x_d, u, infeasible_ticks=0, rejected_inputs=0,
                contact=False, extra=None, measured=None, staircase=None, u_max=None):
    """metrics.json content for one run; arrays are ticks × n (u: ticks).

    `measured`: the measured state names (listed as 'measured'); `staircase`: a spec as
    `staircase_of` returns, which adds 'steps' (`step_metrics` of the first state against
    its setpoint) and 'staircase' (`staircase_summary`); `u_max`: the command's limit, which
    adds 'steady_limit_ticks' (`steady_limit_ticks`).
    """
    if len(t) == 0:
        raise ValueError('no ticks recorded: nothing to compute metrics from')
    track = second_half_rms(np.asarray(x) - np.asarray(x_d), t)
    est = second_half_rms(np.asarray(x) - np.asarray(x_hat), t)
    u = np.asarray(u, dtype=float)
    out = {
        'rms_window': WINDOW,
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
    if measured is not None:
        out['measured'] = [str(nm) for nm in measured]
    if u_max is not None:
        out['steady_limit_ticks'] = steady_limit_ticks(u, t, float(u_max))
    if staircase:
        out['steps'] = step_metrics(t, np.asarray(x)[:, 0], np.asarray(x_d)[:, 0], staircase)
        out['staircase'] = staircase_summary(t, x, x_hat, u, names, out['steps'], staircase)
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
