"""A recorded run read back from a rosbag2 bag into per-tick arrays (no rclpy).

Works on the bags of `mems_recorder` / `mems run` and on those of `ros2 bag record` (MCAP or
sqlite3): messages are decoded from their CDR bytes by rosbags' Jazzy typestore. The arrays
are aligned exactly as `RunCollector.arrays()` aligns them — one row per stamp that has a
`voltage_command`, the other topics picked by header stamp (NaN where one is missing) — so
`bag_metrics` gives the numbers `mems run` computes live.

State names are read from the `true_state` messages, the measured names from `measurement`:
nothing here depends on the device.
"""
import dataclasses
import os
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from mems_control.config.files import node_parameters
from mems_control.loop.metrics import run_metrics

NS_PER_S = 1_000_000_000
JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
# Loop topic -> (field read, names): None names = the state names.
STATE_TOPICS = ('true_state', 'state_estimate', 'setpoint')
REQUIRED_TOPICS = ('true_state', 'state_estimate', 'setpoint', 'voltage_command')
COMMAND_NAME = 'voltage'


class BagError(ValueError):
    """A path that is not a readable bag of a run, with the reason."""


@dataclasses.dataclass
class Diagnostic:
    """One DiagnosticStatus: stamp (ns, header of its array), node status name, values."""

    stamp_ns: int
    name: str
    level: int
    message: str
    values: dict

    @property
    def component(self):
        """'controller' of '/dev1/controller: controller'."""
        return self.name.rpartition(': ')[2]


@dataclasses.dataclass
class RunData:
    """A run read from a bag. `t, x, x_hat, x_d, u` as `RunCollector.arrays()`."""

    bag: str
    namespace: str
    names: tuple
    measured: tuple
    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    x_d: np.ndarray
    u: np.ndarray
    t_meas: np.ndarray          # measurement stamps (s), sorted
    y: np.ndarray               # measurements, len(t_meas) × len(measured)
    meas_ns: np.ndarray         # the same stamps in ns (exact)
    commands: dict              # stamp ns -> u
    estimates: dict             # stamp ns -> recorded x_hat
    truth: dict                 # stamp ns -> true x
    diagnostics: list           # [Diagnostic] of this namespace's nodes, in bag order
    counts: dict                # topic -> messages in the bag
    params: dict = None         # params.yaml of the run folder, if there is one

    def arrays(self):
        return {'t': self.t, 'x': self.x, 'x_hat': self.x_hat, 'x_d': self.x_d, 'u': self.u}

    def unmeasured(self):
        """Return the indices of the unmeasured states (all of them if every state is measured)."""
        idx = [i for i, nm in enumerate(self.names) if nm not in self.measured]
        return idx or list(range(len(self.names)))

    def diag_series(self, key, component=None):
        """(t in s, float values) of diagnostic value `key` (from `component` only)."""
        t, v = [], []
        for d in self.diagnostics:
            if key in d.values and (component is None or d.component == component):
                try:
                    val = float(d.values[key])
                except ValueError:
                    continue
                t.append(d.stamp_ns / NS_PER_S)
                v.append(val)
        return np.array(t), np.array(v)

    def last_values(self):
        """{component: values of its last status}."""
        out = {}
        for d in self.diagnostics:
            out[d.component] = d.values
        return out

    def param(self, node, name, default=None):
        try:
            return node_parameters(self.params, node)[0].get(name, default)
        except (AttributeError, TypeError, KeyError):
            return default


def find_bag(path):
    """Return the bag directory (or storage file) of `path`: a bag, or a run folder holding one."""
    p = Path(path)
    if not p.exists():
        raise BagError(f'{path}: no such file or directory')
    if p.is_file():
        if p.suffix in ('.mcap', '.db3'):
            return p
        raise BagError(f'{path} is not a bag: expected a rosbag2 directory (with metadata.yaml),'
                       ' a run folder holding one, or an .mcap/.db3 file')
    if (p / 'metadata.yaml').is_file():
        return p
    inner = sorted(d for d in p.iterdir() if d.is_dir() and (d / 'metadata.yaml').is_file())
    if len(inner) == 1:
        return inner[0]
    if len(inner) > 1:
        names = ', '.join(d.name for d in inner)
        raise BagError(f'{path} holds several bags ({names}): name one')
    raise BagError(f'{path} is not a bag: no metadata.yaml in it nor in a sub-folder '
                   '(a rosbag2 directory or a `mems run` folder was expected)')


def run_params(bag_path):
    """params.yaml of the run folder around `bag_path` (or in it), else None."""
    bag = Path(bag_path)
    base = bag.parent if bag.is_file() else bag
    for cand in (base / 'params.yaml', base.parent / 'params.yaml'):
        if cand.is_file():
            with open(cand, encoding='utf-8') as fh:
                data = yaml.safe_load(fh)
            return data if isinstance(data, dict) else None
    return None


class JointStateData(NamedTuple):
    """The fields of a sensor_msgs/msg/JointState the loop uses."""

    stamp_ns: int
    name: tuple
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iII')
_EMPTY = np.zeros(0)


def _parse_joint_state_le(raw):
    """Parse little-endian CDR bytes by hand into (JointStateData, layout).

    XCDR1, alignment counted from byte 4. `layout`: the byte ranges that hold no value
    (encapsulation, frame_id, names, sequence lengths) and the (offset, count) of the three
    arrays. Raises on anything unexpected (the caller falls back to rosbags).
    """
    buf = bytes(raw)
    if buf[:2] != b'\x00\x01':
        raise ValueError('not little-endian CDR')
    sec, nsec, flen = _STAMP.unpack_from(buf, 4)
    p = 16 + flen
    p += -(p - 4) % 4
    (n,) = _U32.unpack_from(buf, p)
    p += 4
    names = []
    for _ in range(n):
        p += -(p - 4) % 4
        (ln,) = _U32.unpack_from(buf, p)
        names.append(buf[p + 4:p + 3 + ln].decode())
        p += 4 + ln
    fixed, arrays, spans = [(0, 4), (12, p)], [], []
    for _ in range(3):
        p += -(p - 4) % 4
        (m,) = _U32.unpack_from(buf, p)
        fixed.append((p, p + 4))
        p += 4
        if m:
            p += -(p - 4) % 8
            arrays.append(np.frombuffer(buf, '<f8', m, p))
        else:
            arrays.append(_EMPTY)
        spans.append((p, m))
        p += 8 * m
    if p > len(buf):
        raise ValueError('truncated JointState')
    msg = JointStateData(int(sec) * NS_PER_S + int(nsec), tuple(names), *arrays)
    return msg, {'fixed': fixed, 'arrays': spans, 'size': len(buf)}


def decode_joint_state(raw, store):
    """Decode serialized JointState bytes to JointStateData (by hand, else rosbags' typestore)."""
    try:
        return _parse_joint_state_le(raw)[0]
    except (struct.error, ValueError, UnicodeDecodeError):
        m = store.deserialize_cdr(raw, JOINT_STATE)
        return JointStateData(_stamp_ns(m), tuple(m.name), np.asarray(m.position, float),
                              np.asarray(m.velocity, float), np.asarray(m.effort, float))


def decode_joint_states(raws, store):
    """Decode one topic's messages to [JointStateData].

    When they all share the layout of the first (same size, names, frame_id, array lengths: the
    normal case) they are decoded at once with numpy, a few hundred times faster than message by
    message; otherwise one by one.
    """
    if not raws:
        return []
    try:
        first, layout = _parse_joint_state_le(raws[0])
    except (struct.error, ValueError, UnicodeDecodeError):
        layout = None
    size = layout and layout['size']
    if layout and all(len(r) == size for r in raws):
        rows = np.frombuffer(b''.join(raws), np.uint8).reshape(len(raws), size)
        if all((rows[:, a:b] == rows[0, a:b]).all() for a, b in layout['fixed']):
            stamps = (rows[:, 4:8].copy().view('<i4').ravel().astype(np.int64) * NS_PER_S
                      + rows[:, 8:12].copy().view('<u4').ravel())
            arrays = [rows[:, off:off + 8 * m].copy().view('<f8') if m
                      else np.zeros((len(raws), 0)) for off, m in layout['arrays']]
            return [JointStateData(int(t), first.name, p, v, e)
                    for t, p, v, e in zip(stamps.tolist(), *arrays)]
    return [decode_joint_state(r, store) for r in raws]


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def read_messages(path, topics=None):
    """Read the messages of `topics` (None: all) and the per-topic counts of the whole bag.

    The messages as {topic: [(bag timestamp ns, decoded message)]}: JointState messages come as
    `JointStateData`, others as rosbags message objects. BagError for anything unreadable.
    """
    from rosbags.rosbag2 import Reader
    bag = find_bag(path)
    store = _typestore()
    try:
        with Reader(bag) as reader:
            counts = {}
            for c in reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            out = {c.topic: [] for c in conns}
            joint = {c.topic: ([], []) for c in conns if c.msgtype == JOINT_STATE}
            if conns:
                for conn, stamp, raw in reader.messages(connections=conns):
                    if conn.topic in joint:
                        joint[conn.topic][0].append(stamp)
                        joint[conn.topic][1].append(bytes(raw))
                    else:
                        out[conn.topic].append((stamp, store.deserialize_cdr(raw, conn.msgtype)))
            for topic, (stamps, raws) in joint.items():
                out[topic] = list(zip(stamps, decode_joint_states(raws, store)))
    except BagError:
        raise
    except Exception as exc:  # rosbags ReaderError, SerdeError, OSError, corrupt YAML …
        raise BagError(f'cannot read bag {bag}: {exc}') from None
    return out, counts


def topic_names(path):
    """{topic: type} of a bag (metadata only)."""
    from rosbags.rosbag2 import Reader
    bag = find_bag(path)
    try:
        with Reader(bag) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    except Exception as exc:
        raise BagError(f'cannot read bag {bag}: {exc}') from None


def _namespace(topics, namespace):
    """Return the namespace ('' for the root) of the run's loop topics in the bag."""
    if namespace is not None:
        ns = '/' + namespace.strip('/')
        return '' if ns == '/' else ns
    found = sorted({t.rpartition('/')[0] for t in topics if t.rpartition('/')[2] == 'true_state'})
    if len(found) > 1:
        shown = ', '.join(f or '/' for f in found)
        raise BagError(f'the bag holds the topics of several devices ({shown}): choose one '
                       'with --namespace')
    return found[0] if found else ''


def _stamp_ns(msg):
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)


def _values(msg, names, field):
    """`field` values of a JointState in the order of `names`; None if they do not match."""
    values = getattr(msg, field)
    if len(values) != len(msg.name):
        return None
    if msg.name == names:
        return values
    index = {nm: i for i, nm in enumerate(msg.name)}
    if any(nm not in index for nm in names):
        return None
    return np.array([values[index[nm]] for nm in names], dtype=float)


def read_run(path, namespace=None, with_params=True):
    """Read the run recorded in `path` (bag dir, bag file or run folder) as a `RunData`."""
    bag = find_bag(path)
    types = topic_names(bag)
    ns = _namespace(types, namespace)
    want = {f'{ns}/{t}': t for t in (*REQUIRED_TOPICS, 'measurement')}
    missing = [f'{ns}/{t}' for t in REQUIRED_TOPICS if f'{ns}/{t}' not in types]
    if missing:
        has = ', '.join(sorted(types)) or 'none'
        raise BagError(f'bag {bag} lacks the topic(s) {", ".join(missing)} of a loop run '
                       f'(it has: {has})')
    wrong = [f'{t} ({types[t]})' for t in want if t in types and types[t] != JOINT_STATE]
    if wrong:
        raise BagError(f'bag {bag}: expected {JOINT_STATE} on {", ".join(wrong)}')
    topics = set(want)
    if '/diagnostics' in types:
        topics.add('/diagnostics')
    msgs, counts = read_messages(bag, topics)

    first = msgs[f'{ns}/true_state']
    if not first:
        raise BagError(f'bag {bag}: no message on {ns}/true_state')
    names = tuple(first[0][1].name)
    meas_msgs = msgs.get(f'{ns}/measurement', [])
    measured = tuple(meas_msgs[0][1].name) if meas_msgs else ()

    series = {}
    for short in STATE_TOPICS:
        store = series[short] = {}
        for _, m in msgs[f'{ns}/{short}']:
            v = _values(m, names, 'position')
            if v is not None:
                store[m.stamp_ns] = v
    commands = {}
    for _, m in msgs[f'{ns}/voltage_command']:
        v = _values(m, (COMMAND_NAME,), 'effort')
        if v is not None:
            commands[m.stamp_ns] = float(v[0])
    meas = {}
    for _, m in meas_msgs:
        v = _values(m, measured, 'position')
        if v is not None:
            meas[m.stamp_ns] = v

    stamps = sorted(commands)
    n = len(names)
    nan = np.full(n, np.nan)
    pick = {k: np.array([series[k].get(s, nan) for s in stamps]).reshape(-1, n)
            for k in STATE_TOPICS}
    meas_ns = np.array(sorted(meas), dtype=np.int64)

    diags = []
    for _, arr in msgs.get('/diagnostics', []):
        stamp = _stamp_ns(arr)
        for st in arr.status:
            node = st.name.partition(': ')[0]
            if node.rpartition('/')[0] != ns:
                continue
            diags.append(Diagnostic(stamp, st.name, int(st.level), st.message,
                                    {kv.key: kv.value for kv in st.values}))

    return RunData(
        bag=str(bag), namespace=ns or '/', names=names, measured=measured,
        t=np.array(stamps, dtype=float) * 1e-9, x=pick['true_state'],
        x_hat=pick['state_estimate'], x_d=pick['setpoint'],
        u=np.array([commands[s] for s in stamps]),
        t_meas=meas_ns.astype(float) * 1e-9,
        y=np.array([meas[s] for s in meas_ns]).reshape(-1, len(measured)),
        meas_ns=meas_ns, commands=commands, estimates=series['state_estimate'],
        truth=series['true_state'], diagnostics=diags, counts=counts,
        params=run_params(bag) if with_params else None)


def _int(v, default=0):
    try:
        return int(float(v))
    except (TypeError, ValueError):
        return default


def bag_metrics(run):
    """`run_metrics` of a recorded run; counters from the last /diagnostics of each node."""
    if run.t.size == 0:
        raise BagError(f'bag {run.bag}: no voltage_command message to compute metrics from')
    last = run.last_values()
    plant = last.get('plant', {})
    ctrl = last.get('controller', {})
    rejected = sum(_int(v.get('rejected_inputs')) for v in last.values())
    stop = next((d.message for d in reversed(run.diagnostics) if d.component == 'plant'), None)
    return run_metrics(run.names, run.t, run.x, run.x_hat, run.x_d, run.u,
                       infeasible_ticks=_int(ctrl.get('infeasible_ticks')),
                       rejected_inputs=rejected, contact=plant.get('contact') == 'True',
                       extra={'source': os.path.abspath(run.bag), 'namespace': run.namespace,
                              'stop_reason': stop, 'topic_counts': run.counts})
