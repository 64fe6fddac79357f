"""The end of a soak: the estimator killed with SIGKILL, the wall time to the safe command.

Every node alive until then, the safe-state entries the controller reports before the kill
are the soak's false trips. A subscriber of `voltage_command` in the bench process (beside the
plant, on the same host) takes the wall time at which the first safe command (0 V, the
default `safe_mode`) arrives after the kill. Wall times: `time.monotonic()`.
"""
import signal
import time

WATCH_BEFORE = 3.0      # s: the command subscriber is made this long before the kill


class EstimatorKill:
    """Kill the estimator `at` wall seconds after `start`; measure the way to the safe command.

    `poll(procs)` in the run's sampling loop; `result()` after the run.
    """

    def __init__(self, listener, start, at):
        self.listener, self.kill_at = listener, start + at
        self.commands = []            # (wall, stamp ns, u) heard from WATCH_BEFORE on
        self.watching = False
        self.killed_wall = None
        self.before = None            # the controller's last /diagnostics before the kill

    def poll(self, procs):
        """Watch the commands near the kill time, then kill -9 the estimator once."""
        now = time.monotonic()
        if not self.watching and now >= self.kill_at - WATCH_BEFORE:
            self._watch()
        if self.killed_wall is None and now >= self.kill_at:
            self.before = dict(self.listener.latest.get('controller', {}))
            self.killed_wall = time.monotonic()
            procs['estimator'].send_signal(signal.SIGKILL)

    def _watch(self):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from mems_control.ros import fast_io
        read = fast_io.reader(('voltage',), 'effort')

        def keep(msg):
            wall = time.monotonic()
            t_ns, u = read(msg)
            self.commands.append((wall, t_ns, float(u[0])))
        self.listener.node.create_subscription(
            JointState, 'voltage_command', keep,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT), raw=fast_io.raw())
        self.watching = True

    def result(self):
        """Return the figures: safe entries before the kill, kill to first safe command (ms)."""
        if self.killed_wall is None:
            return None
        k = self.killed_wall
        safe = next(((w, t) for w, t, u in self.commands if w > k and u == 0.0), None)
        law = [t for w, t, u in self.commands if w <= k]
        return {'safe_entries_before': self.before.get('safe_entries'),
                'commands_heard_before': len(law),
                'kill_to_safe_command_ms': None if safe is None else (safe[0] - k) * 1e3,
                'safe_command_stamp_s': None if safe is None else safe[1] * 1e-9,
                'last_command_before_kill_s': max(law) * 1e-9 if law else None}
