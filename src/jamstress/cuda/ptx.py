"""The CUDA engine compiled for a GPU without one: ``python -m jamstress.cuda.ptx [--arch sm_90] [--json FILE]``.

numba-cuda's ``compile_ptx`` needs no device for a kernel, but the device functions a kernel calls
are compiled for the current device's compute capability; ``compile_kernels`` supplies the target's
capability for the compile only (where no GPU is present). With ``ptxas`` on the PATH each kernel's
PTX is also assembled (``ptxas -v -c``) for its registers, stack frame and spills. Needs numba-cuda,
NVVM and NVRTC (``pip install -e '.[cuda]'`` brings numba-cuda and NVRTC; CUDA's NVVM comes with the
toolkit). Exit status 77 with one line ``unavailable: ...`` when one of these is missing.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

UNAVAILABLE = 77  # exit status: the toolchain is missing (automake's "skipped")
MISSING = (("nvrtc", "NVRTC"), ("nvvm", "NVVM"))  # words of numba-cuda's "library not found" errors


class ToolchainMissing(RuntimeError):
    """numba-cuda, NVVM or NVRTC is not installed."""


def kernel_types(spec) -> tuple:
    """numba types of a kernel's arguments from (name, dtype, ndim) entries (C-contiguous arrays)."""
    from numba import types

    return tuple(getattr(types, dtype) if ndim == 0 else types.Array(getattr(types, dtype), ndim, "C")
                 for _, dtype, ndim in spec)


def kernels() -> dict:
    """Every kernel (not device function) of jamstress.cuda.kernels, with its argument spec."""
    from numba.cuda.dispatcher import CUDADispatcher

    from . import kernels as K

    found = {name: obj for name, obj in vars(K).items()
             if isinstance(obj, CUDADispatcher) and not obj.targetoptions.get("device")}
    specs = {"advance": K.ADVANCE_ARGS}
    unknown = sorted(set(found) - set(specs))
    if unknown:
        raise RuntimeError(f"kernels without an argument spec in jamstress.cuda.ptx: {unknown}")
    return {name: (found[name], specs[name]) for name in found}


@contextlib.contextmanager
def compute_capability(cc: tuple[int, int]):
    """Compile device functions for ``cc`` where no GPU is present (numba-cuda asks the current device)."""
    from numba import cuda
    from numba.cuda import dispatcher

    if cuda.is_available():
        yield
        return

    class Target:
        compute_capability = cc

    original = dispatcher.get_current_device
    dispatcher.get_current_device = Target
    try:
        yield
    finally:
        dispatcher.get_current_device = original


def compile_kernels(cc: tuple[int, int] = (9, 0)) -> dict[str, str]:
    """PTX of every kernel for compute capability ``cc``: {kernel name: PTX text}."""
    if importlib.util.find_spec("numba_cuda") is None:
        raise ToolchainMissing("numba-cuda is not installed (pip install -e '.[cuda]')")
    from numba import config, cuda

    if config.ENABLE_CUDASIM:
        raise ToolchainMissing("NUMBA_ENABLE_CUDASIM is set: the simulator compiles nothing")
    out = {}
    with compute_capability(cc):
        for name, (kernel, spec) in kernels().items():
            try:
                out[name], _ = cuda.compile_ptx(kernel.py_func, kernel_types(spec), cc=cc)
            except Exception as exc:  # the toolchain's libraries are looked up at the first compile
                text = str(exc)
                for needle, what in MISSING:
                    if needle in text.lower() and ("find" in text.lower() or "found" in text.lower()):
                        raise ToolchainMissing(f"{what} not found: {text.strip().splitlines()[0]}") from exc
                raise
    return out


def ptx_summary(ptx: str) -> dict:
    """Target, entry count and double-precision FMA count of a PTX text (NVVM contracts a·b + c)."""
    target = re.search(r"^\.target\s+(\S+)", ptx, re.M)
    return {"target": target.group(1) if target else None, "entries": len(re.findall(r"^\.visible \.entry", ptx, re.M)),
            "lines": ptx.count("\n"), "fma_f64": len(re.findall(r"\bfma\.rn\.f64\b", ptx))}


def ptxas_report(ptx: str, arch: str) -> dict | None:
    """``ptxas -v`` of one kernel's PTX: registers, stack frame, spill stores/loads (bytes); None without ptxas."""
    ptxas = shutil.which("ptxas")
    if ptxas is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / "kernel.ptx"
        source.write_text(ptx)
        # -c: the grid sync calls into cudadevrt, linked only when the driver loads the kernel
        run = subprocess.run([ptxas, "-v", "-c", f"-arch={arch}", str(source), "-o", str(Path(tmp) / "kernel.o")],
                             capture_output=True, text=True)
    text = run.stdout + run.stderr
    if run.returncode != 0:
        raise RuntimeError(f"ptxas failed: {text.strip()[-2000:]}")
    numbers = {"registers": r"Used (\d+) registers", "stack_bytes": r"(\d+) bytes stack frame",
               "spill_store_bytes": r"(\d+) bytes spill stores", "spill_load_bytes": r"(\d+) bytes spill loads"}
    found = {key: re.search(pattern, text) for key, pattern in numbers.items()}
    return {key: int(match.group(1)) if match else None for key, match in found.items()}


def report(arch: str = "sm_90") -> dict:
    """Compile every kernel for ``arch`` and summarise: {kernel: {target, entries, lines, fma_f64, ptxas}}."""
    cc = (int(arch[3:-1]), int(arch[-1]))
    return {name: {**ptx_summary(ptx), "ptxas": ptxas_report(ptx, arch)} for name, ptx in compile_kernels(cc).items()}


def describe(name: str, entry: dict) -> str:
    """One line per kernel, for logs."""
    line = f"{name}: PTX for {entry['target']} ({entry['lines']} lines, {entry['fma_f64']} fma.rn.f64)"
    p = entry["ptxas"]
    if p is None:
        return line + "; ptxas not found, registers unknown"
    return (line + f"; ptxas: {p['registers']} registers, {p['stack_bytes']} B stack, {p['spill_store_bytes']} B spill "
            f"stores, {p['spill_load_bytes']} B spill loads")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", default="sm_90", help="target, sm_XY (default sm_90: H100, H200)")
    ap.add_argument("--json", type=Path, help="also write the report as JSON here")
    a = ap.parse_args(argv)
    if not re.fullmatch(r"sm_\d\d+", a.arch):
        print(f"error: --arch = {a.arch!r}: expected sm_XY, e.g. sm_90", file=sys.stderr)
        return 2
    try:
        result = report(a.arch)
    except ToolchainMissing as exc:
        print(f"unavailable: {exc}")
        return UNAVAILABLE
    for name, entry in result.items():
        print(describe(name, entry))
    if a.json is not None:
        a.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
