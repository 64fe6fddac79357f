"""`LoopSession.run_until_finished` against `spin_until`: the same run, bit for bit.

`run_until_finished` is the executor's own dispatch loop on the plant's `finished_future`,
`spin_until` a Python `spin_once` loop: every callback runs in both; and a stop flag ends it
early with the loop still consistent.
"""
import numpy as np

from mems_control.tools.session import LoopSession, prepare_params


def _run(tmp_path, name, future_loop):
    params = prepare_params('vdp_duffing', duration=3.0)
    with LoopSession(params, str(tmp_path / f'{name}.yaml')) as s:
        s.start()
        if future_loop:
            s.run_until_finished(120.0)
        else:
            s.spin_until(lambda: s.plant.finished, 120.0)
        s.drain()
        metrics, data = s.metrics()
        reason = s.plant.finished_future.result()
    return metrics, data, reason


def test_future_dispatch_is_bit_identical_to_the_spin_once_loop(tmp_path):
    m_future, future, reason = _run(tmp_path, 'future', True)
    m_spin, spin, _ = _run(tmp_path, 'spin', False)
    assert reason == 'duration'
    assert m_future['ticks'] == m_spin['ticks'] == 300
    assert m_future['command_misses'] == 0 and m_future['rejected_inputs'] == 0
    for key in ('t', 'x', 'x_hat', 'x_d', 'u'):
        assert np.array_equal(future[key], spin[key]), key
    assert np.all(np.isfinite(future['u'])) and not np.all(future['u'] == 0.0)


class _StopAt:
    """A StopFlag stand-in that is set once the plant's simulated time reaches `t`."""

    def __init__(self, plant, t):
        self.plant, self.t = plant, t

    @property
    def set(self):
        return self.plant.sim.t >= self.t


def test_stop_flag_ends_run_until_finished_before_the_plant_finishes(tmp_path):
    params = prepare_params('vdp_duffing', duration=60.0)
    with LoopSession(params, str(tmp_path / 'p.yaml')) as s:
        s.start()
        progress = []
        s.run_until_finished(120.0, stop=_StopAt(s.plant, 0.5),
                             on_progress=lambda: progress.append(s.plant.sim.t))
        assert not s.plant.finished and not s.plant.finished_future.done()
        assert 0.5 <= s.plant.sim.t < 60.0
        assert progress and progress == sorted(progress)
        s.drain()
        metrics, _ = s.metrics()
    assert metrics['command_misses'] == 0 and metrics['rejected_inputs'] == 0
