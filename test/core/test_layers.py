"""The layers: one dependency direction, a ROS-free core, a mems_sim free of mems_control.

    tools → ros → config → loop → numerics → mems_sim

A module may import its own layer and the ones below, never one above (every import counts,
at module level or inside a function). Only `mems_control.ros` imports rclpy or a message
package when it is imported: every other module imports in an interpreter where they cannot
be (the `run_blocked` fixture).
"""
import ast
import pathlib
import pkgutil

import mems_control
import mems_sim

REPO = pathlib.Path(mems_control.__file__).resolve().parent.parent
LAYERS = ('mems_sim', 'mems_control.numerics', 'mems_control.loop', 'mems_control.config',
          'mems_control.ros', 'mems_control.tools')
ROS_LAYER = 'mems_control.ros'
# tools modules that are ROS entry points by design (they import rclpy when imported)
ROS_ENTRY_POINTS = ()


def _modules():
    """Map the name of every module of mems_sim and mems_control to its source path."""
    out = {}
    for pkg in (mems_sim, mems_control):
        out[pkg.__name__] = pathlib.Path(pkg.__file__)
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):
            spec = info.module_finder.find_spec(info.name)
            out[info.name] = pathlib.Path(spec.origin)
    return out


MODULES = _modules()


def _layer(name):
    """Index of the layer of module `name` in LAYERS; None for the package roots."""
    for i in reversed(range(len(LAYERS))):
        if name == LAYERS[i] or name.startswith(LAYERS[i] + '.'):
            return i
    return None


def _imports(name, path):
    """List (imported module, line, at import time) of a module's source."""
    tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = []

    def visit(node, top):
        for child in ast.iter_child_nodes(node):
            inner = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                   ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, top) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ''
                if child.level:
                    parts = package.split('.')
                    parts = parts[:len(parts) - child.level + 1]
                    base = '.'.join(parts + ([base] if base else []))
                found.append((base, child.lineno, top))
                found.extend((f'{base}.{a.name}', child.lineno, top) for a in child.names
                             if f'{base}.{a.name}' in MODULES)
            visit(child, inner)
    visit(tree, True)
    return found


def _violations(blocked):
    upward, mems_sim_out, ros_at_import = [], [], []
    for name, path in sorted(MODULES.items()):
        mine = _layer(name)
        for target, line, top in _imports(name, path):
            where = f'{path.relative_to(REPO)}:{line} imports {target}'
            theirs = _layer(target)
            if mine is not None and theirs is not None and theirs > mine:
                upward.append(f'{where} ({LAYERS[mine]} → {LAYERS[theirs]})')
            if name.startswith('mems_sim') and target.startswith('mems_control'):
                mems_sim_out.append(where)
            if (top and target.partition('.')[0] in blocked
                    and not name.startswith(ROS_LAYER + '.') and name not in ROS_ENTRY_POINTS):
                ros_at_import.append(where)
    return upward, mems_sim_out, ros_at_import


def test_the_walk_finds_every_layer():
    for layer in LAYERS:
        assert any(_layer(nm) == LAYERS.index(layer) for nm in MODULES), layer
    assert 'mems_control.tools.cli.main' in MODULES


def test_no_layer_imports_a_higher_one(ros_packages):
    upward, _, _ = _violations(ros_packages)
    assert upward == []


def test_mems_sim_imports_nothing_from_mems_control(ros_packages):
    _, mems_sim_out, _ = _violations(ros_packages)
    assert mems_sim_out == []


def test_only_the_ros_layer_imports_ros_at_import_time(ros_packages):
    _, _, ros_at_import = _violations(ros_packages)
    assert ros_at_import == []


CODE = '''
import importlib, json, sys, traceback
failed = {{}}
for name in {names!r}:
    try:
        importlib.import_module(name)
    except Exception:
        failed[name] = traceback.format_exc(limit=-3)
after_sim = sorted(m for m in sys.modules if m.startswith('mems_control'))
print(json.dumps({{'failed': failed, 'mems_control_after_mems_sim': after_sim}}))
'''


def test_every_module_outside_the_ros_layer_imports_without_ros(run_blocked):
    # a `__main__` module runs its program when imported: its imports are checked above
    names = [nm for nm in sorted(MODULES, key=lambda n: (not n.startswith('mems_sim'), n))
             if not nm.startswith(ROS_LAYER + '.') and nm not in ROS_ENTRY_POINTS
             and not nm.endswith('.__main__')]
    sim = [nm for nm in names if nm.split('.')[0] == 'mems_sim']
    # mems_sim first, alone: it must not bring in mems_control
    out = run_blocked(CODE.format(names=sim))
    assert out == {'failed': {}, 'mems_control_after_mems_sim': []}
    out = run_blocked(CODE.format(names=names))
    assert out['failed'] == {}
