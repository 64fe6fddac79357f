"""Optional numba compilation of the numeric kernels, with the plain path kept.

`kernel(*signatures)` makes a function a `Kernel`: at its first call (or `load_kernels()`)
numba is imported and ``numba.njit(signatures, cache=True, nogil=True)`` compiles it, or
loads its machine code from numba's cache (``__pycache__`` beside the module, or
``NUMBA_CACHE_DIR``, or the user's cache when the install is read-only). Importing a module
of kernels costs nothing, so a command that only checks a configuration never loads numba;
the builders of the loop's objects call `load_kernels()` so that no tick pays the loading.
With ``MEMS_NUMBA=0`` or without numba the function is returned as it is. Either way the
plain Python function is ``kernel.py_func``. `nogil`: the kernels touch no Python object, so
a thread running one (the controller's ρ_min worker) lets a tick go on.

`ENABLED` says whether the callers use the compiled kernels now; benchmarks and tests set it
to False for the reference path (`reference_path()`). The callers read it at each call.
"""
import contextlib
import importlib.metadata
import importlib.util
import os
import sys
import threading
import types

#: numba installed and not switched off by MEMS_NUMBA=0 (known without importing it)
AVAILABLE = (os.environ.get('MEMS_NUMBA', '1').strip() != '0'
             and importlib.util.find_spec('numba') is not None)
#: the callers use the compiled kernels (module attribute, read at every call)
ENABLED = AVAILABLE

_LOCK = threading.RLock()
_KERNELS = []           # every Kernel made in this process, for load_kernels()
_numba = None


def _import_numba():
    """Return the numba module (imported once), or None where it does not import.

    numba installed but broken (e.g. against this numpy): said once, and `AVAILABLE` and
    `ENABLED` become False, so that the callers take their numpy paths.
    """
    global _numba, AVAILABLE, ENABLED
    if _numba is None:
        try:
            import numba
        except Exception as exc:
            sys.stderr.write(f'mems: numba does not import ({exc}); kernels run as Python\n')
            numba = False
            AVAILABLE = ENABLED = False
        _numba = numba
    return _numba or None


class Kernel:
    """A function compiled by numba at its first use; `py_func` is the plain function.

    `template` is compiled with its global names `parts` bound to those kernels, and every
    other global that is a Kernel bound to its compiled form (numba calls compiled code
    only). `options` go to ``numba.njit``.
    """

    def __init__(self, template, signatures, options, parts=None, plain=None):
        self._template, self._signatures, self._options = template, signatures, options
        self._parts = parts or {}
        self.py_func = plain or template
        self.__name__ = self.__qualname__ = template.__qualname__
        self.__doc__ = template.__doc__
        self._compiled = None
        _KERNELS.append(self)

    def compiled(self):
        """Return the numba dispatcher, compiling or loading it from the cache once."""
        if self._compiled is None:
            with _LOCK:
                if self._compiled is None:
                    self._compiled = self._compile()
        return self._compiled

    def _compile(self):
        numba = _import_numba()
        if numba is None:
            return self.py_func
        t = self._template
        names = {k: g.compiled() for k in t.__code__.co_names
                 if isinstance(g := t.__globals__.get(k), Kernel) and g is not self}
        names.update({k: part.compiled() for k, part in self._parts.items()})
        fn = types.FunctionType(t.__code__, {**t.__globals__, **names}, t.__name__,
                                t.__defaults__, t.__closure__)
        fn.__qualname__, fn.__doc__ = t.__qualname__, t.__doc__     # the cache's file name
        jit = numba.njit(list(self._signatures), **self._options) if self._signatures \
            else numba.njit(**self._options)
        return jit(fn)

    def __call__(self, *args):
        """Call the compiled function."""
        return (self._compiled or self.compiled())(*args)


def load_kernels():
    """Compile or load every kernel made so far (the builders call it: no tick pays it)."""
    if ENABLED:
        for k in list(_KERNELS):
            k.compiled()


def kernel(*signatures):
    """Compile with numba for `signatures` (cached) at first use, or keep the function.

    Without signatures the function is compiled for the types it is first called with (a
    helper called by compiled kernels is compiled with, and cached with, its caller).
    """
    def wrap(fn):
        if not AVAILABLE:
            fn.py_func = fn
            return fn
        return Kernel(fn, signatures, {'cache': True, 'nogil': True})
    return wrap


def compose(template, name, *signatures, **parts):
    """Kernel `name`: the function `template` with its global names `parts` bound to kernels.

    Compiled, it calls the compiled parts (numba inlines them); its `py_func` runs the
    template on their plain functions, so the plain path stays plain. The parts must be
    defined in the template's file: numba's cache checks that one file for changes.
    """
    source = template.__code__.co_filename
    elsewhere = [k for k, part in parts.items() if part.py_func.__code__.co_filename != source]
    if elsewhere:
        raise ValueError(f'{name}: parts {elsewhere} are not defined in {source}')

    def bind(functions):
        fn = types.FunctionType(template.__code__, {**template.__globals__, **functions}, name)
        fn.__qualname__, fn.__doc__ = name, template.__doc__    # the cache's file name
        return fn

    plain = bind({k: part.py_func for k, part in parts.items()})
    if not AVAILABLE:
        plain.py_func = plain
        return plain
    # error_model 'numpy': x/0 gives inf (the callers check finiteness) instead of raising,
    # which frees loop-invariant divisions to be hoisted
    return Kernel(bind({}), signatures, {'cache': True, 'nogil': True, 'error_model': 'numpy'},
                  parts=parts, plain=plain)


def version():
    """Return numba's version string (AVAILABLE only)."""
    return importlib.metadata.version('numba')


def pick(compiled):
    """Return the compiled kernel when `ENABLED`, else its plain Python function."""
    if not ENABLED:
        return compiled.py_func
    return compiled.compiled() if isinstance(compiled, Kernel) else compiled


@contextlib.contextmanager
def reference_path(use_reference=True):
    """Run the block of this context manager on the plain (reference) path."""
    global ENABLED
    keep = ENABLED
    ENABLED = AVAILABLE and not use_reference
    try:
        yield
    finally:
        ENABLED = keep
