"""The device models' parameters with their defaults, typed and validated, defined once."""
import dataclasses
import math


def check_finite(name, value):
    """Return `value` as float, or raise ValueError naming the parameter."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(v):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return v


def params_from_dict(cls, values):
    """Build dataclass `cls` from a mapping, refusing unknown keys with their names."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f'unknown {cls.__name__} parameter(s) {unknown}; known: {sorted(names)}')
    return cls(**values)


def _finite_fields(params):
    for f in dataclasses.fields(params):
        object.__setattr__(params, f.name, check_finite(f.name, getattr(params, f.name)))


@dataclasses.dataclass(frozen=True)
class VdpDuffingParams:
    """Normalized parameters of (6.81).

    Damping γ1 (Van der Pol) and γ2 (Duffing), Ω = ω2/ω1, coupling k ≠ 0, Duffing
    stiffness δ, carrier frequency ν = ω_d/ω1.
    """

    gamma1: float = 0.5
    gamma2: float = 0.3
    Omega: float = 1.1
    k: float = 0.8
    delta: float = 0.8
    nu: float = 1.0

    def __post_init__(self):
        _finite_fields(self)
        if self.k == 0.0:
            raise ValueError('k must be non-zero: the coupling carries the input to x1 '
                             '(flatness (6.126) divides by k)')


@dataclasses.dataclass(frozen=True)
class MicroactuatorParams:
    """Normalized parameters (6.6): damping ratio ζ ≥ 0, electrical constant r_e = ω0 C0 R > 0."""

    zeta: float = 1.0
    r_e: float = 1.0

    def __post_init__(self):
        _finite_fields(self)
        if self.zeta < 0.0:
            raise ValueError(f'zeta must be >= 0, got {self.zeta}')
        if self.r_e <= 0.0:
            raise ValueError(f'r_e must be > 0, got {self.r_e}')
