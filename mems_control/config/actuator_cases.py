"""The microactuator's acceptance grid without ROS: one configuration for every case.

`DEFAULTS` is the `microactuator` scenario resolved as its nodes declare it (the schema's
defaults of `config.actuator_methods` and `config.plant`, with the scenario's choices: noise
and seed), grouped for the grid ζ, r_e ∈ {0.1, 0.3, 1, 2, 3}:

* `sim`        — plant simulator settings (not seen by observer/controller);
* `staircase`  — levels, step time, smoothing-filter bandwidth ω and start y0, shared by the
                 estimator and the controller (each builds its own ReferenceFilter from it);
* `gains`      — poles of K (A − BKᵀ) and K_o (A − K_oCᵀ), shared by estimator and controller;
* `observer`   — FlatnessObserver options (nominal ζ̂ for reporting q̂);
* `controller` — AdaptiveFuzzyController keyword arguments.

`CHAPTER` is the chapter's form (config/microactuator_chapter.yaml) and `RE_SMALL_CONFIG`
its documented overrides for r_e = 0.1 (config/microactuator_re01.yaml; the default needs none)
and `SCENARIOS` the staircases of the chapter's five simulation tests (section 6.2.7 shows five
tracking tests without giving the setpoints; config/microactuator_test*.yaml): below and past
the pull-in point x = 1/3, descending, and close to contact (0.9).

`run_case(zeta, r_e, ...)` runs one case (`loop.actuator_loop.run_staircase` has its metrics).
"""
import copy

from mems_control.config.actuator_methods import controller_kwargs
from mems_control.config.factories import loop_values
from mems_control.config.files import load_scenario
from mems_control.loop.actuator_loop import run_staircase
from mems_control.numerics.controllers.adaptive_fuzzy import AdaptiveFuzzyController
from mems_control.numerics.estimators.flatness_observer import (FlatnessObserver, feedback_gain,
                                                                observer_gain)
from mems_control.numerics.reference_filter import reference_from_params
from mems_sim.models.microactuator import Microactuator, MicroactuatorParams
from mems_sim.simulator import PlantSimulator

SCENARIO = 'microactuator'

# r_e = 0.1 under CHAPTER: the true input gain g = (4/(9 r_e)) q ≈ 4.4 q ≈ 3.4–6.4 on the
# staircase is ~10× the chapter's ĝ0 = 0.35, so the loop gain g/ĝ ≈ 10–18 is far past the
# fast-oscillation limit (linearized eigenvalues up to +9). The linearized loop is stable over
# ζ ∈ {0.1, 1, 3}, x_eq ∈ [0.05, 0.9] for ĝ ∈ [2.9, 4.7] (slowest eigenvalue −0.12 at ĝ = 3):
# ĝ0 = 3. Nothing else changes. With the chapter's ĝ0 the loop does not reach contact but
# chatters at u_max (steady RMS 0.5–2.5e-2 on 12-unit steps).
RE_SMALL_CONFIG = {'controller': {'theta_g0': 3.0}}

SCENARIOS = {
    'test1_below_pullin': [0.1, 0.2, 0.3],
    'test2_past_pullin': [0.2, 0.5, 0.7],
    'test3_descending': [0.7, 0.5, 0.2],
    'test4_wide': [0.3, 0.6, 0.4, 0.8],
    'test5_near_contact': [0.5, 0.7, 0.9],
}


def scenario_config(params):
    """Return the grid configuration of a merged microactuator parameter dict."""
    v = loop_values(params)
    p, e, c = v['plant'], v['estimator'], v['controller']
    return {
        'sim': {'dt': p['dt'], 'substeps': p['substeps'], 'sigma_v': p['sigma_v'],
                'sigma_w': p['sigma_w'], 'dropout': p['dropout'], 'seed': p['seed'],
                'x0': p['initial_state']},
        'staircase': {k: c[f'staircase.{k}']
                      for k in ('levels', 'step_time', 'bandwidth', 'y0')},
        'gains': {'K_poles': c['K_poles'], 'Ko_poles': c['Ko_poles']},
        'observer': {'zeta_hat': e['zeta_hat']},
        # zeta_hat, solve_each_tick: the controller's own switches, not node parameters
        'controller': dict(controller_kwargs(c), zeta_hat=None, solve_each_tick=False),
    }


DEFAULTS = scenario_config(load_scenario(SCENARIO))
# the chapter's form (config/microactuator_chapter.yaml), the comparison of the default
CHAPTER = scenario_config(load_scenario('microactuator_chapter'))


def merged_config(overrides=None, base=None):
    """Return a deep copy of `base` (DEFAULTS) with nested `overrides` (unknown keys refused)."""
    cfg = copy.deepcopy(DEFAULTS if base is None else base)
    for group, values in (overrides or {}).items():
        if group not in cfg:
            raise ValueError(f'unknown configuration group {group!r}; known: {sorted(cfg)}')
        for key, val in values.items():
            if key not in cfg[group]:
                raise ValueError(f'unknown key {group}.{key}; known: {sorted(cfg[group])}')
            cfg[group][key] = copy.deepcopy(val)
    return cfg


def make_reference(cfg):
    """Return a fresh smoothed staircase of the configuration's `staircase` group."""
    return reference_from_params(**cfg['staircase'])


def build_estimator_controller(cfg):
    """Return (FlatnessObserver, AdaptiveFuzzyController) of one configuration.

    Each owns its own reference filter, both use the same K and K_o. The controller is
    attached to the observer (in-process flat estimate).
    """
    K = feedback_gain(cfg['gains']['K_poles'])
    K_o = observer_gain(cfg['gains']['Ko_poles'])
    obs = FlatnessObserver(make_reference(cfg), K, K_o, **cfg['observer'])
    ctl = AdaptiveFuzzyController.from_config(make_reference(cfg), K, K_o, cfg['controller'])
    ctl.attach(obs)
    return obs, ctl


def build_case(zeta, r_e, cfg):
    """Return (PlantSimulator, observer, controller) of the plant (ζ, r_e) under `cfg`."""
    model = Microactuator(MicroactuatorParams(zeta=zeta, r_e=r_e))
    s = cfg['sim']
    sim = PlantSimulator(model, s['x0'], s['dt'], substeps=s['substeps'], measured=('x',),
                         sigma_w=s['sigma_w'], sigma_v=s['sigma_v'],
                         dropout=s['dropout'], seed=s['seed'])
    obs, ctl = build_estimator_controller(cfg)
    return sim, obs, ctl


def run_case(zeta, r_e, levels=None, step_time=None, overrides=None, duration=None, base=None):
    """Run one (ζ, r_e) case over a staircase; return the metrics of `run_staircase`.

    `levels`/`step_time` default to the configuration's staircase; `overrides` is a nested
    dict as in `merged_config` over `base` (DEFAULTS, or e.g. CHAPTER); `duration` defaults
    to len(levels)·step_time.
    """
    cfg = merged_config(overrides, base)
    if levels is not None:
        cfg['staircase']['levels'] = list(levels)
    if step_time is not None:
        cfg['staircase']['step_time'] = float(step_time)
    st = cfg['staircase']
    if duration is None:
        duration = len(st['levels']) * st['step_time']
    sim, obs, ctl = build_case(zeta, r_e, cfg)
    res = run_staircase(sim, obs, ctl, int(round(duration / cfg['sim']['dt'])), st['levels'],
                        st['step_time'], st['y0'])
    return {'zeta': zeta, 'r_e': r_e, **res}
