"""The parameter schema: each node's parameters declared once, checked without ROS.

A `Param` names a parameter with its default, description, kind and range; `coerce` checks a
value against it. `resolve_values` gives the values a node would declare from a parameter-file
section, with the same refusals (`ConfigError`); the ros layer declares the same specs on a
node (`ros.parameters.ParameterSet`).

Types are static, as ROS declares them: a `float` parameter is a double and takes no integer
(``rho: 7`` in a parameter file, or ``ros2 param set /controller rho 7``, is refused: write
``7.0``), a `float_list` a double array; `check_type` is that refusal for a value read from a
file. `convert` is the one place an integer becomes a double: a value typed on `mems run`'s
command line (``--set controller.rho=7``).
"""
import dataclasses
import math
import re
from typing import Any, Optional, Sequence

from mems_control.numerics.weights import weight_matrix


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

    def check_type(self, value):
        """Raise ValueError if `value` has the wrong ROS type: an integer for a double.

        rcl reads ``7`` in a parameter file as an integer and a double parameter refuses it
        with a type error; this is the same refusal, before the node declares it and in the
        offline path.
        """
        ints = (self.kind == 'float' and _is_int(value)) or (
            self.kind == 'float_list' and isinstance(value, (list, tuple))
            and any(_is_int(v) for v in value)
            and all(_is_int(v) or isinstance(v, float) for v in value))
        if ints:
            what = ('a double parameter, got the integer' if self.kind == 'float' else
                    'a double array parameter, got integers in')
            raise ValueError(f'{self.name} is {what} {value!r}: write '
                             f'{_as_double_text(value)}')

    def convert(self, value):
        """Return `value` made a double (array) where this parameter is one.

        `mems run --set` uses it: a value typed there is read as YAML, where ``7`` is an
        integer and ``1e-5`` (no dot) a string, which rcl reads as a double. Anything else is
        returned unchanged, for `coerce` to check.
        """
        if self.kind == 'float':
            return _double(value)
        if self.kind == 'float_list' and isinstance(value, (list, tuple)):
            out = [_double(v) for v in value]
            return out if all(isinstance(v, float) for v in out) else value
        return value

    def coerce(self, value):
        """Return the value in this parameter's kind, or raise ValueError with a reason."""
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


# a number as rcl's parameter-file parser reads it (strtod), exponent without a dot included
NUMBER = re.compile(r'[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?')
INTEGER = re.compile(r'[-+]?\d+')


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _double(value):
    """Return an integer, or a text rcl reads as a double, as a float; else `value` unchanged."""
    if _is_int(value) or (isinstance(value, str) and NUMBER.fullmatch(value.strip())
                          and not INTEGER.fullmatch(value.strip())):
        return float(value)
    return value


def _as_double_text(value):
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_as_double_text(v) for v in value) + ']'
    return repr(float(value)) if _is_int(value) else repr(value)


def _number(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return v


def refuse_unknown(known, given, where, shared=()):
    """Raise ConfigError naming the parameters of `given` that node `where` does not declare.

    rclpy's own `use_sim_time` aside, and the names in `shared`: the other nodes'
    parameters, which a ``/**`` section gives every node.
    """
    unknown = sorted(k for k in given if k not in known and k not in shared
                     and k != 'use_sim_time')
    if unknown:
        raise ConfigError(f'unknown parameter(s) for node {where!r}: {", ".join(unknown)}; '
                          f'known: {", ".join(sorted(known))}')


def flatten(section, prefix=''):
    """Return a parameter-file section (nested mappings) as {dotted name: value}."""
    flat = {}
    for key, value in (section or {}).items():
        if isinstance(value, dict):
            flat.update(flatten(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def resolve_values(specs, given, where, own=None):
    """Return the values a node declares, without a node.

    Each spec's value in `given` (a parameter-file section, nested mappings as dotted names)
    or its default, checked by `Param.check_type` and `Param.coerce`; ConfigError for invalid
    values and for unknown names among `own` (the names given in the node's own sections;
    default: all of `given`), as `ros.parameters.ParameterSet` refuses them.
    """
    flat = flatten(given)
    refuse_unknown({p.name for p in specs}, flat if own is None else own, where)
    try:
        for p in specs:
            if p.name in flat:
                p.check_type(flat[p.name])
        return {p.name: p.coerce(flat.get(p.name, p.default)) for p in specs}
    except ValueError as exc:
        raise ConfigError(f'invalid parameter for node {where!r}: {exc}') from None


def diag_or_full(name, values, n):
    """Return a float_list parameter (n diagonal or n² row-major entries) as an n×n matrix.

    The matrix is the symmetric positive definite one of `numerics.weights.weight_matrix`,
    the one weight check.
    """
    return weight_matrix(name, values, n)
