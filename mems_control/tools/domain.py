"""A private ROS domain for a run: the first free domain id on this host, held by a lock file.

`mems run` (without --domain) and the test suite's `ros_domain` fixture claim their domain
here, so no two of them on one machine share one: the claim is an exclusive `flock` on
``<tmp>/mems_control_ros_domain_<id>.lock``, held until the context ends (released by the
kernel if the process dies). Discovery is limited to this host (`private_environment`), so
a run on another machine that claimed the same id cannot see it either.
"""
import contextlib
import fcntl
import os
import tempfile

#: the domain ids whose DDS ports (7400 + 250 id + ...) stay below the ephemeral range
DOMAIN_IDS = range(1, 102)


def lock_path(domain):
    """Return the lock file of domain id `domain`."""
    return os.path.join(tempfile.gettempdir(), f'mems_control_ros_domain_{domain}.lock')


@contextlib.contextmanager
def claimed_domain(ids=DOMAIN_IDS):
    """Yield the first domain id in `ids` whose lock file this process can hold.

    RuntimeError when every one is held by another process.
    """
    for domain in ids:
        with open(lock_path(domain), 'w') as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue
            yield domain
            return
    raise RuntimeError(f'no free ROS domain id in {ids.start}..{ids.stop - 1}: '
                       'give one with --domain N')


def private_environment(domain):
    """Return the environment variables of a run on private domain `domain`, this host only."""
    return {'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'ROS_STATIC_PEERS': ''}
