"""Lockstep: periodic /diagnostics and ρ_min in simulated time; the adaptive law's figures."""
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from mems_control.tools.session import LoopSession, prepare_params

pytestmark = pytest.mark.ros
NS = 10 ** 9


class Listener(Node):
    """Keeps every /diagnostics status as (name, stamp_ns, {key: value})."""

    def __init__(self, context):
        super().__init__('diag_listener', context=context)
        self.statuses = []
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on, 100)

    def _on(self, msg):
        stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        for st in msg.status:
            self.statuses.append((st.name, stamp, {kv.key: kv.value for kv in st.values}))


def run(scenario, duration, overrides, tmp_path, hook=None):
    params = prepare_params(scenario, duration, overrides=overrides)
    listeners = []

    def make(ctx):
        listeners.append(Listener(ctx))
        return listeners[-1]
    with LoopSession(params, str(tmp_path / 'params.yaml'), extra_nodes=[make]) as s:
        if hook is not None:
            hook(s)
        s.start()
        s.run_until_finished(300.0)
    return listeners[0].statuses


def test_periodic_points_are_at_multiples_of_the_period_in_simulated_time(tmp_path):
    """2 τ at Ts = 0.01, diagnostics_period = rho_min_period = 0.5: due at 0, 0.5, 1.0, 1.5.

    Each loop node's periodic /diagnostics is sent at those stamps whatever the machine
    (idle ones, before the start and after the end, carry the first or last stamp), and the
    controller submits its ρ_min evaluation at the same four stamps.
    """
    submits = []

    def hook(s):
        worker, submit = s.controller.rho_worker, s.controller.rho_worker.submit
        worker.submit = lambda ctrl: (submits.append(s.controller.last_stamp_ns),
                                      submit(ctrl))
    statuses = run('vdp_duffing', 2.0, ['*.diagnostics_period=0.5',
                                        'controller.rho_min_period=0.5'], tmp_path, hook)
    due = {0, NS // 2, NS, 3 * NS // 2}
    last = 199 * NS // 100
    for component in ('plant', 'estimator', 'controller'):
        stamps = {stamp for name, stamp, _ in statuses if name.endswith(f': {component}')}
        assert due - {0} <= stamps <= due | {last}, (component, sorted(stamps))
    assert submits == sorted(due)


def test_the_adaptive_law_reports_its_adaptation(tmp_path):
    """The microactuator's controller diagnostics carry ĝ, ‖θ_f‖ and ‖θ_g‖ (finite)."""
    statuses = run('microactuator', 0.5, ['*.diagnostics_period=0.1'], tmp_path)
    ctrl = [values for name, stamp, values in statuses
            if name.endswith(': controller') and stamp > 0]
    assert ctrl, 'no controller /diagnostics after the start'
    for key in ('g_hat', 'theta_f_norm', 'theta_g_norm'):
        assert key in ctrl[-1], sorted(ctrl[-1])
        assert float(ctrl[-1][key]) == pytest.approx(float(ctrl[-1][key]))   # not NaN
