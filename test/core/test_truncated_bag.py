"""`mems report` on truncated bags: what is missing is said, the rest is reported.

A synthetic loop run (200 samples of every loop topic, a chunk every 20 samples) is written by
the recorder's `BagWriter` (MCAP, no ROS), then damaged as a copy or a full disk would: its
metadata.yaml deleted, its MCAP file cut mid-file, both, or cut before the first whole chunk.
The report reads what is there, warns on stderr and exits 0; a bag with nothing readable exits
2 with the reason.
"""
import json
import os
import shutil

import numpy as np
import pytest

from mems_control.ros.bag_writer import BagWriter
from mems_control.tools.bag_io import BagError, read_run
from mems_control.tools.cli.main import main

TICKS, CHUNK = 200, 20
STATES = ('x1', 'x2', 'x3', 'x4')


@pytest.fixture(scope='module')
def store():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def joint_state(store, names, k, position=(), effort=()):
    types = store.types
    msg = types['sensor_msgs/msg/JointState'](
        types['std_msgs/msg/Header'](types['builtin_interfaces/msg/Time'](0, k * 10_000_000),
                                     ''),
        list(names), np.array(position, float), np.array([]), np.array(effort, float))
    return store.serialize_cdr(msg, 'sensor_msgs/msg/JointState')


@pytest.fixture(scope='module')
def whole(tmp_path_factory, store):
    """Write the synthetic run's bag (closed normally): its directory."""
    bag = tmp_path_factory.mktemp('truncated') / 'bag'
    writer = BagWriter(str(bag), 'mcap', store)
    writer.open()
    jt = 'sensor_msgs/msg/JointState'
    conns = {t: writer.add_connection(f'/{t}', jt) for t in (
        'measurement', 'true_state', 'state_estimate', 'setpoint', 'voltage_command')}
    for k in range(TICKS):
        x = (np.sin(0.01 * k), np.cos(0.01 * k), 0.5, 0.0)
        t = k * 10_000_000
        writer.write(conns['measurement'], t, joint_state(store, ('x1', 'x3'), k, x[::2]))
        writer.write(conns['true_state'], t, joint_state(store, STATES, k, x))
        writer.write(conns['state_estimate'], t, joint_state(store, STATES, k, x))
        writer.write(conns['setpoint'], t, joint_state(store, STATES, k, np.zeros(4)))
        writer.write(conns['voltage_command'], t + 1,
                     joint_state(store, ('voltage',), k, effort=(0.1 * k,)))
        if k % CHUNK == CHUNK - 1:
            writer.checkpoint()
    writer.close()
    return bag


def damaged(whole, tmp_path, keep=None, metadata=True):
    """Copy the bag; cut its MCAP file to `keep` of its size; drop metadata.yaml if asked."""
    bag = tmp_path / 'bag'
    shutil.copytree(whole, bag)
    mcap = bag / 'bag.mcap'
    if keep is not None:
        os.truncate(mcap, int(mcap.stat().st_size * keep))
    if not metadata:
        (bag / 'metadata.yaml').unlink()
    return bag


def report(bag, tmp_path, capsys):
    out = tmp_path / 'report'
    code = main(['report', str(bag), '--out', str(out)])
    captured = capsys.readouterr()
    return code, captured.err, out


def test_the_whole_bag_reports_without_warnings(whole, tmp_path, capsys):
    code, err, out = report(whole, tmp_path, capsys)
    assert code == 0 and 'warning' not in err, err
    metrics = json.loads((out / 'bag_metrics.json').read_text())
    assert metrics['ticks'] == TICKS and metrics['warnings'] == []


def test_a_bag_without_metadata_is_read_from_its_storage_file(whole, tmp_path, capsys):
    bag = damaged(whole, tmp_path, metadata=False)
    code, err, out = report(bag, tmp_path, capsys)
    assert code == 0, err
    assert 'warning:' in err and 'has no metadata.yaml: read bag.mcap alone' in err
    metrics = json.loads((out / 'bag_metrics.json').read_text())
    assert metrics['ticks'] == TICKS and len(metrics['warnings']) == 1


@pytest.mark.parametrize('metadata', [True, False])
def test_a_cut_mcap_file_is_read_up_to_the_cut(whole, tmp_path, capsys, metadata):
    bag = damaged(whole, tmp_path, keep=0.6, metadata=metadata)
    run = read_run(bag)
    ticks = run.t.size
    # whole chunks only, and the first ones: 0 < ticks < TICKS, a multiple of CHUNK
    assert 0 < ticks < TICKS and ticks % CHUNK == 0, ticks
    np.testing.assert_array_equal(run.u, 0.1 * np.arange(ticks))
    assert any('is cut short at byte' in w and 'the rest is lost' in w for w in run.warnings)
    if metadata:       # metadata.yaml says how much is missing, per topic
        assert any(f'/true_state {TICKS - ticks} of {TICKS}' in w for w in run.warnings)
    code, err, out = report(bag, tmp_path, capsys)
    assert code == 0, err
    assert 'warning:' in err and 'cut short' in err
    assert json.loads((out / 'bag_metrics.json').read_text())['ticks'] == ticks


def test_a_file_cut_before_its_first_chunk_exits_2_with_the_reason(whole, tmp_path, capsys):
    bag = damaged(whole, tmp_path, keep=0.02)
    code, err, _ = report(bag, tmp_path, capsys)
    assert code == 2
    assert 'cannot read bag' in err and 'no complete chunk before the cut' in err
    with pytest.raises(BagError):
        read_run(bag)


def test_garbage_is_not_salvaged(whole, tmp_path, capsys):
    bag = damaged(whole, tmp_path, keep=0.6, metadata=False)
    with open(bag / 'bag.mcap', 'r+b') as fh:
        fh.write(b'garbage!')
    code, err, _ = report(bag, tmp_path, capsys)
    assert code == 2 and 'not an MCAP file' in err, err
