"""The loop across two hosts: the plant on one, the estimator and the controller on the other.

The hosts are two network namespaces joined by a veth pair (`tools.netns.HostPair`); the
nodes reach each other over UDP on that link only, discovered as on two machines
(`netns.dds_environment`: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, Fast DDS on UDPv4 only;
see docs/cross_host.md). Two figures: the realtime loop across the hosts (`bench_realtime`
with the nodes placed on them: in-time fraction, latency), and whether the lockstep loop
across the hosts computes what the same loop computes on one host, bit for bit (each run
recorded by a recorder node, the bags' trajectories compared).
"""
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from mems_control.tools import netns
from mems_control.tools.bench.realtime import (NODE_MODULES, bench_realtime, loop_env,
                                               stop_processes)

HOST_OF = {'plant': 'a', 'estimator': 'b', 'controller': 'b', 'recorder': 'b'}
MODULES = {**NODE_MODULES, 'recorder': 'mems_control.ros.recorder_node'}
WAIT = 5.0      # wall seconds the estimator waits for a measurement or a command (lockstep)
COUNTERS = ('predictions', 'missing_commands', 'command_misses', 'rejected_inputs',
            'safe_entries', 'superseded_estimates')
STALL = 'no command for sample'       # the plant's lockstep timeout line
SAMPLE_0 = 'no command for sample t=0.0000 '
TRAJECTORY = ('t', 'x', 'x_hat', 'x_d', 'u', 'meas_ns', 'y')


def placement(pair, discovery='subnet'):
    """({node: command prefix}, {node: environment}) of the nodes on the pair's hosts."""
    prefix = {node: pair.prefix(host) for node, host in HOST_OF.items()}
    env = {node: netns.dds_environment(discovery, pair.address['b' if host == 'a' else 'a'])
           for node, host in HOST_OF.items()}
    return prefix, env


def realtime_across(rate, seconds, discovery='subnet', domain=None, **kwargs):
    """`bench_realtime` with the plant on host a, estimator and controller on host b.

    Adds `hosts`: the discovery, the subnet and the bytes that crossed the link.
    """
    with netns.HostPair() as pair:
        prefix, env = placement(pair, discovery)
        before = pair.counters('a')
        res = bench_realtime(rate, seconds, domain=domain, node_prefix=prefix, node_env=env,
                             **kwargs)
        after = pair.counters('a')
    res['hosts'] = {'discovery': discovery, 'subnet': str(pair.subnet),
                    'link_rx_bytes': after[0] - before[0],
                    'link_tx_bytes': after[1] - before[1]}
    return res


def lockstep_argv(node, params_file, out, duration, seed):
    """Return a node's command line in the recorded lockstep run (over `params_file`)."""
    argv = [sys.executable, '-m', MODULES[node], '--ros-args']
    if node == 'recorder':
        return argv + ['-p', f'output:={out}']
    argv += ['--params-file', params_file]
    if node == 'estimator':      # lockstep: a late message is waited for, never taken as lost
        argv += ['-p', f'loss_wait:={WAIT}', '-p', f'command_wait:={WAIT}']
    if node == 'controller':     # its dead-estimator rule is on wall time (a lease): off
        argv += ['-p', 'watchdog_periods:=0']
    if node == 'plant':
        argv += ['-p', 'mode:=lockstep', '-p', f'duration:={duration}', '-p', f'seed:={seed}',
                 '-p', 'lockstep_timeout:=10.0', '-p', 'wait_for_recorder:=recorder',
                 '-p', 'start_delay:=1.0']
    return argv


def lockstep_run(bag, duration, seed, domain, scenario='vdp_duffing', node_prefix=None,
                 node_env=None, timeout=300.0, attempts=3):
    """Run the lockstep loop and a recorder as four processes to the plant's end.

    The bag goes to `bag`; returns {'attempts': runs made, 'exit': {node: code}}. A run whose
    sample 0 got no command (a start-up race of the DDS matching: the plant sees the
    controller's publisher before that publisher has matched the plant's subscription) is
    made again, at most `attempts` times in all; any other miss, a process that fails, a bag
    without a loop topic or a command for a measurement (`complete`), or a plant not done
    within `timeout` s, is a RuntimeError with the end of each stderr.
    """
    from mems_control.config.files import resolve_scenario
    params_file = resolve_scenario(scenario)
    for attempt in range(1, attempts + 1):
        if os.path.isdir(bag):
            shutil.rmtree(bag)
        stall, codes, tails = _lockstep_once(bag, params_file, duration, seed, domain,
                                             node_prefix or {}, node_env or {}, timeout)
        if attempt == attempts:
            break
        if stall and SAMPLE_0 in tails['plant']:
            continue
        break
    failed = stall or any(codes.values()) or not os.path.isdir(bag)
    if failed or not complete(bag):
        why = ('a command missed its sample, ' if stall else '' if failed
               else 'the bag lacks messages of the loop, ')
        raise RuntimeError(f'lockstep run failed ({why}exit codes {codes}, attempt '
                           f'{attempt}): ' + '; '.join(f'{n}: {t[-800:]!r}'
                                                       for n, t in tails.items()))
    return {'attempts': attempt, 'exit': codes}


def _lockstep_once(bag, params_file, duration, seed, domain, prefix, node_env, timeout):
    """One recorded lockstep run: (stalled, {node: exit code}, {node: stderr})."""
    env = loop_env(domain)
    procs, logs = {}, {}
    t0 = time.monotonic()
    stalled = False
    try:
        for node in ('controller', 'estimator', 'recorder', 'plant'):
            logs[node] = tempfile.TemporaryFile('w+', encoding='utf-8')
            procs[node] = subprocess.Popen(
                [*prefix.get(node, ()), *lockstep_argv(node, params_file, bag, duration, seed)],
                env={**env, **node_env.get(node, {})}, stdout=subprocess.DEVNULL,
                stderr=logs[node], text=True)
        while procs['plant'].poll() is None and time.monotonic() - t0 < timeout:
            logs['plant'].seek(0)
            if STALL in logs['plant'].read():     # a lockstep miss: not the loop's result
                stalled = True
                break
            time.sleep(0.2)
    finally:
        stop_processes(procs.values(), 20.0)
    tails = {}
    for node, fh in logs.items():
        fh.seek(0)
        tails[node] = fh.read()
        fh.close()
    return stalled, {node: p.returncode for node, p in procs.items()}, tails


def complete(bag):
    """Tell whether the bag holds every loop topic and a command for every measurement."""
    from mems_control.tools.bag_io import BagError
    try:
        run = trajectory(bag)
    except BagError:            # a topic missing altogether
        return False
    return run['t'].size > 0 and np.array_equal(np.round(run['t'] * 1e9).astype(np.int64),
                                                run['meas_ns'])


def trajectory(bag):
    """Read the recorded run's arrays (`TRAJECTORY`: stamps, states, estimates, commands, y).

    Also `steps_per_s`: the loop's rate from the recorder's receive times of true_state.
    """
    from mems_control.tools.bag_io import read_messages, read_run
    run = read_run(bag, with_params=False)
    out = {k: np.asarray(getattr(run, k)) for k in TRAJECTORY}
    received = [t for t, _ in read_messages(bag, [run.namespace.rstrip('/') + '/true_state'])[0]
                .popitem()[1]]
    span = (received[-1] - received[0]) * 1e-9 if len(received) > 1 else 0.0
    out['steps_per_s'] = (len(received) - 1) / span if span > 0 else None
    out['counters'] = {}            # the nodes' last /diagnostics: what a late message did
    for d in run.diagnostics:
        out['counters'][d.name] = {k: d.values[k] for k in COUNTERS if k in d.values}
    return out


def identical(a, b):
    """Return the names of the arrays in which trajectories `a` and `b` differ in any bit."""
    return [k for k in TRAJECTORY if a[k].shape != b[k].shape or a[k].dtype != b[k].dtype
            or a[k].tobytes() != b[k].tobytes()]


def lockstep_across(duration, seed, domain, discovery='subnet', folder=None):
    """Run the recorded lockstep loop on one host, then across the hosts; compare them.

    Returns {'one_host': {...}, 'across': {...}, 'differ': [...], 'equal': bool, 'ticks'}.
    """
    folder = folder or tempfile.mkdtemp(prefix='mems_hosts_')
    out = {}
    one = lockstep_run(os.path.join(folder, 'one_host'), duration, seed, domain)
    with netns.HostPair() as pair:
        prefix, env = placement(pair, discovery)
        across = lockstep_run(os.path.join(folder, 'across'), duration, seed, domain,
                              node_prefix=prefix, node_env=env)
        out['link_rx_bytes'] = pair.counters('a')[0]
    a = trajectory(os.path.join(folder, 'one_host'))
    b = trajectory(os.path.join(folder, 'across'))
    differ = identical(a, b)
    ticks = int(len(a['t']))
    out.update({'one_host': {'attempts': one['attempts'], 'ticks': ticks,
                             'steps_per_s': a['steps_per_s'], 'counters': a['counters']},
                'across': {'attempts': across['attempts'], 'ticks': int(len(b['t'])),
                           'steps_per_s': b['steps_per_s'], 'counters': b['counters']},
                'differ': differ, 'equal': not differ and ticks > 0, 'ticks': ticks,
                'folder': folder, 'discovery': discovery})
    return out


def bench_hosts(rate=500.0, seconds=6.0, lockstep_duration=2.0, seed=7, domain=None,
                discovery='subnet', log=None, executor='events', reliable=False, qos_depth=1):
    """Measure the realtime loop at `rate` Hz and compare the lockstep loop across two hosts.

    Returns {'skipped': reason} where namespaces cannot be made (not root, no `ip netns`),
    {'error': message} for a run that failed (the targets are then not met).
    """
    log = log or (lambda msg: None)
    ok, reason = netns.available()
    if not ok:
        return {'skipped': reason}
    domain = 150 + os.getpid() % 50 if domain is None else int(domain)
    log(f'across two hosts (network namespaces): realtime {rate:g} Hz, and on one host '
        'beside it ...')
    try:
        res = {'realtime_one_host': bench_realtime(rate, seconds, executor, reliable,
                                                   qos_depth, domain=domain),
               'realtime': realtime_across(rate, seconds, discovery, domain,
                                           executor=executor, reliable=reliable,
                                           qos_depth=qos_depth)}
        log('across two hosts: lockstep, against the same loop on one host ...')
        res['lockstep'] = lockstep_across(lockstep_duration, seed, domain, discovery)
    except (RuntimeError, netns.NetnsError, OSError) as exc:
        log(f'across two hosts: FAILED: {exc}')
        return {'error': str(exc)}
    return res


def format_hosts(res):
    """Return the across-hosts lines of the bench's table."""
    if 'skipped' in res:
        return f'across two hosts: skipped ({res["skipped"]})'
    if 'error' in res:
        return f'across two hosts: FAILED: {res["error"][:2000]}'
    r, ls = res['realtime'], res['lockstep']
    lines = [f'across two hosts (network namespaces, veth, UDPv4, discovery '
             f'{r["hosts"]["discovery"]}; plant | estimator + controller)',
             _realtime_line('across two hosts', r)
             + f'; {r["hosts"]["link_tx_bytes"] / 1e6:.1f} MB over the link',
             _realtime_line('one host (beside it)', res['realtime_one_host']),
             f'  lockstep {ls["ticks"]} ticks (four processes, reliable QoS): one host '
             f'{_rate(ls["one_host"])}, across {_rate(ls["across"])} steps/s; recorded '
             'trajectories '
             + ('bit-identical' if ls['equal'] else f'DIFFER in {", ".join(ls["differ"])}')]
    return '\n'.join(lines)


def _rate(run):
    return '?' if run['steps_per_s'] is None else f'{run["steps_per_s"]:.0f}'


def _realtime_line(label, r):
    lat = r['latency']
    return (f'  realtime {r["rate_hz"]:g} Hz {r["executor"]}, {label}: achieved '
            f'{r["achieved_rate_hz"]:.0f} Hz, in time {100 * r["in_time_fraction"]:.1f}%, '
            f'latency p50 {lat["p50_us"]:.0f} us, p99 {lat["p99_us"]:.0f} us, max '
            f'{lat["max_us"]:.0f} us')
