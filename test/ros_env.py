"""Test isolation for ROS: a private domain per test process, discovery on this host only.

Import this module before rclpy is initialized.
"""
import os

os.environ['ROS_DOMAIN_ID'] = str(100 + os.getpid() % 100)
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def subprocess_env(domain_offset=0):
    """Environment for node subprocesses: the repo on PYTHONPATH, the same private domain."""
    env = dict(os.environ)
    env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
    env['ROS_DOMAIN_ID'] = str(int(os.environ['ROS_DOMAIN_ID']) + domain_offset)
    return env
