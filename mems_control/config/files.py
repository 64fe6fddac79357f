"""Where the YAML scenarios live and how a scenario file is resolved and merged.

A scenario is a ROS parameter file. One may name a base file in an extra section
``mems_run: {ros__parameters: {base: other.yaml}}`` (a node name no node has, so ROS ignores
it): `mems run` merges the scenario over its base; with `ros2 run` pass both files,
base first, as two `--params-file` arguments.
"""
import copy
import os
import sys

import yaml

PACKAGE = 'mems_control'
RUN_SECTION = 'mems_run'


def load_params_file(path):
    """A ROS parameter YAML as a dict {node: {'ros__parameters': {...}}}; ValueError if not."""
    try:
        with open(path, encoding='utf-8') as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise ValueError(f'cannot read parameter file {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ValueError(f'malformed YAML in {path}{where}: {problem}') from None
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping of node names to '
                         '{ros__parameters: {...}}')
    for node, section in data.items():
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise ValueError(f'{path}: section {node!r} must contain a ros__parameters mapping')
    return data


def config_dir():
    """The installed share/mems_control/config, or the source tree's config/."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory(PACKAGE), 'config'))
    except Exception:  # not on an ament index (plain pip install, source tree)
        pass
    candidates.append(os.path.join(sys.prefix, 'share', PACKAGE, 'config'))
    here = os.path.abspath(__file__)            # <root>/mems_control/config/files.py
    candidates.append(os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(here))),
                                   'config'))
    for c in candidates:
        if os.path.isdir(c):
            return c
    raise FileNotFoundError('no mems_control config directory found in ' + ', '.join(candidates))


def scenario_names():
    return sorted(f[:-5] for f in os.listdir(config_dir()) if f.endswith('.yaml'))


def resolve_scenario(name_or_path):
    """A path to a scenario YAML from a name in config/ or a path."""
    if os.path.isfile(name_or_path):
        return os.path.abspath(name_or_path)
    path = os.path.join(config_dir(), name_or_path + ('' if name_or_path.endswith('.yaml')
                                                       else '.yaml'))
    if os.path.isfile(path):
        return path
    raise ValueError(f'no scenario {name_or_path!r}: not a file, and not one of '
                     f'{", ".join(scenario_names())}')


def merge(base, over):
    """Deep merge of parameter dicts; `over` wins."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_scenario(name_or_path, _seen=()):
    """The merged parameter dict of a scenario (its base chain applied), without mems_run."""
    path = resolve_scenario(name_or_path)
    if path in _seen:
        raise ValueError(f'scenario base chain loops at {path}')
    data = load_params_file(path)
    run = data.pop(RUN_SECTION, {}).get('ros__parameters', {})
    base = run.get('base')
    if base:
        base_path = base if os.path.isabs(base) else os.path.join(os.path.dirname(path), base)
        data = merge(load_scenario(base_path, _seen + (path,)), data)
    return data
