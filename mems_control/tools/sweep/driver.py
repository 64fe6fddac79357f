"""A sweep run to its end (or to Ctrl-C): the cases on an engine, the table, the figures."""
import datetime
import os
import sys
import time

from mems_control.tools.report import save_figures
from mems_control.tools.sweep import figures as fg
from mems_control.tools.sweep.cases import metric_columns, run_case
from mems_control.tools.sweep.engines import execute
from mems_control.tools.sweep.table import columns, mark_bounds, summarize, write_table


class Progress:
    """A progress bar with the cases done and an ETA on a terminal (stderr); silent otherwise."""

    def __init__(self, total, stream=None):
        self.stream = stream or sys.stderr
        self.total, self.done, self.failed = total, 0, 0
        self.enabled = self.stream.isatty() and total > 0
        self.t0 = time.monotonic()

    def __call__(self, row):
        """Count `row` (failed if it has an error) and redraw."""
        self.done += 1
        self.failed += row.get('error') is not None
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        bar = '#' * int(25 * self.done / self.total)
        self.stream.write(f'\r[{bar:<25}] {self.done}/{self.total} cases, {self.failed} '
                          f'failed, {elapsed:.0f} s, ETA {eta:.0f} s ')
        self.stream.flush()

    def close(self):
        """End the bar's line."""
        if self.enabled:
            self.stream.write('\n')
            self.stream.flush()


def key_metric(metric_names, bounds):
    """Return the metric that ranks cases without bounds: the first state's RMS tracking."""
    if bounds:
        return bounds[0][0]
    return next((m for m in metric_names if m.startswith('rms_tracking_error.')),
                metric_names[0])


def run_sweep(sweep, out_dir, engine='process', workers=None, scheduler=None, client=None,
              ros=False, progress=None, figures=True, command='', scenario=''):
    """Run every case of `sweep` and write the table in `out_dir`.

    Returns (rows sorted by case, summary, interrupted). On KeyboardInterrupt the rows that
    finished are written and `interrupted` is True.
    """
    metric_names = metric_columns(sweep.params)
    bad = [m for m, _ in sweep.bounds if m not in metric_names]
    if bad:
        raise ValueError(f'--bound {bad[0]}: no such metric (metrics: '
                         f'{", ".join(metric_names[:12])}, ...)')
    rows = []

    def on_row(row):
        rows.append(row)
        if progress:
            progress(row)
    t0 = time.monotonic()
    interrupted = False
    try:
        execute(sweep.params, sweep.cases, on_row, engine, workers, scheduler, client, ros)
    except KeyboardInterrupt:
        interrupted = True
    wall = time.monotonic() - t0
    rows.sort(key=lambda r: r['case'])
    mark_bounds(rows, sweep.bounds)
    cols = columns(sweep.names, metric_names, rows, sweep.bounds)
    key = key_metric(metric_names, sweep.bounds)
    summary = summarize(rows, cols, sweep.names, sweep.bounds, key)
    meta = {'scenario': scenario, 'command': command, 'engine': engine,
            'workers': workers or (1 if engine == 'serial' else os.cpu_count()),
            'scheduler': scheduler, 'ros': ros, 'seed': sweep.seed, 'samples': sweep.samples,
            'grid': [[n, v] for n, v in sweep.axes],
            'perturb': [{'name': n, 'fraction': f, 'scenario_value': c}
                        for n, f, c in sweep.perturb],
            'bounds': [[m, lim] for m, lim in sweep.bounds],
            'date': datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
            'wall_s': wall, 'cases_per_s': len(rows) / wall if wall > 0 else None,
            'cpus': os.cpu_count(), 'load_average': list(os.getloadavg()),
            'interrupted': interrupted, 'planned_cases': len(sweep.cases)}
    write_table(out_dir, rows, cols, summary, meta)
    if figures and not interrupted and rows:
        draw_figures(sweep, rows, summary, key, out_dir)
    return rows, summary, interrupted


def draw_figures(sweep, rows, summary, key, out_dir):
    """Heatmap (2-D grid) or line (1-D grid), distributions (Monte Carlo), the worst case."""
    from mems_control.config.factories import loop_values
    from mems_control.tools.sweep.spec import apply_values
    limits = dict(sweep.bounds)
    shown = [m for m, _ in sweep.bounds] or [key]
    figs = {}
    if not sweep.perturb and len(sweep.axes) in (1, 2):
        for m in shown:
            name = m.replace('.', '_')
            if len(sweep.axes) == 2:
                figs[f'heatmap_{name}'] = fg.heatmap(rows, sweep.axes, m, limits.get(m))
            else:
                figs[f'line_{name}'] = fg.line(rows, sweep.axes[0], m, limits.get(m))
    if sweep.perturb:
        prefixes = ('rms_tracking_error.', 'rms_estimation_error.')
        ms = [m for m in summary['metrics'] if m.startswith(prefixes)]
        ms += [m for m in ['max_abs_voltage', *shown]
               if m not in ms and m in summary['metrics']]
        figs['distributions'] = fg.distributions(rows, ms, sweep.bounds)
    worst = summary['worst_case']
    if worst is not None:
        case = sweep.cases[worst]
        row = run_case(sweep.params, case, keep_data=True)
        if '_data' in row:
            p = apply_values(sweep.params, case.values)
            resolved = loop_values(p)
            names = [k.split('.', 1)[1] for k in row if k.startswith('rms_tracking_error.')]
            figs.update(fg.worst_case_figures(row, row['_data'], names,
                                              resolved['plant']['measured'], out_dir,
                                              resolved))
    save_figures(figs, out_dir)
