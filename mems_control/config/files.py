"""Where the YAML scenarios live and how a scenario file is resolved and merged.

A scenario is a ROS parameter file. One may name a base file in an extra section
``mems_run: {ros__parameters: {base: other.yaml}}`` (a node name no node has, so ROS ignores
it): `mems run` merges the scenario over its base; with `ros2 run` pass both files,
base first, as two `--params-file` arguments.

Sections are matched to a node as rcl matches them: a key is a node name (``plant``,
``/dev1/plant``) or a pattern where ``/*`` is one namespace token and ``/**`` any number
(``/**`` for every node, ``/**/plant`` for a plant in any namespace); the sections that match
apply in the order of the file, a later one over an earlier one (`node_parameters`). rcl files
a command-line ``-p name:=value`` under ``/**`` too, so a scenario's ``/**`` section comes last
(where ``-p`` still wins) and holds only names no node section repeats; `set_parameter` gives
one node a value whatever the order.
"""
import copy
import os
import re
import sys

import yaml

from mems_control.config.schema import flatten

PACKAGE = 'mems_control'
RUN_SECTION = 'mems_run'


class ParamsLoader(yaml.SafeLoader):
    """PyYAML's safe loader reading numbers as rcl does: ``1e-5`` (no dot) is a double.

    YAML 1.1 makes it a string; rcl's parameter-file parser, and so every node, a double.
    """


ParamsLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float', re.compile(r'^[-+]?[0-9]+[eE][-+]?[0-9]+$'), list('-+0123456789'))


def load_params_file(path):
    """Read a ROS parameter YAML as {node: {'ros__parameters': {...}}}; ValueError if not."""
    try:
        with open(path, encoding='utf-8') as fh:
            data = yaml.load(fh, Loader=ParamsLoader)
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
    """Return the installed share/mems_control/config, or the source tree's config/."""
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
    """Return the path of a scenario YAML from a name in config/ or a path."""
    if os.path.isfile(name_or_path):
        return os.path.abspath(name_or_path)
    suffix = '' if name_or_path.endswith('.yaml') else '.yaml'
    path = os.path.join(config_dir(), name_or_path + suffix)
    if os.path.isfile(path):
        return path
    raise ValueError(f'no scenario {name_or_path!r}: not a file, and not one of '
                     f'{", ".join(scenario_names())}')


def merge(base, over):
    """Return the deep merge of parameter dicts; `over` wins."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_scenario(name_or_path, _seen=()):
    """Return the merged parameter dict of a scenario (base chain applied), without mems_run."""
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


def _node_pattern(key):
    r"""Return the regular expression of a section key, as rcl builds it.

    '/*' becomes one namespace token '(/\w+)', so '/**' becomes '(/\w+)*'.
    """
    name = key if key.startswith('/') else '/' + key
    parts = [re.escape(part).replace(r'\*', '*') for part in name.split('/*')]
    return re.compile(r'(/\w+)'.join(parts))


def matching_sections(params, node, namespace='/'):
    """Return [(key, ros__parameters)] of the sections rcl applies to `namespace`/`node`.

    They come in the order rcl applies them.
    """
    fqn = namespace.rstrip('/') + '/' + node
    return [(key, section['ros__parameters']) for key, section in params.items()
            if _node_pattern(key).fullmatch(fqn)]


def node_section(params, node, namespace='/'):
    """Return the nested ros__parameters mapping rcl gives node `namespace`/`node`.

    The matching sections are merged in order, a later one over an earlier one.
    """
    out = {}
    for _, section in matching_sections(params, node, namespace):
        out = merge(out, section)
    return out


def node_parameters(params, node, namespace='/'):
    """Return ({dotted name: value}, own names) of node `namespace`/`node`, as rcl reads them.

    Own names are those given in a section that names the node (``plant``, ``/dev1/plant``,
    ``/**/plant``); a name given only in a wildcard section (``/**``, ``/dev1/*``) is not
    the node's to refuse if it does not declare it.
    """
    own = set()
    for key, section in matching_sections(params, node, namespace):
        if not key.rsplit('/', 1)[-1].startswith('*'):
            own.update(flatten(section))
    return flatten(node_section(params, node, namespace)), own


def set_parameter(params, node, name, value):
    """Give node `node` parameter `name` (dotted) = `value` in `params`, as rcl will read it.

    The value is first given the parameter's type (`Param.convert`): an integer typed on the
    command line (``--set controller.rho=7``) becomes the double a double parameter takes. It
    goes into the node's own section, which moves after a wildcard section that gives the
    same name (a later section wins).
    """
    from mems_control.config.factories import loop_parameter_specs   # it imports this module
    spec = loop_parameter_specs().get(name)
    if spec is not None:
        value = spec.convert(value)
    section = params[node]['ros__parameters']
    *path, leaf = name.split('.')
    for part in path:
        section = section.setdefault(part, {})
    section[leaf] = value
    keys = list(params)
    later = keys[keys.index(node) + 1:]
    if any(name in flatten(params[key]['ros__parameters']) for key in later
           if _node_pattern(key).fullmatch('/' + node)):
        params[node] = params.pop(node)
