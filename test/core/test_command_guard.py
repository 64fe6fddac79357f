"""What a controller may emit beyond its law (`command_guard`), without ROS.

The slew-rate limit, the safe values, and both controllers' limits on their own commands
and on an external (safe) one.
"""
import math

import numpy as np
import pytest

from mems_control.config import actuator_methods
from mems_control.config.controller import (adaptive_fuzzy_params, controller_from_values,
                                            controller_params)
from mems_control.numerics.controllers.command_guard import SlewRateLimit, safe_value

X_HAT = np.array([0.3, -0.1, 0.2, 0.05])


def vdp_controller(slew_rate=0.0):
    """Build the H∞ controller of the default parameters with `slew_rate`."""
    v = {p.name: p.default for p in controller_params('vdp_duffing')}
    return controller_from_values('vdp_duffing', {**v, 'slew_rate': slew_rate})


def test_slew_rate_limit_bounds_every_step_and_zero_disables():
    rng = np.random.default_rng(5)
    target = rng.uniform(-10, 10, 200)
    times = np.cumsum(rng.uniform(0.005, 0.02, 200))
    lim = SlewRateLimit(50.0)
    out = np.array([lim.limit(t, u, -8.0, 8.0) for t, u in zip(times, target)])
    steps = np.abs(np.diff(out)) - 50.0 * np.diff(times)
    assert steps.max() <= 1e-12 and lim.limited > 100
    assert np.all(np.abs(out) <= 8.0)
    off = SlewRateLimit(0.0)
    assert [off.limit(t, u, -8.0, 8.0) for t, u in zip(times, target)] == list(
        np.clip(target, -8.0, 8.0)) and off.limited == 0
    with pytest.raises(ValueError, match='slew_rate'):
        SlewRateLimit(-1.0)


def test_safe_values():
    assert safe_value('zero', 3.0, 5.0, 1.0, 0.5) == 0.0
    assert safe_value('hold', 3.0, 1.0, 1.0, 0.5) == 3.0
    assert safe_value('hold', 3.0, 2.0, 1.0, 0.5) == pytest.approx(3.0 * math.exp(-2.0),
                                                                   rel=1e-15)


def test_hinf_slew_rate_after_saturation():
    """Limit the H∞ law's slew after its saturation.

    Estimates far apart: the unlimited law jumps by up to 2·u_max between ticks; with
    slew_rate 200 every step is ≤ 200·Ts, the output stays in ±u_max, and limited ticks are
    counted; slew_rate 0 gives exactly the unlimited law.
    """
    xs = [X_HAT * s for s in (1, -40, 40, -40, 3, 0.5, -2, 40)]
    free, lim, off = vdp_controller(), vdp_controller(200.0), vdp_controller(0.0)
    u_free = [free.compute(k * 0.01, x) for k, x in enumerate(xs)]
    u_lim = [lim.compute(k * 0.01, x) for k, x in enumerate(xs)]
    u_off = [off.compute(k * 0.01, x) for k, x in enumerate(xs)]
    assert max(np.abs(np.diff(u_free))) > 10.0
    assert max(np.abs(np.diff(u_lim))) <= 200.0 * 0.01 + 1e-12
    assert max(np.abs(u_lim)) <= lim.u_max and lim.diagnostics()['slew_limited'] >= 5
    assert u_off == u_free and off.diagnostics()['slew_limited'] == 0


def adaptive_controller(**over):
    """Build the adaptive fuzzy controller of the default parameters with `over`."""
    v = {p.name: p.default for p in adaptive_fuzzy_params('microactuator')}
    v.update(over)
    return actuator_methods.build_controller(v)


def test_adaptive_external_command_respects_bounds_and_slew():
    c = adaptive_controller(slew_rate=5.0)
    assert c.external_command(0.0, -1.0) == 0.0                  # [0, u_max]
    assert c.external_command(0.01, 10.0) == pytest.approx(0.05, abs=1e-15)   # 5·0.01
    c2 = adaptive_controller()
    assert c2.external_command(0.0, 10.0) == c2.u_max
    with pytest.raises(ValueError, match='slew_rate'):
        c2.set_params(slew_rate=-1.0)
