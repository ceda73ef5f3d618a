"""``njit_variant``: several numba compilations (threaded, serial) of one kernel source, each cached apart."""

import types

import numba


def njit_variant(impl, name: str, **options):
    """``numba.njit(cache=True, **options)`` of a copy of ``impl`` renamed ``name``.

    numba's on-disk cache files are named after the function's qualified name and first line,
    and its index keys entries by signature, not by options such as ``parallel=True``: two
    dispatchers of the same Python function would load each other's machine code (a "serial"
    kernel that runs threaded). A renamed copy gets a cache file of its own.
    """
    fn = types.FunctionType(impl.__code__, impl.__globals__, name, impl.__defaults__, impl.__closure__)
    fn.__qualname__ = name
    fn.__doc__ = impl.__doc__
    return numba.njit(cache=True, **options)(fn)
