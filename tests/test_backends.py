"""The backend registry: one check, one capability table, one lazy load; the protocol summary as a pure function."""

import subprocess
import sys
import types

import numpy as np
import pytest

import jamstress as js
from jamstress import backends
from jamstress.protocols import LOG_FIELDS, protocol_summary, settings_from


def _start():
    return js.Packing.random(n=24, packing_fraction=0.4, seed=5)


@pytest.mark.parametrize("call, field", [
    (lambda p: js.compress(p, js.HertzMindlin(), backend="cuda", checkpoint="x.h5"), "checkpoint"),
    (lambda p: js.compress(p, js.HertzMindlin(), backend="cuda", viscous_damping=1.0), "viscous_damping"),
    (lambda p: js.Simulation(p, js.HertzMindlin(), dt=1e-4, backend="cuda", viscous_damping=2.0), "viscous_damping"),
])
def test_every_refusal_comes_from_the_capability_table_in_one_line(call, field):
    """Refused before numba.cuda is imported or anything runs, naming the field and the backend."""
    with pytest.raises(js.JamstressError) as err:
        call(_start())
    text = str(err.value)
    assert text.startswith(f"{field} = ") and "cuda backend" in text and "\n" not in text


def test_unknown_backend_and_capability_tables():
    with pytest.raises(js.JamstressError, match="backend = 'gpu': expected one of numba, cuda, lammps"):
        backends.get("gpu")
    numba_b, cuda_b = backends.get("numba"), backends.get("cuda")
    assert numba_b.module is None and backends.load("numba") is None
    assert numba_b.supports("checkpoints") and not cuda_b.supports("checkpoints")
    assert cuda_b.supports("batching") and cuda_b.supports("device_protocol") and not numba_b.supports("batching")
    with pytest.raises(js.JamstressError, match="capabilities"):
        backends.Backend("bad", None, frozenset({"teleport"}))


def test_importing_jamstress_loads_no_backend_module():
    code = "import sys, jamstress; print(any(m.startswith(('numba.cuda', 'jamstress.cuda')) for m in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip() == "False"


@pytest.fixture
def recording_backend(monkeypatch):
    """A registered backend "recording" that runs the CPU engine and records each call: dispatch goes by name."""
    calls = []
    module = types.ModuleType("recording_backend")

    def run_simulation(sim, n_steps, force_tol):
        calls.append(n_steps)
        sim.backend = "numba"
        try:
            return sim._run(n_steps, force_tol)
        finally:
            sim.backend = "recording"

    module.run_simulation = run_simulation
    monkeypatch.setitem(sys.modules, "recording_backend", module)
    monkeypatch.setitem(backends._REGISTRY, "recording",
                        backends.Backend("recording", "recording_backend", frozenset(), lever_arms=("seed",)))
    return calls


def test_a_registered_backend_runs_simulations_and_host_driven_protocols(recording_backend):
    """A backend without "device_protocol" gets the Compressor on the host, stepping its Simulation.run;
    this one runs the numba engine, so the result has the numba backend's bits."""
    settings = dict(strain_step=2e-3, target_pressure=2.0)
    on_numba = js.compress(_start(), js.HertzMindlin(), **settings)
    recorded = js.compress(_start(), js.HertzMindlin(), backend="recording", **settings)
    assert len(recording_backend) > on_numba.summary["cycles"]
    assert np.array_equal(recorded.packing.positions, on_numba.packing.positions)
    with pytest.raises(js.JamstressError, match="model.lever_arm = 'lammps': the recording backend implements"):
        js.Simulation(_start(), js.HertzMindlin(lever_arm="lammps"), dt=1e-4, backend="recording")
    with pytest.raises(js.JamstressError, match="checkpoint = "):
        js.compress(_start(), js.HertzMindlin(), backend="recording", checkpoint="x.h5", **settings)


def test_protocol_summary_of_a_hand_made_log():
    """Two cycles and one settling row: steps summed, the last row reported, on_target from the tolerance."""
    log = {name: [0.0, 0.0, 0.0] for name in LOG_FIELDS}
    log.update(cycle=[1, 2, 2], md_steps=[10, 20, 5], pressure=[0.5, 2.1, 2.01], converged=[True, False, True],
               jammed=[False, True, True])
    s = settings_from(target_pressure=2.0, pressure_tolerance=0.01)
    summary = protocol_summary(s, log, cycles=2, settle_iterations=1, wall_time_s=3.0, jamming={"cycle": 2},
                               velocities=np.array([[3.0, 4.0], [0.0, 1.0]]), omegas=np.array([-2.0, 1.0]))
    assert summary["md_steps"] == 35 and summary["pressure"] == 2.01 and summary["on_target"]
    assert summary["unconverged_cycles"] == 1 and summary["relaxed"] and summary["n_particles"] == 2
    assert summary["max_velocity"] == 5.0 and summary["max_omega"] == 2.0 and summary["jamming"] == {"cycle": 2}
    log["pressure"][-1] = 2.05
    assert not protocol_summary(s, log, cycles=2, settle_iterations=1, wall_time_s=3.0, jamming={},
                                velocities=np.zeros((2, 2)), omegas=np.zeros(2))["on_target"]
