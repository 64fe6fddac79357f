"""Plant (realtime), estimator and controller as three processes.

Rate, deadlines, latency, CPU and RSS per node (sampled from /proc); the long soak run's RSS
growth.
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

import mems_control
from mems_control.tools.bench.estimator_kill import WATCH_BEFORE, EstimatorKill
from mems_control.tools.bench.pauses import ProcessPauser

REALTIME_RATES = (250.0, 500.0, 1000.0)
NODE_MODULES = {'plant': 'mems_control.ros.plant_node',
                'estimator': 'mems_control.ros.estimator_node',
                'controller': 'mems_control.ros.controller_node'}


READY_LINE = ' ready: '     # what a loop node logs once its topics exist (LoopNode.announce_ready)


class NodeStderr:
    """A node process's stderr, drained by a thread; `ready` is set at its ready line."""

    def __init__(self, proc):
        self.lines = []
        self.ready = threading.Event()
        self._thread = threading.Thread(target=self._drain, args=(proc.stderr,), daemon=True)
        self._thread.start()

    def _drain(self, stream):
        for line in stream:
            self.lines.append(line)
            if READY_LINE in line:
                self.ready.set()

    def text(self, timeout=15.0):
        """Return everything the process wrote (waits up to `timeout` s for its end)."""
        self._thread.join(timeout)
        return ''.join(self.lines)


def stop_processes(procs, timeout):
    """SIGINT each live process of `procs` (an iterable), wait up to `timeout` s each, kill."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def proc_sample(pid):
    """(cpu seconds, rss kB) of a live process from /proc, or None."""
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii') as fh:
            fields = fh.read().rsplit(')', 1)[1].split()
        with open(f'/proc/{pid}/status', encoding='ascii') as fh:
            rss = next(int(ln.split()[1]) for ln in fh if ln.startswith('VmRSS:'))
    except (OSError, StopIteration, IndexError, ValueError):
        return None
    tick = os.sysconf('SC_CLK_TCK')
    return (int(fields[11]) + int(fields[12])) / tick, rss


def loop_env(domain):
    """Return the node processes' environment.

    ROS domain `domain`, localhost discovery, one BLAS thread, this checkout first on
    PYTHONPATH.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['OPENBLAS_NUM_THREADS'] = '1'
    root = os.path.dirname(os.path.dirname(os.path.abspath(mems_control.__file__)))
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    return env


def bench_realtime(rate, seconds, executor='events', reliable=False, qos_depth=1,
                   domain=None, sample_period=0.5, scenario='vdp_duffing', keep_series=False,
                   node_params=None, diagnostics=False, node_prefix=None, node_env=None,
                   kill_estimator_at=None, pause=None):
    """Plant (realtime at `rate` Hz), estimator and controller as three processes.

    `node_prefix` {node: argv} goes before a node's command (e.g. ``ip netns exec NAME``),
    `node_env` {node: {variable: value}} over its environment.

    The plant's `stats_file` gives the achieved rate, the ticks answered before the next
    tick and the sense→actuate latency; /proc gives CPU (fraction of one core over the run)
    and RSS per node, sampled every `sample_period` s (rss_first/rss_last/rss_max). With
    `diagnostics`, the last /diagnostics values of each node (rejected inputs, ...) too.
    `kill_estimator_at` (wall s after the plant's launch, with `diagnostics`): the estimator
    is killed with SIGKILL then (`estimator_kill`), and `estimator_kill` reports the way to
    the safe command. `pause` (seconds, every): from 5 s after the plant's launch the three
    processes stand still together that long, that often (`pauses.ProcessPauser`).
    """
    from mems_control.config.files import resolve_scenario
    from mems_control.ros.diagnostics_listener import DiagnosticsListener
    domain = 150 + os.getpid() % 50 if domain is None else int(domain)
    params_file = resolve_scenario(scenario)
    dt = 0.01
    duration = round(max(1, int(round(rate * seconds))) * dt, 9)
    env = loop_env(domain)
    tmp = tempfile.mkdtemp(prefix='mems_bench_')
    stats_path = os.path.join(tmp, 'plant_stats.json')
    common = ['-p', f'reliable:={"true" if reliable else "false"}',
              '-p', f'qos_depth:={qos_depth}', '-p', 'diagnostics_clock:=wall']
    extra = {'plant': ['-p', 'mode:=realtime', '-p', f'rate:={float(rate)}', '-p',
                       f'duration:={duration}', '-p', f'stats_file:={stats_path}',
                       '-p', 'start_delay:=0.5'],
             'estimator': [], 'controller': []}
    for name, assignments in (node_params or {}).items():   # {'controller': ['rho:=8.0']}
        for item in assignments:
            extra[name] += ['-p', item]
    procs, samples, stderr, pauser = {}, {}, {}, None
    listener = DiagnosticsListener(domain) if diagnostics else None
    wait = listener.spin_for if listener else time.sleep
    plant_rc = None
    try:
        for name in ('controller', 'estimator', 'plant'):
            if name == 'plant':
                # the plant's wall-clock run starts once the others have built their topics,
                # as the launch files do: a plant that matched endpoints of an earlier run
                # (DDS forgets them only at their lease's end) would run before the loop
                # exists and measure nothing
                limit = time.monotonic() + 300.0
                while not all(stderr[n].ready.is_set() for n in stderr):
                    if time.monotonic() > limit or any(p.poll() is not None
                                                       for p in procs.values()):
                        raise RuntimeError('the estimator or controller did not start')
                    time.sleep(0.05)
            procs[name] = subprocess.Popen(
                [*(node_prefix or {}).get(name, ()), sys.executable, '-m', NODE_MODULES[name],
                 '--executor', executor,
                 '--ros-args', '--params-file', params_file, *common, *extra[name]],
                env={**env, **(node_env or {}).get(name, {})},
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            stderr[name] = NodeStderr(procs[name])
        limit = time.monotonic() + 60.0 + 3.0 * seconds
        pauser = None if pause is None else ProcessPauser(
            [p.pid for p in procs.values()], *pause, start_after=5.0).start()
        kill = None if kill_estimator_at is None or not listener else EstimatorKill(
            listener, time.monotonic(), kill_estimator_at)
        while procs['plant'].poll() is None and time.monotonic() < limit:
            if kill is not None:
                if pauser is not None and time.monotonic() >= kill.kill_at - WATCH_BEFORE:
                    pauser.stop()       # the way to the safe command is timed unpaused
                kill.poll(procs)
            now = time.monotonic()
            for name, p in procs.items():
                s = proc_sample(p.pid)
                if s is not None:
                    samples.setdefault(name, []).append((now, *s))
            wait(sample_period)
        plant_rc = procs['plant'].poll()
        if pauser is not None:
            pauser.stop()
        for name in ('estimator', 'controller'):
            s = proc_sample(procs[name].pid)
            if s is not None:
                samples.setdefault(name, []).append((time.monotonic(), *s))
        if listener:        # the plant's last status; one more (1 s period) from the others
            listener.spin_for(1.5)
    finally:
        if pauser is not None:
            pauser.stop()
        if listener:
            listener.close()
        stop_processes(procs.values(), 15.0)
        errors = {name: err.text() for name, err in stderr.items()}
    if plant_rc != 0 or not os.path.exists(stats_path):
        raise RuntimeError(f'realtime run at {rate} Hz failed (plant exit {plant_rc}): '
                           f'{(errors.get("plant") or "")[-500:]}')
    with open(stats_path, encoding='utf-8') as fh:
        stats = json.load(fh)
    os.unlink(stats_path)
    os.rmdir(tmp)
    if not stats['latency']['count']:
        tails = '; '.join(f'{n}: {(errors.get(n) or "")[-300:]!r}' for n in procs)
        raise RuntimeError(f'realtime run at {rate} Hz: no command reached the plant in '
                           f'{stats["ticks"]} ticks ({tails})')
    nodes = {}
    for name, rows in samples.items():
        # CPU over the loop's run: from the first sample after the plant started (skip the
        # start-up imports) to the last one.
        rows = rows[2:] if len(rows) > 4 else rows
        (t0, c0, r0), (t1, c1, r1) = rows[0], rows[-1]
        nodes[name] = {'cpu_fraction': (c1 - c0) / (t1 - t0) if t1 > t0 else None,
                       'rss_first_kb': r0, 'rss_last_kb': r1,
                       'rss_max_kb': max(r for _, _, r in rows), 'samples': len(rows)}
        if keep_series:
            nodes[name]['rss_series_kb'] = [[round(t - t0, 2), r] for t, _, r in rows]
    if 'plant' in nodes:
        nodes['plant']['max_rss_kb_getrusage'] = stats.get('max_rss_kb')
    out = {'rate_hz': float(rate), 'seconds': seconds, 'executor': executor,
           'reliable': reliable, 'qos_depth': qos_depth,
           'achieved_rate_hz': stats['achieved_rate_hz'], 'ticks': stats['ticks'],
           'in_time_fraction': stats['in_time_fraction'],
           'command_misses': stats['command_misses'], 'latency': stats['latency'],
           'nodes': nodes}
    if pauser is not None:
        out['pauses'] = {'pause_s': pause[0], 'every_s': pause[1], 'count': pauser.count}
    if listener:
        out['diagnostics'] = listener.latest
    if kill is not None:
        out['estimator_kill'] = kill.result()
    return out


def bench_soak(seconds, rate=1000.0, executor='events', reliable=False, qos_depth=1,
               domain=None, sample_period=1.0, kill_estimator=False, pause=None):
    """Run one long realtime run.

    RSS per node sampled every `sample_period` s: growth after warm-up; the nodes' last
    /diagnostics (rejected inputs, safe-state entries, ...). With `kill_estimator`, the
    estimator is killed with SIGKILL 2 wall seconds before the plant's end (`estimator_kill`):
    `safe_entries_alive` are the controller's entries before it. `pause`: as `bench_realtime`.
    """
    at = max(seconds - 2.0, 1.0) if kill_estimator else None
    res = bench_realtime(rate, seconds, executor, reliable, qos_depth, domain=domain,
                         sample_period=sample_period, keep_series=True, diagnostics=True,
                         kill_estimator_at=at, pause=pause)
    kill = res.get('estimator_kill')
    res['safe_entries_alive'] = (kill or {}).get('safe_entries_before', res.get(
        'diagnostics', {}).get('controller', {}).get('safe_entries'))
    for node in res['nodes'].values():
        series = node['rss_series_kb']
        # warm-up: imports, first solves, DDS pools (~5-10 s); growth is counted after it
        warm = next((i for i, (t, _) in enumerate(series) if t >= min(30.0, 0.1 * seconds)),
                    0)
        t = np.array([p[0] for p in series[warm:]], dtype=float)
        r = np.array([p[1] for p in series[warm:]], dtype=float)
        node['rss_warm_kb'] = int(r[0]) if r.size else None
        node['rss_growth_kb'] = int(r[-1] - r[0]) if r.size else None
        node['rss_slope_kb_per_min'] = (float(np.polyfit(t, r, 1)[0] * 60.0)
                                        if r.size > 2 else None)
    return res
