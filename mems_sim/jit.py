"""Optional numba compilation of the numeric kernels, with the plain path kept.

`kernel(*signatures)` compiles a function ahead of its first call with
``numba.njit(signatures, cache=True, nogil=True)`` when numba imports and the environment variable
``MEMS_NUMBA`` is not ``0``; otherwise the function is returned as it is. Either way the
plain Python function is ``kernel.py_func``. The machine code is cached beside the module
(``__pycache__``, or ``NUMBA_CACHE_DIR``, or the user's cache when the install is
read-only), so a process start loads it instead of compiling. `nogil`: the kernels touch no
Python object, so a thread running one (the controller's ρ_min worker) lets a tick go on.

`ENABLED` says whether the callers use the compiled kernels now; benchmarks and tests set it
to False for the reference path (`reference_path()`). The callers read it at each call.
"""
import contextlib
import os
import types


def _import_numba():
    if os.environ.get('MEMS_NUMBA', '1').strip() == '0':
        return None
    try:
        import numba
    except Exception:          # not installed, or broken against this numpy: plain path
        return None
    return numba


_numba = _import_numba()
#: numba imported and not switched off by MEMS_NUMBA=0
AVAILABLE = _numba is not None
#: the callers use the compiled kernels (module attribute, read at every call)
ENABLED = AVAILABLE


def kernel(*signatures):
    """Compile with numba for `signatures` (cached), or keep the function: a decorator.

    Without signatures the function is compiled where a compiled kernel first calls it (a
    helper, cached with its caller).
    """
    def wrap(fn):
        if _numba is None:
            fn.py_func = fn
            return fn
        if signatures:
            return _numba.njit(list(signatures), cache=True, nogil=True)(fn)
        return _numba.njit(cache=True, nogil=True)(fn)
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
    if _numba is None:
        plain.py_func = plain
        return plain
    # error_model 'numpy': x/0 gives inf (the callers check finiteness) instead of raising,
    # which frees loop-invariant divisions to be hoisted
    compiled = _numba.njit(list(signatures), cache=True, nogil=True,
                           error_model='numpy')(bind(parts))
    compiled.py_func = plain
    return compiled


def version():
    """Return numba's version string (AVAILABLE only)."""
    return _numba.__version__


def pick(compiled):
    """Return the compiled kernel when `ENABLED`, else its plain Python function."""
    return compiled if ENABLED else compiled.py_func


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
