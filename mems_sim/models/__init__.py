"""Device models: drift, input vector, analytic Jacobians and flatness maps.

Each model's equations are written once in `equations`, its parameters in `params`.

`make_model(name, params, **options)` builds a model by the name used in the YAML files.
"""
from mems_sim.models.microactuator import Microactuator, MicroactuatorParams
from mems_sim.models.vdp_duffing import VdpDuffing, VdpDuffingParams

MODELS = {'vdp_duffing': VdpDuffing, 'microactuator': Microactuator}


def make_model(name, params=None, **options):
    """Model `name` ('vdp_duffing' | 'microactuator') from a parameter mapping."""
    try:
        cls = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}: expected one of {sorted(MODELS)}") from None
    return cls.from_dict(params or {}, **options)


__all__ = ['MODELS', 'make_model', 'Microactuator', 'MicroactuatorParams',
           'VdpDuffing', 'VdpDuffingParams']
