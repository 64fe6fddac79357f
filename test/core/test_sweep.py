"""`mems sweep`: the cases, their determinism, failing cases, bounds, summary, refusals."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from mems_control.tools.cli.main import main
from mems_control.tools.sweep.cases import TIMING
from mems_control.tools.sweep.driver import run_sweep
from mems_control.tools.sweep.spec import SweepError, build_sweep, draw
from mems_control.tools.sweep.table import PERCENTILES, mark_bounds, read_csv, summarize

PERTURB = 'plant.gamma1,plant.gamma2,plant.Omega,plant.k,plant.delta=20%'


def _deterministic(rows):
    """Return the rows without the timing columns (the only ones a worker may change)."""
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_same_seed_same_table_bit_for_bit(tmp_path):
    sweep = build_sweep('vdp_duffing', perturbs=[PERTURB], samples=3, seed=1, duration=1.0)
    a, _, _ = run_sweep(sweep, str(tmp_path / 'a'), 'serial', figures=False)
    again = build_sweep('vdp_duffing', perturbs=[PERTURB], samples=3, seed=1, duration=1.0)
    b, _, _ = run_sweep(again, str(tmp_path / 'b'), 'serial', figures=False)
    ta, tb = (_deterministic(read_csv(str(tmp_path / d / 'sweep.csv'))) for d in 'ab')
    assert ta == tb and len(ta) == 3
    assert _deterministic(a) == _deterministic(b)
    other = build_sweep('vdp_duffing', perturbs=[PERTURB], samples=3, seed=2, duration=1.0)
    assert [c.values for c in other.cases] != [c.values for c in sweep.cases]


def test_draws_depend_only_on_seed_and_index():
    sweep = build_sweep('vdp_duffing', perturbs=[PERTURB], samples=8, seed=5, duration=1.0)
    # sample 6 drawn alone, out of order, equals the sweep's case 6, bit for bit
    assert draw(5, 6, sweep.perturb) == sweep.cases[6].values
    nominal = {'plant.gamma1': 0.5, 'plant.gamma2': 0.3, 'plant.Omega': 1.1, 'plant.k': 0.8,
               'plant.delta': 0.8}
    for case in sweep.cases:
        for name, v in case.values.items():
            assert abs(v / nominal[name] - 1.0) <= 0.2 + 1e-12
    # the controller and the estimator keep the nominal model: only the plant's value moves
    from mems_control.config.factories import loop_values
    from mems_control.tools.sweep.spec import apply_values
    v = loop_values(apply_values(sweep.params, sweep.cases[0].values))
    assert v['plant']['Omega'] == sweep.cases[0].values['plant.Omega']
    assert v['controller']['Omega'] == 1.1 and v['estimator']['Omega'] == 1.1


def test_a_failing_case_is_a_row_and_the_rest_complete(tmp_path):
    # delta = -50: the plant's states leave the finite numbers; k = 0: the model raises
    sweep = build_sweep('vdp_duffing', grids=['plant.delta=0.8,-50', 'plant.k=0,0.8'],
                        duration=1.0, bounds=['rms_tracking_error.x1=1e9'])
    rows, summary, interrupted = run_sweep(sweep, str(tmp_path), 'serial', figures=True)
    assert not interrupted and [r['case'] for r in rows] == [0, 1, 2, 3]
    err = {(r['plant.delta'], r['plant.k']): r['error'] for r in rows}
    assert err[(0.8, 0.8)] is None
    assert 'non-zero' in err[(0.8, 0)] and 'non-zero' in err[(-50, 0)]
    assert 'non_finite' in err[(-50, 0.8)]
    assert summary['failed'] == 3 and summary['failed_cases'] == [0, 2, 3]
    assert summary['met_all'] == 1 and summary['bounds'][0]['met'] == 1
    good = next(r for r in rows if r['error'] is None)
    assert good['ticks'] == 100 and good['met'] is True
    # the worst case has a trajectory: the non-finite one, whose builder did not raise
    assert summary['worst_case'] == 3
    assert os.path.isfile(tmp_path / 'worst_case_states.png')
    assert os.path.isfile(tmp_path / 'heatmap_rms_tracking_error_x1.png')


def test_bounds_counted_right():
    rows = [{'case': 0, 'a': 0.01, 'b': 1.0, 'error': None},
            {'case': 1, 'a': 0.03, 'b': 1.0, 'error': None},
            {'case': 2, 'a': 0.02, 'b': 3.0, 'error': None},     # a on the limit: met
            {'case': 3, 'a': 0.0, 'b': 0.0, 'error': 'contact at t = 1'},
            {'case': 4, 'a': float('nan'), 'b': 1.0, 'error': None}]
    bounds = [('a', 0.02), ('b', 2.0)]
    mark_bounds(rows, bounds)
    assert [r['met'] for r in rows] == [True, False, False, False, False]
    s = summarize(rows, ['case', 'a', 'b', 'error', 'met'], [], bounds, 'a')
    assert [b['met'] for b in s['bounds']] == [2, 3] and s['met_all'] == 1
    assert s['worst_case'] is None          # no row has a trajectory ('ticks')
    for r in rows:
        r['ticks'] = 10
    assert summarize(rows, ['case', 'a', 'b', 'error'], [], bounds, 'a')['worst_case'] == 3


def test_summary_percentiles_are_numpys_on_the_table(tmp_path):
    sweep = build_sweep('vdp_duffing', perturbs=[PERTURB], samples=7, seed=3, duration=1.0)
    run_sweep(sweep, str(tmp_path), 'serial', figures=True)
    rows = read_csv(str(tmp_path / 'sweep.csv'))
    with open(tmp_path / 'summary.json', encoding='utf-8') as fh:
        summary = json.load(fh)
    checked = 0
    for col, s in summary['metrics'].items():
        vals = np.array([r[col] for r in rows if isinstance(r[col], (int, float))
                         and not isinstance(r[col], bool) and math.isfinite(r[col])], float)
        assert s['n'] == vals.size
        for q in PERCENTILES:
            assert s[f'p{q}'] == np.percentile(vals, q), (col, q)     # bit for bit
        assert s['median'] == np.median(vals) and s['max'] == vals.max()
        assert rows[s['worst_case']][col] == vals.max()
        checked += 1
    assert checked >= 10 and 'rms_tracking_error.x1' in summary['metrics']
    assert os.path.isfile(tmp_path / 'distributions.png')
    with open(tmp_path / 'sweep.json', encoding='utf-8') as fh:
        table = json.load(fh)
    assert len(table['rows']) == 7 and table['meta']['seed'] == 3
    assert (tmp_path / 'sweep.md').read_text().count('\n| ') >= 7 + 8


def test_ctrl_c_leaves_the_finished_rows(tmp_path):
    sweep = build_sweep('vdp_duffing', grids=['plant.Omega=0.9,1.0,1.1,1.2'], duration=1.0)
    done = []

    def progress(row):
        done.append(row)
        if len(done) == 2:
            raise KeyboardInterrupt
    rows, _, interrupted = run_sweep(sweep, str(tmp_path), 'serial', progress=progress)
    assert interrupted and len(rows) == 2
    assert [r['case'] for r in read_csv(str(tmp_path / 'sweep.csv'))] == [0, 1]


@pytest.mark.parametrize('argv, words', [
    (['--grid', 'plant.nonexistent=1'], 'nonexistent'),
    (['--perturb', 'plant.zeta=abc', '--samples', '4'], 'abc'),
    (['--perturb', 'plant.zeta=20%', '--samples', '4'], 'zeta'),
    (['--grid', 'plant.k='], 'empty'),
    (['--grid', 'plant.k=0.5,,0.6'], 'empty'),
    (['--grid', 'actuator.k=1'], 'actuator'),
    (['--grid', 'plant.k=1', '--bound', 'rms_tracking_error.x1=abc'], 'abc'),
    (['--grid', 'plant.k=1', '--bound', 'rms_tracking_error.x9=1'], 'x9'),
    (['--grid', 'plant.Omega=fast'], 'Omega'),
    (['--perturb', 'plant.k=20%'], '--samples'),
    (['--grid', 'plant.k=1', '--ros', '--engine', 'process'], '--ros'),
])
def test_bad_arguments_refused_with_one_line(argv, words, capsys, tmp_path):
    code = main(['sweep', 'vdp_duffing', '--duration', '1', '--out', str(tmp_path), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and 'error: ' in err and len(err.splitlines()) == 1, err
    assert words in err
    assert not os.path.exists(tmp_path / 'sweep.csv')     # refused before any case ran


def test_refusal_from_the_command_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'mems_control.tools.cli.main', 'sweep',
                           'vdp_duffing', '--grid', 'plant.nonexistent=1', '--out',
                           str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count('\n') == 1 and 'Traceback' not in proc.stderr, proc.stderr


def test_the_command_writes_table_summary_and_figures(tmp_path, capsys):
    code = main(['sweep', 'vdp_duffing', '--grid', 'plant.Omega=1.0,1.1', '--grid',
                 'plant.k=0.8,0.9', '--duration', '1', '--engine', 'serial', '--bound',
                 'rms_tracking_error.x1=0.4', '--set', 'controller.rho=6', '--out',
                 str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and 'all bounds: met by' in out
    for name in ('sweep.csv', 'sweep.json', 'sweep.md', 'summary.json',
                 'heatmap_rms_tracking_error_x1.png', 'worst_case_states.png'):
        assert os.path.isfile(tmp_path / name), name
    rows = read_csv(str(tmp_path / 'sweep.csv'))
    assert [(r['plant.Omega'], r['plant.k']) for r in rows] == [
        (1.0, 0.8), (1.0, 0.9), (1.1, 0.8), (1.1, 0.9)]
    assert rows[2]['rms_tracking_error.x1'] != rows[3]['rms_tracking_error.x1']


def test_sweep_error_is_a_value_error():
    with pytest.raises(SweepError):
        build_sweep('vdp_duffing', grids=['plant.k=1'], perturbs=[PERTURB], samples=2)
    with pytest.raises(SweepError, match='twice'):
        build_sweep('vdp_duffing', grids=['plant.k=1'], perturbs=['plant.k=5%'], samples=2)


def test_contact_is_an_error_row(monkeypatch):
    from mems_control.tools.sweep import cases
    from mems_control.tools.sweep.spec import Case

    def contact_run(p, ros):
        assert not ros and p['plant']['ros__parameters']['zeta'] == 0.1
        return ({'contact': True, 'stop_reason': 'contact', 'finite': True, 'ticks': 42,
                 'rms_tracking_error': {'x': 0.5}}, {'t': np.array([0.0, 0.041])})
    monkeypatch.setattr(cases, '_run', contact_run)
    monkeypatch.setattr(cases, 'warm_up', lambda params: None)
    sweep = build_sweep('microactuator', grids=['plant.zeta=0.1'], duration=0.01)
    row = cases.run_case(sweep.params, Case(0, {'plant.zeta': 0.1}))
    assert row['error'] == 'contact at t = 0.041'
    assert row['rms_tracking_error.x'] == 0.5 and row['ticks'] == 42
