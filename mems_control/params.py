"""Declared, validated ROS parameters, applied atomically (DESIGN.md §5).

A node lists its parameters as `Param` specs; `ParameterSet` declares them (description and
range in the `ParameterDescriptor`, read-only where a value fixes dimensions), refuses unknown
names in the parameter file, validates the initial values as one batch (a `ConfigError` with a
readable message at start-up) and validates every later change before it takes effect: the
node's `apply(values)` builds its new objects from the candidate values and raises ValueError
to refuse; only when it returns are the values committed, so a batch is applied whole or not
at all and a refused change leaves the old values and the loop running.
"""
import dataclasses
import math
from typing import Any, Callable, Optional, Sequence

import numpy as np

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException


class ConfigError(Exception):
    """Start-up configuration that cannot work; the message says what and where."""


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter: name, default, description, kind and constraints."""

    name: str
    default: Any
    description: str
    kind: str = 'float'      # float | int | bool | str | float_list | str_list
    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False    # lo < value instead of lo <= value
    choices: Optional[Sequence[str]] = None
    read_only: bool = False

    def descriptor(self):
        text = self.description
        if self.choices:
            text += f' One of: {", ".join(self.choices)}.'
        d = ParameterDescriptor(description=text, read_only=self.read_only, dynamic_typing=True)
        if self.kind in ('float', 'int') and (self.lo is not None or self.hi is not None):
            # a one-sided bound is open on the other side; an open lower bound (lo < value)
            # shows as lo here and is refused by `coerce`
            if self.kind == 'int':
                big = 2 ** 63 - 1
                d.integer_range = [IntegerRange(
                    from_value=-big if self.lo is None else int(self.lo),
                    to_value=big if self.hi is None else int(self.hi), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(
                    from_value=-math.inf if self.lo is None else float(self.lo),
                    to_value=math.inf if self.hi is None else float(self.hi), step=0.0)]
        return d

    def coerce(self, value):
        """The value in this parameter's kind, or ValueError with a reason."""
        name = self.name
        if self.kind == 'float':
            v = _number(name, value)
            self._check_range(v)
            return v
        if self.kind == 'int':
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f'{name} must be an integer, got {value!r}')
            self._check_range(value)
            return int(value)
        if self.kind == 'bool':
            if not isinstance(value, bool):
                raise ValueError(f'{name} must be true or false, got {value!r}')
            return value
        if self.kind == 'str':
            if not isinstance(value, str):
                raise ValueError(f'{name} must be a string, got {value!r}')
            if self.choices and value not in self.choices:
                raise ValueError(f'{name} must be one of {list(self.choices)}, got {value!r}')
            return value
        if self.kind == 'float_list':
            if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
                raise ValueError(f'{name} must be a list of numbers, got {value!r}')
            out = [_number(name, v) for v in value]
            for v in out:
                self._check_range(v)
            return out
        if self.kind == 'str_list':
            if isinstance(value, str) or not hasattr(value, '__iter__') or not all(
                    isinstance(v, str) for v in value):
                raise ValueError(f'{name} must be a list of strings, got {value!r}')
            return list(value)
        raise AssertionError(self.kind)

    def _check_range(self, v):
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            raise ValueError(f'{self.name} must be {">" if self.lo_open else ">="} {self.lo}, '
                             f'got {v}')
        if self.hi is not None and v > self.hi:
            raise ValueError(f'{self.name} must be <= {self.hi}, got {v}')


def _number(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return v


def _refuse_unknown(known, given, where):
    """ConfigError naming the parameters of `given` that node `where` does not declare
    (rclpy's own `use_sim_time` aside)."""
    unknown = sorted(k for k in given if k not in known and k != 'use_sim_time')
    if unknown:
        raise ConfigError(f'unknown parameter(s) for node {where!r}: {", ".join(unknown)}; '
                          f'known: {", ".join(sorted(known))}')


def resolve_values(specs, given, where):
    """The values a node declares, without a node: each spec's value in `given` (a
    parameter-file section, nested mappings as dotted names) or its default, checked by
    `Param.coerce`; ConfigError for unknown names or invalid values, as `ParameterSet`."""
    flat = {}

    def walk(section, prefix):
        for key, value in section.items():
            if isinstance(value, dict):
                walk(value, f'{prefix}{key}.')
            else:
                flat[f'{prefix}{key}'] = value
    walk(given or {}, '')
    _refuse_unknown({p.name for p in specs}, flat, where)
    try:
        return {p.name: p.coerce(flat.get(p.name, p.default)) for p in specs}
    except ValueError as exc:
        raise ConfigError(f'invalid parameter for node {where!r}: {exc}') from None


class ParameterSet:
    """Declares `specs` on `node`; `values` holds the committed values by name."""

    def __init__(self, node, specs: Sequence[Param], apply: Callable[[dict], None]):
        self.node = node
        self.specs = {p.name: p for p in specs}
        self.apply = apply
        self._attempts = self._accepted = 0
        overrides = getattr(node, '_parameter_overrides', {}) or {}
        _refuse_unknown(self.specs, overrides, node.get_name())
        values = {}
        try:
            for p in specs:
                given = overrides.get(p.name)
                if given is not None:     # our own check first: the clearer message
                    p.coerce(given.value)
                values[p.name] = p.coerce(
                    node.declare_parameter(p.name, p.default, p.descriptor()).value)
            apply(values)
        except (ValueError, ParameterException) as exc:
            raise ConfigError(f'invalid parameter for node {node.get_name()!r}: {exc}') from None
        self.values = values
        node.add_on_set_parameters_callback(self._on_set)
        # every set attempt passes the pre-set callback, only an applied one the post-set one:
        # refusals by rclpy itself (read-only, undeclared, descriptor range) count as well
        node.add_pre_set_parameters_callback(self._count_attempt)
        node.add_post_set_parameters_callback(self._count_applied)

    @property
    def refused(self):
        """Parameter changes refused so far, whatever refused them."""
        return self._attempts - self._accepted

    def _count_attempt(self, params):
        self._attempts += 1
        return params

    def _count_applied(self, params):
        self._accepted += 1

    def _on_set(self, params):
        candidate = dict(self.values)
        try:
            for prm in params:
                spec = self.specs.get(prm.name)
                if spec is None:
                    if prm.name == 'use_sim_time':
                        continue
                    raise ValueError(f'unknown parameter {prm.name!r}')
                candidate[prm.name] = spec.coerce(prm.value)
            self.apply(candidate)
        except ValueError as exc:
            self.node.get_logger().warning(f'parameter change refused: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        self.values = candidate
        return SetParametersResult(successful=True)


def diag_or_full(name, values, n):
    """A float_list parameter as an n×n matrix: n values are its diagonal, n² values the
    matrix row by row; ValueError with the reason otherwise."""
    a = np.asarray(values, dtype=float).ravel()
    if a.size == n:
        return np.diag(a)
    if a.size == n * n:
        return a.reshape(n, n)
    raise ValueError(f'{name} needs {n} diagonal or {n * n} entries, got {a.size}')
