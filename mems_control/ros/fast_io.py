"""JointState on the loop topics without rclpy's Python message objects.

rclpy converts every received sensor_msgs/JointState into Python objects (Header, Time, a
list of str, three array.array) and every published one back: ~40 µs to take one message and
~25 µs to build and convert one on this kind of machine, more than the DDS transport itself.
The loop nodes therefore subscribe their loop topics with ``raw=True`` (the CDR bytes) and
publish bytes they serialize themselves; the wire format is the standard one, so any other
subscriber (the recorder, `ros2 topic echo`, the tests) sees ordinary JointState messages.

* `JointStateEncoder(names, field)`: a publisher's fixed layout (names, which of
  position/effort carries the values); `encode(stamp_ns, values)` → CDR bytes, ~2 µs.
* `decode(data)` → ((sec, nanosec), names, position, velocity, effort), ~4 µs; anything
  but plain little-endian CDR (XCDR1, encapsulation 0x0001) goes through rclpy's
  deserializer.
* `JointStateReader(names, field).read(msg)` → (stamp_ns, validated values) from raw bytes
  or a message object, with the same rejections as `ros_io.read_joint_state`; bytes laid out
  as the encoder writes them are read at fixed offsets (~3 µs).
* `writer(names, field)` / `reader(names, field)` / `raw()`: what the nodes use.
* `encode_clock(stamp_ns)` / `clock_writer()`: the plant's /clock as CDR bytes (~1 µs
  against ~10 µs for a Clock message object).
* `read_clock(msg)` → the stamp of a rosgraph_msgs/Clock (raw bytes or message) in ns,
  rejecting a malformed stamp (the estimator and controller follow the plant's /clock).

`ENABLED` is decided once per process by `self_test()`: the encoder's bytes must deserialize
with rclpy to the same message, and rclpy's bytes must decode to the same fields; otherwise
(another RMW's encoding, say) the nodes use message objects as before. ``MEMS_FAST_IO=0`` in
the environment turns it off.
"""
import math
import os
import struct

import numpy as np

from mems_control.loop.rejection import InputRejected
from mems_control.ros.ros_io import (NS_PER_S, checked_stamp_ns, joint_state, ns_to_stamp,
                                     values_by_name)

_CDR_LE = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
FIELDS = ('position', 'velocity', 'effort')


def _pad(n, align):
    return (-n) % align


class JointStateEncoder:
    """CDR serializer of JointState for fixed `names`, the values in `field`."""

    def __init__(self, names, field='position'):
        if field not in FIELDS:
            raise ValueError(f'field must be one of {FIELDS}, got {field!r}')
        self.names = tuple(names)
        self.field = field
        n = len(self.names)
        body = bytearray()
        p = 8                                   # stamp (sec, nanosec) written per message
        body += _U32.pack(1) + b'\x00'          # frame_id = '' (length 1: the NUL)
        p += 5
        pad = _pad(p, 4)
        body += b'\x00' * pad
        p += pad
        body += _U32.pack(n)
        p += 4
        for nm in self.names:
            pad = _pad(p, 4)
            raw = nm.encode('utf-8') + b'\x00'
            body += b'\x00' * pad + _U32.pack(len(raw)) + raw
            p += pad + 4 + len(raw)
        self._values_at = None
        tail = bytearray()
        target = body
        for f in FIELDS:
            count = n if f == field else 0
            pad = _pad(p, 4)
            target += b'\x00' * pad + _U32.pack(count)
            p += pad + 4
            if count:
                pad = _pad(p, 8)
                target += b'\x00' * pad
                p += pad
                p += 8 * count
                target = tail                   # the values go between body and tail
        self._body = bytes(body)
        self._tail = bytes(tail)
        self._vals = struct.Struct(f'<{n}d')
        self.size = 4 + p

    def encode(self, stamp_ns, values):
        """CDR bytes of the JointState (stamp, names, `values` in `field`)."""
        sec, nsec = divmod(int(stamp_ns), NS_PER_S)
        return b''.join((_CDR_LE, _STAMP.pack(sec, nsec), self._body,
                         self._vals.pack(*values), self._tail))


def decode(data):
    """((sec, nanosec), names, position, velocity, effort) of serialized JointState bytes."""
    if data[:2] != b'\x00\x01':               # not little-endian plain CDR: use rclpy's
        return _decode_rclpy(data)
    unpack = struct.unpack_from
    b = 4                                      # CDR alignment origin: after the encapsulation
    sec, nsec = _STAMP.unpack_from(data, b)
    flen, = unpack('<I', data, b + 8)
    p = 12 + flen
    p += _pad(p, 4)
    count, = unpack('<I', data, b + p)
    p += 4
    names = []
    for _ in range(count):
        p += _pad(p, 4)
        slen, = unpack('<I', data, b + p)
        p += 4
        names.append(data[b + p:b + p + slen - 1].decode('utf-8'))
        p += slen
    arrays = []
    for _ in FIELDS:
        p += _pad(p, 4)
        count, = unpack('<I', data, b + p)
        p += 4
        if count:
            p += _pad(p, 8)
            arrays.append(unpack(f'<{count}d', data, b + p))
            p += 8 * count
        else:
            arrays.append(())
    if b + p > len(data):
        raise struct.error('truncated JointState')
    return (sec, nsec), tuple(names), arrays[0], arrays[1], arrays[2]


def _decode_rclpy(data):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    try:
        msg = deserialize_message(data, JointState)
    except RuntimeError:          # rclpy's RMWError: truncated, garbage, wrong encapsulation
        raise InputRejected('malformed', f'{len(data)} bytes that are not a serialized '
                            'JointState') from None
    return _fields(msg)


def _fields(msg):
    st = msg.header.stamp
    return ((st.sec, st.nanosec), tuple(msg.name), tuple(msg.position), tuple(msg.velocity),
            tuple(msg.effort))


class JointStateView:
    """Stamp and validated values of a received JointState (message object or CDR bytes)."""

    __slots__ = ('stamp_ns', 'names', '_fields')

    def __init__(self, msg):
        if isinstance(msg, (bytes, bytearray, memoryview)):
            try:
                f = decode(bytes(msg))
            except InputRejected:
                raise
            except (struct.error, UnicodeDecodeError, ValueError):
                f = _decode_rclpy(bytes(msg))
        else:
            f = _fields(msg)
        self.stamp_ns, self.names = checked_stamp_ns(*f[0]), f[1]
        self._fields = f[2:]

    def read(self, names, field='position'):
        """Return the values of `names` in `field`, validated as `read_joint_state` does."""
        return values_by_name(self.names, self._fields[FIELDS.index(field)], names, field)


class JointStateReader:
    """A subscription's reader: `read(msg)` → (stamp_ns, values as a float array).

    Validated as `ros_io.read_joint_state` does (InputRejected with the reason; 'malformed'
    for bytes that are no serialized JointState). `msg` is raw CDR bytes or a message object.
    Bytes laid out as `JointStateEncoder(names, field)` writes them (the other loop nodes)
    are read at fixed offsets; anything else is decoded in full.
    """

    def __init__(self, names, field='position'):
        self.names = tuple(names)
        self.field = field
        enc = JointStateEncoder(self.names, field)
        self._size = enc.size
        self._body = enc._body
        self._body_end = 12 + len(enc._body)
        self._vals = enc._vals
        self._tail = enc._tail
        self._tail_at = self._body_end + enc._vals.size

    def read(self, msg):
        if isinstance(msg, bytes):
            if (len(msg) >= self._size and msg[:2] == b'\x00\x01'
                    and msg[12:self._body_end] == self._body
                    and msg[self._tail_at:self._tail_at + len(self._tail)] == self._tail):
                stamp_ns = checked_stamp_ns(*_STAMP.unpack_from(msg, 4))
                values = self._vals.unpack_from(msg, self._body_end)
                for v in values:
                    if not math.isfinite(v):
                        raise InputRejected('non_finite', f'{self.field} {list(values)}')
                return stamp_ns, np.array(values)
            view = JointStateView(msg)
            return view.stamp_ns, view.read(self.names, self.field)
        from mems_control.ros.ros_io import read_joint_state
        st = msg.header.stamp
        return (checked_stamp_ns(st.sec, st.nanosec),
                read_joint_state(msg, self.names, self.field))


def encode_clock(stamp_ns):
    """CDR bytes of the rosgraph_msgs/Clock stamped `stamp_ns` (12 bytes)."""
    return _CDR_LE + _STAMP.pack(*divmod(int(stamp_ns), NS_PER_S))


def read_clock(msg):
    """Return the stamp in ns of a rosgraph_msgs/Clock.

    `msg` is raw CDR bytes (12: encapsulation, int32 sec, uint32 nanosec) or a message
    object; InputRejected('malformed') for a stamp before 0 or nanosec ≥ 1e9, or bytes that
    are no Clock.
    """
    if isinstance(msg, (bytes, bytearray, memoryview)):
        data = bytes(msg)
        if len(data) >= 12 and data[:2] == b'\x00\x01':
            sec, nsec = _STAMP.unpack_from(data, 4)
        else:
            from rclpy.serialization import deserialize_message
            from rosgraph_msgs.msg import Clock
            try:
                st = deserialize_message(data, Clock).clock
            except RuntimeError:         # rclpy's RMWError: truncated or garbage bytes
                raise InputRejected('malformed', f'{len(data)} bytes that are not a '
                                    'serialized Clock') from None
            sec, nsec = st.sec, st.nanosec
    else:
        sec, nsec = msg.clock.sec, msg.clock.nanosec
    return checked_stamp_ns(sec, nsec, 'clock stamp')


def self_test():
    """Tell whether this process's rclpy serializes JointState as this module does."""
    try:
        from rclpy.serialization import deserialize_message, serialize_message
        from sensor_msgs.msg import JointState
        cases = [(('x1', 'x3'), 'position', (0.25, -1.5e-300)),
                 (('x1', 'x2', 'x3', 'x4'), 'position', (1.0, -2.0, 3.5, math.pi)),
                 (('voltage',), 'effort', (-12.75,)),
                 (('x', 'v', 'q'), 'position', (0.1, 0.2, 0.3)),
                 (('abcde',), 'velocity', (7.0,))]
        stamp = 1_234_567_891_011
        for names, field, values in cases:
            enc = JointStateEncoder(names, field)
            ours = enc.encode(stamp, values)
            msg = deserialize_message(ours, JointState)
            kw = {field: values}
            ref = joint_state(names, stamp, **kw)
            if (msg.header.stamp != ref.header.stamp or list(msg.name) != list(names)
                    or msg.header.frame_id != ''
                    or any(list(getattr(msg, f)) != list(getattr(ref, f)) for f in FIELDS)):
                return False
            if decode(serialize_message(ref)) != _fields(ref):
                return False
            if decode(ours) != _fields(ref):
                return False
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock
        clock = Clock(clock=Time(sec=1234, nanosec=567_891_011))
        if read_clock(serialize_message(clock)) != stamp:
            return False
        if deserialize_message(encode_clock(stamp), Clock) != clock:
            return False
        return True
    except Exception:  # any surprise: message objects, as before
        return False


_ENABLED = None


def enabled():
    """Whether the loop nodes use raw CDR I/O in this process (decided once)."""
    global _ENABLED
    if _ENABLED is None:
        _ENABLED = os.environ.get('MEMS_FAST_IO', '1') != '0' and self_test()
    return _ENABLED


def writer(names, field='position'):
    """Return f(stamp_ns, values) → what a loop publisher publishes.

    CDR bytes when `enabled()`, else a JointState message (the values in `field`, for the
    fixed `names`).
    """
    names = tuple(names)
    if enabled():
        encode = JointStateEncoder(names, field).encode

        def write(stamp_ns, values):
            return encode(stamp_ns, values.tolist() if hasattr(values, 'tolist') else values)
        return write
    return lambda stamp_ns, values: joint_state(names, stamp_ns, **{field: values})


def clock_writer():
    """Return f(stamp_ns) → what the plant publishes on /clock.

    `encode_clock` bytes when `enabled()`, else a Clock message.
    """
    if enabled():
        return encode_clock
    from rosgraph_msgs.msg import Clock
    return lambda stamp_ns: Clock(clock=ns_to_stamp(stamp_ns))


def publish_function(pub):
    """Return the call a loop node publishes with on `pub` (`LoopNode.bind_publish`).

    When the loop publishes CDR bytes (`enabled()`) rclpy's own `publish_raw` on the
    publisher's handle, which is what `Publisher.publish` calls for bytes after its type
    checks and handle context (~2 µs of ~4–5 a publication, six a lockstep step); else
    `pub.publish`. The seam for a test that counts or captures what a node publishes: wrap
    this function while the node is built.
    """
    raw = getattr(pub.handle, 'publish_raw', None) if enabled() else None
    return pub.publish if raw is None else raw


def reader(names, field='position'):
    """`JointStateReader(names, field).read`: msg (bytes or message) → (stamp_ns, values)."""
    return JointStateReader(names, field).read


def raw():
    """Return the `raw` argument of the loop nodes' JointState subscriptions."""
    return enabled()
