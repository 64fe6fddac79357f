"""Shared test set-up: markers by folder, ROS isolation and node processes as fixtures.

Tests under test/ros are marked `ros`, those under test/system `system`. Both folders run on
a private ROS domain per module (`ros_domain`, autouse there through their own conftest.py);
test/core needs no ROS. The node-process helpers live in test/proc_helpers.py, imported only
here; the tests get them as the fixtures below.
"""
import contextlib
import functools
import os
import pathlib

import pytest

import proc_helpers
from mems_control.tools.domain import claimed_domain   # shared with `mems run`

TEST_DIR = pathlib.Path(__file__).resolve().parent
REPO = str(TEST_DIR.parent)
FOLDER_MARKERS = {'ros': 'ros', 'system': 'system'}


def pytest_sessionstart(session):
    """Load every compiled kernel once (a fresh clone: compile and cache them, ~30-90 s).

    As on a machine that ran the project before: the node processes and CLI runs the tests
    start load the kernels from numba's cache, and say nothing of compiling
    (test_cli_progress tests that announcement on its own).
    """
    from mems_control.config.factories import load_loop_kernels
    load_loop_kernels()


def pytest_collection_modifyitems(config, items):
    """Mark every test by its folder: test/ros → `ros`, test/system → `system`."""
    for item in items:
        try:
            folder = pathlib.Path(item.path).resolve().relative_to(TEST_DIR).parts[0]
        except ValueError:
            continue
        if folder in FOLDER_MARKERS:
            item.add_marker(FOLDER_MARKERS[folder])


@pytest.fixture(scope='session')
def _claimed_domains():
    """Hold every domain the session claims until it ends, so that none is used twice."""
    with contextlib.ExitStack() as stack:
        yield stack


@pytest.fixture(scope='module')
def ros_domain(_claimed_domains):
    """Claim a private ROS domain for the test module, discovery on this host only: its id.

    Each module gets a domain of its own, never reused in the session: a node or process an
    earlier module left behind (a leftover recorder would open a lockstep plant's start gate)
    cannot reach a later one. Sets ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    in this process's environment (read by every later `rclpy.init` and inherited by node
    subprocesses) and restores them at the end of the module.
    """
    domain = _claimed_domains.enter_context(claimed_domain())
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(domain))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        mp.setenv('OPENBLAS_NUM_THREADS', os.environ.get('OPENBLAS_NUM_THREADS', '1'))
        yield domain


@pytest.fixture(scope='session')
def repo():
    """Return the repository's root folder."""
    return REPO


@pytest.fixture
def node_env(ros_domain):
    """Environment for node subprocesses: the repository on PYTHONPATH, the private domain."""
    return proc_helpers.subprocess_env(REPO)


@pytest.fixture(scope='session')
def run_launch():
    """Run a launch file of launch/ to its end: ({process: exit code}, wall limit hit).

    Arguments: the file's name, its launch arguments, the wall bound, `key` of the exit codes.
    """
    def run(name, arguments, wall, key='node_name'):
        return proc_helpers.run_launch(os.path.join(REPO, 'launch', name), arguments, wall, key)
    return run


@pytest.fixture(scope='session')
def ros_args():
    """Build a node's `--ros-args ...` (arguments: params_file, params, remaps)."""
    return proc_helpers.ros_args


@pytest.fixture
def run_node(node_env):
    """Run a node process to its end on the private domain: its CompletedProcess.

    Arguments: the node, its arguments, `timeout` (60 s) and `cwd`.
    """
    return functools.partial(proc_helpers.run_node, env=node_env)


@pytest.fixture
def node_process(node_env):
    """Start node processes (NodeProcess) on the private domain unless `env` is given.

    Arguments: the node, its arguments, `argv`, `env`, `cwd`, `name`. A process that still
    runs at teardown is killed.
    """
    started = []

    def start(node, *args, env=None, **kwargs):
        started.append(proc_helpers.NodeProcess(node, *args, env=node_env if env is None
                                                else env, **kwargs))
        return started[-1]
    yield start
    for proc in started:
        proc.close()


@pytest.fixture
def node_processes(node_env):
    """Provide a NodeProcesses on the private domain; what still runs is killed at teardown."""
    with proc_helpers.NodeProcesses(node_env) as procs:
        yield procs
