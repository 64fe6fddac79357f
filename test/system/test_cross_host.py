"""The loop across two hosts: two network namespaces joined by a veth pair, DDS over UDP.

The plant runs on host a, the estimator and the controller (and a recorder) on host b; every
message between them crosses the veth link (Fast DDS on UDPv4 only, discovery as across
machines: tools.netns). Needs root and ``ip netns``; skipped otherwise. Each test's pair is
removed when the test ends, passed or failed (HostPair's context), and the machine's own
interfaces are checked unchanged afterwards.
"""
import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from mems_control.config.files import resolve_scenario
from mems_control.tools import netns
from mems_control.tools.bench.hosts import lockstep_across, placement
from mems_control.tools.bench.realtime import NODE_MODULES

OK, WHY = netns.available()
pytestmark = pytest.mark.skipif(not OK, reason=f'cannot make network namespaces: {WHY}')

RATE = 100.0            # Hz: a realtime loop that holds on a busy 2-core machine
TICKS = 800             # 8 s of wall time at RATE
WAIT = 180.0            # wall seconds: a generous bound on each awaited condition
LOG_TIME = re.compile(r'^\[(\w+)\] \[(\d+\.\d+)\] \[[^\]]*\]: (.*)$')


def own_links():
    """List the machine's own interfaces as ``ip -br link`` does (name, state)."""
    out = subprocess.run([netns.IP, '-br', 'link'], capture_output=True, text=True,
                         check=True).stdout
    return sorted(line.split()[0] + ' ' + line.split()[1] for line in out.splitlines())


def our_namespaces(pid):
    """Our namespaces of process `pid` that exist now."""
    out = subprocess.run([netns.IP, 'netns', 'list'], capture_output=True, text=True).stdout
    return [ln.split()[0] for ln in out.splitlines() if ln.startswith(f'mc{pid}_')]


@pytest.fixture
def untouched_machine():
    """Check after the test that its namespaces are gone and our own interfaces unchanged."""
    links = own_links()
    yield
    assert our_namespaces(os.getpid()) == []
    assert own_links() == links


@pytest.mark.parametrize('discovery', ['subnet', 'static'])
def test_lockstep_across_hosts_equals_the_same_loop_on_one_host(untouched_machine, ros_domain,
                                                                tmp_path, discovery):
    res = lockstep_across(1.0, seed=11, domain=ros_domain, discovery=discovery,
                          folder=str(tmp_path))
    assert res['ticks'] == 100
    # every recorded array, stamps, states, estimates, setpoints, commands and measurements:
    # bit for bit
    assert res['differ'] == [] and res['equal'], (res['one_host'], res['across'])
    assert res['link_rx_bytes'] > 100 * 100      # the run's messages went over the veth


def _log_events(text):
    """[(wall time, level, message)] of a node's stderr (rcutils' default format)."""
    out = []
    for line in text.splitlines():
        m = LOG_TIME.match(line)
        if m:
            out.append((float(m.group(2)), m.group(1), m.group(3)))
    return out


def _first(events, pattern, after):
    """Wall time of the first event matching `pattern` at or after `after`, or None."""
    return next((t for t, _, msg in events if t >= after and re.search(pattern, msg)), None)


def _wait_for(condition, what, procs):
    limit = time.monotonic() + WAIT
    while not condition():
        assert time.monotonic() < limit, f'{what} within {WAIT} s\n{procs.describe()}'
        assert all(p.running for p in procs.procs.values()), procs.describe()
        time.sleep(0.1)


def test_a_one_second_link_drop_goes_safe_and_recovers(untouched_machine, node_env,
                                                       node_processes, tmp_path):
    params_file = resolve_scenario('vdp_duffing')
    stats = tmp_path / 'plant_stats.json'
    common = ['-p', 'reliable:=false', '-p', 'qos_depth:=1', '-p', 'diagnostics_clock:=wall']
    extra = {'plant': ['-p', 'mode:=realtime', '-p', f'rate:={RATE}', '-p',
                       f'duration:={TICKS * 0.01}', '-p', f'stats_file:={stats}',
                       '-p', 'start_delay:=1.0'], 'estimator': [], 'controller': []}
    with netns.HostPair() as pair:
        prefix, env = placement(pair)
        for name in ('controller', 'estimator'):
            node_processes.start(name, env={**node_env, **env[name]}, argv=[
                *prefix[name], *node_processes_argv(name, params_file, common + extra[name])])
        _wait_for(lambda: all(' ready: ' in node_processes[n].stderr()
                              for n in ('controller', 'estimator')),
                  'estimator and controller ready', node_processes)
        node_processes.start('plant', env={**node_env, **env['plant']}, argv=[
            *prefix['plant'], *node_processes_argv('plant', params_file,
                                                   common + extra['plant'])])

        def flowing():
            # the loop runs across the link: samples one way, commands the other, for 2 s
            # on end (discovery's bursts are shorter)
            for _ in range(4):
                a0, b0 = pair.counters('a')[0], pair.counters('b')[0]
                time.sleep(0.5)
                if pair.counters('b')[0] - b0 < 10_000 or pair.counters('a')[0] - a0 < 3_000:
                    return False
            return True
        _wait_for(flowing, 'the loop running across the link', node_processes)
        time.sleep(1.0)
        t_down = time.time()
        pair.link(False)
        time.sleep(1.0)
        pair.link(True)
        t_up = time.time()
        assert node_processes['plant'].wait(WAIT) == 0, node_processes.describe()
        for name in ('estimator', 'controller'):        # both at once, then wait for each
            node_processes[name].send_signal(signal.SIGTERM)
        for name in ('estimator', 'controller'):
            assert node_processes[name].wait(WAIT) == 0, node_processes.describe()
    logs = {n: _log_events(node_processes[n].stderr()) for n in NODE_MODULES}
    summary = json.loads(stats.read_text())
    assert summary['ticks'] == TICKS, summary           # the run went on to its end
    # the plant: no command through the drop (it held the last one), commands again after
    # (its log lines are throttled to one a second per kind: a hold logged just before the
    # cut covers the drop's; a hold logged after the first one means that commands came
    # in between)
    held = _first(logs['plant'], r'^holding u=', t_down - 1.0)
    assert held is not None, logs['plant']
    assert _first(logs['plant'], r'^(commands resumed|holding u=)', held + 1e-6) is not None, \
        logs['plant']
    assert summary['command_misses'] >= 20, summary
    # the controller: its estimator (same host) stays alive, so a late estimate is waited
    # for; whether the first /clock after the drop finds the estimate too old depends on
    # which of the two comes first. A safe state it enters, it leaves with the next estimate
    safe = _first(logs['controller'], r'^safe state: no estimate for', t_down)
    if safe is not None:
        assert _first(logs['controller'], r'^estimates resumed: safe state left',
                      safe) is not None, logs['controller']
    # the estimator: the samples of the gap are predictions (degraded), then measurements
    degraded = _first(logs['estimator'], r'^degraded: \d+ consecutive missing', t_down)
    assert degraded is not None, logs['estimator']
    assert _first(logs['estimator'], r'^measurements resumed', degraded) is not None, \
        logs['estimator']
    safe_at = 'never' if safe is None else f'at {safe - t_down:.3f} s'
    print(f'link down at 0.000 s, up at {t_up - t_down:.3f} s; plant holding at '
          f'{held - t_down:.3f} s; controller safe {safe_at}; estimator degraded at '
          f'{degraded - t_down:.3f} s; plant misses {summary["command_misses"]}')


def node_processes_argv(name, params_file, params):
    """``python -m <node> --ros-args --params-file F PARAMS``."""
    return [sys.executable, '-m', NODE_MODULES[name], '--ros-args', '--params-file',
            params_file, *params]
