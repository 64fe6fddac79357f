"""`mems run`'s progress, its first-run note on compiling, and Ctrl-C of an offline run.

The progress line and the kernel-cache check are driven directly (a fake stream and clock, a
private NUMBA_CACHE_DIR); Ctrl-C is a SIGINT sent to `mems run --offline` once its first
progress line is out: it exits 130 with params.yaml and the metrics of what ran, which are
those of a run of that many ticks.
"""
import hashlib
import io
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time

import pytest

from mems_control.tools import kernel_cache
from mems_control.tools.cli.run import Progress
from mems_control.tools.offline import run_offline
from mems_control.tools.session import prepare_params

CLI = [sys.executable, '-m', 'mems_control.tools.cli.main']
CORE = ('rms_tracking_error', 'rms_estimation_error', 'max_abs_voltage', 'ticks',
        'infeasible_ticks', 'rejected_inputs', 'contact', 'finite')


class _Stream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_progress_lines_off_a_terminal_show_time_percentage_and_eta():
    stream, clock = _Stream(False), _Clock()
    progress = Progress(40.0, stream=stream, clock=clock)
    for k in range(41):                    # 1 s of wall time per simulated time unit
        progress(float(k))
        clock.now += 1.0
    lines = stream.getvalue().splitlines()
    assert len(lines) == 11, lines         # the start, then every tenth of the run
    assert lines[0] == 'progress   0%  t 0 / 40  ETA ?'
    assert lines[1] == 'progress  10%  t 4 / 40  ETA 36 s'
    assert lines[5] == 'progress  50%  t 20 / 40  ETA 20 s'
    assert lines[-1] == 'progress 100%  t 40 / 40  ETA 0 s'
    progress.close()
    assert stream.getvalue().count('\n') == 11


def test_progress_bar_on_a_terminal_redraws_in_place_and_ends_its_line():
    stream, clock = _Stream(True), _Clock()
    progress = Progress(100.0, stream=stream, clock=clock)
    progress(0.0)
    clock.now += 0.05
    progress(1.0)                          # within the redraw period: not drawn
    clock.now += 1.0
    progress(25.0)
    text = stream.getvalue()
    assert '\n' not in text and text.count('\r') == 2
    assert text.endswith('\r[######                   ]  25%  t 25 / 100  ETA 3 s\x1b[K')
    progress.close()
    progress.close()
    assert stream.getvalue().endswith('\x1b[K\n') and stream.getvalue().count('\n') == 1


def test_kernel_cache_check_reads_numba_index_files(tmp_path, monkeypatch):
    sources = kernel_cache.kernel_sources()
    names = {os.path.basename(p) for p in sources}
    assert {'equations.py', 'kernels.py', 'small_eig.py', 'hinf_kf_kernels.py'} <= names
    assert kernel_cache.cold_sources() == []     # this process imported them: cached
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(tmp_path))
    assert kernel_cache.cold_sources() == sources
    stream = io.StringIO()
    assert kernel_cache.announce_compilation(stream) is True
    assert stream.getvalue() == 'compiling kernels (first run only, ~30 s) ...\n'

    # an index file of the right numba version: fresh only for the source's own text
    from importlib.metadata import version
    source = sources[0]
    folder = kernel_cache.cache_dirs(source)[0]
    os.makedirs(folder)
    stem = os.path.splitext(os.path.basename(source))[0]
    index = os.path.join(folder, f'{stem}.f-1.py{sys.version_info[0]}{sys.version_info[1]}'
                         f'{getattr(sys, "abiflags", "")}.nbi')

    def write(stamp):
        with open(index, 'wb') as fh:
            pickle.dump(version('numba'), fh, protocol=-1)
            fh.write(pickle.dumps((stamp, {}), protocol=-1))
    write(b'another text')
    assert source in kernel_cache.cold_sources()
    with open(source, 'rb') as fh:
        write(hashlib.sha256(fh.read()).digest())
    assert source not in kernel_cache.cold_sources()
    monkeypatch.setenv('MEMS_NUMBA', '0')
    assert kernel_cache.cold_sources() == []


def test_ctrl_c_of_an_offline_run_writes_what_ran_and_exits_130(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.Popen([*CLI, 'run', 'vdp_duffing', '--offline', '--duration', '100000',
                             '--out', str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    first = threading.Event()
    err = []

    def read_stderr():
        for line in proc.stderr:
            err.append(line)
            if line.startswith('progress'):
                first.set()
    # each pipe read by its own thread (communicate() would race this reader for stderr)
    outs = []
    readers = [threading.Thread(target=read_stderr, daemon=True),
               threading.Thread(target=lambda: outs.append(proc.stdout.read()), daemon=True)]
    for reader in readers:
        reader.start()
    try:
        deadline = time.monotonic() + 600               # a generous bound on the condition
        while not first.wait(0.2):
            assert proc.poll() is None, ''.join(err)     # it ended before its first progress
            assert time.monotonic() < deadline, ''.join(err)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for reader in readers:
        reader.join(60)
    stdout = ''.join(outs)
    assert proc.returncode == 130, ''.join(err)
    assert 'Traceback' not in ''.join(err)
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['stop_reason'] == 'interrupted' and metrics['signal'] == signal.SIGINT
    assert 0 < metrics['ticks'] < 10_000_000 and metrics['finite']
    assert metrics['version']
    assert (out / 'params.yaml').is_file()
    assert 'stop: interrupted' in stdout
    # what ran is the run of that many ticks, exactly
    want, _ = run_offline(prepare_params('vdp_duffing', duration=metrics['ticks'] * 0.01))
    for key in CORE:
        assert metrics[key] == want[key], key


@pytest.mark.parametrize('steps', [1, 199, 200, 401])
def test_chunked_offline_loop_equals_one_run_loop_call(steps):
    """The chunks carry the state on: the arrays of one `run_loop` call, bit for bit."""
    import numpy as np

    from mems_control.config.factories import loop_objects
    from mems_control.loop.closed_loop import run_loop
    from mems_control.tools.offline import run_chunked
    params = prepare_params('vdp_duffing', duration=steps * 0.01)
    whole = run_loop(*loop_objects(params))
    seen = []
    chunked = run_chunked(*loop_objects(params), progress=seen.append)
    assert chunked['stop'] == whole['stop']
    for key in ('t', 'x', 'x_hat', 'x_d', 'u'):
        assert np.array_equal(chunked[key], whole[key]), key
    assert len(seen) == -(-steps // 200) and seen == sorted(seen)


def test_an_offline_run_stopped_before_its_first_tick_is_an_interruption():
    class _Set:
        set = True
    with pytest.raises(KeyboardInterrupt):
        run_offline(prepare_params('vdp_duffing', duration=1.0), stop=_Set())
