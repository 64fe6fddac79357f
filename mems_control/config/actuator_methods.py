"""Parameters and construction of the microactuator's estimator and controller methods.

The methods are `flatness_observer` (6.43–6.44) and `adaptive_fuzzy` (6.32–6.67).

These specs are the one place of the microactuator loop's defaults (one configuration for
the whole grid ζ, r_e ∈ {0.1, 0.3, 1, 2, 3}); `config.actuator_cases` and
config/microactuator.yaml derive from them. Both nodes build their own `ReferenceFilter` from
the same `staircase.*` parameters and use the same gains from `K_poles`/`Ko_poles` (the
observer needs the controller's nominal chain input, see
`mems_control.numerics.estimators.flatness_observer`): keep these parameters equal in both
nodes' sections. The controller never receives ζ or r_e.

How the defaults were derived (`loop.actuator_loop.linearized_closed_loop` is the tool):
linearize the whole loop — plant (6.25) at an equilibrium x_eq, observer (6.43), −Kᵀê, u_a and
f̂ as a leaky integrator of ẽ1 and e_y — with ĝ frozen, over ζ, r_e ∈ {0.1, 0.3, 1, 2, 3} and
x_eq ∈ {0.2, 0.35, 0.5, 0.7}: K/K_o poles −3/−50, ĝ = θ_g0 = 1.05 (γ_g = 0),
γ_f|p_1n| = 3000, γ_t = 4 and the leak σ_f = 0.3 give every eigenvalue ≤ −0.17. The leak
brings f̂ back to 0, its value at rest (u_s holds every equilibrium), so that the lag of a
start from rest is not paid back as overshoot. docs/models.md section 2.5 has the reasoning;
the chapter's form (config/microactuator_chapter.yaml) sets γ_t = σ_f = 0.
"""
from mems_control.config.schema import Param
from mems_control.numerics.controllers.adaptive_fuzzy import AdaptiveFuzzyController
from mems_control.numerics.estimators.flatness_observer import (ESTIMATE_NAMES, FlatnessObserver,
                                                                feedback_gain, observer_gain)
from mems_control.numerics.reference_filter import Staircase, reference_from_params

FUZZY_CENTERS = [[0.0, 0.4, 0.8], [-0.5, 0.0, 0.5], [-0.5, 0.0, 0.5]]   # per (y, ẏ, ÿ)


def shared_specs():
    """Return the staircase and gain parameters both nodes must agree on."""
    return [
        Param('staircase.levels', [0.2, 0.5, 0.7], 'Deflection setpoints, one per step.',
              'float_list', lo=0.0, hi=0.99),
        Param('staircase.step_time', 30.0, 'Time each level is held.', lo=0.0, lo_open=True),
        Param('staircase.bandwidth', 0.5, 'Bandwidth ω of the third-order filter ω³/(s+ω)³ '
              'that smooths the staircase into y_d.', lo=0.0, lo_open=True),
        Param('staircase.y0', 0.0, 'Initial state of the smoothing filter.', lo=0.0, hi=0.99,
              read_only=True),
        Param('K_poles', [-3.0] * 3, 'Poles of A − BKᵀ (3, negative).', 'float_list',
              read_only=True),
        Param('Ko_poles', [-50.0] * 3, 'Poles of A − K_oCᵀ (3, negative).', 'float_list',
              read_only=True),
    ]


def make_reference(v):
    """Return a fresh smoothed staircase y_d of the `staircase.*` values."""
    if not v['staircase.levels']:
        raise ValueError('staircase.levels must not be empty')
    return reference_from_params(v['staircase.levels'], v['staircase.step_time'],
                                 v['staircase.bandwidth'], v['staircase.y0'])


def _schedule(v):
    return Staircase.uniform(v['staircase.levels'], v['staircase.step_time'])


def gains(v):
    """Return (K, K_o) of the pole parameters (6.43–6.44)."""
    for name in ('K_poles', 'Ko_poles'):
        if len(v[name]) != 3 or max(v[name]) >= 0.0:
            raise ValueError(f'{name} needs 3 negative poles, got {v[name]}')
    return feedback_gain(v['K_poles']), observer_gain(v['Ko_poles'])


# -- estimator ----------------------------------------------------------------------------
def observer_specs():
    """Return the flatness observer's parameters."""
    return [*shared_specs(),
            Param('zeta_hat', 1.0, 'Nominal ζ used only to report q̂ through (6.19).', lo=0.0)]


def build_observer(v):
    """Return the flatness observer of a full set of estimator values (ValueError if invalid)."""
    K, K_o = gains(v)
    return FlatnessObserver(make_reference(v), K, K_o, zeta_hat=v['zeta_hat'])


def update_observer(obs, v):
    """Apply changed tunables; the reference schedule is replaced, its state kept."""
    if v['staircase.bandwidth'] != obs.reference.bandwidth:
        raise ValueError('staircase.bandwidth cannot change while running')
    obs.reference.set_schedule(_schedule(v))
    obs.zeta_hat = float(v['zeta_hat'])


# -- controller ---------------------------------------------------------------------------
_TUNABLE = ('r', 'rho', 'Q1', 'Q2', 'gamma_f', 'gamma_g', 'm_theta_f', 'm_theta_g', 'g_min',
            'u_max', 'contact_guard', 'use_ub', 'literal_signs', 'freeze_on_saturation',
            'max_adapt_dt', 'slew_rate', 'gamma_t', 'normalized_laws',
            'static_feedforward', 'sigma_f')     # slew_rate: the controller node's guard_params


def controller_specs():
    """Return the adaptive neurofuzzy controller's parameters."""
    return [
        *shared_specs(),
        Param('r', 0.1, 'Input weight r of (6.59) and u_a (6.62).', lo=0.0, lo_open=True),
        Param('rho', 1.0, 'Attenuation level ρ of (6.59).', lo=0.0, lo_open=True),
        Param('Q1', [1.0] * 3, 'Q1 of the Lyapunov equation (6.58) (3 or 9).', 'float_list'),
        Param('Q2', [1.0] * 3, 'Q2 of the Riccati equation (6.59) (3 or 9).', 'float_list'),
        Param('fuzzy_centers', [c for row in FUZZY_CENTERS for c in row],
              'Gaussian centers, 3 per flat variable (y, ẏ, ÿ), row by row.', 'float_list',
              read_only=True),
        Param('fuzzy_spreads', [0.3, 0.4, 0.4], 'Gaussian spreads per flat variable.',
              'float_list', read_only=True),
        Param('gamma_f', 318.0, 'Adaptation gain of θ_f (6.66).', lo=0.0),
        Param('gamma_g', 0.0, 'Adaptation gain of θ_g (6.67).', lo=0.0),
        Param('theta_f0', 0.0, 'Initial weights of f̂.', read_only=True),
        Param('theta_g0', 1.05, 'Initial weights of ĝ.', lo=0.0, lo_open=True,
              read_only=True),
        Param('m_theta_f', 50.0, 'Projection bound ‖θ_f‖ ≤ m.', lo=0.0, lo_open=True),
        Param('m_theta_g', 50.0, 'Projection bound ‖θ_g‖ ≤ m.', lo=0.0, lo_open=True),
        Param('g_min', 0.02, 'Floor of ĝ (never reaches zero).', lo=0.0, lo_open=True),
        Param('u_max', 3.0, 'Voltage limit 0 ≤ u ≤ u_max.', lo=0.0, lo_open=True),
        Param('contact_guard', 0.95, 'Deflection at which the command is cut (contact at 1).',
              lo=0.0, lo_open=True, hi=0.999),
        Param('use_ub', False, 'Add u_b of (6.63) (off: it drives to contact).', 'bool'),
        Param('literal_signs', False, "The chapter's literal signs (experiments).", 'bool'),
        Param('freeze_on_saturation', True, 'Freeze adaptation while u saturates.', 'bool'),
        Param('max_adapt_dt', 0.1, 'Longest interval one adaptation step covers.', lo=0.0,
              lo_open=True),
        Param('gamma_t', 4.0, 'Gain of the tracking error y − y_d in the f-law (integral '
              'action; 0: the chapter).', lo=0.0),
        Param('sigma_f', 0.3, 'Leak σ of the f-law, θ̇_f −= σ θ_f (σ-modification; 0: the '
              'chapter).', lo=0.0),
        Param('static_feedforward', True, 'Add the static voltage u_s(y_d) of the normalized '
              'model (independent of ζ, r_e) to the command.', 'bool'),
        Param('normalized_laws', True, 'Divide the laws by ‖φ‖² (ḟ̂ = γ_f w ẽ1 + γ_t e_y).',
              'bool'),
    ]


def _tunables(v):
    return {name: v[name] for name in _TUNABLE}


def controller_kwargs(v):
    """Return the `AdaptiveFuzzyController` keyword arguments of a set of controller values."""
    centers = list(v['fuzzy_centers'])
    if len(centers) != 9 or len(v['fuzzy_spreads']) != 3:
        raise ValueError('fuzzy_centers needs 9 values (3 per flat variable) and '
                         'fuzzy_spreads 3')
    return dict(_tunables(v), centers=[centers[i:i + 3] for i in (0, 3, 6)],
                spreads=list(v['fuzzy_spreads']), theta_f0=v['theta_f0'],
                theta_g0=v['theta_g0'])


def build_controller(v):
    """Return the adaptive controller of a full set of controller values (ValueError if bad)."""
    K, K_o = gains(v)
    return AdaptiveFuzzyController(make_reference(v), K, K_o, **controller_kwargs(v))


def update_controller(ctrl, v):
    """Validate and apply tunables at once (set_params is all or nothing)."""
    if v['staircase.bandwidth'] != ctrl.reference.bandwidth:
        raise ValueError('staircase.bandwidth cannot change while running')
    schedule = _schedule(v)
    ctrl.set_params(**_tunables(v))
    ctrl.reference.set_schedule(schedule)


__all__ = ['ESTIMATE_NAMES', 'build_controller', 'build_observer', 'controller_kwargs',
           'controller_specs', 'observer_specs', 'update_controller', 'update_observer']
