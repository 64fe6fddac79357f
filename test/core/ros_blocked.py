"""A fresh interpreter in which rclpy and every ROS message package cannot be imported.

`run_blocked(code)` runs `code` in a subprocess after `install()` has put an import hook first
on `sys.meta_path`. A helper of the core tests, not a test module.
"""
import importlib.abc
import json
import os
import subprocess
import sys

BLOCKED = ('rclpy', 'rcl_interfaces', 'sensor_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
           'builtin_interfaces', 'std_msgs', 'lifecycle_msgs', 'rosidl_runtime_py', 'rpyutils')


class BlockRos(importlib.abc.MetaPathFinder):
    """Refuses every module of the BLOCKED packages."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname.partition('.')[0] in BLOCKED:
            raise ImportError(f'{fullname} is blocked: this interpreter has no ROS')
        return None


def run_blocked(code, cwd=None, timeout=600):
    """Run `code` in a fresh interpreter with ROS blocked; returns the JSON it prints last."""
    here = os.path.dirname(os.path.abspath(__file__))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [here] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    script = 'import ros_blocked\nros_blocked.install()\n' + code
    proc = subprocess.run([sys.executable, '-c', script], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f'exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}'
    return json.loads(proc.stdout.strip().splitlines()[-1])


def install():
    """Put the hook first on sys.meta_path (nothing of ROS may be imported yet)."""
    early = [nm for nm in sys.modules if nm.partition('.')[0] in BLOCKED]
    if early:
        raise RuntimeError(f'imported before the block: {early}')
    sys.meta_path.insert(0, BlockRos())
