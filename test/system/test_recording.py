"""Recording of runs (rosbag2 bags), reports, offline replay and comparison.

One short lockstep run (2 time units) is recorded once for the module; a second one (LQR) for
the comparison. The recorder also runs as a subprocess to be killed (SIGKILL, SIGTERM).
"""
import json
import os
import shutil
import signal
import struct
import time
from unittest import mock

import numpy as np
import pytest
import yaml

from mems_control.ros import fast_io
from mems_control.tools.bag_io import BagError, bag_metrics, read_run
from mems_control.tools.cli.main import main
from mems_control.tools.cli.replay import build_estimator, estimator_section, replay, score
from mems_control.tools.report import DPI, FIGSIZE, build_figures, write_report
from mems_control.tools.session import BAG_DIR, LoopSession, prepare_params, run_closed_loop

DURATION = 2.0
# the run lasts well under a second of wall time: sample the diagnostics often enough
DENSE_DIAGNOSTICS = ['*.diagnostics_period=0.05', 'controller.rho_min_period=0.05']
CORE_KEYS = ('rms_tracking_error', 'rms_estimation_error', 'max_abs_voltage', 'ticks',
             'duration', 'infeasible_ticks', 'rejected_inputs', 'contact', 'finite')
PNG_SIZE = (int(FIGSIZE[0] * DPI), int(FIGSIZE[1] * DPI))


def _counted(publish, counts, topic):
    def counted(msg):
        counts[topic] = counts.get(topic, 0) + 1
        return publish(msg)
    return counted


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record a lockstep run: (run folder, live metrics, collector arrays, published counts)."""
    run_dir = tmp_path_factory.mktemp('hinf')
    params = prepare_params('vdp_duffing', duration=DURATION, overrides=DENSE_DIAGNOSTICS)
    published = {}
    bind = fast_io.publish_function     # the loop topics: counted as the nodes bind them
    with mock.patch.object(fast_io, 'publish_function',
                           lambda pub: _counted(bind(pub), published, pub.topic_name)), \
            LoopSession(params, str(run_dir / 'params.yaml'),
                        bag_path=str(run_dir / BAG_DIR)) as s:
        for nd in (s.plant, s.estimator, s.controller):
            nd.pub_diag.publish = _counted(nd.pub_diag.publish, published, '/diagnostics')
        s.start()
        s.spin_until(lambda: s.plant.finished, 120)
        s.drain()
        s.finish_recording()
        assert s.recorder.write_errors == 0
        recorded_counts = s.recorder.counts()
        metrics, data = s.metrics()
    assert recorded_counts == published
    return run_dir, metrics, data, published


def _read_all(bag):
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        return {c.topic: c.msgcount for c in reader.connections}, [
            (c.topic, c.msgtype, raw) for c, _, raw in reader.messages()]


def test_bag_opens_with_rosbags_and_mcap_with_the_published_counts(recorded):
    run_dir, _, _, published = recorded
    bag = run_dir / BAG_DIR
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert {k: t['message_count'] for k, t in topics.items()} == published
    qos = topics['/measurement']['topic_metadata']['offered_qos_profiles']
    assert qos and qos[0]['reliability'] == 'reliable' and qos[0]['durability'] == 'volatile'
    # one profile per /diagnostics publisher the graph lists: the three loop nodes (and, for
    # a moment, any participant of an earlier test in this process that discovery still
    # lists: seen as 6 in long runs)
    assert len(topics['/diagnostics']['topic_metadata']['offered_qos_profiles']) >= 3
    assert topics['/clock']['topic_metadata']['type'] == 'rosgraph_msgs/msg/Clock'

    counts, msgs = _read_all(bag)
    assert counts == published
    assert {t: sum(1 for m in msgs if m[0] == t) for t in counts} == published

    from mcap.reader import make_reader
    with open(bag / 'bag.mcap', 'rb') as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == sum(published.values())
        by_topic = {}
        for _, channel, _ in reader.iter_messages():
            by_topic[channel.topic] = by_topic.get(channel.topic, 0) + 1
    assert by_topic == published


def test_decoded_values_equal_the_in_memory_trajectory(recorded):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    run_dir, _, data, _ = recorded
    run = read_run(run_dir)
    assert run.names == ('x1', 'x2', 'x3', 'x4') and run.measured == ('x1', 'x3')
    for key in ('t', 'x', 'x_hat', 'x_d', 'u'):
        assert np.array_equal(run.arrays()[key], data[key], equal_nan=True), key
    assert data['t'].size == int(round(DURATION / 0.01))
    # the stored bytes are the CDR rclpy produced: rclpy decodes them to the same values
    _, msgs = _read_all(run_dir / BAG_DIR)
    raw = [m[2] for m in msgs if m[0] == '/true_state']
    x = np.array([deserialize_message(r, JointState).position for r in raw])
    np.testing.assert_array_equal(x, data['x'])


def test_the_bulk_joint_state_decoder_equals_rosbags(recorded):
    from rosbags.typesys import Stores, get_typestore
    from mems_control.tools.bag_io import decode_joint_states
    store = get_typestore(Stores.ROS2_JAZZY)
    _, msgs = _read_all(recorded[0] / BAG_DIR)
    for topic in ('/measurement', '/voltage_command', '/true_state'):
        raws = [bytes(r) for t, _, r in msgs if t == topic]
        ref = [store.deserialize_cdr(r, 'sensor_msgs/msg/JointState') for r in raws]
        # a big-endian message and one with other names break the common layout
        odd = ref[0].__class__(ref[0].header, ['a', 'bb'], np.array([1.5, -2.0]),
                               np.array([]), np.array([7.0]))
        raws += [bytes(store.serialize_cdr(ref[1], 'sensor_msgs/msg/JointState',
                                           little_endian=False)),
                 bytes(store.serialize_cdr(odd, 'sensor_msgs/msg/JointState'))]
        ref += [ref[1], odd]
        for layout_ok in (raws[:-2], raws):
            got = decode_joint_states(layout_ok, store)
            assert len(got) == len(layout_ok)
            for g, r in zip(got, ref):
                assert g.name == tuple(r.name)
                assert g.stamp_ns == r.header.stamp.sec * 10**9 + r.header.stamp.nanosec
                for f in ('position', 'velocity', 'effort'):
                    np.testing.assert_array_equal(getattr(g, f), getattr(r, f))


def test_metrics_from_the_bag_equal_the_live_metrics(recorded):
    run_dir, live, _, _ = recorded
    from_bag = bag_metrics(read_run(run_dir))
    for key in CORE_KEYS:
        assert from_bag[key] == live[key], key
    assert from_bag['stop_reason'] == 'duration'


def _png_size(path):
    with open(path, 'rb') as fh:
        head = fh.read(24)
    assert head[:8] == b'\x89PNG\r\n\x1a\n' and head[12:16] == b'IHDR', path
    return struct.unpack('>II', head[16:24])


def test_figures_are_pngs_of_the_expected_size_and_plot_the_data(recorded, tmp_path):
    run_dir, _, data, _ = recorded
    metrics, paths = write_report(run_dir, str(tmp_path))
    names = {os.path.basename(p) for p in paths}
    assert {'states.png', 'control.png', 'estimation_error.png', 'riccati.png',
            'bag_metrics.json'} <= names
    for p in paths:
        if p.endswith('.png'):
            assert _png_size(p) == PNG_SIZE
            assert 10_000 < os.path.getsize(p) < 300_000
    figs = build_figures(read_run(run_dir))
    ax_x1, ax_x2 = figs['states'].axes[:2]
    lines = {ln.get_label(): ln for ln in ax_x2.get_lines()}
    np.testing.assert_array_equal(lines['true'].get_xdata(), data['t'])
    np.testing.assert_array_equal(lines['true'].get_ydata(), data['x'][:, 1])
    np.testing.assert_array_equal(lines['setpoint'].get_ydata(), data['x_d'][:, 1])
    np.testing.assert_array_equal(lines['estimate'].get_ydata(), data['x_hat'][:, 1])
    assert lines['true'].get_color() == 'tab:blue' and lines['setpoint'].get_color() == 'tab:red'
    assert lines['estimate'].get_color() == 'tab:green'
    assert 'τ' in ax_x2.get_xlabel() or 'τ' in figs['states'].axes[-1].get_xlabel()
    err = figs['estimation_error'].axes[0].get_lines()[0].get_ydata()   # x2: unmeasured
    np.testing.assert_array_equal(err, data['x'][:, 1] - data['x_hat'][:, 1])
    u = figs['control'].axes[0].get_lines()[0].get_ydata()
    np.testing.assert_array_equal(u, data['u'])
    rho_min_line = figs['riccati'].axes[1].get_lines()[0]
    assert rho_min_line.get_label().startswith('ρ_min')
    assert np.isfinite(rho_min_line.get_ydata()).sum() >= 2


def test_replay_with_the_runs_parameters_reproduces_the_recorded_estimate(recorded, tmp_path):
    run_dir, _, _, _ = recorded
    run = read_run(run_dir)
    section, source = estimator_section(run)
    assert 'params.yaml' in source
    est, names, measured, output = build_estimator(section)
    # the device's states first, then what the default filter estimates beyond them (its
    # model's parameters)
    assert names[:len(run.names)] == run.names
    result = replay(run, est, measured, names, output)
    s = score(run, result)
    assert s['steps'] == len(run.meas_ns) and result['failures'] == 0
    assert s['max_abs_diff_to_recorded'] <= 1e-12
    live = bag_metrics(run)['rms_estimation_error']
    for nm in run.names:
        assert s['rms_replay'][nm] == pytest.approx(live[nm], rel=1e-9, abs=1e-15)
    # the command line; θ = 0 (the EKF of the same model) gives another estimate
    out = tmp_path / 'theta0.json'
    assert main(['replay', str(run_dir), '--set', 'estimator.theta=0', '--json', str(out),
                 '--out', str(tmp_path)]) == 0
    res = json.loads(out.read_text())
    assert res['estimator']['theta'] == 0 and res['max_abs_diff_to_recorded'] > 1e-9
    assert _png_size(tmp_path / 'replay_estimation_error.png') == PNG_SIZE
    assert main(['replay', str(run_dir), '--method', 'ekf', '--set', 'theta=0']) == 0


def test_replay_refuses_bad_parameters(recorded, capsys):
    run_dir = str(recorded[0])
    assert main(['replay', run_dir, '--set', 'estimator.thta=1']) == 2
    assert 'unknown parameter' in capsys.readouterr().err
    assert main(['replay', run_dir, '--set', 'controller.rho=3']) == 2
    assert 'estimator only' in capsys.readouterr().err
    assert main(['replay', run_dir, '--method', 'nope']) == 2
    assert 'nope' in capsys.readouterr().err


@pytest.fixture(scope='module')
def lqr_run(tmp_path_factory):
    """Run the same scenario under LQR through `run_closed_loop` (bag and figures included)."""
    lqr_dir = tmp_path_factory.mktemp('lqr')
    params = prepare_params('vdp_duffing', duration=DURATION,
                            overrides=['controller.method=lqr', *DENSE_DIAGNOSTICS])
    metrics, _ = run_closed_loop(params, str(lqr_dir), quiet=True)
    return lqr_dir, metrics


def test_compare_puts_hinf_and_lqr_side_by_side(recorded, lqr_run, tmp_path, capsys):
    run_dir = recorded[0]
    lqr_dir, metrics = lqr_run
    assert (lqr_dir / BAG_DIR / 'metadata.yaml').is_file()
    assert _png_size(lqr_dir / 'states.png') == PNG_SIZE            # `mems run` draws them
    assert json.loads((lqr_dir / 'bag_metrics.json').read_text())['ticks'] == metrics['ticks']
    out = tmp_path / 'cmp'
    assert main(['compare', str(run_dir), str(lqr_dir), '--out', str(out)]) == 0
    table = capsys.readouterr().out
    assert 'controller.method=hinf' in table and 'controller.method=lqr' in table
    assert 'RMS tracking x1' in table
    data = json.loads((out / 'compare.json').read_text())
    assert set(data) == {'controller.method=hinf', 'controller.method=lqr'}
    assert data['controller.method=lqr']['rms_tracking_error'] == metrics['rms_tracking_error']
    for name in ('compare_tracking', 'compare_estimation', 'compare_control'):
        assert _png_size(out / f'{name}.png') == PNG_SIZE
    assert '| RMS tracking x1 |' in (out / 'compare.md').read_text()


# -- the recorder as a process ----------------------------------------------------------------
def _recorder(node_process, ros_args, bag, storage, namespace='/dev7'):
    return node_process('mems_control.ros.recorder_node', *ros_args(
        params={'output': bag, 'storage': storage, 'flush_period': 0.2,
                'topics': ['measurement', 'true_state', '/clock']},
        remaps={'__ns': namespace}), name='recorder')


class _Publisher:
    """A publisher of measurement, true_state (in /dev7) and /clock in the test process."""

    def __init__(self):
        import rclpy
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        from mems_control.ros.ros_io import loop_qos
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = Node('feeder', namespace='/dev7', context=self.ctx)
        self.JointState, self.Clock = JointState, Clock
        qos = loop_qos(depth=2000)     # a burst: keep-last 10 would drop unacknowledged ones
        self.meas = self.node.create_publisher(JointState, 'measurement', qos)
        self.true = self.node.create_publisher(JointState, 'true_state', qos)
        self.clock = self.node.create_publisher(Clock, '/clock', qos)
        self.sent = 0

    def wait_connected(self, proc, wall=30.0):
        t0 = time.monotonic()
        while not all(p.get_subscription_count() >= 1 for p in (self.meas, self.true, self.clock)):
            assert proc.running, proc.describe()
            assert time.monotonic() - t0 < wall, 'the recorder did not connect'
            time.sleep(0.05)

    def publish(self, count):
        from mems_control.ros.ros_io import joint_state, ns_to_stamp
        for _ in range(count):
            k = self.sent
            t_ns = k * 10_000_000
            self.meas.publish(joint_state(('x1', 'x3'), t_ns, (0.001 * k, -0.5 * k)))
            self.true.publish(joint_state(('x1', 'x2', 'x3', 'x4'), t_ns, (k, k + 0.25, 2, 3)))
            self.clock.publish(self.Clock(clock=ns_to_stamp(t_ns)))
            self.sent += 1
            if k % 50 == 49:
                time.sleep(0.01)

    def close(self):
        import rclpy
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _metadata_count(bag):
    try:
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
        return meta['rosbag2_bagfile_information']['message_count']
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return -1


def _wait_count(bag, proc, count, wall=120.0):
    """Wait until the bag's metadata counts `count` messages (a generous bound on it)."""
    t0 = time.monotonic()
    while _metadata_count(bag) < count:
        assert proc.running, proc.describe()
        assert time.monotonic() - t0 < wall, f'the bag never held {count} messages'
        time.sleep(0.05)


def _check_prefix(bag, at_least):
    """Check the bag reads with rosbags; its messages are the first ones published, in order."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    counts, msgs = _read_all(bag)
    assert set(counts) == {'/dev7/measurement', '/dev7/true_state', '/clock'}
    meas = [store.deserialize_cdr(r, t) for top, t, r in msgs if top == '/dev7/measurement']
    assert len(meas) >= at_least
    for k, m in enumerate(meas):
        assert m.header.stamp.nanosec == (k * 10_000_000) % 1_000_000_000
        assert list(m.position) == [0.001 * k, -0.5 * k]
    return counts, len(msgs)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigkill_leaves_a_bag_readable_up_to_the_last_chunk(tmp_path, storage, node_process,
                                                            ros_args):
    bag = tmp_path / 'killed'
    proc = _recorder(node_process, ros_args, bag, storage)
    feeder = _Publisher()
    try:
        feeder.wait_connected(proc)
        feeder.publish(300)
        _wait_count(bag, proc, 900)
        feeder.publish(100)                 # some of these are still in memory: lost
        proc.kill()
    finally:
        proc.close()
        feeder.close()
    counts, total = _check_prefix(bag, 300)
    assert 900 <= total <= 1200
    if storage == 'mcap':
        from mcap.reader import make_reader
        with open(bag / 'killed.mcap', 'rb') as fh:
            assert sum(1 for _ in make_reader(fh).iter_messages()) == total
    assert main(['report', str(bag)]) == 2       # readable, but not a loop run


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_sigterm_closes_the_bag_completely(tmp_path, storage, node_process, ros_args):
    bag = tmp_path / 'stopped'
    proc = _recorder(node_process, ros_args, bag, storage)
    feeder = _Publisher()
    try:
        feeder.wait_connected(proc)
        feeder.publish(250)
        _wait_count(bag, proc, 750)
        proc.stop(signal.SIGTERM)
    finally:
        proc.close()
        feeder.close()
    proc.assert_clean_exit()
    assert 'closed: 750 messages' in proc.stderr(), proc.describe()
    counts, total = _check_prefix(bag, 250)
    assert counts == {'/dev7/measurement': 250, '/dev7/true_state': 250, '/clock': 250}
    if storage == 'mcap':
        from mcap.reader import make_reader
        with open(bag / 'stopped.mcap', 'rb') as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None and summary.statistics.message_count == 750
    else:
        assert not (bag / 'stopped.db3-wal').exists()


# -- bad input ----------------------------------------------------------------------------------
def _partial_bag(path):
    """Write a valid bag with only a measurement topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    JointState = store.types['sensor_msgs/msg/JointState']
    Header, Time = store.types['std_msgs/msg/Header'], store.types['builtin_interfaces/msg/Time']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/measurement', JointState.__msgtype__, typestore=store)
        msg = JointState(Header(Time(0, 0), ''), ['x1'], np.array([1.0]), np.array([]),
                         np.array([]))
        w.write(conn, 1, store.serialize_cdr(msg, JointState.__msgtype__))


def test_bad_input_gives_a_clear_error_and_a_nonzero_exit(recorded, tmp_path, capsys):
    _partial_bag(tmp_path / 'partial')
    assert main(['report', str(tmp_path / 'partial')]) == 2
    assert 'lacks the topic(s) /true_state' in capsys.readouterr().err

    corrupt = tmp_path / 'corrupt'
    shutil.copytree(recorded[0] / BAG_DIR, corrupt)
    with open(corrupt / 'bag.mcap', 'r+b') as fh:
        fh.seek(0)
        fh.write(b'not an mcap file at all')
    assert main(['report', str(corrupt)]) == 2
    assert 'cannot read bag' in capsys.readouterr().err

    garbled = tmp_path / 'garbled'
    shutil.copytree(recorded[0] / BAG_DIR, garbled)
    (garbled / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    assert main(['report', str(garbled)]) == 2
    assert 'cannot read bag' in capsys.readouterr().err

    plain = tmp_path / 'plain'
    plain.mkdir()
    (plain / 'notes.txt').write_text('hello')
    for argv in (['report', str(plain)], ['replay', str(plain)],
                 ['compare', str(plain), str(recorded[0])]):
        assert main(argv) == 2
        assert 'is not a bag' in capsys.readouterr().err
    assert main(['report', str(tmp_path / 'missing')]) == 2
    assert 'no such file' in capsys.readouterr().err
    with pytest.raises(BagError):
        read_run(tmp_path / 'partial')


def test_a_run_folder_with_a_bag_is_never_overwritten(recorded):
    params = prepare_params('vdp_duffing', duration=0.1)
    with pytest.raises(ValueError, match='holds a recorded run already'):
        run_closed_loop(params, str(recorded[0]), quiet=True)
