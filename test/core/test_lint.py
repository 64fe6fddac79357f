"""Lint as tests, as ROS packages do with ament_flake8 and ament_pep257.

flake8 (pycodestyle and pyflakes, lines up to 99 characters) and pydocstyle with the pep257
convention, both configured in setup.cfg, over the packages, the tests, the scripts and
setup.py. pydocstyle ignores, besides the convention's own exclusions (D203, D212, D213,
D214, D215, D404, D405–D411, D413, D415–D417), the missing docstrings of methods, functions,
magic methods, nested classes and `__init__` (D102, D103, D105, D106, D107): modules, classes
and packages need one.
"""
import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PATHS = ('mems_control', 'mems_sim', 'test', 'scripts', 'launch', 'setup.py')


def run_linter(module):
    """`python -m MODULE PATHS` in the repository (its setup.cfg applies): the result."""
    return subprocess.run([sys.executable, '-m', module, *PATHS], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def test_flake8():
    result = run_linter('flake8')
    assert result.returncode == 0 and not result.stderr, result.stdout + result.stderr


def test_pep257():
    result = run_linter('pydocstyle')
    assert result.returncode == 0 and not result.stderr, result.stdout + result.stderr
