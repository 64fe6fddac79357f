"""A sweep's cases from its arguments: grid axes, Monte Carlo perturbations, bounds.

`--grid NODE.PARAM=v1,v2,...` axes combine as a cartesian product; `--perturb
NODE.A,NODE.B=P%` draws each listed parameter uniformly in ±P % of its scenario value, one
draw per sample from the generator seeded with (seed, sample index), so a sample's values
depend only on the seed and its index. With both, every grid point gets every sample. Each
case's parameters are resolved by the config layer (`factories.loop_values`) before any case
runs; a refusal there is a `SweepError` (a one-line CLI error, exit 2).
"""
import copy
import dataclasses
import itertools
import math

import numpy as np
import yaml

from mems_control.config.factories import LOOP_NODES, loop_values
from mems_control.config.files import set_parameter
from mems_control.config.schema import ConfigError
from mems_control.tools.session import prepare_params


class SweepError(ValueError):
    """A sweep that cannot run as given; the message is one line."""


@dataclasses.dataclass(frozen=True)
class Case:
    """One case: its index and its values {NODE.PARAM: value}, in column order."""

    index: int
    values: dict


@dataclasses.dataclass
class Sweep:
    """The base parameters, the axes, the perturbations, the bounds and the cases."""

    params: dict
    axes: list            # [(name, [values])]
    perturb: list         # [(name, fraction, scenario value)]
    samples: int
    seed: int
    bounds: list          # [(metric, limit)]
    cases: list

    @property
    def names(self):
        """Return the value columns: grid axes, then perturbed parameters."""
        return [n for n, _ in self.axes] + [n for n, _, _ in self.perturb]


def _split_name(option, key, params):
    """Return (node, param) of `NODE.PARAM`; SweepError if the node has no section."""
    node, dot, name = key.strip().partition('.')
    if not (dot and node and name):
        raise SweepError(f'{option} expects NODE.PARAM, got {key!r}')
    if node != '*' and node not in params:
        raise SweepError(f'{option} {key}: no node {node!r} in the scenario (nodes: '
                         f'{", ".join(k for k in params if k in LOOP_NODES)})')
    return node, name


def _check_declared(option, node, name, declared):
    for nd in (LOOP_NODES if node == '*' else (node,)):
        if name not in declared.get(nd, ()):
            raise SweepError(f'{option} {node}.{name}: node {nd!r} has no parameter {name!r}')


def parse_grid(text, params):
    """Return (NODE.PARAM, [values]) of `NODE.PARAM=v1,v2,...` (values in YAML)."""
    key, sep, rest = text.partition('=')
    if not sep:
        raise SweepError(f'--grid expects NODE.PARAM=V1,V2,..., got {text!r}')
    node, name = _split_name('--grid', key, params)
    items = [s.strip() for s in rest.split(',')]
    if not rest.strip() or any(not s for s in items):
        raise SweepError(f'--grid {key}: empty value list {rest!r}')
    values = []
    for s in items:
        try:
            v = yaml.safe_load(s)
        except yaml.YAMLError:
            raise SweepError(f'--grid {key}: malformed value {s!r}') from None
        if isinstance(v, (dict, list)) or v is None:
            raise SweepError(f'--grid {key}: {s!r} is not a scalar value')
        values.append(v)
    if len(set(map(repr, values))) != len(values):
        raise SweepError(f'--grid {key}: repeated value in {rest!r}')
    return f'{node}.{name}', values


def parse_perturb(text, params):
    """Return ([NODE.PARAM, ...], fraction) of `NODE.A,NODE.B=P%`."""
    keys, sep, rest = text.partition('=')
    rest = rest.strip()
    if not sep:
        raise SweepError(f'--perturb expects NODE.PARAM[,NODE.PARAM...]=P%, got {text!r}')
    if not rest.endswith('%'):
        raise SweepError(f'--perturb {keys}: {rest!r} is not a percentage such as 20%')
    try:
        pct = float(rest[:-1])
    except ValueError:
        raise SweepError(f'--perturb {keys}: {rest!r} is not a percentage') from None
    if not (math.isfinite(pct) and 0.0 < pct < 100.0):
        raise SweepError(f'--perturb {keys}: the range must be in (0, 100) %, got {rest}')
    names = []
    for key in keys.split(','):
        node, name = _split_name('--perturb', key, params)
        names.append(f'{node}.{name}')
    return names, pct / 100.0


def parse_bound(text):
    """Return (metric, limit) of `METRIC=LIMIT` (a case meets it when metric ≤ limit)."""
    key, sep, rest = text.partition('=')
    key = key.strip()
    if not sep or not key:
        raise SweepError(f'--bound expects METRIC=LIMIT, got {text!r}')
    try:
        limit = float(rest)
    except ValueError:
        raise SweepError(f'--bound {key}: {rest.strip()!r} is not a number') from None
    if not math.isfinite(limit):
        raise SweepError(f'--bound {key}: the limit must be finite, got {rest.strip()!r}')
    return key, limit


def apply_values(params, values):
    """Return a copy of `params` with {NODE.PARAM: value} set (`files.set_parameter`)."""
    out = copy.deepcopy(params)
    for key, value in values.items():
        node, _, name = key.partition('.')
        for nd in (LOOP_NODES if node == '*' else (node,)):
            set_parameter(out, nd, name, value)
    return out


def draw(seed, sample, perturb):
    """Return the values of Monte Carlo sample `sample`: {name: center·(1 + f·U(−1, 1))}."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(sample)]))
    return {name: float(center * (1.0 + frac * rng.uniform(-1.0, 1.0)))
            for name, frac, center in perturb}


def _scenario_value(name, resolved):
    node, _, param = name.partition('.')
    vals = {resolved[nd][param] for nd in (LOOP_NODES if node == '*' else (node,))}
    if len(vals) != 1:
        raise SweepError(f'--perturb {name}: the nodes have different values {sorted(vals)}')
    v = vals.pop()
    if isinstance(v, bool) or not isinstance(v, float):
        raise SweepError(f'--perturb {name}: not a numeric parameter (value {v!r})')
    return v


def build_sweep(scenario, grids=(), perturbs=(), samples=None, seed=0, overrides=(),
                duration=None, bounds=()):
    """Return the validated `Sweep`; SweepError (one line) for anything that cannot run."""
    try:
        params = prepare_params(scenario, duration, False, overrides)
        resolved = loop_values(params)
    except (ConfigError, ValueError) as exc:
        raise SweepError(str(exc).splitlines()[0]) from None
    declared = {nd: set(v) for nd, v in resolved.items()}
    axes = [parse_grid(g, params) for g in grids or ()]
    pert = []
    for text in perturbs or ():
        names, frac = parse_perturb(text, params)
        pert += [(n, frac) for n in names]
    names = [n for n, _ in axes] + [n for n, _ in pert]
    for n in names:
        node, _, param = n.partition('.')
        _check_declared('--grid' if n in dict(axes) else '--perturb', node, param, declared)
    if len(set(names)) != len(names):
        raise SweepError(f'a parameter is swept twice: {", ".join(names)}')
    perturb = [(n, f, _scenario_value(n, resolved)) for n, f in pert]
    if perturb and not samples:
        raise SweepError('--perturb needs --samples N (N >= 1)')
    if samples is not None and (samples < 1 or not perturb):
        raise SweepError('--samples N needs N >= 1 and a --perturb')
    if not axes and not perturb:
        raise SweepError('nothing to sweep: give --grid and/or --perturb')
    points = list(itertools.product(*[vals for _, vals in axes]))
    draws = [draw(seed, j, perturb) for j in range(samples or 1)] if perturb else [{}]
    cases = []
    for point in points:
        for d in draws:
            values = dict(zip([n for n, _ in axes], point))
            values.update(d)
            cases.append(Case(len(cases), values))
    sweep = Sweep(params, axes, perturb, samples or 0, int(seed),
                  [parse_bound(b) for b in bounds or ()], cases)
    for case in cases:
        try:
            loop_values(apply_values(params, case.values))
        except (ConfigError, ValueError) as exc:
            raise SweepError(f'case {case.index} {_show(case.values)}: '
                             f'{str(exc).splitlines()[0]}') from None
    return sweep


def _show(values):
    return ', '.join(f'{k}={v:.6g}' if isinstance(v, float) else f'{k}={v}'
                     for k, v in values.items())
