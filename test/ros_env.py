"""Test isolation for ROS: a private domain per test process, discovery on this host only.

Import this module before rclpy is initialized. The domain is the first of 1..101 (the ids
whose DDS ports stay below the ephemeral range) whose lock file this process can hold: two
test runs on one machine never share a domain, and the lock goes with the process.
"""
import fcntl
import os
import tempfile

_LOCK = None


def _claim_domain():
    global _LOCK
    for domain in range(1, 102):
        fh = open(os.path.join(tempfile.gettempdir(), f'mems_control_ros_domain_{domain}.lock'),
                  'w')
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _LOCK = fh            # held (open) for the life of the process
        return domain
    raise RuntimeError('no free ROS domain id in 1..101 for the tests')


if _LOCK is None:
    os.environ['ROS_DOMAIN_ID'] = str(_claim_domain())
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

DOMAIN_ID = int(os.environ['ROS_DOMAIN_ID'])
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def subprocess_env():
    """Environment for node subprocesses: the repo on PYTHONPATH, the same private domain."""
    env = dict(os.environ)
    env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
    env['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    return env
