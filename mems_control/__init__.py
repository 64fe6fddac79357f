"""Estimators, controllers, Riccati solvers, ROS nodes and the `mems` command line."""


def _version():
    """Return the installed distribution's version, else package.xml's (a source tree)."""
    from importlib import metadata
    try:
        return metadata.version(__name__)
    except metadata.PackageNotFoundError:
        pass
    import os
    import re
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        with open(os.path.join(root, 'package.xml'), encoding='utf-8') as fh:
            found = re.search(r'<version>\s*([^<\s]+)\s*</version>', fh.read())
    except OSError:
        found = None
    return found.group(1) if found else 'unknown'


def __getattr__(name):
    """`mems_control.__version__`, read from the package metadata on first use."""
    if name == '__version__':
        value = globals()['__version__'] = _version()
        return value
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
