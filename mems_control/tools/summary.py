"""The summary table of a run's metrics (`mems run`, `mems report`), plain text.

The run-wide RMS figures are over the second half of the run (`loop.metrics.WINDOW`); for a
staircase reference (the microactuator) the table adds one row per step with the steady RMS
over the second half of that step and the overshoot (`loop.metrics.step_metrics`), the
figures of docs/results.md's acceptance grid. Booleans print as yes/no.
"""


def yes_no(value):
    """Return 'yes' or 'no' for a truth value, '?' for None."""
    if value is None:
        return '?'
    if isinstance(value, str):
        return value
    return 'yes' if value else 'no'


def _num(value, fmt):
    try:
        return format(float(value), fmt)
    except (TypeError, ValueError):
        return str(value)


def rms_heading(metrics):
    """Return 'RMS errors over the second half of the run; measured: x' of the metrics."""
    measured = metrics.get('measured')
    head = f'RMS errors over the {metrics.get("rms_window", "second half")} of the run'
    if measured is not None:
        head += f'; measured: {", ".join(measured) if measured else "none"}'
    return head


def state_rows(metrics):
    """Lines of the per-state table: RMS tracking and estimation error, measured or not."""
    names = list(metrics['rms_tracking_error'])
    measured = metrics.get('measured')
    lines = [rms_heading(metrics),
             f'{"state":<8}{"measured":>9}{"RMS tracking":>14}{"RMS estimation":>16}']
    for nm in names:
        meas = '?' if measured is None else yes_no(nm in measured)
        lines.append(f'{nm:<8}{meas:>9}{_num(metrics["rms_tracking_error"][nm], ">14.5f")}'
                     f'{_num(metrics["rms_estimation_error"][nm], ">16.5f")}')
    return lines


def step_rows(steps, name='x'):
    """Lines of the per-step table of a staircase (empty without steps)."""
    if not steps:
        return []
    lines = [f'staircase of {name}: steady RMS of {name} − {name}_d over the second half of '
             'each step; overshoot / step size',
             f'{"step":<6}{"level":>7}{"from τ":>9}{"to τ":>8}{"steady RMS":>12}'
             f'{"overshoot":>11}{"complete":>10}']
    for i, s in enumerate(steps, 1):
        lines.append(f'{i:<6}{_num(s["level"], ">7.3g")}{_num(s.get("start"), ">9.4g")}'
                     f'{_num(s.get("end"), ">8.4g")}{_num(s["steady_rms"], ">12.2e")}'
                     f'{_num(s["overshoot"], ">11.3f")}{yes_no(s.get("complete")):>10}')
    return lines


def format_summary(metrics, out_dir=None):
    """Format the metrics of a run (metrics.json or bag_metrics.json) as a small table."""
    names = list(metrics['rms_tracking_error'])
    lines = [''] + state_rows(metrics)
    steps = step_rows(metrics.get('steps'), names[0] if names else 'x')
    if steps:
        lines += [''] + steps
    lines += ['',
              f'ticks {metrics["ticks"]}  max |V| {_num(metrics["max_abs_voltage"], ".4g")}  '
              f'infeasible ticks {metrics["infeasible_ticks"]}  rejected inputs '
              f'{metrics["rejected_inputs"]}  contact {yes_no(metrics["contact"])}  '
              f'finite {yes_no(metrics.get("finite"))}']
    tail = [f'stop: {metrics.get("stop_reason")}']
    if 'mode' in metrics:
        tail.append(f'mode: {metrics["mode"]}')
    if metrics.get('steps_per_second'):
        tail.append(f'{metrics["steps_per_second"]:.0f} steps/s')
    lines.append('  '.join(tail))
    if out_dir:
        lines.append(f'run folder: {out_dir}')
    return '\n'.join(lines)
