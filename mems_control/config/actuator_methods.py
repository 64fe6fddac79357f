"""Parameters and construction of the microactuator's methods for the estimator and controller
nodes: `flatness_observer` (6.43–6.44) and `adaptive_fuzzy` (6.32–6.67).

Both nodes build their own `ReferenceFilter` from the same `reference.*` parameters and use
the same gains from `K_poles`/`Ko_poles` (the observer needs the controller's nominal chain
input, see `mems_control.numerics.estimators.flatness_observer`): keep these parameters equal in both
nodes' sections. The controller never receives ζ or r_e. Defaults mirror
`mems_control.loop.actuator_loop.DEFAULTS`.
"""
import numpy as np

from mems_control.loop.actuator_loop import DEFAULTS
from mems_control.numerics.controllers.adaptive_fuzzy import AdaptiveFuzzyController
from mems_control.numerics.estimators.flatness_observer import (ESTIMATE_NAMES, FlatnessObserver,
                                                      feedback_gain, observer_gain)
from mems_control.config.schema import Param, diag_or_full
from mems_control.numerics.reference_filter import ReferenceFilter, Staircase

_REF = DEFAULTS['reference']
_GAINS = DEFAULTS['gains']
_CTRL = DEFAULTS['controller']


def shared_specs():
    """Reference and gain parameters both nodes must agree on."""
    return [
        Param('reference.levels', list(_REF['levels']), 'Staircase of deflection setpoints.',
              'float_list', lo=0.0, hi=0.99),
        Param('reference.step_time', _REF['step_time'], 'Time each level is held.', lo=0.0,
              lo_open=True),
        Param('reference.bandwidth', _REF['bandwidth'],
              'Bandwidth ω of the third-order reference filter ω³/(s+ω)³.', lo=0.0,
              lo_open=True),
        Param('reference.y0', _REF['y0'], 'Initial state of the reference filter.', lo=0.0,
              hi=0.99, read_only=True),
        Param('K_poles', list(_GAINS['K_poles']), 'Poles of A − BKᵀ (3, negative).',
              'float_list', read_only=True),
        Param('Ko_poles', list(_GAINS['Ko_poles']), 'Poles of A − K_oCᵀ (3, negative).',
              'float_list', read_only=True),
    ]


def make_reference(v):
    levels = v['reference.levels']
    if not levels:
        raise ValueError('reference.levels must not be empty')
    return ReferenceFilter(Staircase.uniform(levels, v['reference.step_time']),
                           bandwidth=v['reference.bandwidth'], y0=v['reference.y0'])


def gains(v):
    for name in ('K_poles', 'Ko_poles'):
        if len(v[name]) != 3 or max(v[name]) >= 0.0:
            raise ValueError(f'{name} needs 3 negative poles, got {v[name]}')
    return feedback_gain(v['K_poles']), observer_gain(v['Ko_poles'])


# -- estimator ----------------------------------------------------------------------------
def observer_specs():
    return [*shared_specs(),
            Param('zeta_hat', DEFAULTS['observer']['zeta_hat'],
                  'Nominal ζ used only to report q̂ through (6.19).', lo=0.0)]


def build_observer(v):
    K, K_o = gains(v)
    return FlatnessObserver(make_reference(v), K, K_o, zeta_hat=v['zeta_hat'])


def update_observer(obs, v):
    """Apply changed tunables; the reference schedule is replaced, its state kept."""
    if v['reference.bandwidth'] != obs.reference.bandwidth:
        raise ValueError('reference.bandwidth cannot change while running')
    obs.reference.set_schedule(Staircase.uniform(v['reference.levels'],
                                                 v['reference.step_time']))
    obs.zeta_hat = float(v['zeta_hat'])


# -- controller ---------------------------------------------------------------------------
_TUNABLE = ('r', 'rho', 'gamma_f', 'gamma_g', 'm_theta_f', 'm_theta_g', 'g_min', 'u_max',
            'contact_guard', 'use_ub', 'literal_signs', 'freeze_on_saturation',
            'max_adapt_dt', 'slew_rate')     # slew_rate: the controller node's guard_params


def controller_specs():
    c = _CTRL
    return [
        *shared_specs(),
        Param('r', c['r'], 'Input weight r of (6.59) and u_a (6.62).', lo=0.0, lo_open=True),
        Param('rho', c['rho'], 'Attenuation level ρ of (6.59).', lo=0.0, lo_open=True),
        Param('Q1', [float(c['Q1'])] * 3, 'Q1 of the Lyapunov equation (6.58) (3 or 9).',
              'float_list'),
        Param('Q2', [float(c['Q2'])] * 3, 'Q2 of the Riccati equation (6.59) (3 or 9).',
              'float_list'),
        Param('fuzzy_centers', [v for row in c['centers'] for v in row],
              'Gaussian centers, 3 per flat variable (y, ẏ, ÿ), row by row.', 'float_list',
              read_only=True),
        Param('fuzzy_spreads', list(c['spreads']), 'Gaussian spreads per flat variable.',
              'float_list', read_only=True),
        Param('gamma_f', c['gamma_f'], 'Adaptation gain of θ_f (6.66).', lo=0.0),
        Param('gamma_g', c['gamma_g'], 'Adaptation gain of θ_g (6.67).', lo=0.0),
        Param('theta_f0', c['theta_f0'], 'Initial weights of f̂.', read_only=True),
        Param('theta_g0', c['theta_g0'], 'Initial weights of ĝ.', lo=0.0, lo_open=True,
              read_only=True),
        Param('m_theta_f', c['m_theta_f'], 'Projection bound ‖θ_f‖ ≤ m.', lo=0.0,
              lo_open=True),
        Param('m_theta_g', c['m_theta_g'], 'Projection bound ‖θ_g‖ ≤ m.', lo=0.0,
              lo_open=True),
        Param('g_min', c['g_min'], 'Floor of ĝ (never reaches zero).', lo=0.0, lo_open=True),
        Param('u_max', c['u_max'], 'Voltage limit 0 ≤ u ≤ u_max.', lo=0.0, lo_open=True),
        Param('contact_guard', c['contact_guard'],
              'Deflection at which the command is cut (contact at 1).', lo=0.0, lo_open=True,
              hi=0.999),
        Param('use_ub', c['use_ub'], 'Add u_b of (6.63) (off: it drives to contact).', 'bool'),
        Param('literal_signs', c['literal_signs'], "The chapter's literal signs (experiments).",
              'bool'),
        Param('freeze_on_saturation', c['freeze_on_saturation'],
              'Freeze adaptation while u saturates.', 'bool'),
        Param('max_adapt_dt', c['max_adapt_dt'], 'Longest interval one adaptation step covers.',
              lo=0.0, lo_open=True),
    ]


def _config(v):
    cfg = {name: v[name] for name in _TUNABLE}
    cfg['Q1'] = diag_or_full('Q1', v['Q1'], 3)
    cfg['Q2'] = diag_or_full('Q2', v['Q2'], 3)
    return cfg


def build_controller(v):
    K, K_o = gains(v)
    centers = np.asarray(v['fuzzy_centers'], dtype=float)
    if centers.size != 9 or len(v['fuzzy_spreads']) != 3:
        raise ValueError('fuzzy_centers needs 9 values (3 per flat variable) and '
                         'fuzzy_spreads 3')
    cfg = _config(v)
    cfg.update(centers=centers.reshape(3, 3).tolist(), spreads=list(v['fuzzy_spreads']),
               theta_f0=v['theta_f0'], theta_g0=v['theta_g0'])
    return AdaptiveFuzzyController(make_reference(v), K, K_o, **cfg)


def update_controller(ctrl, v):
    """Validate and apply tunables at once (set_params is all or nothing)."""
    if v['reference.bandwidth'] != ctrl.reference.bandwidth:
        raise ValueError('reference.bandwidth cannot change while running')
    schedule = Staircase.uniform(v['reference.levels'], v['reference.step_time'])
    ctrl.set_params(**_config(v))
    ctrl.reference.set_schedule(schedule)


__all__ = ['ESTIMATE_NAMES', 'build_controller', 'build_observer', 'controller_specs',
           'observer_specs', 'update_controller', 'update_observer']
