"""Typed, validated model parameters shared by the device models."""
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


def measured_indices(model, measured):
    """(names, indices) of the measured states: `measured` (default: the model's own
    subset) as distinct state names of `model`, or ValueError with the state names."""
    names = tuple(model.state_names)
    measured = tuple(measured or getattr(model, 'default_measured', ()))
    unknown = [m for m in measured if m not in names]
    if unknown or not measured or len(set(measured)) != len(measured):
        raise ValueError(f'measured must be distinct names among {names}, got {list(measured)}')
    return measured, [names.index(m) for m in measured]


def params_from_dict(cls, values):
    """Build dataclass `cls` from a mapping, refusing unknown keys with their names."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f'unknown {cls.__name__} parameter(s) {unknown}; known: {sorted(names)}')
    return cls(**values)
