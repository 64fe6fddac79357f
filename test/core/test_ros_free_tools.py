"""`mems run --offline`, `mems report` and `mems compare` where no ROS package can be imported.

Each runs through `mems_control.tools.cli.main.main` in a subprocess whose import hook refuses
rclpy and the message packages (the `run_blocked` fixture). The bags are written here with
rosbags alone (a synthetic run with known arrays), so the expected metrics are `run_metrics` of
those arrays.
"""
import json

import numpy as np
import pytest

from mems_control.loop.metrics import run_metrics
from mems_control.tools.offline import run_offline
from mems_control.tools.session import prepare_params

NAMES = ('x1', 'x2', 'x3', 'x4')
MEASURED = ('x1', 'x3')
TICKS = 200
DT_NS = 10_000_000


def _arrays(gain):
    """t, x, x_hat, x_d, u of a synthetic run: tracking error grows with `gain`."""
    t = np.arange(TICKS) * DT_NS * 1e-9
    x = np.stack([np.sin(t + i) for i in range(len(NAMES))], axis=1)
    x_d = (1.0 - gain) * x
    x_hat = x + 0.01 * np.cos(3.0 * t)[:, None] * np.arange(1, len(NAMES) + 1)
    u = gain * np.sin(2.0 * t)
    return t, x, x_hat, x_d, u


def _write_bag(path, gain):
    """Write a rosbag2 (MCAP) of the loop topics of `_arrays(gain)` and one /diagnostics."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    JointState = store.types['sensor_msgs/msg/JointState']
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    Array = store.types['diagnostic_msgs/msg/DiagnosticArray']
    Status = store.types['diagnostic_msgs/msg/DiagnosticStatus']
    KeyValue = store.types['diagnostic_msgs/msg/KeyValue']
    t, x, x_hat, x_d, u = _arrays(gain)
    empty = np.zeros(0)

    def joint(k, names, position=empty, effort=empty):
        stamp = Time(sec=k * DT_NS // 10**9, nanosec=k * DT_NS % 10**9)
        return JointState(Header(stamp, ''), list(names), np.asarray(position, float), empty,
                          np.asarray(effort, float))

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {topic: w.add_connection(topic, JointState.__msgtype__, typestore=store)
                 for topic in ('/measurement', '/true_state', '/state_estimate', '/setpoint',
                               '/voltage_command')}
        diag = w.add_connection('/diagnostics', Array.__msgtype__, typestore=store)
        for k in range(TICKS):
            msgs = {'/measurement': joint(k, MEASURED, x[k, [0, 2]]),
                    '/true_state': joint(k, NAMES, x[k]),
                    '/state_estimate': joint(k, NAMES, x_hat[k]),
                    '/setpoint': joint(k, NAMES, x_d[k]),
                    '/voltage_command': joint(k, ('voltage',), effort=[u[k]])}
            for topic, msg in msgs.items():
                w.write(conns[topic], k * DT_NS + 1,
                        store.serialize_cdr(msg, JointState.__msgtype__))
        status = [Status(0, '/plant: plant', 'duration', '', [
                      KeyValue('rejected_inputs', '2'), KeyValue('contact', 'False')]),
                  Status(0, '/controller: controller', 'ok', '', [
                      KeyValue('infeasible_ticks', '3'), KeyValue('rejected_inputs', '1')])]
        last = TICKS - 1
        arr = Array(Header(Time(sec=last * DT_NS // 10**9, nanosec=last * DT_NS % 10**9), ''),
                    status)
        w.write(diag, TICKS * DT_NS, store.serialize_cdr(arr, Array.__msgtype__))


def _expected(gain):
    t, x, x_hat, x_d, u = _arrays(gain)
    return run_metrics(NAMES, t, x, x_hat, x_d, u, infeasible_ticks=3, rejected_inputs=3)


CORE = ('rms_tracking_error', 'rms_estimation_error', 'max_abs_voltage', 'ticks', 'duration',
        'infeasible_ticks', 'rejected_inputs', 'contact', 'finite')


def _assert_metrics(got, want):
    for key in CORE:
        if isinstance(want[key], dict):
            assert got[key].keys() == want[key].keys(), key
            for nm in want[key]:
                assert got[key][nm] == pytest.approx(want[key][nm], rel=1e-12, abs=1e-15), key
        else:
            assert got[key] == pytest.approx(want[key], rel=1e-12), key


CODE = '''
import json, sys
from mems_control.tools.cli.main import main
runs, bag_a, bag_b, cmp_out = {args}
codes = [main(['run', 'vdp_duffing', '--offline', '--duration', '2', '--out', runs]),
         main(['report', bag_a]),
         main(['compare', bag_a, bag_b, '--out', cmp_out])]
blocked = sorted(m for m in sys.modules if m.partition('.')[0] in BLOCKED)
try:
    import rclpy  # noqa: F401
    refused = False
except ImportError:
    refused = True
print(json.dumps({{'codes': codes, 'ros_modules': blocked, 'rclpy_refused': refused}}))
'''


def test_offline_run_report_and_compare_need_no_ros(tmp_path, run_blocked):
    run_dir, cmp_dir = tmp_path / 'offline', tmp_path / 'compare'
    bag_a, bag_b = tmp_path / 'a' / 'bag', tmp_path / 'b' / 'bag'
    _write_bag(bag_a, 0.1)
    _write_bag(bag_b, 0.3)
    args = repr(tuple(str(p) for p in (run_dir, bag_a, bag_b, cmp_dir)))
    out = run_blocked(CODE.format(args=args), cwd=str(tmp_path))
    assert out == {'codes': [0, 0, 0], 'ros_modules': [], 'rclpy_refused': True}

    # the offline run folder: its metrics are those of the same loop run here
    metrics = json.loads((run_dir / 'metrics.json').read_text())
    want, _ = run_offline(prepare_params('vdp_duffing', duration=2.0))
    for key in CORE:
        assert metrics[key] == want[key], key
    assert metrics['ticks'] > 0 and metrics['finite']
    assert (run_dir / 'params.yaml').is_file() and not (run_dir / 'bag').exists()

    # the report of a bag: the metrics of its arrays, the figures beside the bag
    report = json.loads((tmp_path / 'a' / 'bag_report' / 'bag_metrics.json').read_text())
    _assert_metrics(report, _expected(0.1))
    assert report['stop_reason'] == 'duration'
    assert report['topic_counts']['/true_state'] == TICKS
    for name in ('states', 'control', 'estimation_error'):
        assert (tmp_path / 'a' / 'bag_report' / f'{name}.png').stat().st_size > 0

    # the comparison: one column per bag, each with its own metrics
    table = json.loads((cmp_dir / 'compare.json').read_text())
    assert len(table) == 2
    (lab_a, m_a), (lab_b, m_b) = table.items()
    _assert_metrics(m_a, _expected(0.1))
    _assert_metrics(m_b, _expected(0.3))
    assert m_b['rms_tracking_error']['x1'] > m_a['rms_tracking_error']['x1']
    assert f'| RMS tracking x1 | {m_a["rms_tracking_error"]["x1"]:.5f}' in (
        cmp_dir / 'compare.md').read_text()
    assert (cmp_dir / 'compare_tracking.png').stat().st_size > 0
