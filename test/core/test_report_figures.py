"""The report's figures from a synthetic RunData: what each one claims and draws.

Checked on the matplotlib Figure before it is saved (axes limits, lines, titles), then the
PNGs written.
"""
import numpy as np
import pytest
from PIL import Image

from mems_control.tools.bag_io import Diagnostic, RunData
from mems_control.tools.report import (DPI, FIGSIZE, PULL_IN, adaptation_figure,
                                       build_figures, control_figure, estimation_error_figure,
                                       riccati_figure, run_extras, save_figures, states_figure)

DT = 0.01


def _run(names, measured, x, x_hat, x_d, diagnostics=(), params=None):
    t = np.arange(x.shape[0]) * DT
    return RunData(bag='/tmp/synthetic/bag', namespace='/', names=tuple(names),
                   measured=tuple(measured), t=t, x=x, x_hat=x_hat, x_d=x_d,
                   u=np.sin(t), t_meas=t, y=x[:, :len(measured)],
                   meas_ns=np.round(t * 1e9).astype(np.int64), commands={}, estimates={},
                   truth={}, diagnostics=list(diagnostics), counts={}, params=params)


def _diag(t, **values):
    return Diagnostic(int(round(t * 1e9)), '/controller: controller', 0, 'running',
                      {k: str(v) for k, v in values.items()})


def _vdp_run(infeasible=(0, 0, 0, 0), rho_min=(4.5, 4.5, 4.6, 4.6)):
    """4000 ticks: estimation error 0.8·e^(−20τ) + 0.01 sin(3τ) on x2 and x4."""
    n = 4000
    t = np.arange(n) * DT
    x = np.stack([np.sin(t + i) for i in range(4)], axis=1)
    err = 0.8 * np.exp(-20.0 * t) + 0.01 * np.sin(3.0 * t)
    x_hat = x.copy()
    x_hat[:, 1] -= err
    x_hat[:, 3] -= 0.5 * err
    diags = [_diag(tk, solve_time_us=150.0 + k, rho_min=r, rho=6.0, infeasible_ticks=c,
                   ticks=int(round(tk / DT)) + 1)
             for k, (tk, c, r) in enumerate(zip((0.5, 10.0, 20.0, 39.99), infeasible,
                                                rho_min))]
    return _run(('x1', 'x2', 'x3', 'x4'), ('x1', 'x3'), x, x_hat, x, diags)


def test_second_half_panel_is_scaled_by_the_second_half():
    run = _vdp_run()
    fig = estimation_error_figure(run)
    axes = fig.axes
    assert len(axes) == 4                      # x2, x4: whole run | second half
    whole, half = axes[0], axes[1]
    assert whole.get_ylim()[1] > 0.7           # the τ = 0 transient sets the whole-run scale
    lo, hi = half.get_ylim()
    assert -0.012 < lo < -0.0095 and 0.0095 < hi < 0.012    # ±0.01 with an 8 % margin
    assert half.get_xlim()[0] == pytest.approx(20.0, abs=DT)
    lo4, hi4 = axes[3].get_ylim()
    assert -0.006 < lo4 < -0.0047 and 0.0047 < hi4 < 0.006  # x4: ±0.005
    assert 'second half' in half.get_title()


def test_riccati_figure_claims_every_tick_only_without_infeasible_ticks():
    fig = riccati_figure(_vdp_run())
    titles = ' '.join(ax.get_title() for ax in fig.axes)
    assert 'at every tick: 0 of 4000 infeasible' in titles
    assert 'not every tick' in titles and '4 samples' in titles
    rho_min = fig.axes[1].lines[0]           # a held value is one evaluation, drawn once
    assert list(rho_min.get_xdata()) == [0.5, 20.0]
    assert list(rho_min.get_ydata()) == [4.5, 4.6]
    assert '2 evaluations' in fig.axes[1].get_title()

    fig = riccati_figure(_vdp_run(infeasible=(0, 120, 120, 900)))
    titles = ' '.join(ax.get_title() for ax in fig.axes)
    assert 'at every tick' not in titles
    assert 'infeasible at 900 of 4000 ticks' in titles
    a2 = fig.axes[1]
    spans = [p for p in a2.patches]             # the intervals in which the count grew
    assert len(spans) == 2
    x0s = sorted(round(p.get_x(), 6) for p in spans)
    assert x0s == [0.5, 20.0]
    counts = fig.axes[2].lines[0].get_ydata()
    assert list(counts) == [0, 120, 120, 900]


def test_riccati_figure_absent_without_its_values():
    run = _vdp_run()
    run.diagnostics = []
    assert riccati_figure(run) is None


def _actuator_run(with_adaptation=True, guard=0.9):
    n = 3000
    t = np.arange(n) * DT
    level = np.where(t < 10.0, 0.2, np.where(t < 20.0, 0.5, 0.7))
    x = np.stack([level, np.zeros(n), np.sqrt(3.0 * level)], axis=1)
    diags = []
    if with_adaptation:
        diags = [_diag(tk, g_hat=0.35 + 0.01 * tk, theta_f_norm=0.1 * tk, theta_g_norm=1.0)
                 for tk in np.arange(0.0, 30.0, 1.0)]
    params = {'/**': {'ros__parameters': {'model': 'microactuator',
                                          'staircase': {'levels': [0.2, 0.5, 0.7],
                                                        'step_time': 10.0}}},
              'controller': {'ros__parameters': {'method': 'adaptive_fuzzy',
                                                 'contact_guard': guard, 'g_min': 0.02}}}
    return _run(('x', 'v', 'q'), ('x',), x, x.copy(), x.copy(), diags, params)


def _hlines(ax):
    return sorted(float(ln.get_ydata()[0]) for ln in ax.lines
                  if len(set(np.asarray(ln.get_ydata(), dtype=float))) == 1
                  and len(ln.get_ydata()) == 2)


def test_actuator_states_show_pull_in_and_the_contact_guard():
    fig = states_figure(_actuator_run(guard=0.9))
    assert _hlines(fig.axes[0]) == pytest.approx([PULL_IN, 0.9])
    assert fig.axes[0].get_title().endswith('steady RMS per step (2nd half of each) 0, 0, 0')
    labels = [tx.get_text() for tx in fig.axes[0].get_legend().get_texts()]
    assert labels == ['pull-in x = 1/3', 'contact guard x = 0.9 (command cut; contact at x = 1)']
    # a run without the parameter: the controller's declared default
    run = _actuator_run()
    del run.params['controller']['ros__parameters']['contact_guard']
    assert _hlines(states_figure(run).axes[0]) == pytest.approx([PULL_IN, 0.95])
    # the coupled MEMS has neither
    assert _hlines(states_figure(_vdp_run()).axes[0]) == []


def test_adaptation_figure_draws_what_the_diagnostics_carry():
    fig = adaptation_figure(_actuator_run())
    assert len(fig.axes) == 3
    g = fig.axes[0].lines[0]
    assert list(g.get_xdata()) == pytest.approx(np.arange(0.0, 30.0, 1.0))
    assert g.get_ydata()[-1] == pytest.approx(0.35 + 0.29)
    assert 'floor g_min = 0.02' in fig.axes[0].get_title()
    assert adaptation_figure(_actuator_run(with_adaptation=False)) is None
    run = _actuator_run()
    for d in run.diagnostics:
        del d.values['theta_g_norm']
    assert len(adaptation_figure(run).axes) == 2


def test_report_pngs_and_per_step_figures(tmp_path):
    run = _actuator_run()
    figs = build_figures(run)
    assert set(figs) == {'states', 'control', 'estimation_error', 'adaptation'}
    paths = save_figures(figs, str(tmp_path))
    for p in paths:
        with Image.open(p) as im:
            assert im.size == (int(FIGSIZE[0] * DPI), int(FIGSIZE[1] * DPI))
    extras = run_extras(run)
    assert extras['measured'] == ['x']
    assert [s['level'] for s in extras['steps']] == [0.2, 0.5, 0.7]
    assert [s['steady_rms'] for s in extras['steps']] == [0.0, 0.0, 0.0]   # x = x_d
    assert set(build_figures(_vdp_run())) == {'states', 'control', 'estimation_error',
                                              'riccati'}


def _fixed_gain_run(gamma_g=None):
    """ĝ at 1.05 up to 1e-13 (the default γ_g = 0), ‖θ_f‖ growing, ‖θ_g‖ at 1.05·√2."""
    run = _actuator_run(with_adaptation=False)
    run.diagnostics = [_diag(tk, g_hat=repr(1.05 + 1e-13 * (k % 2)), theta_f_norm=0.1 * tk,
                             theta_g_norm=1.05 * np.sqrt(2.0))
                       for k, tk in enumerate(np.arange(0.0, 30.0, 1.0))]
    if gamma_g is not None:
        run.params['controller']['ros__parameters']['gamma_g'] = gamma_g
    return run


def test_adaptation_figure_says_a_constant_series_is_fixed_without_an_offset():
    fig = adaptation_figure(_fixed_gain_run())
    fig.canvas.draw()
    g, f, th = fig.axes
    assert g.get_title().startswith('ĝ fixed at 1.05 (gamma_g = 0): constant over the run')
    assert [tx.get_text() for tx in g.get_legend().get_texts()] == ['ĝ fixed at 1.05']
    assert th.get_title().startswith('‖θ_g‖ fixed at 1.485 (gamma_g = 0)')
    assert 'fixed' not in f.get_title() and 'fixed' not in f.get_legend().get_texts()[0].get_text()
    for ax in fig.axes:                       # no '1e-12+1.05' offset, no scientific ticks
        fmt = ax.yaxis.get_major_formatter()
        assert fmt.get_offset() == ''
        assert all('e' not in lab.get_text() for lab in ax.get_yticklabels())
    lo, hi = g.get_ylim()
    assert lo < 1.05 - 0.05 and hi > 1.05 + 0.05     # 8 % of the value either side
    # a gain that adapts but happened to stay put: fixed, without blaming gamma_g
    fig = adaptation_figure(_fixed_gain_run(gamma_g=0.5))
    assert fig.axes[0].get_title().startswith('ĝ fixed at 1.05: constant over the run')


def test_states_draw_the_true_state_over_a_noisy_estimate():
    run = _actuator_run()
    run.x_hat = run.x + 0.05 * np.random.default_rng(3).standard_normal(run.x.shape)
    for ax in states_figure(run).axes:
        lines = {ln.get_label(): ln for ln in ax.lines}
        est, true = lines['estimate'], lines['true']
        assert true.get_zorder() > est.get_zorder()
        assert est.get_alpha() < 1.0 and est.get_linewidth() < true.get_linewidth()


def _average_lines(fig):
    return [ln for ln in fig.axes[0].lines if 'moving average' in ln.get_label()]


def test_control_figure_averages_a_command_that_changes_every_tick():
    run = _actuator_run()
    rng = np.random.default_rng(5)
    trend = 1.0 + 0.2 * np.sin(0.2 * run.t)
    run.u = trend + rng.uniform(-1.0, 1.0, run.t.size)         # a band of width 2 about it
    (avg,) = _average_lines(control_figure(run))
    assert avg.get_label() == 'u, moving average over 1 τ'
    t, v = avg.get_xdata(), avg.get_ydata()
    assert t[0] == pytest.approx(0.5, abs=1.5 * DT)                     # a centred window
    assert t[-1] == pytest.approx(run.t[-1] - 0.5, abs=1.5 * DT)
    # mean of 100 uniform samples: standard deviation 0.058; the trend moves 0.02 per window
    assert np.max(np.abs(v - np.interp(t, run.t, trend))) < 0.3
    run.u = trend                                              # a smooth command: no average
    assert _average_lines(control_figure(run)) == []
