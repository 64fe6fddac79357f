"""`mems run` on a terminal: the progress bar, with the nodes' log lines kept off its line.

The run's stderr is a pseudo-terminal. The bar is redrawn in place (a carriage return); a
node's log line starts with a carriage return and an erase-line (rcutils' format, set by
`mems run`), so it replaces the bar instead of being appended to it.
"""
import os
import pty
import re
import select
import subprocess
import sys
import time

CLI = [sys.executable, '-m', 'mems_control.tools.cli.main', 'run', 'vdp_duffing']


def _run_on_a_terminal(args, timeout=600.0):
    """Run `mems run` with stdout and stderr on a pseudo-terminal: (exit status, output)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([*CLI, *args], stdin=subprocess.DEVNULL, stdout=slave,
                            stderr=slave)
    os.close(slave)
    chunks, deadline = [], time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.5)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:         # the terminal closed: the process ended
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    return proc.returncode, b''.join(chunks).decode('utf-8', 'replace')


def test_progress_bar_and_node_logs_on_a_terminal(tmp_path):
    code, text = _run_on_a_terminal(['--duration', '2', '--out', str(tmp_path / 'run')])
    assert code == 0, text
    segments = re.split(r'[\r\n]', text)
    bars = [s for s in segments if s.startswith('[') and '%  t ' in s]
    assert bars, text
    assert re.search(r'\d+%  t [\d.]+ / 2  ETA (\?|\d+ s)', bars[-1]), bars[-1]
    logs = [s for s in segments if '[INFO]' in s]
    assert any('simulation finished' in s for s in logs), text
    for line in logs:           # each log line on a line of its own, never after the bar
        assert '%  t ' not in line, line
    assert 'drawing figures ...' in text and 'run folder:' in text
