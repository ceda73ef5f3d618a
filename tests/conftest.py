import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import jamstress as js  # noqa: E402


def overlapping_packing(n=200, phi=0.88, seed=0, v_scale=1.0, w_scale=1.0, **kwargs):
    """A random packing squeezed to ``phi`` (many overlaps), with random velocities and spins."""
    rng = np.random.default_rng(seed)
    p = js.Packing.random(n=n, packing_fraction=0.45, seed=seed)
    f = np.sqrt(0.45 / phi)
    return js.Packing(box=(p.box[0] * f, p.box[1] * f), positions=p.positions * f, radii=p.radii,
                      velocities=v_scale * rng.normal(size=(n, 2)), omegas=w_scale * rng.normal(size=n), **kwargs)


@pytest.fixture
def dense():
    return overlapping_packing()


# ---------------------------------------------------------------- the sm_90 compile (test_cuda_compile.py)
compile_reports = []  # one line per kernel: target, FMA count, ptxas registers and spills


def pytest_terminal_summary(terminalreporter):
    """Print what the cuda_compile check compiled (registers, spills), so that CI's log shows it."""
    if compile_reports:
        terminalreporter.write_sep("-", "cuda_compile: jamstress.cuda kernels compiled without a GPU")
        for line in compile_reports:
            terminalreporter.write_line(line)


# ---------------------------------------------------------------- the CUDA-simulator scenarios (test_cuda.py)
_simulator = {}


def _needs_simulator(item) -> bool:
    return "simulated" in getattr(item, "fixturenames", ())


def pytest_collection_modifyitems(session, config, items):
    """The tests that wait for the simulator run last, so that the others run beside it."""
    waiting = [item for item in items if _needs_simulator(item)]
    items[:] = [item for item in items if not _needs_simulator(item)] + waiting


def simulator_environment() -> dict:
    """This environment with numba's CUDA simulator on and this jamstress importable (for subprocesses)."""
    return dict(os.environ, NUMBA_ENABLE_CUDASIM="1",
                PYTHONPATH=os.pathsep.join([str(Path(js.__file__).parents[1]), os.environ.get("PYTHONPATH", "")]))


def pytest_collection_finish(session):
    """Start tests/cuda_scenarios.py on numba's CUDA simulator as soon as the tests are known, if any needs it:
    the simulator keeps one core busy for minutes, so it runs beside the other tests on the second core."""
    if session.config.option.collectonly or not any(_needs_simulator(item) for item in session.items):
        return
    folder = Path(tempfile.mkdtemp(prefix="jamstress_cuda_sim_"))
    env = simulator_environment()
    with open(folder / "output.txt", "w") as output:  # a file, not a pipe: nothing can fill up and stall it
        process = subprocess.Popen([sys.executable, str(Path(__file__).parent / "cuda_scenarios.py"),
                                    str(folder / "scenarios.npz")], env=env, stdout=output, stderr=subprocess.STDOUT)
    _simulator.update(process=process, folder=folder)


def simulator_scenarios(timeout: float) -> Path:
    """Wait for the simulator subprocess started at collection; its .npz (asserts it ran and succeeded)."""
    assert "process" in _simulator, "the simulator subprocess was not started at collection"
    returncode = _simulator["process"].wait(timeout=timeout)
    assert returncode == 0, (_simulator["folder"] / "output.txt").read_text()[-3000:]
    return _simulator["folder"] / "scenarios.npz"


@pytest.fixture(scope="session")
def simulated():
    """Every scenario of tests/cuda_scenarios.py run once on numba's CUDA simulator, as {scenario: {name:
    array}}: one subprocess, started right after collection so that it runs beside the other tests."""
    # the timeout only guards against a hang: on a loaded machine the simulator needs many minutes
    data = np.load(simulator_scenarios(timeout=1800))
    result = {}
    for key in data.files:
        scenario, name = key.split("/", 1)
        result.setdefault(scenario, {})[name] = data[key]
    return result


def pytest_sessionfinish(session, exitstatus):
    if "process" in _simulator:
        if _simulator["process"].poll() is None:
            _simulator["process"].kill()
            _simulator["process"].wait()
        shutil.rmtree(_simulator["folder"], ignore_errors=True)
