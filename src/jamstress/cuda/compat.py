"""numba-cuda under numpy >= 2.5 (the GPU machine's image has numpy 2.5.2), and its simulator at speed.

numba-cuda (0.30.4 at least) runs ``overload(np.row_stack)`` when its array module is first imported,
which happens at the first real compile; numpy 2.5 removed ``np.row_stack``, so that compile raises
``AttributeError`` (the maintainers declined a fix upstream). ``prepare_numba_cuda`` imports that module
once with ``np.row_stack`` set to ``np.vstack`` (what it was in numpy 2.0-2.4: an alias) and removes it
again, so numpy is left as it was for everything else. It does nothing on the simulator (which never
compiles), with a numpy that still has ``row_stack``, or where that module does not exist.
"""

import importlib
import importlib.util
import threading
import time

import numpy as np
from numba import config

ARRAY_MODULE = "numba.cuda.np.arrayobj"  # numba-cuda's module that registers the numpy array overloads


def prepare_numba_cuda() -> None:
    """Import numba-cuda's array overloads with ``np.row_stack`` present (see the module docstring)."""
    if config.ENABLE_CUDASIM or hasattr(np, "row_stack") or importlib.util.find_spec("numba_cuda") is None:
        return
    np.row_stack = np.vstack
    try:
        importlib.import_module(ARRAY_MODULE)
    except ModuleNotFoundError:  # another layout: nothing of ours to prepare
        pass
    finally:
        del np.row_stack


def yielding_simulator() -> None:
    """Let numba's CUDA simulator give up the GIL while it polls its threads (runs under NUMBA_ENABLE_CUDASIM=1).

    The simulator runs each GPU thread as a Python thread and a block manager that polls ``is_alive``
    of every thread without sleeping; it starves the workers (measured: 42 s for the protocol scenario of
    tests/cuda_scenarios.py instead of 2 s). A ``sleep(0)`` in that poll changes nothing else. Does
    nothing where the simulator's thread class is not found.
    """
    from numba.cuda.simulator import kernel as simulator_kernel

    thread_type = getattr(simulator_kernel, "BlockThread", None)
    if thread_type is None:
        return
    is_alive = threading.Thread.is_alive

    def polite_is_alive(self):
        time.sleep(0)
        return is_alive(self)

    thread_type.is_alive = polite_is_alive
