"""A fleet on one host: N devices, realtime, one process per role (`mems_fleet`).

Each point runs the N plants in one process, the N estimators in a second and the N
controllers in a third (`ros.fleet`, EventsExecutor), the plants realtime at `rate` Hz. Per
device, from its plant's stats file: the ticks answered before the next tick (in time) and
the sense→actuate latency; per process, from /proc (`realtime.proc_sample`): CPU over the
run and RSS. The plants start once every estimator and controller is built and spinning (a
device whose loop ran while the others were still being built would count their start-up
as late ticks); each point has its own namespaces (/p3_dev1 ...), so that no plant takes the
endpoints of an earlier point, which DDS remembers until their lease ends, for its loop. Two
comparison rows: the same fleet with its plants started at once
(`--no-stagger`), and one process per node (3N processes: one device, the usual three node
processes, and four devices).
"""
import json
import os
import subprocess
import sys
import tempfile
import itertools
import time

import numpy as np

from mems_control.tools.bench.realtime import (NODE_MODULES, NodeStderr, loop_env, proc_sample,
                                               stop_processes)

FLEET_SIZES = (1, 2, 4, 8, 16)
FLEET_RATES = (100.0, 250.0)
FLEET_MODULE = 'mems_control.ros.fleet'
ROLES = ('plant', 'estimator', 'controller')
READY = 'fleet ready: '         # ros.fleet.READY (not imported: that would import rclpy)
DT = 0.01
_POINTS = itertools.count(1)    # each point's namespace prefix p<i>_dev


def _run_args(rate, seconds, reliable, qos_depth):
    """Return the parameters of every node, and the plants' own, as `-p` arguments."""
    duration = round(max(1, int(round(rate * seconds))) * DT, 9)
    common = ['-p', f'reliable:={"true" if reliable else "false"}', '-p',
              f'qos_depth:={qos_depth}', '-p', 'diagnostics_clock:=wall']
    plant = ['-p', 'mode:=realtime', '-p', f'rate:={float(rate)}', '-p',
             f'duration:={duration}', '-p', 'start_delay:=0.5']
    return common, plant


def _commands(layout, devices, params_file, tmp, common, plant, stagger, prefix):
    """[(role, process name, argv, plant stats files)] of a fleet point's processes."""
    out = []
    if layout == 'role':
        for role in ROLES:
            opts = ['--role', role, '--devices', str(devices), '--prefix', prefix]
            files = []
            if role == 'plant':
                opts += ['--seed', '1', '--stats-file', os.path.join(tmp, 'stats_{device}.json')]
                opts += [] if stagger else ['--no-stagger']
                files = [os.path.join(tmp, f'stats_{prefix}{k}.json')
                         for k in range(1, devices + 1)]
            out.append((role, role, [sys.executable, '-m', FLEET_MODULE, *opts, '--ros-args',
                                     '--params-file', params_file, *common,
                                     *(plant if role == 'plant' else [])], files))
        return out
    for k in range(1, devices + 1):                 # one process per node: 3N processes
        for role in ROLES:
            extra, files = [], []
            if role == 'plant':
                files = [os.path.join(tmp, f'stats_dev{k}.json')]
                extra = plant + ['-p', f'seed:={k}', '-p', f'stats_file:={files[0]}']
            out.append((role, f'{role}{k}', [
                sys.executable, '-m', NODE_MODULES[role], '--ros-args', '--params-file',
                params_file, '-r', f'__ns:=/{prefix}{k}', '-r', '/clock:=clock', *common, *extra],
                files))
    return out


def _ready(err, layout, role):
    """Return True once a process has built all its nodes."""
    mark = READY if layout == 'role' else f'{role} ready: '
    return any(mark in line for line in list(err.lines))


def bench_fleet_point(devices, rate, seconds, layout='role', stagger=True, reliable=False,
                      qos_depth=1, domain=None, sample_period=0.25, scenario='vdp_duffing'):
    """One point of the scaling curve: N devices at `rate` Hz for about `seconds` s."""
    from mems_control.config.files import resolve_scenario
    from mems_control.ros.fleet import any_namespace_files
    domain = 150 + os.getpid() % 50 if domain is None else int(domain)
    env = loop_env(domain)
    tmp = tempfile.mkdtemp(prefix='mems_bench_fleet_')
    # the file's node sections for every namespace (what mems_fleet does with its own files)
    params_file = any_namespace_files(['--params-file', resolve_scenario(scenario)], tmp)[1]
    common, plant = _run_args(rate, seconds, reliable, qos_depth)
    specs = _commands(layout, devices, params_file, tmp, common, plant, stagger,
                      f'p{next(_POINTS)}_dev')
    procs, errs, samples, started = {}, {}, {}, None
    try:
        for phase in ('others', 'plant'):
            for role, name, argv, _ in specs:
                if (role == 'plant') == (phase == 'plant'):
                    procs[name] = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                                                   stderr=subprocess.PIPE, text=True)
                    errs[name] = NodeStderr(procs[name])
            limit = time.monotonic() + 180.0
            while not all(_ready(errs[n], layout, r) for r, n, _, _ in specs if n in procs):
                ended = {n: p.poll() for n, p in procs.items() if p.poll() is not None}
                if ended or time.monotonic() > limit:
                    late = [n for r, n, _, _ in specs if n in procs and n not in ended
                            and not _ready(errs[n], layout, r)]
                    raise RuntimeError(
                        f'fleet of {devices}: not every process was ready at once (the devices '
                        f'would not run together): ended before that {ended}, not ready {late}: '
                        + '; '.join(f'{n}: {errs[n].text(0.1)[-300:]!r}' for n in procs))
                time.sleep(0.05)
        started = time.monotonic()
        plants = [n for r, n, _, _ in specs if r == 'plant']
        limit = started + 90.0 + 3.0 * seconds
        while any(procs[n].poll() is None for n in plants) and time.monotonic() < limit:
            now = time.monotonic()
            for name, p in procs.items():
                s = proc_sample(p.pid)
                if s is not None:
                    samples.setdefault(name, []).append((now, *s))
            time.sleep(sample_period)
        codes = {n: procs[n].poll() for n in plants}
    finally:
        stop_processes(procs.values(), 20.0)
    stats = []
    for _, name, _, files in specs:
        for path in files:
            if codes.get(name) != 0 or not os.path.exists(path):
                raise RuntimeError(f'fleet of {devices} at {rate:g} Hz: {name} exited '
                                   f'{codes.get(name)}: {errs[name].text()[-500:]!r}')
            with open(path, encoding='utf-8') as fh:
                stats.append(json.load(fh))
    for name in os.listdir(tmp):
        os.unlink(os.path.join(tmp, name))
    os.rmdir(tmp)
    return summarize(devices, rate, seconds, layout, stagger, stats,
                     _process_figures(samples, started + 0.5 + 1.0))


def _process_figures(samples, run_start):
    """{process: cpu_fraction, rss_max_kb} over the samples after `run_start` (the loop's)."""
    out = {}
    for name, rows in samples.items():
        run = [r for r in rows if r[0] >= run_start]
        run = run if len(run) >= 2 else rows[-2:]
        (t0, c0, _), (t1, c1, _) = run[0], run[-1]
        out[name] = {'cpu_fraction': (c1 - c0) / (t1 - t0) if t1 > t0 else None,
                     'rss_max_kb': max(r for _, _, r in rows)}
    return out


def summarize(devices, rate, seconds, layout, stagger, stats, processes):
    """Return the point's figures from the plants' stats and the processes' CPU and RSS."""
    if any(not s['latency']['count'] for s in stats):
        raise RuntimeError(f'fleet of {devices} at {rate:g} Hz: a device got no command')
    in_time = [s['in_time_fraction'] or 0.0 for s in stats]
    p99 = [s['latency']['p99_us'] for s in stats]
    cpu = sum(p['cpu_fraction'] or 0.0 for p in processes.values())
    # CPU time a device's tick costs, per process and in all: N·rate·cost is the load, and a
    # process (one executor thread) saturates when its N·rate·cost nears one core
    for proc in processes.values():
        proc['cpu_us_per_tick'] = (proc['cpu_fraction'] or 0.0) * 1e6 / (devices * rate)
    return {'devices': devices, 'rate_hz': float(rate), 'seconds': seconds, 'layout': layout,
            'stagger': stagger, 'processes': processes,
            'in_time_min': min(in_time), 'in_time_median': float(np.median(in_time)),
            'p99_us_max': max(p99), 'p99_us_median': float(np.median(p99)),
            'p50_us_median': float(np.median([s['latency']['p50_us'] for s in stats])),
            'achieved_rate_hz_min': min(s['achieved_rate_hz'] or 0.0 for s in stats),
            'ticks': sum(s['ticks'] for s in stats),
            'cpu_fraction_total': cpu, 'cpu_fraction_per_device': cpu / devices,
            'cpu_us_per_device_tick': cpu * 1e6 / (devices * rate),
            'rss_kb_per_process_max': max(p['rss_max_kb'] for p in processes.values()),
            'rss_kb_total': sum(p['rss_max_kb'] for p in processes.values())}


def bench_fleet(quick=False, seconds=None, reliable=False, qos_depth=1, domain=None, log=None,
                sizes=FLEET_SIZES, rates=FLEET_RATES):
    """Run the scaling curve (every size at every rate) and the comparison rows."""
    log = log or (lambda msg: None)
    secs = seconds or (1.5 if quick else 4.0)
    plan = [(n, r, 'role', True) for r in rates for n in sizes]
    if quick:
        plan = [(n, rates[0], 'role', True) for n in sizes[:2]]
    else:
        # the baselines, side by side: the same 8 x 250 Hz fleet with its plants started at
        # once, and one process per node (the single device as three node processes: the
        # other rows' reference on the machine as it is now; 4 devices: 12 processes)
        plan += [(8, 250.0, 'role', False), (1, 250.0, 'node', True), (4, 250.0, 'node', True)]
    out = []
    for n, rate, layout, stagger in plan:
        log(f'fleet: {n} devices at {rate:g} Hz, one process per '
            f'{"role" if layout == "role" else "node"}{"" if stagger else ", not staggered"} ...')
        try:
            out.append(bench_fleet_point(n, rate, secs, layout, stagger, reliable, qos_depth,
                                         domain))
        except RuntimeError as exc:       # a saturated point: said, and the curve goes on
            log(f'  failed: {exc}')
            out.append({'devices': n, 'rate_hz': float(rate), 'layout': layout,
                        'stagger': stagger, 'error': str(exc)[:500]})
    return out


def fleet_lines(points):
    """Format the scaling table as text: one row per point."""
    lines = ['', 'fleet on one host: N devices, realtime, EventsExecutor (in time and p99 per '
             'device: min / median, max / median; CPU: % of one core)',
             f"{'N':>3}{'rate':>6}  {'layout':<14}{'in time min/med %':>19}"
             f"{'p99 us max/med':>16}{'CPU % total':>12}{'per device':>11}"
             f"{'us/tick':>8}{'RSS MB/process':>16}{'procs':>6}"]
    for p in points:
        label = ('per role' if p['layout'] == 'role' else 'per node') + (
            '' if p['stagger'] else ', at once')
        if 'error' in p:
            lines.append(f"{p['devices']:>3}{p['rate_hz']:>6.0f}  {label:<14}  failed: "
                         f"{p['error'][:60]}")
            continue
        lines.append(
            f"{p['devices']:>3}{p['rate_hz']:>6.0f}  {label:<14}"
            f"{100 * p['in_time_min']:>10.1f} /{100 * p['in_time_median']:>6.1f}"
            f"{p['p99_us_max']:>9.0f} /{p['p99_us_median']:>5.0f}"
            f"{100 * p['cpu_fraction_total']:>12.0f}{100 * p['cpu_fraction_per_device']:>11.1f}"
            f"{p['cpu_us_per_device_tick']:>8.0f}"
            f"{p['rss_kb_per_process_max'] / 1024:>16.0f}{len(p['processes']):>6}")
    return lines
