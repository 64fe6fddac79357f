"""A recorded run read back from a rosbag2 bag into per-tick arrays (no rclpy).

Works on the bags of `mems_recorder` / `mems run` and on those of `ros2 bag record` (MCAP or
sqlite3): messages are decoded from their CDR bytes by rosbags' Jazzy typestore. The arrays
are aligned exactly as `RunCollector.arrays()` aligns them — one row per stamp that has a
`voltage_command`, the other topics picked by header stamp (NaN where one is missing) — so
`bag_metrics` gives the numbers `mems run` computes live.

State names are read from the `true_state` messages, the measured names from `measurement`:
nothing here depends on the device.

A truncated bag is read as far as it goes, with warnings (`RunData.warnings`, and 'warnings'
in `bag_metrics`) saying what is missing: a bag directory without metadata.yaml is read from
its one storage file; an MCAP file cut short (no footer: a copy or a disk that stopped
mid-file) is read record by record up to the cut; fewer messages than metadata.yaml lists
are reported per topic. What cannot be read at all is a BagError with the reason.
"""
import dataclasses
import os
from pathlib import Path

import numpy as np
import yaml

from mems_control.config.files import node_parameters
from mems_control.loop.metrics import run_metrics
from mems_control.tools.bag_cdr import (  # noqa: F401  (JointStateData, decoders: re-exported)
    JOINT_STATE, NS_PER_S, JointStateData, _stamp_ns, decode_joint_state, decode_joint_states)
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
    warnings: list = dataclasses.field(default_factory=list)   # what the bag is missing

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
    if _is_bag_dir(p):
        return p
    inner = sorted(d for d in p.iterdir() if d.is_dir() and _is_bag_dir(d))
    if len(inner) == 1:
        return inner[0]
    if len(inner) > 1:
        names = ', '.join(d.name for d in inner)
        raise BagError(f'{path} holds several bags ({names}): name one')
    raise BagError(f'{path} is not a bag: no metadata.yaml in it nor in a sub-folder '
                   '(a rosbag2 directory or a `mems run` folder was expected)')


STORAGE_SUFFIXES = ('.mcap', '.db3')
MCAP_MAGIC = b'\x89MCAP0\r\n'


def _storage_files(folder):
    return sorted(f for f in folder.iterdir() if f.is_file() and f.suffix in STORAGE_SUFFIXES)


def _is_bag_dir(folder):
    """Return True for a rosbag2 directory: metadata.yaml, or (truncated) a storage file."""
    return (folder / 'metadata.yaml').is_file() or bool(_storage_files(folder))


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


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _metadata_counts(folder):
    """{topic: message_count} of a bag directory's metadata.yaml ({} if unreadable)."""
    try:
        with open(folder / 'metadata.yaml', encoding='utf-8') as fh:
            info = yaml.safe_load(fh)['rosbag2_bagfile_information']
        return {t['topic_metadata']['name']: int(t['message_count'])
                for t in info['topics_with_message_count']}
    except (OSError, TypeError, KeyError, ValueError, yaml.YAMLError):
        return {}


def salvage_mcap(path):
    """Read an MCAP file record by record up to where it is cut.

    Returns ({topic: type}, [(topic, log time ns, raw bytes)], complete): the messages of every
    whole chunk before the cut; `complete` is False when the file ends before its footer.
    BagError when it is not an MCAP file.
    """
    from mcap.records import Channel, Footer, Message, Schema
    from mcap.stream_reader import StreamReader
    with open(path, 'rb') as fh:
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f'cannot read bag {path}: not an MCAP file (bad magic)')
        fh.seek(0)
        schemas, channels, types, msgs, complete = {}, {}, {}, [], False
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                    types[rec.topic] = schemas.get(rec.schema_id, '')
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    msgs.append((channels[rec.channel_id], rec.log_time, rec.data))
                elif isinstance(rec, Footer):
                    complete = True
        except Exception:  # the cut: EndOfFile, a partial record or chunk, a bad CRC …
            complete = False
    return types, msgs, complete


class _Source:
    """A bag opened for reading: topic types and counts, and what it is missing."""

    def __init__(self, path):
        self.bag = find_bag(path)
        self.warnings = []
        self.file = None          # the storage file read alone (no metadata.yaml)
        self.salvaged = None      # the messages read up to a cut
        folder = self.bag if self.bag.is_dir() else None
        if folder is not None and not (folder / 'metadata.yaml').is_file():
            files = _storage_files(folder)
            if len(files) > 1:
                raise BagError(f'cannot read bag {folder}: no metadata.yaml, and several '
                               f'storage files ({", ".join(f.name for f in files)}): name one')
            self.file = files[0]
            self.warnings.append(f'{folder} has no metadata.yaml: read {self.file.name} alone')
        from rosbags.rosbag2 import Reader
        try:
            with Reader(self.file or self.bag) as reader:
                self.types = {c.topic: c.msgtype for c in reader.connections}
                self.counts = {}
                for c in reader.connections:
                    self.counts[c.topic] = self.counts.get(c.topic, 0) + c.msgcount
        except Exception as exc:  # rosbags ReaderError, OSError, corrupt YAML …
            self._salvage(folder, exc)

    def _salvage(self, folder, exc):
        """Read an MCAP file cut short (rosbags refuses it: `exc`) up to the cut."""
        target = self.file or self.bag
        if target.is_dir():
            files = [f for f in _storage_files(target) if f.suffix == '.mcap']
            target = files[0] if len(files) == 1 else None
        if target is None or target.suffix != '.mcap':
            raise BagError(f'cannot read bag {self.bag}: {exc}') from None
        types, msgs, complete = salvage_mcap(target)
        if complete or not msgs:      # whole but unreadable, or nothing before the cut
            why = 'no complete chunk before the cut' if not msgs else exc
            raise BagError(f'cannot read bag {self.bag}: {why}') from None
        self.types, self.salvaged = types, msgs
        self.counts = {}
        for topic, _, _ in msgs:
            self.counts[topic] = self.counts.get(topic, 0) + 1
        self.warnings.append(f'{target.name} is cut short at byte {target.stat().st_size} '
                             f'(no MCAP footer): read the {len(msgs)} messages before the '
                             'cut, the rest is lost')
        listed = _metadata_counts(folder or target.parent)
        lost = {t: n - self.counts.get(t, 0) for t, n in listed.items()
                if n > self.counts.get(t, 0)}
        if lost:
            self.warnings.append('missing against metadata.yaml: ' + ', '.join(
                f'{t} {n} of {listed[t]}' for t, n in sorted(lost.items())))

    def raw_messages(self, topics):
        """Yield (topic, type, timestamp ns, raw bytes) of `topics` in file order."""
        if self.salvaged is not None:
            for topic, stamp, raw in self.salvaged:
                if topic in topics:
                    yield topic, self.types[topic], stamp, raw
            return
        from rosbags.rosbag2 import Reader
        with Reader(self.file or self.bag) as reader:
            conns = [c for c in reader.connections if c.topic in topics]
            if conns:
                for conn, stamp, raw in reader.messages(connections=conns):
                    yield conn.topic, conn.msgtype, stamp, raw

    def read(self, topics=None):
        """Decode the messages of `topics` (None: all): {topic: [(stamp, message)]}."""
        topics = set(self.types) if topics is None else set(topics) & set(self.types)
        store = _typestore()
        out = {t: [] for t in topics}
        joint = {t: ([], []) for t in topics if self.types[t] == JOINT_STATE}
        try:
            for topic, msgtype, stamp, raw in self.raw_messages(topics):
                if topic in joint:
                    joint[topic][0].append(stamp)
                    joint[topic][1].append(bytes(raw))
                else:
                    out[topic].append((stamp, store.deserialize_cdr(raw, msgtype)))
            for topic, (stamps, raws) in joint.items():
                out[topic] = list(zip(stamps, decode_joint_states(raws, store)))
        except BagError:
            raise
        except Exception as exc:  # rosbags ReaderError, SerdeError, OSError …
            raise BagError(f'cannot read bag {self.bag}: {exc}') from None
        short = {t: (len(out[t]), self.counts[t]) for t in topics
                 if len(out[t]) < self.counts.get(t, 0)}
        if short:
            self.warnings.append('fewer messages than metadata.yaml lists: ' + ', '.join(
                f'{t} {n} of {m}' for t, (n, m) in sorted(short.items())))
            self.counts.update({t: n for t, (n, _) in short.items()})
        return out


def read_messages(path, topics=None):
    """Read the messages of `topics` (None: all) and the per-topic counts of the whole bag.

    The messages as {topic: [(bag timestamp ns, decoded message)]}: JointState messages come as
    `JointStateData`, others as rosbags message objects. BagError for anything unreadable.
    """
    source = _Source(path)
    return source.read(topics), source.counts


def topic_names(path):
    """{topic: type} of a bag (metadata only)."""
    return dict(_Source(path).types)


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
    source = _Source(path)
    bag, types = source.bag, source.types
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
    msgs = source.read(topics)
    counts = source.counts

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
        params=run_params(bag) if with_params else None, warnings=source.warnings)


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
                              'stop_reason': stop, 'topic_counts': run.counts,
                              'warnings': list(run.warnings)})
