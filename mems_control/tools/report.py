"""Figures of a run in the manner of the chapter's Fig. 6.4–6.8 and 6.11–6.19 (matplotlib Agg).

From a `mems_control.tools.bag_io.RunData`:

* `states`: each state over normalized time τ, true value blue, setpoint red, estimate green
  (the chapter's colours);
* `control`: the control input u (in carrier mode also the applied voltage V = u cos ντ);
* `estimation_error`: x − x̂ of the states that are not measured;
* `riccati`: the controller's Riccati solve time and ρ_min (with ρ) over τ, from the
  /diagnostics status values 'solve_time_us', 'rho_min', 'rho'.

and for `mems compare` the same quantities of several runs overlaid. Figures are
`matplotlib.figure.Figure` objects on an Agg canvas (no pyplot, no global backend): build them,
inspect their lines, then `save_figures`. Every PNG is FIGSIZE × DPI pixels. `write_report`
puts the metrics of a recorded run (`bag_metrics.json`) and its figures in a folder.
"""
import json
import math
import os
import re

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

FIGSIZE = (9.0, 6.5)
DPI = 100
PALETTE = 256     # colours of the saved PNGs
TRUE, SETPOINT, ESTIMATE = 'tab:blue', 'tab:red', 'tab:green'
TAU = 'time τ (normalized)'
LINE = {'linewidth': 1.1}


def new_figure(nrows=1, ncols=1, sharex=True):
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False).ravel()
    return fig, axes


def tex(name, hat=False, sub=''):
    """Mathtext of a state name: 'x1' -> $x_{1}$; a hat for an estimate, `sub` e.g. 'd'."""
    m = re.fullmatch(r'([A-Za-z]+)_?(\d*)', name)
    if not m:
        return name
    base = rf'\hat{{{m.group(1)}}}' if hat else m.group(1)
    index = ','.join(p for p in (m.group(2), sub) if p)
    return f'${base}_{{{index}}}$' if index else f'${base}$'


def shared_legend(fig, ax):
    """One legend for all panels (the series of `ax`), below the plots."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc='outside lower center', ncols=min(len(labels), 4),
               fontsize=9, frameon=False)


def _grid(n):
    """(rows, cols) for n state panels: two columns when n is even and at least 4."""
    return (n // 2, 2) if n >= 4 and n % 2 == 0 else (n, 1)


def _second_half_rms(err, t):
    if t.size == 0:
        return math.nan
    mask = t >= 0.5 * (t[0] + t[-1])
    e = err[mask]
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else math.nan


def _title(run, what):
    return f'{what} — {os.path.basename(os.path.dirname(run.bag)) or run.bag}'


def states_figure(run):
    """Each state with its setpoint and its estimate (Fig. 6.11–6.19 style)."""
    rows, cols = _grid(len(run.names))
    fig, axes = new_figure(rows, cols)
    for i, (ax, nm) in enumerate(zip(axes, run.names)):
        ax.plot(run.t, run.x[:, i], color=TRUE, label='true', linewidth=2.0)
        ax.plot(run.t, run.x_d[:, i], color=SETPOINT, label='setpoint', **LINE)
        ax.plot(run.t, run.x_hat[:, i], color=ESTIMATE, label='estimate', linestyle='--',
                **LINE)
        tag = ' (measured)' if nm in run.measured else ''
        ax.set_ylabel(f'{tex(nm)} (normalized)')
        ax.set_title(f'{nm}{tag}: RMS tracking error (2nd half) '
                     f'{_second_half_rms(run.x[:, i] - run.x_d[:, i], run.t):.3g}', fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-cols:]:
        ax.set_xlabel(TAU)
    shared_legend(fig, axes[0])
    fig.suptitle(_title(run, 'State, setpoint and estimate'))
    return fig


def control_figure(run):
    """Plot the control input u over τ (and V = u cos ντ in carrier mode)."""
    fig, (ax,) = new_figure()
    ax.plot(run.t, run.u, color='tab:purple', label='u (command)', **LINE)
    nu = run.param('controller', 'nu')
    if run.param('controller', 'input_mode') == 'carrier' and nu is not None:
        ax.plot(run.t, run.u * np.cos(float(nu) * run.t), color='tab:gray', alpha=0.7,
                label='V = u cos ντ (applied)', linewidth=0.8)
    ax.set_xlabel(TAU)
    ax.set_ylabel('u (normalized voltage)')
    ax.set_title(f'max |u| {np.nanmax(np.abs(run.u)) if run.u.size else 0:.4g}', fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    fig.suptitle(_title(run, 'Control input'))
    return fig


def estimation_error_figure(run):
    """Plot the estimation error x − x̂ of the unmeasured states."""
    idx = run.unmeasured()
    fig, axes = new_figure(len(idx), 1)
    for ax, i in zip(axes, idx):
        nm = run.names[i]
        err = run.x[:, i] - run.x_hat[:, i]
        ax.plot(run.t, err, color=ESTIMATE, label=f'{tex(nm)} − {tex(nm, hat=True)}', **LINE)
        ax.axhline(0.0, color='black', linewidth=0.6)
        ax.set_ylabel(f'{tex(nm)} − {tex(nm, hat=True)} (normalized)')
        ax.set_title(f'{nm}: RMS estimation error (2nd half) {_second_half_rms(err, run.t):.3g}',
                     fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel(TAU)
    fig.suptitle(_title(run, 'Estimation error of the unmeasured states'))
    return fig


def riccati_figure(run):
    """Riccati solve time and ρ_min over τ from /diagnostics; None without those values."""
    ts, solve = run.diag_series('solve_time_us', 'controller')
    ts, solve = ts[solve > 0], solve[solve > 0]          # 0: no tick solved yet
    tr, rho_min = run.diag_series('rho_min', 'controller')
    if ts.size == 0 and tr.size == 0:
        return None
    t_rho, rho = run.diag_series('rho', 'controller')
    fig, (a1, a2) = new_figure(2, 1)
    a1.plot(ts, solve, color='tab:orange', marker='o', markersize=3,
            label='solve time of the last tick', **LINE)
    a1.set_ylabel('Riccati solve time (µs)')
    if solve.size:
        a1.set_yscale('log')
        a1.set_title(f'(6.111) solved at every tick: median {np.median(solve):.0f} µs, max '
                     f'{np.max(solve):.0f} µs ({solve.size} /diagnostics samples)', fontsize=9)
    a1.legend(loc='upper right', fontsize=8)
    a2.plot(tr, rho_min, color='tab:red', marker='o', markersize=3, label='ρ_min (bisection)',
            **LINE)
    if t_rho.size:
        a2.plot(t_rho, rho, color='black', linestyle='--', label='ρ (set)', **LINE)
    a2.set_ylabel('attenuation level ρ (–)')
    a2.set_xlabel(TAU)
    a2.legend(loc='lower right', fontsize=8)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    fig.suptitle(_title(run, 'H-infinity Riccati solve'))
    return fig


FIGURES = {'states': states_figure, 'control': control_figure,
           'estimation_error': estimation_error_figure, 'riccati': riccati_figure}


def build_figures(run):
    """{name: Figure} of one run (a figure without data is left out)."""
    out = {}
    for name, make in FIGURES.items():
        fig = make(run)
        if fig is not None:
            out[name] = fig
    return out


def write_png(fig, path, colors=PALETTE):
    """Save the figure to `path` as a palette PNG of FIGSIZE × DPI pixels.

    Octree-quantized to `colors` colours: line plots lose nothing visible and the file is a
    third of the RGB one.
    """
    from PIL import Image
    fig.canvas.draw()
    rgb = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())).convert('RGB')
    rgb.quantize(colors=colors, method=Image.Quantize.FASTOCTREE,
                 dither=Image.Dither.NONE).save(path, optimize=True)


def save_figures(figures, out_dir, prefix=''):
    """PNG files `out_dir/<prefix><name>.png`; returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, fig in figures.items():
        path = os.path.join(out_dir, f'{prefix}{name}.png')
        write_png(fig, path)
        paths.append(path)
    return paths


def replay_figure(run, scored, label='replay'):
    """Plot the estimation error of the unmeasured states, recorded and replayed.

    The recorded estimate against an offline replay (`scored` from
    `mems_control.tools.cli.replay.score`).
    """
    idx = run.unmeasured()
    fig, axes = new_figure(len(idx), 1)
    for ax, i in zip(axes, idx):
        nm = run.names[i]
        ax.plot(scored['t'], scored['err_recorded'][:, i], color=ESTIMATE, label='recorded',
                **LINE)
        ax.plot(scored['t'], scored['err_replay'][:, i], color='tab:orange', linestyle='--',
                label=label, **LINE)
        ax.axhline(0.0, color='black', linewidth=0.6)
        ax.set_ylabel(f'{tex(nm)} − {tex(nm, hat=True)} (normalized)')
        ax.set_title(f'RMS (2nd half): recorded {scored["rms_recorded"][nm]:.3g}, '
                     f'{label} {scored["rms_replay"][nm]:.3g}', fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(TAU)
    shared_legend(fig, axes[0])
    fig.suptitle(_title(run, 'Estimation error, recorded and replayed'))
    return fig


BAG_METRICS = 'bag_metrics.json'


def default_out_dir(bag_path):
    """Return the run folder (the bag's parent when it holds params.yaml), else `<bag>_report`."""
    bag = os.path.abspath(str(bag_path))
    parent = os.path.dirname(bag)
    if os.path.isfile(os.path.join(parent, 'params.yaml')):
        return parent
    return (os.path.splitext(bag)[0] if os.path.isfile(bag) else bag.rstrip('/')) + '_report'


def write_report(source, out_dir=None, namespace=None):
    """Read the run of `source`, write bag_metrics.json and the PNGs; (metrics, paths)."""
    from mems_control.tools.bag_io import bag_metrics, find_bag, read_run
    bag = find_bag(source)
    run = read_run(bag, namespace)
    metrics = bag_metrics(run)
    out = out_dir or default_out_dir(bag)
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, BAG_METRICS)
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump(metrics, fh, indent=2)
    paths = [path] + save_figures(build_figures(run), out)
    return metrics, paths


# -- comparison of runs ---------------------------------------------------------------------
def _cycle(k):
    return f'C{k % 10}'


def compare_figures(runs, labels):
    """{name: Figure}: tracking error, estimation error, control input, solve time overlaid."""
    names = runs[0].names
    out = {}
    rows, cols = _grid(len(names))
    fig, axes = new_figure(rows, cols)
    for i, (ax, nm) in enumerate(zip(axes, names)):
        for k, (run, lab) in enumerate(zip(runs, labels)):
            j = run.names.index(nm) if nm in run.names else None
            if j is not None:
                ax.plot(run.t, run.x[:, j] - run.x_d[:, j], color=_cycle(k), label=lab, **LINE)
        ax.axhline(0.0, color='black', linewidth=0.6)
        ax.set_ylabel(f'{tex(nm)} − {tex(nm, sub="d")} (normalized)')
        ax.grid(alpha=0.3)
    for ax in axes[-cols:]:
        ax.set_xlabel(TAU)
    shared_legend(fig, axes[0])
    fig.suptitle('Tracking error x − x_d')
    out['compare_tracking'] = fig

    idx = runs[0].unmeasured()
    fig, axes = new_figure(len(idx), 1)
    for ax, i in zip(axes, idx):
        nm = names[i]
        for k, (run, lab) in enumerate(zip(runs, labels)):
            if nm in run.names:
                j = run.names.index(nm)
                ax.plot(run.t, run.x[:, j] - run.x_hat[:, j], color=_cycle(k), label=lab, **LINE)
        ax.axhline(0.0, color='black', linewidth=0.6)
        ax.set_ylabel(f'{tex(nm)} − {tex(nm, hat=True)} (normalized)')
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(TAU)
    shared_legend(fig, axes[0])
    fig.suptitle('Estimation error x − x̂ of the unmeasured states')
    out['compare_estimation'] = fig

    fig, (ax,) = new_figure()
    for k, (run, lab) in enumerate(zip(runs, labels)):
        ax.plot(run.t, run.u, color=_cycle(k), label=lab, **LINE)
    ax.set_xlabel(TAU)
    ax.set_ylabel('u (normalized voltage)')
    ax.grid(alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    fig.suptitle('Control input')
    out['compare_control'] = fig

    series = [run.diag_series('solve_time_us', 'controller') for run in runs]
    series = [(t[v > 0], v[v > 0]) for t, v in series]
    if any(t.size for t, _ in series):
        fig, (ax,) = new_figure()
        for k, ((t, v), lab) in enumerate(zip(series, labels)):
            if t.size:
                ax.plot(t, v, color=_cycle(k), marker='o', markersize=3, label=lab, **LINE)
        ax.set_xlabel(TAU)
        ax.set_ylabel('Riccati solve time (µs)')
        ax.set_yscale('log')
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
        fig.suptitle('Riccati solve time')
        out['compare_riccati'] = fig
    return out
