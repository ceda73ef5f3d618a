"""CUDA backend (numba-cuda, FP64): B independent systems stepped together, protocol control on the device.

Importing this subpackage imports ``numba.cuda``; the CPU package never does. Without a GPU,
set ``NUMBA_ENABLE_CUDASIM=1`` before numba is first imported to run it on numba's simulator.
"""

from .batch import DeviceBatch, compress_batch, run_simulation

__all__ = ["DeviceBatch", "compress_batch", "run_simulation"]
