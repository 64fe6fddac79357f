"""`mems compare`'s table: yes/no, the RMS window and measured states, a run stopped early."""
import json
from types import SimpleNamespace

from mems_control.tools.cli.compare import comparison_table, run_stop_reason, stopped_early


def _metrics(rms, contact=False, stop='duration', measured=('x1', 'x3')):
    return {'rms_tracking_error': {'x1': rms, 'x2': 2 * rms},
            'rms_estimation_error': {'x1': rms / 10, 'x2': rms / 5},
            'max_abs_voltage': 1.5, 'ticks': 4000, 'infeasible_ticks': 0,
            'rejected_inputs': 0, 'contact': contact, 'finite': True,
            'stop_reason': stop, 'rms_window': 'second half', 'measured': list(measured)}


def _row(text, name):
    return next(ln for ln in text.splitlines() if ln.startswith(name)).split()


def test_the_table_says_yes_no_and_over_what_the_rms_is():
    text, md = comparison_table([_metrics(0.1), _metrics(0.3, contact=True)], ['a', 'b'])
    assert 'True' not in text + md and 'False' not in text + md
    assert _row(text, 'contact') == ['contact', 'no', 'yes']
    assert '| contact | no | yes |' in md
    head = 'RMS errors over the second half of the run; measured: x1, x3'
    assert text.splitlines()[0] == head and md.splitlines()[0] == head
    assert _row(text, 'stop') == ['stop', 'duration', 'duration']
    assert 'WARNING' not in text and not stopped_early(_metrics(0.1))
    # runs that measure different states: a row says which, the heading does not
    text, _ = comparison_table([_metrics(0.1), _metrics(0.1, measured=('x1',))], ['a', 'b'])
    assert text.splitlines()[0] == 'RMS errors over the second half of the run'
    assert _row(text, 'measured') == ['measured', 'x1,', 'x3', 'x1']


def test_an_interrupted_run_is_marked(tmp_path):
    runs = [_metrics(0.1), _metrics(0.1, stop='interrupted')]
    text, md = comparison_table(runs, ['full', 'cut'])
    warnings = [ln for ln in text.splitlines() if ln.startswith('WARNING')]
    assert warnings == ['WARNING cut stopped before its duration (stop_reason interrupted): '
                        'its metrics and figures cover only what ran']
    assert '**cut stopped before its duration' in md
    assert stopped_early(runs[1]) and stopped_early(_metrics(0.1, stop='contact'))
    # the stop reason of a `mems run` folder is its metrics.json's
    (tmp_path / 'bag').mkdir()
    run = SimpleNamespace(bag=str(tmp_path / 'bag'))
    assert run_stop_reason(run) is None
    (tmp_path / 'metrics.json').write_text(json.dumps({'stop_reason': 'interrupted'}))
    assert run_stop_reason(run) == 'interrupted'
