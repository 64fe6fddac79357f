"""Whether the compiled kernels are in numba's cache, known without importing numba.

The kernels (`mems_sim.jit.kernel`, `compose`) are compiled at their first use (the loop's
builders load them all), ~30 s on a first run, then loaded from numba's cache.
`cold_sources` reads the cache's index files as numba does (`numba.core.caching`): an index
beside the source (``__pycache__``), in
``NUMBA_CACHE_DIR`` or in the user's cache, written by this numba version for this source
text (its SHA-256). A source file with no such index will be compiled.
"""
import glob
import hashlib
import importlib.metadata
import importlib.util
import os
import pickle
import pickletools
import re
import sys

_USES_KERNELS = re.compile(r'^from mems_sim\.jit import [^\n]*\b(kernel|compose)\b', re.M)


def _package_dirs():
    for name in ('mems_sim', 'mems_control'):
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            yield from spec.submodule_search_locations


def kernel_sources():
    """Return the source files that define compiled kernels."""
    found = []
    for root in _package_dirs():
        for path in sorted(glob.glob(os.path.join(root, '**', '*.py'), recursive=True)):
            try:
                with open(path, encoding='utf-8') as fh:
                    if _USES_KERNELS.search(fh.read()):
                        found.append(path)
            except OSError:
                continue
    return found


def _subpath(py_file):
    directory = os.path.dirname(os.path.abspath(py_file))
    return '_'.join([os.path.basename(directory),
                     hashlib.sha1(directory.encode()).hexdigest()])


def cache_dirs(py_file):
    """Return the directories where numba may cache the kernels of `py_file`."""
    own = os.environ.get('NUMBA_CACHE_DIR')
    if own:
        return [os.path.join(own, _subpath(py_file))]
    user = os.path.join(os.environ.get('XDG_CACHE_HOME') or os.path.expanduser('~/.cache'),
                        'numba')
    return [os.path.join(os.path.dirname(py_file), '__pycache__'),
            os.path.join(user, _subpath(py_file))]


def _index_stamp(path, version):
    """Return the source stamp an index file was written for (None: other numba, unreadable)."""
    try:
        with open(path, 'rb') as fh:
            if pickle.load(fh) != version:
                return None
            data = fh.read()
        for op, arg, _ in pickletools.genops(data):
            if isinstance(arg, bytes):
                return arg
    except Exception:      # a truncated or foreign file: not a usable index
        return None
    return None


def cold_sources():
    """Return the kernel source files with no fresh index in numba's cache.

    Empty when numba is not installed or switched off (``MEMS_NUMBA=0``): nothing compiles.
    """
    if os.environ.get('MEMS_NUMBA', '1').strip() == '0':
        return []
    try:
        version = importlib.metadata.version('numba')
    except importlib.metadata.PackageNotFoundError:
        return []
    suffix = f'.py{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, "abiflags", "")}.nbi'
    cold = []
    for source in kernel_sources():
        with open(source, 'rb') as fh:
            stamp = hashlib.sha256(fh.read()).digest()
        stem = os.path.splitext(os.path.basename(source))[0]
        indexes = [p for d in cache_dirs(source)
                   for p in glob.glob(os.path.join(glob.escape(d), f'{stem}.*{suffix}'))]
        if not any(_index_stamp(p, version) == stamp for p in indexes):
            cold.append(source)
    return cold


def announce_compilation(stream=None):
    """Say once, before the kernels are loaded, that they will be compiled."""
    try:
        cold = cold_sources()
    except OSError:
        return False
    if cold:
        stream = stream or sys.stderr
        stream.write('compiling kernels (first run only, ~30 s) ...\n')
        stream.flush()
    return bool(cold)
