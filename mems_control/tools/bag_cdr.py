"""sensor_msgs/msg/JointState from its CDR bytes: by hand, a whole topic at once with numpy.

The bags hold the CDR bytes the loop nodes published; `decode_joint_states` turns one topic's
messages into `JointStateData` rows, falling back to rosbags' typestore for any message that
does not share the common layout (another byte order, other names or array lengths).
"""
import struct
from typing import NamedTuple

import numpy as np

NS_PER_S = 1_000_000_000
JOINT_STATE = 'sensor_msgs/msg/JointState'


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


def _stamp_ns(msg):
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)
