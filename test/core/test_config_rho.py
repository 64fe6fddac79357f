"""ρ against ρ_min wherever it is set, and runtime updates that rebuild only what changed.

At start-up (`controller_from_values`: the node's configure and the offline loop) ρ is checked
at the initial operating point x̂ = 0 with the reason of the runtime refusal; a runtime update
(`update_hinf`) of unchanged values rebuilds nothing and bisects nothing, a change rebuilds
only what it touches and bisects ρ_min only when ρ, Q, r, the method or the model changed.
"""
import numpy as np
import pytest

from mems_control.config import controller as cn
from mems_control.config.factories import loop_objects, loop_values
from mems_control.config.schema import ConfigError
from mems_control.numerics.controllers.hinf import HInfController
from mems_control.tools.session import prepare_params

LOW = 0.001


def controller_values(*overrides):
    return loop_values(prepare_params('vdp_duffing', 1.0, overrides=overrides))['controller']


def test_an_infeasible_rho_is_refused_at_start_up_with_the_runtime_reason():
    v = controller_values()
    ctrl = cn.controller_from_values('vdp_duffing', v)       # the default ρ = 6 is accepted
    assert ctrl.last_x is None                                # start-up: x̂ = 0
    bound = ctrl.rho_min().rho_min
    assert 1.0 < bound < v['rho']         # 4.64 at x̂ = 0 for the chapter's parameters
    reason = cn.rho_refusal(ctrl, LOW)
    assert reason == (f'rho={LOW} is below rho_min={bound:.4g} at the current operating '
                      'point: (6.111) has no positive semi-definite stabilizing solution')
    with pytest.raises(ValueError) as factory:
        cn.controller_from_values('vdp_duffing', controller_values(f'controller.rho={LOW}'))
    assert str(factory.value) == reason
    with pytest.raises(ConfigError) as offline:       # mems run --offline, the bench
        loop_objects(prepare_params('vdp_duffing', 1.0, overrides=[f'controller.rho={LOW}']))
    assert str(offline.value) == f"invalid parameter for node 'controller': {reason}"


def test_lqr_has_no_rho_to_check():
    ctrl = cn.controller_from_values('vdp_duffing', controller_values(
        'controller.method=lqr', f'controller.rho={LOW}'))
    assert ctrl.effective_rho == np.inf


class Counted:
    """Counts `HInfController.rho_min` calls (the bisection)."""

    def __init__(self, monkeypatch):
        self.calls = 0
        real = HInfController.rho_min

        def counted(ctrl, *args, **kwargs):
            self.calls += 1
            return real(ctrl, *args, **kwargs)
        monkeypatch.setattr(HInfController, 'rho_min', counted)


def running_controller():
    v = controller_values()
    ctrl = cn.controller_from_values('vdp_duffing', v)
    ctrl.compute(0.0, np.array([0.3, -0.1, 0.2, 0.05]))
    return ctrl, v


def parts(ctrl):
    return ctrl.model, ctrl.setpoint, ctrl.Q


@pytest.mark.parametrize('change, rebuilt, bisected', [
    ({}, (False, False, False), False),
    ({'u_max': 40.0, 'feedforward': False, 'slew_rate': 5.0, 'ff_gate': 0.3},
     (False, False, False), False),
    ({'reference.amplitudes': [0.5]}, (False, True, False), False),
    ({'rho': 7.0}, (False, False, False), True),
    ({'r': 0.02}, (False, False, False), True),
    ({'Q': [2.0, 1.0, 1.0, 1.0]}, (False, False, True), True),
    ({'method': 'lqr'}, (False, False, False), False),      # lqr: no ρ_min to clear
    ({'gamma1': 0.6}, (True, True, False), True)])
def test_an_update_rebuilds_and_bisects_only_for_what_changed(
        monkeypatch, change, rebuilt, bisected):
    ctrl, old = running_controller()
    before = parts(ctrl)
    count = Counted(monkeypatch)
    new = dict(old, **change)
    cn.update_hinf(ctrl, 'vdp_duffing', old, new)
    assert tuple(a is not b for a, b in zip(parts(ctrl), before)) == rebuilt
    assert count.calls == (1 if bisected else 0)
    for name, value in change.items():
        if name == 'Q':
            assert np.array_equal(np.diag(ctrl.Q), value)
        elif name == 'gamma1':
            assert ctrl.model.params.gamma1 == value
        elif name == 'reference.amplitudes':
            assert [a for a, _, _ in ctrl.setpoint.reference.sines] == value
        elif name == 'slew_rate':
            assert ctrl.slew.rate == value
        else:
            assert getattr(ctrl, name) == value, name


def test_a_refused_update_changes_nothing(monkeypatch):
    ctrl, old = running_controller()
    before = parts(ctrl) + (ctrl.rho, ctrl.u_max)
    bound = ctrl.rho_min().rho_min            # at the last estimate
    with pytest.raises(ValueError, match=f'below rho_min={bound:.4g} at the current'):
        cn.update_hinf(ctrl, 'vdp_duffing', old, dict(old, rho=0.5 * bound, u_max=1.0))
    after = parts(ctrl) + (ctrl.rho, ctrl.u_max)
    assert all(a is b or a == b for a, b in zip(after, before))
    # a model change is checked with the candidate model, not the running one
    with pytest.raises(ValueError, match='rho_min'):
        cn.update_hinf(ctrl, 'vdp_duffing', old, dict(old, rho=LOW, gamma1=0.6))
    assert ctrl.model is before[0]
