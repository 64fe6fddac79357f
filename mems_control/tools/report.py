"""Figures of a run in the manner of the chapter's Fig. 6.4–6.8 and 6.11–6.19 (matplotlib Agg).

From a `mems_control.tools.bag_io.RunData`:

* `states`: each state over normalized time τ, true value blue, setpoint red, estimate green
  (the chapter's colours); the microactuator's deflection with the pull-in line x = 1/3 and
  the contact guard (the deflection at which the controller cuts the command; contact at 1);
* `control`: the control input u (in carrier mode also the applied voltage V = u cos ντ);
* `estimation_error`: x − x̂ of the states that are not measured, over the whole run and
  over its second half on its own scale;
* `riccati`: the controller's Riccati solve time, ρ_min (with ρ) and the infeasible ticks of
  (6.111) over τ, from the /diagnostics status values 'solve_time_us', 'rho_min', 'rho',
  'infeasible_ticks' (one value per /diagnostics sample: the figure says how many);
* `adaptation`: the adaptive controller's ĝ, ‖θ_f‖ and ‖θ_g‖ (6.66)–(6.67) over τ, from the
  values 'g_hat', 'theta_f_norm', 'theta_g_norm' (those present).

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
    e = err[second_half(t)]
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else math.nan


def _title(run, what):
    return f'{what} — {os.path.basename(os.path.dirname(run.bag)) or run.bag}'


PULL_IN = 1.0 / 3.0     # the microactuator's pull-in deflection (static stability limit)


def _is_microactuator(run):
    model = run.param('plant', 'model') or run.param('controller', 'model')
    return model == 'microactuator' or (model is None and tuple(run.names) == ('x', 'v', 'q'))


def _declared(run, name):
    """Return the adaptive controller's parameter `name` of the run, else its declared default."""
    value = run.param('controller', name)
    if value is None:
        from mems_control.config.actuator_methods import controller_specs
        value = next(p.default for p in controller_specs() if p.name == name)
    return float(value)


def contact_guard(run):
    """Return the deflection at which the run's controller cuts the command (contact at 1)."""
    return _declared(run, 'contact_guard')


def _deflection_lines(run, ax):
    """Pull-in x = 1/3 and the contact guard on the microactuator's deflection panel."""
    pull = ax.axhline(PULL_IN, color='tab:gray', linestyle=':', linewidth=1.2,
                      label='pull-in x = 1/3')
    guard = contact_guard(run)
    cut = ax.axhline(guard, color='black', linestyle='-.', linewidth=1.0,
                     label=f'contact guard x = {guard:g} (command cut; contact at x = 1)')
    ax.legend(handles=[pull, cut], loc='lower right', fontsize=8)


def states_figure(run):
    """Each state with its setpoint and its estimate (Fig. 6.11–6.19 style)."""
    rows, cols = _grid(len(run.names))
    fig, axes = new_figure(rows, cols)
    for i, (ax, nm) in enumerate(zip(axes, run.names)):
        # the estimate thin and translucent below the true state, which a noisy one would hide
        ax.plot(run.t, run.x_hat[:, i], color=ESTIMATE, label='estimate', linestyle='--',
                linewidth=0.8, alpha=0.6, zorder=2)
        ax.plot(run.t, run.x[:, i], color=TRUE, label='true', linewidth=1.6, zorder=3)
        ax.plot(run.t, run.x_d[:, i], color=SETPOINT, label='setpoint', zorder=4, **LINE)
        tag = ' (measured)' if nm in run.measured else ''
        ax.set_ylabel(f'{tex(nm)} (normalized)')
        ax.set_title(f'{nm}{tag}: RMS tracking error (2nd half) '
                     f'{_second_half_rms(run.x[:, i] - run.x_d[:, i], run.t):.3g}', fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-cols:]:
        ax.set_xlabel(TAU)
    shared_legend(fig, axes[0])
    steps = run_extras(run).get('steps')
    if steps:
        rms = ', '.join(f'{st["steady_rms"]:.2g}' for st in steps)
        axes[0].set_title(f'{axes[0].get_title()}; steady RMS per step (2nd half of each) {rms}',
                          fontsize=9)
    if _is_microactuator(run) and 'x' in run.names:
        _deflection_lines(run, axes[run.names.index('x')])
    fig.suptitle(_title(run, 'State, setpoint and estimate'))
    return fig


AVERAGE_SPAN = 1.0   # τ of the moving average drawn over a command that changes every tick
CHATTER = 5.0        # ... drawn when u varies this many times more than its average


def moving_average(t, values, span):
    """(t, mean of `values` over a centred window of `span` τ); empty if the run is shorter."""
    t, values = np.asarray(t, dtype=float), np.asarray(values, dtype=float)
    n = int(round(span / float(np.median(np.diff(t))))) if t.size > 1 else 0
    if n < 2 or n > t.size:
        return t[:0], values[:0]
    avg = np.convolve(values, np.full(n, 1.0 / n), mode='valid')
    return t[(n - 1) // 2:(n - 1) // 2 + avg.size], avg


def _total_variation(v):
    d = np.abs(np.diff(np.asarray(v, dtype=float)))
    return float(np.sum(d[np.isfinite(d)]))


def control_figure(run):
    """Plot the control input u over τ (and V = u cos ντ in carrier mode)."""
    fig, (ax,) = new_figure()
    ax.plot(run.t, run.u, color='tab:purple', label='u (command)', **LINE)
    t_avg, u_avg = moving_average(run.t, run.u, AVERAGE_SPAN)
    if u_avg.size and _total_variation(run.u) > CHATTER * _total_variation(u_avg):
        ax.plot(t_avg, u_avg, color='black', linewidth=1.6, zorder=4,
                label=f'u, moving average over {AVERAGE_SPAN:g} τ')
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


def second_half(t):
    """Mask of the samples in the second half of the run (t ≥ (t0 + t_end)/2)."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    return t >= 0.5 * (t[0] + t[-1])


def padded_range(values, pad=0.08):
    """(lo, hi) of the finite values with `pad` of their span either side (None if none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    lo, hi = float(np.min(v)), float(np.max(v))
    span = hi - lo if hi > lo else max(abs(hi), 1e-12)
    return lo - pad * span, hi + pad * span


def estimation_error_figure(run):
    """Plot the estimation error x − x̂ of the unmeasured states: whole run, second half.

    The right-hand panels show the second half on their own y-scale (set by that half alone),
    where the start-up transient of the left-hand panels would hide the steady error.
    """
    idx = run.unmeasured()
    fig, axes = new_figure(len(idx), 2, sharex=False)
    late = second_half(run.t)
    for row, i in enumerate(idx):
        whole, half = axes[2 * row], axes[2 * row + 1]
        nm = run.names[i]
        err = run.x[:, i] - run.x_hat[:, i]
        label = f'{tex(nm)} − {tex(nm, hat=True)}'
        if late.any():
            whole.axvspan(run.t[late][0], run.t[late][-1], color='tab:gray', alpha=0.2,
                          linewidth=0, label='second half (right)')
        for ax, m in ((whole, slice(None)), (half, late)):
            ax.plot(run.t[m], err[m], color=ESTIMATE, label=label, **LINE)
            ax.axhline(0.0, color='black', linewidth=0.6)
            ax.grid(alpha=0.3)
        whole.set_ylabel(f'{label} (normalized)')
        whole.set_title(f'{nm}: whole run (max |error| {np.nanmax(np.abs(err)):.3g})',
                        fontsize=9)
        half.set_title(f'{nm}: second half, own scale: RMS {_second_half_rms(err, run.t):.3g}',
                       fontsize=9)
        lim = padded_range(err[late])
        if lim is not None:
            half.set_ylim(*lim)
        if late.any():
            half.set_xlim(run.t[late][0], run.t[late][-1])
    axes[-2].set_xlabel(TAU)
    axes[-1].set_xlabel(TAU)
    fig.suptitle(_title(run, 'Estimation error of the unmeasured states'))
    return fig


def _sampling(ts):
    """Describe a /diagnostics series' sampling: 'N samples, one per ≈Δ τ'."""
    if ts.size > 1:
        return f'{ts.size} samples, one per ≈{float(np.median(np.diff(ts))):.3g} τ'
    return f'{ts.size} sample' + ('s' if ts.size != 1 else '')


def evaluations(t, values):
    """Keep the first sample of each run of equal values (a value held between evaluations).

    /diagnostics repeats the last ρ_min until the next evaluation; each evaluation is drawn
    once, at the first sample that carries it.
    """
    if values.size == 0:
        return t, values
    same = np.r_[False, (values[1:] == values[:-1])
                 | (np.isnan(values[1:]) & np.isnan(values[:-1]))]
    return t[~same], values[~same]


def _marker(n):
    return {'marker': 'o', 'markersize': 3} if n <= 60 else {}


def riccati_figure(run):
    """Riccati solve time, ρ_min and infeasible ticks over τ; None without those values.

    The solve time is the last tick's before each /diagnostics sample, not every tick's; the
    infeasible ticks are the controller's count (the last valid P kept at such a tick),
    shaded on the ρ panel where the count grew between two samples.
    """
    ts, solve = run.diag_series('solve_time_us', 'controller')
    ts, solve = ts[solve > 0], solve[solve > 0]          # 0: no tick solved yet
    tr, rho_min = run.diag_series('rho_min', 'controller')
    if ts.size == 0 and tr.size == 0:
        return None
    t_rho, rho = run.diag_series('rho', 'controller')
    t_inf, infeasible = run.diag_series('infeasible_ticks', 'controller')
    if infeasible.size and infeasible[0] > 0 and run.t.size and run.t[0] < t_inf[0]:
        t_inf, infeasible = np.r_[run.t[0], t_inf], np.r_[0.0, infeasible]   # none at start
    _, ticks = run.diag_series('ticks', 'controller')
    n_inf = int(infeasible[-1]) if infeasible.size else None
    n_ticks = int(ticks[-1]) if ticks.size else int(run.t.size)
    fig, (a1, a2, a3) = new_figure(3, 1)
    a1.plot(ts, solve, color='tab:orange', label='solve time of the tick before each sample',
            **_marker(ts.size), **LINE)
    a1.set_ylabel('solve time (µs)')
    if solve.size:
        a1.set_yscale('log')
        a1.set_title(f'Riccati solve (6.111): median {np.median(solve):.0f} µs, max '
                     f'{np.max(solve):.0f} µs over {_sampling(ts)} (not every tick)',
                     fontsize=9)
    a1.legend(loc='best', fontsize=8)
    tr, rho_min = evaluations(tr, rho_min)
    ok = np.isfinite(rho_min)
    a2.plot(tr[ok], rho_min[ok], color='tab:red', marker='o', markersize=3,
            label='ρ_min (bisection), at the first sample that reports it', **LINE)
    if t_rho.size:
        a2.plot(t_rho, rho, color='black', linestyle='--', label='ρ (set)', **LINE)
    grew = np.flatnonzero(np.diff(infeasible) > 0) if infeasible.size > 1 else []
    for k in grew:
        a2.axvspan(t_inf[k], t_inf[k + 1], color='tab:red', alpha=0.15, linewidth=0,
                   label='infeasible ticks in this interval' if k == grew[0] else None)
    a2.set_ylabel('attenuation ρ (–)')
    a2.set_title(f'ρ_min at the current operating point: {int(ok.sum())} evaluations'
                 + ('' if ok.all() else f' (first at τ = {tr[ok][0]:.3g})' if ok.any()
                    else ' (none computed)'), fontsize=9)
    a2.legend(loc='best', fontsize=8)
    if t_inf.size:
        a3.plot(t_inf, infeasible, color='tab:red', label='infeasible ticks (count so far)',
                **_marker(t_inf.size), **LINE)
        a3.legend(loc='upper left', fontsize=8)
    a3.set_ylabel('infeasible ticks')
    a3.set_xlabel(TAU)
    if n_inf is None:
        verdict = 'infeasible ticks not reported'
    elif n_inf == 0:
        verdict = f'(6.111) had its stabilizing solution at every tick: 0 of {n_ticks} infeasible'
    else:
        verdict = (f'(6.111) infeasible at {n_inf} of {n_ticks} ticks '
                   f'({100.0 * n_inf / max(n_ticks, 1):.1f} %): the last valid P was kept')
    a3.set_title(verdict, fontsize=9, color='tab:red' if n_inf else 'black')
    a3.set_ylim(bottom=0.0, top=max(1.0, 1.05 * (n_inf or 0)))
    for ax in (a1, a2, a3):
        ax.grid(alpha=0.3)
    fig.suptitle(_title(run, 'H-infinity Riccati solve'))
    return fig


ADAPTATION = (('g_hat', 'ĝ (input gain estimate)', 'tab:purple'),
              ('theta_f_norm', '‖θ_f‖', 'tab:brown'),
              ('theta_g_norm', '‖θ_g‖', 'tab:olive'))


ADAPTATION_GAIN = {'g_hat': 'g', 'theta_f_norm': 'f', 'theta_g_norm': 'g'}   # gamma_f, gamma_g
CONSTANT = 1e-9      # relative spread below which a series is drawn as constant


def is_constant(values, rel=CONSTANT):
    """Whether the finite `values` stay within `rel` of their largest magnitude."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return bool(v.size) and float(np.ptp(v)) <= rel * max(float(np.max(np.abs(v))), 1e-300)


def adaptation_figure(run):
    """ĝ, ‖θ_f‖ and ‖θ_g‖ of the adaptive laws (6.66)–(6.67) over τ; None without them."""
    series = [(key, label, colour, *run.diag_series(key, 'controller'))
              for key, label, colour in ADAPTATION]
    series = [s for s in series if s[3].size]
    if not series:
        return None
    fig, axes = new_figure(len(series), 1)
    for ax, (key, label, colour, t, v) in zip(axes, series):
        fixed = is_constant(v)
        name = label.split(' ')[0]
        value = v[np.isfinite(v)][0] if fixed else None      # its value (a NaN sample aside)
        ax.plot(t, v, color=colour, label=f'{name} fixed at {value:.4g}' if fixed else label,
                **_marker(t.size), **LINE)
        ax.set_ylabel(label)
        ax.ticklabel_format(axis='y', style='plain', useOffset=False)
        floor = f', floor g_min = {_declared(run, "g_min"):g}' if key == 'g_hat' else ''
        if fixed:
            gain = ADAPTATION_GAIN.get(key)
            why = f' (gamma_{gain} = 0)' if gain and _declared(run, f'gamma_{gain}') == 0 else ''
            ax.set_title(f'{name} fixed at {value:.4g}{why}: constant over the run '
                         f'({_sampling(t)}{floor})', fontsize=9)
            ax.set_ylim(*padded_range([value]))   # the value ± 8 %, not its rounding noise
        else:
            ax.set_title(f'{label}: {v[0]:.4g} at τ = {t[0]:.3g}, {v[-1]:.4g} at '
                         f'τ = {t[-1]:.3g} ({_sampling(t)}{floor})', fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel(TAU)
    fig.suptitle(_title(run, 'Adaptation of the neurofuzzy approximators'))
    return fig


FIGURES = {'states': states_figure, 'control': control_figure,
           'estimation_error': estimation_error_figure, 'riccati': riccati_figure,
           'adaptation': adaptation_figure}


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


def run_extras(run):
    """Return the metrics a bag adds to `run_metrics`: 'measured' and, for a staircase, 'steps'.

    The staircase is the controller's `staircase.*` parameters in the run's params.yaml.
    """
    from mems_control.config.files import node_parameters
    from mems_control.loop.metrics import WINDOW, staircase_from_values, step_metrics
    out = {'rms_window': WINDOW, 'measured': list(run.measured)}
    try:
        values = node_parameters(run.params, 'controller')[0] if run.params else {}
    except (AttributeError, TypeError, KeyError):
        values = {}
    spec = staircase_from_values(values)
    if spec and run.t.size:
        out['steps'] = step_metrics(run.t, run.x[:, 0], run.x_d[:, 0], spec)
    return out


def write_report(source, out_dir=None, namespace=None):
    """Read the run of `source`, write bag_metrics.json and the PNGs; (metrics, paths)."""
    from mems_control.tools.bag_io import bag_metrics, find_bag, read_run
    bag = find_bag(source)
    run = read_run(bag, namespace)
    metrics = bag_metrics(run)
    metrics.update(run_extras(run))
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
