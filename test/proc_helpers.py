"""Node processes for the tests, imported only by test/conftest.py (fixtures for the tests).

Started with a given environment (the test's private ROS domain), stopped by a
signal (SIGTERM, SIGINT, or SIGKILL for `kill -9`), their stderr kept for the message of a
failing assertion, and always cleaned up (`NodeProcesses` kills what is still running).

Output goes to temporary files, not pipes: a node that logs more than a pipe holds (64 kB)
would block on its next write while the test is busy elsewhere.
"""
import os
import signal
import subprocess
import sys
import tempfile

from mems_control.tools.bench.realtime import NODE_MODULES


def subprocess_env(repo):
    """Copy this process's environment with `repo` first on PYTHONPATH (node subprocesses)."""
    env = dict(os.environ)
    env['PYTHONPATH'] = repo + os.pathsep + env.get('PYTHONPATH', '')
    return env


def yaml_value(value):
    """Format a parameter value as `-p name:=VALUE` expects it (YAML)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(yaml_value(v) for v in value) + ']'
    return str(value)


def ros_args(params_file=None, params=None, remaps=None):
    """`--ros-args [--params-file F] [-p name:=value ...] [-r from:=to ...]`."""
    args = ['--ros-args']
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    for name, value in (params or {}).items():
        args += ['-p', f'{name}:={yaml_value(value)}']
    for src, dst in (remaps or {}).items():
        args += ['-r', f'{src}:={dst}']
    return args


def node_argv(node, *args):
    """`python -m MODULE ARGS`; `node` is a loop node's name (`plant`, ...) or a module."""
    return [sys.executable, '-m', NODE_MODULES.get(node, node), *args]


def run_node(node, *args, env, timeout=60.0, cwd=None):
    """Run a node process that ends by itself (e.g. on a bad parameter file).

    Returns the CompletedProcess, output captured.
    """
    return subprocess.run(node_argv(node, *args), env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


class NodeProcess:
    """One node in its own process.

    `node` is a loop node's name or a module run with `python -m`; `argv` replaces that
    command (e.g. an installed executable).
    """

    def __init__(self, node, *args, env, argv=None, cwd=None, name=None):
        self.name = name or node
        self._out = tempfile.TemporaryFile('w+', encoding='utf-8')
        self._err = tempfile.TemporaryFile('w+', encoding='utf-8')
        self.proc = subprocess.Popen(argv or node_argv(node, *args), env=env, cwd=cwd,
                                     stdout=self._out, stderr=self._err, text=True)

    @property
    def pid(self):
        """The process id."""
        return self.proc.pid

    @property
    def returncode(self):
        """The exit code, None while running (as of the last poll or wait)."""
        return self.proc.returncode

    def poll(self):
        """Return the exit code, None while running."""
        return self.proc.poll()

    @property
    def running(self):
        """Whether the process still runs."""
        return self.proc.poll() is None

    def send_signal(self, sig):
        """Send signal `sig` to the process."""
        self.proc.send_signal(sig)

    def wait(self, timeout):
        """Return the exit code; AssertionError (with the stderr tail) if still running."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f'{self.name} still running after {timeout} s\n'
                                 f'{self.describe()}') from None

    def stop(self, sig=signal.SIGTERM, timeout=20.0):
        """Signal the process (if running) and wait for it: its exit code."""
        if self.running:
            self.proc.send_signal(sig)
        return self.wait(timeout)

    def kill(self):
        """`kill -9`: no clean-up runs in the node."""
        return self.stop(signal.SIGKILL, timeout=10.0)

    def _read(self, fh):
        fh.flush()
        fh.seek(0)
        return fh.read()

    def stderr(self):
        """Everything the process wrote to stderr so far."""
        return self._read(self._err)

    def stdout(self):
        """Everything the process wrote to stdout so far."""
        return self._read(self._out)

    def describe(self, tail=3000):
        """Name, pid, exit code and the end of stderr: for assertion messages."""
        return (f'{self.name} (pid {self.pid}, exit {self.poll()}) stderr:\n'
                f'{self.stderr()[-tail:]}')

    def assert_clean_exit(self):
        """Exit code 0 and no traceback in stderr (after SIGINT/SIGTERM or a finished run)."""
        assert self.returncode == 0, self.describe()
        assert 'Traceback' not in self.stderr(), self.describe()

    def close(self):
        """Kill the process if it still runs (its output stays readable)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10.0)


class NodeProcesses:
    """The node processes of one test, by name, all started with one environment.

    `with NodeProcesses(env) as procs: procs.start('plant', *ros_args(...))`; every one is
    closed (killed if running) on exit.
    """

    def __init__(self, env):
        self.env = env
        self.procs = {}

    def start(self, node, *args, name=None, **kwargs):
        """Start a node (a name already in use is replaced: the old one must have ended)."""
        name = name or node
        old = self.procs.get(name)
        assert old is None or not old.running, f'{name} is still running'
        kwargs.setdefault('env', self.env)
        self.procs[name] = NodeProcess(node, *args, name=name, **kwargs)
        return self.procs[name]

    def __getitem__(self, name):
        """Return the process started under `name`."""
        return self.procs[name]

    def describe(self):
        """`NodeProcess.describe` of every process, one after the other."""
        return '\n'.join(p.describe() for p in self.procs.values())

    def close(self):
        """Kill every process that still runs."""
        for p in self.procs.values():
            p.close()

    def __enter__(self):
        """Return the set itself."""
        return self

    def __exit__(self, *exc):
        """Close every process."""
        self.close()


def run_launch(path, arguments, wall, key='node_name'):
    """Run the launch file `path` to its end: ({process: exit code}, wall limit hit).

    Exit codes are collected with OnProcessExit (LaunchService.run() returns 0 even when a
    process fails), keyed by the action's `key` ('node_name' for Node actions, 'name' for
    processes); a Shutdown after `wall` seconds ends a launch that hangs.
    """
    import launch
    from launch.actions import (IncludeLaunchDescription, OpaqueFunction, RegisterEventHandler,
                                Shutdown, TimerAction)
    from launch.event_handlers import OnProcessExit
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    codes, over = {}, []

    def on_exit(event, _context):
        codes[getattr(event.action, key)] = event.returncode

    description = launch.LaunchDescription([
        RegisterEventHandler(OnProcessExit(on_exit=on_exit)),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(path),
                                 launch_arguments={'runner': 'python', **arguments}.items()),
        TimerAction(period=wall, actions=[
            OpaqueFunction(function=lambda _context: over.append(True) or []),
            Shutdown(reason='wall limit')]),
    ])
    service = launch.LaunchService(argv=[])
    service.include_launch_description(description)
    if service.run() != 0:
        raise RuntimeError(f'the launch service of {path} failed')
    return codes, bool(over)
