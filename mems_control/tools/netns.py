"""Two "hosts" on one machine: two network namespaces joined by a veth pair.

`HostPair` creates namespaces ``mc<pid>_<n>a`` and ``mc<pid>_<n>b`` and a veth pair whose
ends are made inside them (``ip link add ... netns A type veth peer ... netns B``): nothing
is ever created in, moved out of or changed in the machine's own namespace. Each end gets an
address of a private /30 (`choose_subnet`: inside 10.200.0.0/16, clear of every network the
machine's routes and addresses use), its loopback is brought up, and multicast goes out on
the veth (a 224.0.0.0/4 route inside each namespace: DDS discovery).

Leaving the context (normally, on an exception, or on SIGTERM, which is turned into
SystemExit while the context is open in the main thread) kills what still runs inside the
two namespaces and deletes them, which removes the veth pair with them. Namespaces of this
naming left by a process that no longer exists (a SIGKILLed run) are removed on the next
start. `available()` tells whether namespaces can be made here (root, `ip netns`).

The ``ip`` commands go through `runner` (argv -> CompletedProcess), so that the logic is
tested with a fake one.
"""
import ipaddress
import os
import re
import shutil
import signal
import subprocess
import threading
from typing import NamedTuple

IP = shutil.which('ip') or '/usr/sbin/ip'
POOL = ipaddress.ip_network('10.200.0.0/16')     # the /30s are taken from here
MULTICAST = '224.0.0.0/4'
DISCOVERY = ('subnet', 'static')
NAME_RE = re.compile(r'^mc(\d+)_(\d+)[ab]$')    # our namespaces: mc<pid>_<n>a|b
_counter = iter(range(10 ** 6))
_lock = threading.Lock()


class NetnsError(RuntimeError):
    """An ``ip`` command failed: the command and its message."""


def run_ip(argv, timeout=20.0):
    """Run ``ip ARGV``: the CompletedProcess (output captured)."""
    return subprocess.run([IP, *argv], capture_output=True, text=True, timeout=timeout)


def _check(runner, argv):
    res = runner(argv)
    if res.returncode != 0:
        raise NetnsError(f'ip {" ".join(argv)}: {(res.stderr or res.stdout).strip()}')
    return res.stdout


def available(runner=run_ip):
    """Return (True, '') if network namespaces can be made here, else (False, the reason)."""
    if os.geteuid() != 0:
        return False, 'network namespaces need root (ip netns add)'
    if not os.path.exists(IP):
        return False, f'no ip command ({IP})'
    try:
        res = runner(['netns', 'list'])
    except (OSError, subprocess.SubprocessError) as exc:
        return False, f'ip netns list failed: {exc}'
    if res.returncode != 0:
        return False, f'ip netns list failed: {(res.stderr or res.stdout).strip()}'
    return True, ''


def used_networks(text):
    """Every IPv4 network or address named in `text` (``ip -4 route``/``ip -4 addr`` output)."""
    out = []
    for token in re.findall(r'\b\d{1,3}(?:\.\d{1,3}){3}(?:/\d{1,2})?\b', text):
        try:
            out.append(ipaddress.ip_network(token, strict=False))
        except ValueError:
            continue
    return out


def choose_subnet(used, seed, pool=POOL):
    """Return a /30 of `pool` that overlaps none of `used`, the search starting at `seed`."""
    subnets = list(pool.subnets(new_prefix=30))
    for i in range(len(subnets)):
        net = subnets[(seed + i) % len(subnets)]
        if not any(net.overlaps(u) for u in used):
            return net
    raise NetnsError(f'no free /30 in {pool}')


class Names(NamedTuple):
    """The namespaces and veth ends of one pair."""

    ns_a: str
    ns_b: str
    veth_a: str
    veth_b: str


def pair_names(pid, n):
    """Names of pair `n` of process `pid` (at most 15 characters: an interface name)."""
    base = f'{pid}_{n}'
    return Names(f'mc{base}a', f'mc{base}b', f've{base}a', f've{base}b')


def stale_namespaces(listing, alive):
    """Our namespaces in `listing` (``ip netns list``) whose creating process is gone."""
    out = []
    for line in listing.splitlines():
        name = line.split(' ', 1)[0].strip()
        m = NAME_RE.match(name)
        if m and not alive(int(m.group(1))):
            out.append(name)
    return out


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class HostPair:
    """Two network namespaces ("hosts" a and b) joined by a veth pair; a context manager.

    `address['a']`, `address['b']`: the two ends' addresses; `prefix(host)`: the command
    prefix that runs a program in that host; `link(up)`: the veth pair up or down (both
    ends); `close()` removes everything (idempotent).
    """

    def __init__(self, runner=run_ip, pid=None, handle_sigterm=True):
        self.runner = runner
        self.pid = os.getpid() if pid is None else pid
        with _lock:
            self.names = pair_names(self.pid, next(_counter))
        self.subnet = None
        self.address = {}
        self.created = []             # namespaces made by this pair
        self._handle_sigterm = handle_sigterm
        self._old_handler = None

    def prefix(self, host):
        """``ip netns exec NAME``: run a command in host `host` ('a' or 'b')."""
        return [IP, 'netns', 'exec', self._ns(host)]

    def _ns(self, host):
        return {'a': self.names.ns_a, 'b': self.names.ns_b}[host]

    def _veth(self, host):
        return {'a': self.names.veth_a, 'b': self.names.veth_b}[host]

    def remove_stale(self):
        """Delete our namespaces left by processes that no longer exist: their names."""
        res = self.runner(['netns', 'list'])
        stale = stale_namespaces(res.stdout if res.returncode == 0 else '', _pid_alive)
        for name in stale:
            self.runner(['netns', 'delete', name])
        return stale

    def open(self):
        """Create the namespaces, the veth pair and the addresses (cleaned up on failure)."""
        self.remove_stale()
        used = used_networks(_check(self.runner, ['-4', 'route', 'show', 'table', 'all'])
                             + _check(self.runner, ['-4', 'addr', 'show']))
        self.subnet = choose_subnet(used, self.pid)
        hosts = list(self.subnet.hosts())
        self.address = {'a': str(hosts[0]), 'b': str(hosts[1])}
        try:
            for host in 'ab':
                _check(self.runner, ['netns', 'add', self._ns(host)])
                self.created.append(self._ns(host))
            n = self.names
            _check(self.runner, ['link', 'add', n.veth_a, 'netns', n.ns_a, 'type', 'veth',
                                 'peer', 'name', n.veth_b, 'netns', n.ns_b])
            for host in 'ab':
                ns, veth = self._ns(host), self._veth(host)
                _check(self.runner, ['-n', ns, 'link', 'set', 'lo', 'up'])
                _check(self.runner, ['-n', ns, 'addr', 'add',
                                     f'{self.address[host]}/{self.subnet.prefixlen}',
                                     'dev', veth])
                _check(self.runner, ['-n', ns, 'link', 'set', veth, 'up'])
                self._multicast_route(host)
        except BaseException:
            self.close()
            raise
        return self

    def _multicast_route(self, host):
        _check(self.runner, ['-n', self._ns(host), 'route', 'replace', MULTICAST,
                             'dev', self._veth(host)])

    def link(self, up):
        """Bring both veth ends up (True) or down (False): the link between the hosts."""
        for host in 'ab':
            _check(self.runner, ['-n', self._ns(host), 'link', 'set', self._veth(host),
                                 'up' if up else 'down'])
        if up:             # a link that went down lost its routes: the multicast one again
            for host in 'ab':
                self._multicast_route(host)

    def counters(self, host):
        """(rx_bytes, tx_bytes) of the veth end in `host`."""
        out = _check(self.runner, ['-n', self._ns(host), '-s', '-j', 'link', 'show',
                                   self._veth(host)])
        import json
        stats = json.loads(out)[0]['stats64']
        return stats['rx']['bytes'], stats['tx']['bytes']

    def close(self):
        """Kill what runs inside the namespaces, delete them (the veth pair goes with them)."""
        while self.created:
            ns = self.created.pop()
            res = self.runner(['netns', 'pids', ns])
            for token in (res.stdout or '').split() if res.returncode == 0 else ():
                try:
                    os.kill(int(token), signal.SIGKILL)
                except (ValueError, OSError):
                    pass
            self.runner(['netns', 'delete', ns])

    def _on_sigterm(self, signum, frame):
        raise SystemExit(128 + signum)

    def __enter__(self):
        """Open the pair; SIGTERM raises SystemExit meanwhile (main thread only)."""
        if self._handle_sigterm and threading.current_thread() is threading.main_thread():
            self._old_handler = signal.signal(signal.SIGTERM, self._on_sigterm)
        try:
            return self.open()
        except BaseException:
            self._restore()
            raise

    def __exit__(self, *exc):
        """Remove everything, restore the SIGTERM handler."""
        try:
            self.close()
        finally:
            self._restore()

    def _restore(self):
        if self._old_handler is not None:
            signal.signal(signal.SIGTERM, self._old_handler)
            self._old_handler = None


def dds_environment(discovery='subnet', peer=None):
    """Return the environment of a node on one of the hosts: DDS over UDP between machines.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (multicast on the subnet); `discovery`
    'static' adds ``ROS_STATIC_PEERS=peer`` (unicast to the other host's address, for
    networks that do not carry multicast). Fast DDS's builtin transports are UDPv4 only
    (``FASTDDS_BUILTIN_TRANSPORTS``, honoured with the SUBNET range; with LOCALHOST the RMW
    sets its own transports, shared memory included): no shared memory, which the two
    namespaces (one /dev/shm) could otherwise use.
    """
    if discovery not in DISCOVERY:
        raise ValueError(f'discovery {discovery!r}: one of {", ".join(DISCOVERY)}')
    if discovery == 'static' and not peer:
        raise ValueError('static discovery needs the peer address')
    return {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
            'ROS_STATIC_PEERS': peer if discovery == 'static' else ''}
