"""The sweep's figures: a heatmap, a line, distributions, the worst case.

A heatmap of a 2-D grid, a line of a 1-D grid, the distributions of a Monte Carlo, and the
worst case's states and command (the case run again offline).
"""
import math
import os
import types

import numpy as np

from mems_control.tools.report import control_figure, new_figure, states_figure


def _values(rows, col):
    return np.array([np.nan if not isinstance(r.get(col), (int, float))
                     or isinstance(r.get(col), bool) else float(r[col]) for r in rows])


def heatmap(rows, axes, metric, limit=None):
    """Return the figure of `metric` over a 2-D grid (rows: the first axis)."""
    (n0, v0), (n1, v1) = axes
    grid = np.full((len(v0), len(v1)), np.nan)
    for r in rows:
        grid[v0.index(r[n0]), v1.index(r[n1])] = _values([r], metric)[0]
    fig, (ax,) = new_figure()
    im = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis')
    ax.set_xticks(range(len(v1)), [f'{v:g}' if isinstance(v, float) else str(v) for v in v1])
    ax.set_yticks(range(len(v0)), [f'{v:g}' if isinstance(v, float) else str(v) for v in v0])
    ax.set_xlabel(n1)
    ax.set_ylabel(n0)
    finite = grid[np.isfinite(grid)]
    mid = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
    for i in range(len(v0)):
        for j in range(len(v1)):
            v = grid[i, j]
            text = 'failed' if math.isnan(v) else f'{v:.3g}'
            if limit is not None and not math.isnan(v) and v > limit:
                text += ' ✗'
            ax.text(j, i, text, ha='center', va='center', fontsize=8,
                    color='black' if math.isnan(v) or v > mid else 'white')
    fig.colorbar(im, ax=ax, label=metric)
    ax.set_title(metric + (f' (bound {limit:g})' if limit is not None else ''))
    return fig


def line(rows, axis, metric, limit=None):
    """Return the figure of `metric` over a 1-D grid."""
    name, vals = axis
    order = sorted(rows, key=lambda r: vals.index(r[name]))
    fig, (ax,) = new_figure()
    xs = range(len(vals))
    ax.plot(xs, _values(order, metric), 'o-', color='tab:blue')
    ax.set_xticks(xs, [f'{v:g}' if isinstance(v, float) else str(v) for v in vals])
    if limit is not None:
        ax.axhline(limit, color='tab:red', linestyle='--', label=f'bound {limit:g}')
        ax.legend()
    ax.set_xlabel(name)
    ax.set_ylabel(metric)
    ax.grid(alpha=0.3)
    return fig


def distributions(rows, metrics, bounds):
    """Return histograms of `metrics` over the cases, each with its bound if any."""
    limits = dict(bounds)
    n = len(metrics)
    cols = 2 if n > 1 else 1
    fig, axs = new_figure((n + cols - 1) // cols, cols, sharex=False)
    for ax, m in zip(axs, metrics):
        v = _values(rows, m)
        v = v[np.isfinite(v)]
        ax.hist(v, bins=max(5, min(30, int(math.sqrt(max(v.size, 1))) * 2)), color='tab:blue',
                alpha=0.8)
        if m in limits:
            ax.axvline(limits[m], color='tab:red', linestyle='--', label='bound')
        if v.size:
            ax.axvline(np.median(v), color='black', linewidth=1.0, label='median')
        ax.set_title(m, fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axs[n:]:
        ax.set_visible(False)
    fig.suptitle(f'distributions over {len(rows)} cases')
    return fig


def worst_case_figures(row, data, names, measured, label, resolved):
    """Return {name: figure} of the worst case's states, setpoints, estimates and command."""
    run = types.SimpleNamespace(names=names, measured=measured, bag=os.path.join(label, 'x'),
                                t=data['t'], x=data['x'], x_hat=data['x_hat'],
                                x_d=data['x_d'], u=data['u'],
                                param=lambda node, name: resolved[node].get(name))
    title = f"worst case {row['case']}: " + ', '.join(
        f'{k}={row[k]:.4g}' if isinstance(row[k], float) else f'{k}={row[k]}'
        for k in row if '.' in k and k.split('.')[0] in ('plant', 'estimator', 'controller',
                                                         '*'))[:160]
    out = {'worst_case_states': states_figure(run)}
    out['worst_case_states'].suptitle(title, fontsize=10)
    out['worst_case_command'] = control_figure(run)
    out['worst_case_command'].suptitle(title, fontsize=10)
    return out
