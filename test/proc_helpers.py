"""Node processes for the tests: started on the test's private ROS domain (`ros_env`), stopped
by a signal (SIGTERM, SIGINT, or SIGKILL for `kill -9`), their stderr kept for the message of
a failing assertion, and always cleaned up (`NodeProcesses` kills what is still running).

Output goes to temporary files, not pipes: a node that logs more than a pipe holds (64 kB)
would block on its next write while the test is busy elsewhere.
"""
import signal
import subprocess
import sys
import tempfile

import ros_env
from mems_control.tools.bench import NODE_MODULES


def yaml_value(value):
    """A parameter value as `-p name:=VALUE` expects it (YAML)."""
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


def run_node(node, *args, timeout=60.0, cwd=None):
    """Run a node process that ends by itself (e.g. on a bad parameter file): the
    CompletedProcess, output captured."""
    return subprocess.run(node_argv(node, *args), env=ros_env.subprocess_env(), cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


class NodeProcess:
    """One node in its own process. `node` is a loop node's name or a module run with
    `python -m`; `argv` replaces that command (e.g. an installed executable)."""

    def __init__(self, node, *args, argv=None, env=None, cwd=None, name=None):
        self.name = name or node
        self._out = tempfile.TemporaryFile('w+', encoding='utf-8')
        self._err = tempfile.TemporaryFile('w+', encoding='utf-8')
        self.proc = subprocess.Popen(argv or node_argv(node, *args),
                                     env=ros_env.subprocess_env() if env is None else env,
                                     cwd=cwd, stdout=self._out, stderr=self._err, text=True)

    @property
    def pid(self):
        return self.proc.pid

    @property
    def returncode(self):
        return self.proc.returncode

    def poll(self):
        return self.proc.poll()

    @property
    def running(self):
        return self.proc.poll() is None

    def send_signal(self, sig):
        self.proc.send_signal(sig)

    def wait(self, timeout):
        """The exit code; AssertionError (with the stderr tail) if still running."""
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
        return self._read(self._err)

    def stdout(self):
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
    """The node processes of one test, by name: `with NodeProcesses() as procs:
    procs.start('plant', *ros_args(...))`; every one is closed (killed if running) on exit."""

    def __init__(self):
        self.procs = {}

    def start(self, node, *args, name=None, **kwargs):
        """Start a node (a name already in use is replaced: the old one must have ended)."""
        name = name or node
        old = self.procs.get(name)
        assert old is None or not old.running, f'{name} is still running'
        self.procs[name] = NodeProcess(node, *args, name=name, **kwargs)
        return self.procs[name]

    def __getitem__(self, name):
        return self.procs[name]

    def describe(self):
        return '\n'.join(p.describe() for p in self.procs.values())

    def close(self):
        for p in self.procs.values():
            p.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
