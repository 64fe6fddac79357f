"""tools.netns without root: names, the subnet choice and the clean-up, with a fake ``ip``."""
import ipaddress
import os
import signal
import subprocess

import pytest

from mems_control.tools import netns

ROUTES = """default via 192.0.2.1 dev eth0
192.0.2.0/24 dev eth0 proto kernel scope link src 192.0.2.2
10.200.0.0/17 dev tun0 scope link
local 127.0.0.0/8 dev lo table local proto kernel scope host src 127.0.0.1
"""
ADDRS = """2: eth0: <BROADCAST,MULTICAST,UP,LOWER_UP> mtu 1500
    inet 192.0.2.2/24 brd 192.0.2.255 scope global eth0
3: tun0: <POINTOPOINT> mtu 1500
    inet 10.200.128.1/24 scope global tun0
"""


class FakeIp:
    """Records every ``ip`` argv; `fail_on`: the first word sequence that fails."""

    def __init__(self, listing='', fail_on=None):
        self.calls = []
        self.listing = listing
        self.fail_on = fail_on

    def __call__(self, argv):
        self.calls.append(list(argv))
        out, rc = '', 0
        if argv[:2] == ['netns', 'list']:
            out = self.listing
        elif argv[:2] == ['-4', 'route']:
            out = ROUTES
        elif argv[:2] == ['-4', 'addr']:
            out = ADDRS
        if self.fail_on and argv[:len(self.fail_on)] == self.fail_on:
            rc = 2
        return subprocess.CompletedProcess(argv, rc, out, 'RTNETLINK answers: failure')

    def deleted(self):
        return [c[2] for c in self.calls if c[:2] == ['netns', 'delete']]

    def added(self):
        return [c[2] for c in self.calls if c[:2] == ['netns', 'add']]


def test_subnet_is_a_private_slash_30_clear_of_the_machines_networks():
    used = netns.used_networks(ROUTES + ADDRS)
    assert ipaddress.ip_network('10.200.0.0/17') in used
    assert ipaddress.ip_network('192.0.2.0/24') in used
    for seed in (0, 1, 12345, 2 ** 22):
        net = netns.choose_subnet(used, seed)
        assert net.prefixlen == 30 and net.subnet_of(netns.POOL) and net.is_private
        assert not any(net.overlaps(u) for u in used), (seed, net)
    # the whole pool taken: refused, never an overlapping choice
    with pytest.raises(netns.NetnsError):
        netns.choose_subnet([netns.POOL], 0)


def test_names_fit_an_interface_name_and_differ_between_pairs():
    names = netns.pair_names(4194304, 999)      # the largest pid, a long-running process
    assert all(len(n) <= 15 for n in names)
    assert len(set(names)) == 4
    assert netns.HostPair(FakeIp(), pid=1).names != netns.HostPair(FakeIp(), pid=1).names


def _ours(pair, argv):
    """Check that a command names only the pair's own namespaces and links."""
    n = pair.names
    own = {n.ns_a, n.ns_b, n.veth_a, n.veth_b}
    if argv[:2] == ['netns', 'list'] or argv[:1] == ['-4']:
        return True                              # reads only
    if argv[0] == '-n':
        ns, rest = argv[1], argv[2:]
        devices = [rest[i + 1] for i, w in enumerate(rest[:-1]) if w == 'dev'] + (
            [rest[2]] if rest[:2] == ['link', 'set'] else []) + (
            [rest[-1]] if rest[:2] in (['link', 'show'], ['-j', 'link']) else [])
        return ns in own and all(d in own | {'lo'} for d in devices)
    if argv[:2] in (['netns', 'add'], ['netns', 'delete'], ['netns', 'pids']):
        return argv[2] in own
    if argv[:2] == ['link', 'add']:
        return {argv[2], argv[4], argv[9], argv[11]} <= own
    return False


def test_open_and_close_touch_only_what_the_pair_made():
    ip = FakeIp()
    with netns.HostPair(ip, pid=4242) as pair:
        assert ip.added() == [pair.names.ns_a, pair.names.ns_b]
        assert pair.address['a'] != pair.address['b']
        assert ipaddress.ip_address(pair.address['a']) in pair.subnet
        # the veth ends are made inside the namespaces: never in the machine's own
        add = next(c for c in ip.calls if c[:2] == ['link', 'add'])
        assert add[3:5] == ['netns', pair.names.ns_a]
        assert add[-2:] == ['netns', pair.names.ns_b]
        pair.link(False)
        pair.link(True)
        assert pair.prefix('b')[-1] == pair.names.ns_b
    assert sorted(ip.deleted()) == sorted([pair.names.ns_a, pair.names.ns_b])
    assert all(_ours(pair, c) for c in ip.calls), [c for c in ip.calls if not _ours(pair, c)]
    pair.close()                                 # idempotent
    assert len(ip.deleted()) == 2


def test_an_exception_in_the_body_still_removes_everything():
    ip = FakeIp()
    with pytest.raises(ZeroDivisionError):
        with netns.HostPair(ip, pid=7) as pair:
            1 / 0
    assert sorted(ip.deleted()) == sorted([pair.names.ns_a, pair.names.ns_b])


def test_a_failure_half_way_through_set_up_removes_what_was_made():
    ip = FakeIp(fail_on=['link', 'add'])
    pair = netns.HostPair(ip, pid=8)
    with pytest.raises(netns.NetnsError, match='link add'):
        with pair:
            pytest.fail('the body must not run')
    made = sorted([pair.names.ns_a, pair.names.ns_b])
    assert sorted(ip.deleted()) == sorted(ip.added()) == made
    ip = FakeIp(fail_on=['netns', 'add', netns.pair_names(9, 0).ns_b])
    pair = netns.HostPair(ip, pid=9)
    pair.names = netns.pair_names(9, 0)
    with pytest.raises(netns.NetnsError):
        pair.open()
    assert ip.deleted() == [pair.names.ns_a]     # b was never made: only a is deleted


def test_sigterm_in_the_body_removes_everything_and_restores_the_handler():
    ip = FakeIp()
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SystemExit) as info:
        with netns.HostPair(ip, pid=10) as pair:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):        # the handler runs between bytecodes
                pass
            pytest.fail('SIGTERM did not end the body')
    assert info.value.code == 128 + signal.SIGTERM
    assert sorted(ip.deleted()) == sorted([pair.names.ns_a, pair.names.ns_b])
    assert signal.getsignal(signal.SIGTERM) == before


def test_stale_namespaces_are_ours_of_dead_processes_only():
    listing = '\n'.join(['mc100_0a (id: 3)', 'mc100_0b', 'mc200_1a', 'mc200_1b',
                         'other_ns', 'mcxyz_0a', 'docker_mc100_0a', 'mc100_0c'])
    stale = netns.stale_namespaces(listing, alive=lambda pid: pid == 200)
    assert stale == ['mc100_0a', 'mc100_0b']
    ip = FakeIp(listing=f'mc{2 ** 30}_0a\nmc{os.getpid()}_5b\nforeign')
    assert netns.HostPair(ip, pid=11).remove_stale() == [f'mc{2 ** 30}_0a']
    assert ip.deleted() == [f'mc{2 ** 30}_0a']


def test_dds_environment_is_udp_only_with_subnet_discovery():
    env = netns.dds_environment()
    assert env == {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
                   'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': ''}
    env = netns.dds_environment('static', '10.200.0.2')
    assert env['ROS_STATIC_PEERS'] == '10.200.0.2'
    assert env['FASTDDS_BUILTIN_TRANSPORTS'] == 'UDPv4'
    with pytest.raises(ValueError):
        netns.dds_environment('static')
    with pytest.raises(ValueError):
        netns.dds_environment('localhost')


def test_unavailable_without_root_or_ip_netns(monkeypatch):
    monkeypatch.setattr(os, 'geteuid', lambda: 1000)
    ok, reason = netns.available(FakeIp())
    assert not ok and 'root' in reason
    monkeypatch.setattr(os, 'geteuid', lambda: 0)
    monkeypatch.setattr(os.path, 'exists', lambda p: True)
    ok, reason = netns.available(FakeIp(fail_on=['netns', 'list']))
    assert not ok and 'ip netns list failed' in reason
    assert netns.available(FakeIp()) == (True, '')
