"""The run summary table and the per-step figures of a staircase, from synthetic arrays.

The arrays are built so that every figure has a closed form: a tracking error of constant
magnitude c over a window has RMS c; an output that exceeds its new level by e once has
overshoot e/|Δ|.
"""
import json
import math
import re

import numpy as np
import pytest

from mems_control.loop.actuator_loop import step_metrics as actuator_step_metrics
from mems_control.loop.metrics import (run_metrics, staircase_from_values, staircase_of,
                                       step_metrics)
from mems_control.numerics.reference_filter import reference_from_params
from mems_control.tools.summary import format_summary, yes_no

VDP = ('x1', 'x2', 'x3', 'x4')
DT = 0.01


def _vdp_metrics():
    """Return metrics of x − x_d = ±c_i, x − x̂ = ±e_i (sign alternating): RMS c_i, e_i."""
    t = np.arange(1000) * DT
    sign = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)[:, None]
    c, e = np.array([1e-3, 2e-3, 3e-3, 4e-3]), np.array([5e-4, 6e-4, 7e-4, 8e-4])
    x = np.stack([np.sin(t + i) for i in range(4)], axis=1)
    x_d, x_hat = x - sign * c, x - sign * e
    m = run_metrics(VDP, t, x, x_hat, x_d, 2.0 * np.sin(t), infeasible_ticks=0,
                    contact=False, measured=('x1', 'x3'),
                    extra={'stop_reason': 'duration', 'mode': 'offline',
                           'steps_per_second': 5000.0})
    return m, c, e


def test_vdp_summary_says_window_measured_states_and_yes_no():
    m, c, e = _vdp_metrics()
    for i, nm in enumerate(VDP):
        assert m['rms_tracking_error'][nm] == pytest.approx(c[i], rel=1e-12)
        assert m['rms_estimation_error'][nm] == pytest.approx(e[i], rel=1e-12)
    assert m['measured'] == ['x1', 'x3'] and m['rms_window'] == 'second half'
    assert 'steps' not in m           # no staircase: no per-step rows
    text = format_summary(m, '/tmp/run')
    assert 'second half' in text and 'measured: x1, x3' in text
    assert 'True' not in text and 'False' not in text
    assert 'contact no' in text and 'finite yes' in text and 'staircase' not in text
    rows = {ln.split()[0]: ln.split() for ln in text.splitlines()
            if ln.split() and ln.split()[0] in VDP}
    assert [rows[nm][1] for nm in VDP] == ['yes', 'no', 'yes', 'no']
    for i, nm in enumerate(VDP):
        assert float(rows[nm][2]) == pytest.approx(c[i], abs=5e-6)   # printed to 5 decimals
        assert float(rows[nm][3]) == pytest.approx(e[i], abs=5e-6)
    assert 'run folder: /tmp/run' in text


def test_yes_no():
    assert [yes_no(v) for v in (True, False, np.bool_(True), None, 0, 1)] == \
        ['yes', 'no', 'yes', '?', 'no', 'yes']


LEVELS, STEP = [0.2, 0.5, 0.3], 10.0
STEADY = [1e-3, 2e-4, 3e-5]          # |x − x_d| over the second half of each step
PEAK = [0.01, 0.006, 0.004]          # one-sample excess past the new level, first half


def _staircase_arrays(duration=30.0):
    """x_d the staircase, x = x_d ± STEADY[i] in step i and one peak past each level."""
    t = np.arange(int(round(duration / DT))) * DT
    x_d = np.zeros((t.size, 3))
    x = np.zeros((t.size, 3))
    sign = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    prev = 0.0
    for i, lev in enumerate(LEVELS):
        m = (t >= i * STEP - 1e-9) & (t < (i + 1) * STEP - 1e-9)
        x_d[m, 0] = lev
        x[m, 0] = lev + sign[m] * STEADY[i]
        k = np.flatnonzero(m)
        if k.size:
            x[k[100], 0] = lev + np.sign(lev - prev) * PEAK[i]   # τ = 1 into the step
        prev = lev
    return t, x, x_d


def _closed_forms():
    deltas = np.diff([0.0] + LEVELS)
    return STEADY, [p / abs(d) for p, d in zip(PEAK, deltas)]


def test_step_metrics_equal_closed_forms():
    t, x, x_d = _staircase_arrays()
    spec = staircase_from_values({'staircase.levels': LEVELS, 'staircase.step_time': STEP})
    assert spec == {'times': [0.0, 10.0, 20.0], 'levels': LEVELS, 'end': 30.0, 'y0': 0.0}
    steps = step_metrics(t, x[:, 0], x_d[:, 0], spec)
    rms, osh = _closed_forms()
    assert [s['level'] for s in steps] == LEVELS
    assert [s['steady_rms'] for s in steps] == pytest.approx(rms, rel=1e-9)
    assert [s['overshoot'] for s in steps] == pytest.approx(osh, rel=1e-9)
    assert [s['overshoot_abs'] for s in steps] == pytest.approx(PEAK, rel=1e-9)
    assert all(s['complete'] for s in steps)
    # the microactuator grid's function is the same one
    out = {'t': t, 'x': x, 'x_d': x_d}
    assert actuator_step_metrics(out, LEVELS, STEP) == steps


def test_an_unfinished_step_is_marked_and_has_no_steady_figure():
    t, x, x_d = _staircase_arrays(duration=24.0)       # the third step stops before its half
    spec = staircase_from_values({'staircase.levels': LEVELS, 'staircase.step_time': STEP})
    steps = step_metrics(t, x[:, 0], x_d[:, 0], spec)
    assert [s['complete'] for s in steps] == [True, True, False]
    assert math.isnan(steps[2]['steady_rms'])


def test_staircase_of_a_controller_reference():
    class Stub:
        reference = reference_from_params([0.2, 0.5, 0.7], 30.0, 1.0, 0.1)
    assert staircase_of(Stub()) == {'times': [0.0, 30.0, 60.0], 'levels': [0.2, 0.5, 0.7],
                                    'end': 90.0, 'y0': 0.1}
    assert staircase_of(object()) is None

    class One:
        reference = reference_from_params([0.4], 30.0)
    assert staircase_of(One()) is None


def test_microactuator_summary_reproduces_the_per_step_table():
    t, x, x_d = _staircase_arrays()
    spec = staircase_from_values({'staircase.levels': LEVELS, 'staircase.step_time': STEP})
    m = run_metrics(('x', 'v', 'q'), t, x, x, x_d, np.ones(t.size), measured=('x',),
                    staircase=spec, contact=False, extra={'stop_reason': 'duration'})
    json.dumps(m)                                          # metrics.json can hold it
    assert len(m['steps']) == 3
    text = format_summary(m)
    assert 'measured: x' in text and 'second half of each step' in text
    assert 'True' not in text and 'False' not in text
    rows = [ln.split() for ln in text.splitlines() if re.match(r'^[123] ', ln)]
    rms, osh = _closed_forms()
    assert [float(r[1]) for r in rows] == LEVELS
    assert [float(r[4]) for r in rows] == pytest.approx(rms, rel=5e-3)   # 3 digits printed
    assert [float(r[5]) for r in rows] == pytest.approx(osh, abs=5e-4)   # 3 decimals
    assert [r[6] for r in rows] == ['yes', 'yes', 'yes']


def test_offline_microactuator_metrics_carry_steps_and_measured():
    from mems_control.tools.offline import run_offline
    from mems_control.tools.session import prepare_params
    params = prepare_params('microactuator', duration=1.2, overrides=[
        'controller.staircase.step_time=0.4', 'estimator.staircase.step_time=0.4'])
    m, _ = run_offline(params)
    assert m['measured'] == ['x']
    got = [v for s in m['steps'] for v in (s['start'], s['end'], s['level'])]
    assert got == pytest.approx([0.0, 0.4, 0.2, 0.4, 0.8, 0.5, 0.8, 1.2, 0.7], abs=1e-12)
    assert all(s['complete'] for s in m['steps'])
