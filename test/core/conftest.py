"""Fixtures of the core tests: a fresh interpreter in which no ROS package can be imported.

`run_blocked(code)` runs `code` in a subprocess whose script first puts an import hook on
`sys.meta_path` that refuses rclpy and every ROS message package (`ros_packages`); the script
defines `BLOCKED`, the tuple of those packages, for `code` to use.
"""
import json
import subprocess
import sys

import pytest

ROS_PACKAGES = ('rclpy', 'rcl_interfaces', 'sensor_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
                'builtin_interfaces', 'std_msgs', 'lifecycle_msgs', 'rosidl_runtime_py',
                'rpyutils')

# run first in the subprocess, after `BLOCKED = ROS_PACKAGES` (nothing of ROS imported yet)
BLOCK_ROS = '''
import importlib.abc
import sys


class BlockRos(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname.partition('.')[0] in BLOCKED:
            raise ImportError(f'{fullname} is blocked: this interpreter has no ROS')
        return None


_early = [nm for nm in sys.modules if nm.partition('.')[0] in BLOCKED]
if _early:
    raise RuntimeError(f'imported before the block: {_early}')
sys.meta_path.insert(0, BlockRos())
'''


def run_blocked(code, cwd=None, timeout=600):
    """Run `code` in a fresh interpreter with ROS blocked; return the JSON it prints last."""
    script = f'BLOCKED = {ROS_PACKAGES!r}\n' + BLOCK_ROS + code
    proc = subprocess.run([sys.executable, '-c', script], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f'exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}'
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope='session')
def ros_packages():
    """Return the top-level ROS packages the core must not import: rclpy, the messages."""
    return ROS_PACKAGES


@pytest.fixture(scope='session', name='run_blocked')
def run_blocked_fixture():
    """Return `run_blocked(code, cwd=None, timeout=600)`, which runs `code` without ROS."""
    return run_blocked
