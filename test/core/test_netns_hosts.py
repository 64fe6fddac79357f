"""bench.hosts without ROS: the bit-for-bit comparison of two trajectories and the targets."""
import numpy as np

from mems_control.tools.bench.hosts import TRAJECTORY, identical
from mems_control.tools.bench.targets import hosts_targets


def _trajectory(seed=3, n=50):
    rng = np.random.default_rng(seed)
    out = {k: rng.standard_normal((n, 4)) for k in ('x', 'x_hat', 'x_d')}
    out.update(t=np.arange(n) * 0.01, u=rng.standard_normal(n),
               meas_ns=np.arange(n, dtype=np.int64) * 10_000_000,
               y=rng.standard_normal((n, 2)))
    return out


def test_identical_finds_a_one_bit_difference_in_any_array():
    a = _trajectory()
    assert identical(a, _trajectory()) == []
    for key in TRAJECTORY:
        b = _trajectory()
        flat = b[key].reshape(-1)
        flat[7] = np.nextafter(flat[7], np.inf) if flat.dtype.kind == 'f' else flat[7] + 1
        assert identical(a, b) == [key], key
    b = _trajectory()
    b['u'] = b['u'][:-1]                          # one tick fewer
    assert identical(a, b) == ['u']
    b = _trajectory()
    b['x'] = b['x'].astype(np.float32).astype(np.float64)   # close, not equal
    assert identical(a, b) == ['x']


def test_hosts_targets():
    assert hosts_targets(None) == {} and hosts_targets({'skipped': 'not root'}) == {}
    res = {'realtime': {'in_time_fraction': 0.995}, 'lockstep': {'equal': True}}
    out = hosts_targets(res)
    assert out['hosts_realtime_500hz_in_time'] == {'value': 0.995, 'target': 0.99,
                                                   'met': True}
    assert out['hosts_lockstep_equal']['met'] is True
    res = {'realtime': {'in_time_fraction': 0.98}, 'lockstep': {'equal': False}}
    out = hosts_targets(res)
    assert not out['hosts_realtime_500hz_in_time']['met']
    assert not out['hosts_lockstep_equal']['met']
    out = hosts_targets({'error': 'lockstep run failed'})     # a failed run: loudly not met
    assert set(out) == {'hosts_realtime_500hz_in_time', 'hosts_lockstep_equal'}
    assert not any(v['met'] for v in out.values())


def test_lockstep_run_raises_on_a_bag_still_incomplete_after_its_attempts(monkeypatch, tmp_path):
    """Sample 0 stalls are made again; an incomplete bag is an error naming it, not a return."""
    import pytest

    from mems_control.tools.bench import hosts
    runs = []

    def once(bag, *args):
        runs.append(bag)
        (tmp_path / 'bag').mkdir(exist_ok=True)
        stalled = len(runs) == 1                   # the first: sample 0 got no command
        return stalled, {'plant': 0}, {'plant': hosts.SAMPLE_0 + 'within 10.0 s' if stalled
                                       else 'finished'}
    monkeypatch.setattr(hosts, '_lockstep_once', once)
    monkeypatch.setattr(hosts, 'complete', lambda bag: False)
    with pytest.raises(RuntimeError, match='the bag lacks messages of the loop.*attempt 2'):
        hosts.lockstep_run(str(tmp_path / 'bag'), 1.0, 11, 21)
    assert len(runs) == 2
    monkeypatch.setattr(hosts, 'complete', lambda bag: True)
    runs.clear()
    assert hosts.lockstep_run(str(tmp_path / 'bag'), 1.0, 11, 21)['attempts'] == 2
