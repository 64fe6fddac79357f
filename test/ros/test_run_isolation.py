"""`mems run` processes side by side: private domains, a foreign publisher refused, Ctrl-C.

Each run is a `python -m mems_control.tools.cli.main run ...` subprocess. Without --domain
two runs at the same time each get a private domain and compute what they compute alone (the
offline loop of the same parameters, to 1e-12). Two runs told to share a domain: a run that
sees the other's publishers on its loop topics, or receives a loop message before its own
plant started, fails (exit 1, one line; usually the first, as soon as the second's nodes
appear); one that took the other's messages before says its result may be wrong (rejected
inputs, exit 1); one that does neither was not disturbed (its metrics are those of the
offline run of as many ticks). Ctrl-C of a run through the topics
closes the bag, writes metrics.json and exits 130. Waits are generous bounds on conditions
(a progress line, an exit).
"""
import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from mems_control.tools.bag_io import read_run
from mems_control.tools.domain import claimed_domain
from mems_control.tools.offline import run_offline
from mems_control.tools.session import prepare_params

CLI = [sys.executable, '-m', 'mems_control.tools.cli.main', 'run', 'vdp_duffing']
CORE = ('rms_tracking_error', 'rms_estimation_error', 'max_abs_voltage', 'ticks',
        'infeasible_ticks', 'rejected_inputs', 'contact', 'finite')
LONG = '100000'          # simulated time units: a run that only a signal ends here
BOUND = 600.0            # s: a generous bound on every wait


class Run:
    """A `mems run` subprocess whose stderr is read as it comes."""

    def __init__(self, *args, env=None):
        self.proc = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env)
        self.err, self.out = [], []
        self.progress = threading.Event()
        # each stream has its own reader (communicate() would race the stderr reader for
        # the last lines)
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.out_reader = threading.Thread(target=lambda: self.out.extend(self.proc.stdout),
                                           daemon=True)
        self.out_reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.err.append(line)
            if line.startswith('progress'):
                self.progress.set()

    def wait_for_progress(self):
        """Wait until the loop runs (its first progress line), or the process ended."""
        while not self.progress.wait(0.5):
            assert self.proc.poll() is None, self.stderr
        return True

    def finish(self, timeout=BOUND):
        """Wait for the exit; return (exit status, stdout)."""
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self.reader.join(10)
        self.out_reader.join(10)
        return self.proc.returncode, ''.join(self.out)

    def kill(self):
        """Kill the process if it still runs."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    @property
    def stderr(self):
        """What the process wrote on stderr so far."""
        return ''.join(self.err)


def _assert_metrics_equal(got, want, rel=1e-12):
    for key in CORE:
        if isinstance(want[key], dict):
            for nm in want[key]:
                assert got[key][nm] == pytest.approx(want[key][nm], rel=rel, abs=1e-15), key
        else:
            assert got[key] == pytest.approx(want[key], rel=rel), key


def _offline(ticks, overrides=()):
    return run_offline(prepare_params('vdp_duffing', duration=ticks * 0.01,
                                      overrides=list(overrides)))[0]


def test_runs_without_domain_get_private_domains_and_their_solo_results(tmp_path):
    cases = {'a': [], 'b': ['--set', 'plant.seed=2']}
    runs = {name: Run('--duration', '3', '--no-record', '--out', str(tmp_path / name), *args)
            for name, args in cases.items()}
    try:
        results = {name: run.finish() for name, run in runs.items()}
    finally:
        for run in runs.values():
            run.kill()
    metrics = {}
    for name, (code, _) in results.items():
        assert code == 0, runs[name].stderr
        metrics[name] = json.loads((tmp_path / name / 'metrics.json').read_text())
    assert metrics['a']['ros_domain'] != metrics['b']['ros_domain']
    assert metrics['a']['rms_tracking_error'] != metrics['b']['rms_tracking_error']
    for name, args in cases.items():
        assert metrics[name]['ticks'] == 300 and metrics[name]['rejected_inputs'] == 0
        assert metrics[name]['command_misses'] == 0
        _assert_metrics_equal(metrics[name], _offline(300, args[1:]))


def test_two_runs_on_one_domain_fail_loudly(tmp_path):
    """Two runs on one domain: each fails loudly, says its result may be wrong, or is exact."""
    with claimed_domain() as domain:   # a fresh one: nothing of the suite's own nodes in it
        _two_runs_on_one_domain(tmp_path, str(domain))


def _two_runs_on_one_domain(tmp_path, domain):
    # the runs' environment names the domain too: with localhost-only discovery, a process
    # whose exported ROS_DOMAIN_ID differs from the one it runs on was seen to discover its
    # peers one way only (Fast DDS, rclpy 7.1.6)
    env = dict(os.environ, ROS_DOMAIN_ID=domain)
    first = Run('--duration', LONG, '--no-record', '--domain', domain, '--out',
                str(tmp_path / 'first'), env=env)
    second = None
    try:
        first.wait_for_progress()
        second = Run('--duration', '3', '--no-record', '--domain', domain, '--out',
                     str(tmp_path / 'second'), env=env)
        codes = {'second': second.finish()[0]}
        try:                   # the first fails too if it saw the second, else Ctrl-C ends it
            first.proc.wait(timeout=60.0)
        except subprocess.TimeoutExpired:
            first.proc.send_signal(signal.SIGINT)
        codes['first'] = first.finish()[0]
    finally:
        for run in (first, second):
            if run is not None:
                run.kill()
    runs = {'first': first, 'second': second}
    # Whether the two discover each other is DDS's affair (with localhost-only discovery
    # neither did in 2 of 5 tries here, and then no message crossed): what must never happen
    # is a silently wrong result. Each run failed loudly, or said it may be wrong, or is
    # undisturbed.
    for name, run in runs.items():
        assert 'Traceback' not in run.stderr, run.stderr
        folder = tmp_path / name
        # the CLI's verdict is its last own line; the nodes may log after it as they close
        last = ([ln for ln in run.stderr.splitlines() if ln.startswith('mems: ')] or [''])[-1]
        if codes[name] == 1 and last.startswith('mems: warning: '):
            # the other run's messages reached it before one of them saw the other: rejected,
            # and said (exit 1)
            assert 'may be wrong' in last and 'rejected inputs' in last, last
            assert json.loads((folder / 'metrics.json').read_text())['rejected_inputs'] > 0
        elif codes[name] == 1:
            assert last.startswith('mems: error: ') and 'another publisher' in last, \
                run.stderr[-3000:]
            assert f'ROS domain {domain}' in last, last
            assert not (folder / 'metrics.json').exists()
        else:
            assert codes[name] == (0 if name == 'second' else 130), (name, run.stderr)
            metrics = json.loads((folder / 'metrics.json').read_text())
            assert metrics['rejected_inputs'] == 0 and metrics['command_misses'] == 0
            _assert_metrics_equal(metrics, _offline(metrics['ticks']))


def test_ctrl_c_through_the_topics_closes_the_bag_and_exits_130(tmp_path):
    out = tmp_path / 'run'
    run = Run('--duration', LONG, '--out', str(out))
    try:
        run.wait_for_progress()
        run.proc.send_signal(signal.SIGINT)
        code, stdout = run.finish()
    finally:
        run.kill()
    assert code == 130, run.stderr
    assert 'Traceback' not in run.stderr, run.stderr[-6000:]
    assert 'drawing figures ...' in run.stderr, run.stderr[-2000:]
    assert 'stop: interrupted' in stdout
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['stop_reason'] == 'interrupted' and metrics['signal'] == signal.SIGINT
    assert 0 < metrics['ticks'] < 10_000_000 and metrics['finite']
    assert (out / 'params.yaml').is_file() and (out / 'bag' / 'metadata.yaml').is_file()
    recorded = read_run(str(out / 'bag'))
    assert len(recorded.commands) == metrics['ticks']       # every tick the collector saw
    assert recorded.counts['/true_state'] >= metrics['ticks']
    assert (out / 'states.png').stat().st_size > 0
