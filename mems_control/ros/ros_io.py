"""JointState ↔ numpy, stamps, validation of incoming messages, diagnostics."""
import collections
import math
import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from sensor_msgs.msg import JointState

from mems_control.loop.rejection import InputRejected

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp):
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def checked_stamp_ns(sec, nanosec, what='stamp'):
    """Return the ns of an incoming (sec, nanosec).

    InputRejected('malformed') before 0 or for nanosec ≥ 1e9 (no sample of the loop is
    stamped so: the same rule on every topic).
    """
    if sec < 0 or not 0 <= nanosec < NS_PER_S:
        raise InputRejected('malformed', f'{what} sec={sec} nanosec={nanosec}')
    return int(sec) * NS_PER_S + int(nanosec)


def ns_to_stamp(ns):
    return Time(sec=int(ns // NS_PER_S), nanosec=int(ns % NS_PER_S))


def seconds_to_ns(t):
    return int(round(t * NS_PER_S))


def joint_state(names, stamp_ns, position=(), velocity=(), effort=()):
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def read_joint_state(msg, names, field='position'):
    """Values of `names` (in that order) from `field` of a JointState, validated.

    Rejects with a reason: unknown or missing names ('names'), array length different from the
    name list ('size'), non-finite values ('non_finite').
    """
    return values_by_name(msg.name, getattr(msg, field), names, field)


def values_by_name(msg_names, values, names, field='position'):
    """Return `values` (a message's `field`, listed for `msg_names`) in the order of `names`.

    Validated: the rejections of `read_joint_state` (also used on raw CDR, `fast_io`).
    """
    if len(values) != len(msg_names):
        raise InputRejected('size', f'{len(msg_names)} names but {len(values)} {field} values')
    if tuple(msg_names) == tuple(names):
        arr = np.array(values, dtype=float)
    else:
        index = {nm: i for i, nm in enumerate(msg_names)}
        if len(index) != len(msg_names) or set(index) != set(names):
            raise InputRejected('names', f'expected names {list(names)}, got {list(msg_names)}')
        arr = np.array([values[index[nm]] for nm in names], dtype=float)
    if not np.isfinite(arr).all():
        raise InputRejected('non_finite', f'{field} {arr.tolist()}')
    return arr


class ThrottledLog:
    """Rclpy's logger at most once per `period` s per key, the throttle checked first.

    `log(level, key, message, period)`, level 'error', 'warning' or 'info'. rclpy's own
    throttle runs after it has looked up the caller's frame (inspect over every loaded
    module: ~3 ms a call here, ~60 ms the first time with numba loaded), a stall of several
    ticks at 1 kHz even for a suppressed message.
    """

    def __init__(self, logger):
        self.logger = logger
        self._next = {}

    def __call__(self, level, key, message, period=2.0):
        now = time.monotonic()
        if now < self._next.get(key, -math.inf):
            return False
        self._next[key] = now + period
        # one call site per severity: rclpy refuses a site whose severity changes
        if level == 'error':
            self.logger.error(message)
        elif level == 'warning':
            self.logger.warning(message)
        else:
            self.logger.info(message)
        return True


class RejectionLog:
    """Counts rejected inputs per reason and logs them, throttled."""

    def __init__(self, logger, throttle_s=2.0):
        self.log = ThrottledLog(logger)
        self.throttle_s = throttle_s
        self.counts = collections.Counter()

    @property
    def total(self):
        return sum(self.counts.values())

    def reject(self, topic, exc):
        self.counts[exc.reason] += 1
        self.log('warning', 'rejected', f'rejected {topic} message ({exc}); {self.total} '
                 'rejected so far', self.throttle_s)


def loop_qos(reliable=True, depth=10):
    """Return the loop topics' QoS: reliable keep-last by default, best effort as an option."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def diagnostic_status(name, hardware_id, values, level=DiagnosticStatus.OK, message='ok'):
    """Return a DiagnosticStatus with `values` (a mapping) as key/value strings."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return status


def _fmt(v):
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)
