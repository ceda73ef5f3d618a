"""The CUDA engine compiled for an H100/H200 (sm_90) without a GPU: numba-cuda's ``compile_ptx`` (jamstress.cuda.ptx).

The simulator never compiles, so this is the only check here of what numba-cuda, NVVM and numpy make of
the kernel source (numpy 2.5 broke numba-cuda's first compile, jamstress.cuda.compat). It runs in a
subprocess (numba's CUDA target is not loaded into the test process), skips with its reason where
numba-cuda, NVVM or NVRTC is missing (``pip install -e '.[cuda]'``), and the session's summary prints the
registers and spills that ``ptxas`` reports.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import jamstress as js
from conftest import compile_reports

UNAVAILABLE = 77  # jamstress.cuda.ptx's exit status for a missing toolchain


@pytest.mark.cuda_compile
def test_every_kernel_compiles_for_sm_90(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(js.__file__).parents[1]), env.get("PYTHONPATH", "")])
    script = ("import sys, inspect, json; from jamstress.cuda import ptx, kernels as K; "
              "names = [n for n, _, _ in K.ADVANCE_ARGS]; "
              "print(json.dumps(names == list(inspect.signature(K.advance.py_func).parameters))); "
              "sys.exit(ptx.main(sys.argv[1:]))")
    run = subprocess.run([sys.executable, "-c", script, "--arch", "sm_90", "--json", str(tmp_path / "ptx.json")],
                         env=env, capture_output=True, text=True, timeout=900)
    if run.returncode == UNAVAILABLE:
        pytest.skip(run.stdout.strip().splitlines()[-1])
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert run.stdout.splitlines()[0] == "true", "kernels.ADVANCE_ARGS does not name advance's parameters in order"
    result = json.loads((tmp_path / "ptx.json").read_text())
    assert set(result) == {"advance"}
    for name, entry in result.items():
        assert entry["target"] == "sm_90" and entry["entries"] == 1 and entry["lines"] > 1000
        assert entry["fma_f64"] > 0  # NVVM contracts a*b + c: the reason GPU and CPU bits differ
        if entry["ptxas"] is not None:
            assert 0 < entry["ptxas"]["registers"] <= 255
    compile_reports.extend(run.stdout.splitlines()[1:])
