"""The controller's parameter schema per method, the controller built from its values, updates.

ρ is checked against ρ_min by one function wherever it is set (`rho_refusal`): at start-up
(`controller_from_values`, the node's configure and `mems run --offline` alike) at the
initial operating point, and at runtime (`update_hinf`) at the last tick's estimate; both
refuse with the same reason. A runtime update rebuilds only what the changed values touch
(the model, the flat setpoint) and bisects ρ_min only when ρ, Q, r, the method or the model
changed.
"""
import copy
import dataclasses

from mems_control.config import actuator_methods
from mems_control.config.models import loop_io_specs, model_from_values, model_param_specs
from mems_control.config.estimator import extra_names
from mems_control.config.schema import ConfigError, Param
from mems_control.numerics.controllers.adaptive_fuzzy import chain_weights
from mems_control.numerics.controllers.command_guard import SAFE_MODES
from mems_control.numerics.controllers.hinf import METHODS, HInfController
from mems_control.numerics.setpoints import REFERENCE_KINDS, FlatSetpoint, Reference
from mems_control.numerics.weights import weight_matrix
from mems_sim.jit import load_kernels
from mems_sim.models import MODELS

RHO_MIN_PERIOD_MAX = 3600.0     # s: the longest rho_min_period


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


def guard_params():
    """Watchdog, safe command and slew-rate limit (both methods)."""
    return [
        Param('watchdog_periods', 4, 'Safe state once the latest /clock is more than this many '
              'periods after the last estimate while the estimator is lost (its liveliness '
              'lapsed) or unknown (0: off).', 'int', lo=0, hi=1_000_000),
        Param('watchdog_late_periods', 50, 'The same bound while the estimator is alive (its '
              'liveliness asserted): a late estimate is waited for, the plant holding the last '
              'command (at least watchdog_periods).', 'int', lo=0, hi=1_000_000),
        Param('safe_mode', 'zero', "Safe command: 'zero', or 'hold' the last command decaying "
              'as exp(-(t - t_last)/safe_decay).', 'str', choices=SAFE_MODES),
        Param('safe_decay', 1.0, "Decay time constant of 'hold' (simulated time units).",
              lo=0.0, lo_open=True),
        Param('slew_rate', 0.0, 'Slew-rate limit |u_k - u_k-1| <= slew_rate (t_k - t_k-1), '
              'V per simulated time unit, after saturation (0: off).', lo=0.0),
    ]


def controller_params(model_name):
    n = MODELS[model_name].n
    return [
        *model_param_specs(model_name),
        Param('method', 'hinf', 'Control law.', 'str', choices=METHODS),
        Param('Q', [1.0] * n, 'State weight Q of (6.111) (n diagonal or n² entries).',
              'float_list'),
        Param('r', 0.01, 'Input weight r of (6.111)-(6.112).', lo=0.0, lo_open=True),
        Param('rho', 6.0, 'Attenuation level ρ of (6.111); must exceed ρ_min at the operating '
              'point (checked at start-up at x̂ = 0 and at every change at the last estimate).',
              lo=0.0, lo_open=True),
        Param('feedforward', True, 'Add the flatness feed-forward (6.127).', 'bool'),
        Param('estimated', '', 'Extra entries of state_estimate (comma-separated: gamma1, '
              'Omega2, k, gamma2, delta, d2, d4) taken into the model at every tick: its '
              "linearization, flat setpoint and feed-forward; '' for the nominal model. The "
              "estimator's `estimated` must list them.", 'str', read_only=True),
        Param('u_max', 50.0, 'Voltage limit |u| <= u_max.', lo=0.0, lo_open=True),
        Param('ff_gate', 0.2, 'Carrier mode: no feed-forward where |cos ντ| < ff_gate.',
              lo=0.0, hi=1.0),
        *reference_params(),
        Param('rho_min_period', 20.0, 'Seconds between ρ_min evaluations for /diagnostics, '
              'of simulated time or wall time as diagnostics_clock says (0: off; a ρ change '
              'is checked at once).',
              lo=0.0, hi=RHO_MIN_PERIOD_MAX, read_only=True),
        *guard_params(),
        *loop_io_specs(),
    ]


def adaptive_fuzzy_params(model_name):
    return [
        *model_param_specs(model_name, with_physics=False),
        Param('method', 'adaptive_fuzzy', 'Control law.', 'str', choices=('adaptive_fuzzy',),
              read_only=True),
        *actuator_methods.controller_specs(),
        *guard_params(),
        *loop_io_specs(),
    ]


def reference_from_values(v):
    return Reference.from_dict({f: v[f'reference.{f}'] for f in REFERENCE_FIELDS})


def rho_refusal(ctrl, rho, Q=None, r=None, model=None):
    """Return why `rho` cannot work at the controller's operating point, or None.

    ρ must exceed ρ_min of (6.111) (`HInfController.rho_min`: the (6.80) test, bisected) at
    the operating point: the last tick's estimate, x̂ = 0 before the first one (start-up).
    `Q`, `r`, `model`: the candidate values (default: the controller's).
    """
    probe = ctrl
    if model is not None and model is not ctrl.model:
        probe = copy.copy(ctrl)       # rho_min reads only the model, Q, r and the estimate
        probe.model = model
    bound = probe.rho_min(Q=Q, r=r)
    if rho > bound.rho_min:
        return None
    return (f'rho={rho} is below rho_min={bound.rho_min:.4g} at the current operating point: '
            '(6.111) has no positive semi-definite stabilizing solution')


def check_rho(ctrl, v, Q=None, model=None):
    """Raise ValueError with `rho_refusal`'s reason if method hinf cannot work with `v`'s ρ."""
    if v['method'] != 'hinf':
        return
    reason = rho_refusal(ctrl, v['rho'], Q, v['r'], model)
    if reason:
        raise ValueError(reason)


def check_weights(model_name, v):
    """Refuse (ValueError) a weight that does not fit, before anything is built.

    H∞: Q of the model's state; adaptive: Q1, Q2 of the error chain (`chain_weights`).
    """
    if v['method'] == 'adaptive_fuzzy':
        chain_weights(v['Q1'], v['Q2'])
    else:
        weight_matrix('Q', v['Q'], model_from_values(model_name, v).n)


def controller_from_values(model_name, v):
    """Return the controller of a full set of controller values (ValueError if invalid).

    The node builds it so at start-up, and so does `mems run --offline`, then loads the
    compiled kernels (`load_kernels`: no tick pays it); an H∞ controller whose ρ is below
    ρ_min at the initial operating point is refused (`check_rho`).
    """
    if v['method'] == 'adaptive_fuzzy':
        ctrl = actuator_methods.build_controller(v)
        load_kernels()
        return ctrl
    model = model_from_values(model_name, v)
    ctrl = HInfController(model, FlatSetpoint(model, reference_from_values(v)),
                          weight_matrix('Q', v['Q'], model.n), v['r'], v['rho'],
                          v['method'], v['feedforward'], v['u_max'], v['ff_gate'],
                          slew_rate=v['slew_rate'], estimated=extra_names(v['estimated']))
    check_rho(ctrl, v)
    load_kernels()
    return ctrl


def model_names(model_name):
    """Return the names of the values the model is built from (`model_from_values`)."""
    return {'input_mode', *(f.name for f in dataclasses.fields(MODELS[model_name]().params))}


def update_hinf(ctrl, model_name, old, new):
    """Apply the controller values `new` (committed: `old`) to a running `HInfController`.

    Only what changed is rebuilt: the model when one of its values changed, the flat setpoint
    when the model or the reference did, Q when Q did; ρ_min is bisected (`check_rho`) only
    when ρ, Q, r, the method or the model changed. ValueError to refuse, before anything is
    applied.
    """
    changed = {name for name, value in new.items() if old.get(name) != value}
    model = ctrl.model
    if changed & model_names(model_name):
        model = model_from_values(model_name, new)
    setpoint = ctrl.setpoint
    if model is not ctrl.model or any(name.startswith('reference.') for name in changed):
        setpoint = FlatSetpoint(model, reference_from_values(new))
    Q = weight_matrix('Q', new['Q'], model.n) if 'Q' in changed else ctrl.Q
    if model is not ctrl.model or changed & {'rho', 'Q', 'r', 'method'}:
        check_rho(ctrl, new, Q, model)
    ctrl.model, ctrl.setpoint, ctrl.Q, ctrl.r, ctrl.rho = model, setpoint, Q, new['r'], new['rho']
    ctrl.set_method(new['method'])
    ctrl.feedforward, ctrl.u_max, ctrl.ff_gate = new['feedforward'], new['u_max'], new['ff_gate']
    ctrl.slew.rate = new['slew_rate']


DEFAULT_METHOD = 'hinf'


def methods(model_name):
    """Return the control laws for `model_name`: hinf or lqr; the microactuator adaptive_fuzzy."""
    return ('adaptive_fuzzy',) if model_name == 'microactuator' else METHODS


def check_method(model_name, method):
    """Return `method` if it is a control law for `model_name`, else raise ConfigError."""
    if method not in methods(model_name):
        raise ConfigError(f'controller method {method!r} does not apply to model '
                          f'{model_name!r}: the coupled MEMS takes hinf or lqr, the '
                          'microactuator adaptive_fuzzy')
    return method


def controller_specs(model_name, method):
    """Return the parameter specs of the controller for `method`."""
    return adaptive_fuzzy_params(model_name) if method == 'adaptive_fuzzy' else (
        controller_params(model_name))
