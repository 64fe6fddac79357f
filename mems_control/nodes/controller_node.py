"""The `controller` node: per-tick linearization, Riccati solve and voltage command (§5).

Subscribes `state_estimate`; publishes `voltage_command` (name `voltage`, effort [V], stamp of
the measurement it answers), `setpoint` (desired state at that tick) and `/diagnostics`.
Methods: `hinf` (6.96–6.112) and `lqr` (ρ = ∞, the baseline).

Runtime parameters (`ros2 param set /controller rho 8.0`) take effect at the next tick; a
value that cannot work is refused with the reason, e.g. ρ below ρ_min at the current
operating point (computed by bisection at that moment, and every `rho_min_period` seconds
off the hot path for /diagnostics).
"""
import math
import time

import numpy as np
from sensor_msgs.msg import JointState

from mems_control.controllers.hinf import METHODS, HInfController, validate_weight_matrix
from mems_control.nodes.base import OK, WARN, LoopNode, model_from_values, model_param_specs
from mems_control.nodes.runtime import main_for
from mems_control.params import Param
from mems_control.ros_io import InputRejected, joint_state, read_joint_state, stamp_to_ns
from mems_control.setpoints import REFERENCE_KINDS, FlatSetpoint, Reference
from mems_sim.models import MODELS

REFERENCE_FIELDS = ('kind', 'offset', 'amplitudes', 'frequencies', 'phases', 'levels',
                    'step_times', 'transition')


def reference_params():
    return [
        Param('reference.kind', 'sines', 'Reference y_d(τ) of the flat output x1.', 'str',
              choices=REFERENCE_KINDS),
        Param('reference.offset', 0.0, 'Constant part / initial level of y_d.'),
        Param('reference.amplitudes', [0.8], 'sines: amplitudes a_i.', 'float_list'),
        Param('reference.frequencies', [0.5], 'sines: angular frequencies ω_i.', 'float_list'),
        Param('reference.phases', [0.0], 'sines: phases φ_i.', 'float_list'),
        Param('reference.levels', [0.5], 'smooth_steps: levels.', 'float_list'),
        Param('reference.step_times', [10.0], 'smooth_steps: start time of each step.',
              'float_list'),
        Param('reference.transition', 2.0, 'smooth_steps: duration of each step.', lo=0.0,
              lo_open=True),
    ]


def controller_params(model_name):
    n = MODELS[model_name].n
    return [
        *model_param_specs(model_name),
        Param('method', 'hinf', 'Control law.', 'str', choices=METHODS),
        Param('Q', [1.0] * n, 'State weight Q of (6.111) (n diagonal or n² entries).',
              'float_list'),
        Param('r', 0.01, 'Input weight r of (6.111)-(6.112).', lo=0.0, lo_open=True),
        Param('rho', 6.0, 'Attenuation level ρ of (6.111); must exceed ρ_min.', lo=0.0,
              lo_open=True),
        Param('feedforward', True, 'Add the flatness feed-forward (6.127).', 'bool'),
        Param('u_max', 50.0, 'Voltage limit |u| <= u_max.', lo=0.0, lo_open=True),
        Param('ff_gate', 0.2, 'Carrier mode: no feed-forward where |cos ντ| < ff_gate.',
              lo=0.0, hi=1.0),
        *reference_params(),
        Param('rho_min_period', 1.0, 'Wall seconds between ρ_min evaluations (0: off).',
              lo=0.0, hi=3600.0, read_only=True),
        Param('reliable', True, 'Reliable QoS on the loop topics (else best effort).', 'bool',
              read_only=True),
        Param('diagnostics_period', 1.0, 'Wall seconds between /diagnostics messages.',
              lo=0.01, hi=3600.0, read_only=True),
    ]


def reference_from_values(v):
    return Reference.from_dict({f: v[f'reference.{f}'] for f in REFERENCE_FIELDS})


class ControllerNode(LoopNode):
    """ROS wrapper of `HInfController`."""

    component = 'controller'

    def __init__(self, node_name='controller', **kwargs):
        super().__init__(node_name, **kwargs)
        self.ctrl = None
        self.rho_min_value = math.nan
        self.hamiltonian_rho_min = math.nan
        v = self.declare_params(controller_params(self.model_name), self._apply)
        self.state_names = self.ctrl.model.state_names
        self.tick_time = 0.0
        self.pub_cmd = self.create_publisher(JointState, 'voltage_command', self.qos)
        self.pub_sp = self.create_publisher(JointState, 'setpoint', self.qos)
        self.create_subscription(JointState, 'state_estimate', self._on_estimate, self.qos)
        if v['rho_min_period'] > 0:
            self.create_timer(v['rho_min_period'], self._update_rho_min)
        self.create_timer(v['diagnostics_period'], self.publish_diagnostics)

    def _apply(self, v):
        model = model_from_values(self.model_name, v)
        setpoint = FlatSetpoint(model, reference_from_values(v))
        Q = validate_weight_matrix(v['Q'], model.n)
        if self.ctrl is None:
            self.ctrl = HInfController(model, setpoint, Q, v['r'], v['rho'], v['method'],
                                       v['feedforward'], v['u_max'], v['ff_gate'])
            return
        if v['method'] == 'hinf' and self.ctrl.last_x is not None:
            bound = self.ctrl.rho_min(Q=Q, r=v['r'])
            if not v['rho'] > bound.rho_min:
                raise ValueError(f'rho={v["rho"]} is below rho_min={bound.rho_min:.4g} at the '
                                 'current operating point: (6.111) has no positive '
                                 'semi-definite stabilizing solution')
        c = self.ctrl
        c.model, c.setpoint, c.Q, c.r, c.rho = model, setpoint, Q, v['r'], v['rho']
        c.set_method(v['method'])
        c.feedforward, c.u_max, c.ff_gate = v['feedforward'], v['u_max'], v['ff_gate']

    def _on_estimate(self, msg):
        try:
            x_hat = read_joint_state(msg, self.state_names)
            t_ns = stamp_to_ns(msg.header.stamp)
            self.check_stamp(t_ns)
        except InputRejected as exc:
            self.rejections.reject('state_estimate', exc)
            return
        t0 = time.perf_counter()
        u = self.ctrl.compute(t_ns * 1e-9, x_hat)
        self.last_stamp_ns = t_ns
        self.pub_cmd.publish(joint_state(('voltage',), t_ns, effort=(u,)))
        self.tick_time = time.perf_counter() - t0
        self.pub_sp.publish(joint_state(self.state_names, t_ns, self.ctrl.last_setpoint))

    def _update_rho_min(self):
        if self.ctrl.last_x is None:
            return
        bound = self.ctrl.rho_min()
        self.rho_min_value = bound.rho_min
        self.hamiltonian_rho_min = bound.hamiltonian_rho_min

    def diagnostic_values(self):
        values = dict(self.ctrl.diagnostics())
        values.update({'tick_time_us': self.tick_time * 1e6, 'rho': self.ctrl.rho,
                       'rho_min': self.rho_min_value,
                       'hamiltonian_rho_min': self.hamiltonian_rho_min})
        level = WARN if self.ctrl.infeasible_ticks else OK
        return level, 'running', values


def main(argv=None):
    return main_for(lambda context: ControllerNode(context=context),
                    'MEMS controller node', argv)


if __name__ == '__main__':
    main()
