"""Protocol scenarios that every backend runs (tests/test_protocol_backends.py).

Each scenario is ``fn(backend) -> {name: array}`` with the capabilities it needs
(``jamstress.backends``); a backend without one of them skips it. The numba backend runs them in
the test process; the cuda backend on numba's CUDA simulator, in the subprocess of
tests/cuda_scenarios.py (saved as ``suite_<scenario>/<name>``); another backend in the test
process if its module imports. Sizes are tiny (16 disks): the simulator runs each GPU thread as
a Python thread.
"""

import functools
import tempfile
from pathlib import Path

import numpy as np

import jamstress as js
from jamstress import backends, protocols

# large strain steps and loose tolerances: a few cycles, a few hundred MD steps each
FAST = dict(strain_step=0.004, force_tol=3e-2, max_relax_steps=100)
# the lever arm every backend implements (the lammps backend has no other)
MODEL = js.HertzMindlin(lever_arm="lammps")


@functools.lru_cache(maxsize=None)
def jammed_start(seed: int = 4) -> js.Packing:
    """16 frictionless disks compressed (numba) to P ≈ 0.5, velocities zeroed: the next strain step overshoots."""
    p = js.Packing.random(n=16, packing_fraction=0.5, seed=seed)
    q = js.compress(p, js.HertzMindlin(mu=0.0), target_pressure=0.5, strain_step=0.009, force_tol=1e-3,
                    max_relax_steps=300, settle=False).packing
    return js.Packing(box=q.box, positions=q.positions, radii=q.radii)


def _result_arrays(result) -> dict:
    s = result.summary
    out = {f"log_{name}": np.asarray(values) for name, values in result.log.items()}
    out.update(positions=result.packing.positions, box=np.array(result.packing.box), cycles=np.array(s["cycles"]),
               settle_iterations=np.array(s["settle_iterations"]), on_target=np.array(s["on_target"]),
               pressure=np.array(s["pressure"]))
    return out


def first_cycle_overshoot(backend: str) -> dict:
    """The first cycle passes the target (P ≈ 0.09 against 0.05): settling starts from the bracket
    (−strain_step, P = 0) on every backend (protocols.Compressor._settle)."""
    settings = dict(FAST, protocol="frictional", target_pressure=0.05, pressure_tolerance=0.2)
    return _result_arrays(js.compress(jammed_start(), MODEL, backend=backend, **settings))


def stop_and_resume(backend: str) -> dict:
    """Stopped after 2 cycles with a checkpoint, resumed from it: the result of one uninterrupted run."""
    settings = protocols.settings_from(**FAST, protocol="frictionless-until-jamming", target_pressure=1.0)
    start = js.Packing(box=tuple(1.02 * b for b in jammed_start(9).box), positions=1.02 * jammed_start(9).positions,
                       radii=jammed_start(9).radii)
    whole = protocols.Compressor(start, MODEL, settings, backend=backend).run()
    with tempfile.TemporaryDirectory() as tmp:
        first = protocols.Compressor(start, MODEL, settings, checkpoint=Path(tmp) / "c.h5", backend=backend)
        assert first.run(stop_after_cycles=2) is None
        resumed = protocols.Compressor.resume(Path(tmp) / "c.h5", backend=backend).run()
    out = {f"whole_{k}": v for k, v in _result_arrays(whole).items()}
    out.update({f"resumed_{k}": v for k, v in _result_arrays(resumed).items()})
    return out


# finite-rate compression: cycles capped at CAPPED["max_relax_steps"], the final state and the settling tries
# at CAPPED["final_relax_steps"]. Two runs (found by a scan of seeds 1-15 and expansions 1-1.04, lever arm
# "lammps"):
# - "backbone": frictional, jamming_requires_relaxed off: it jams on a capped cycle (P 2.8, 5 of 16 rattlers);
# - "relaxed": frictionless until jamming, jamming only on relaxed states: it jams on the final relaxation of
#   an overshoot (friction switched on there), which falls below the band, and compression goes on.
# In both, several final relaxations fall below the band before the last one settles onto it.
CAPPED = dict(strain_step=0.004, force_tol=1e-2, final_relax_steps=300, target_pressure=1.0, pressure_tolerance=0.05)
CAPPED_RUNS = {"backbone": (8, 1.0, dict(CAPPED, protocol="frictional", max_relax_steps=30,
                                          jamming_requires_relaxed=False)),
               "relaxed": (12, 1.02, dict(CAPPED, protocol="frictionless-until-jamming", max_relax_steps=10))}


def capped_relaxations(backend: str) -> dict:
    """The two CAPPED_RUNS, each from its seed's ``jammed_start`` expanded by its factor."""
    out = {}
    for name, (seed, expand, settings) in CAPPED_RUNS.items():
        base = jammed_start(seed)
        start = js.Packing(box=tuple(expand * b for b in base.box), positions=expand * base.positions,
                           radii=base.radii)
        result = js.compress(start, MODEL, backend=backend, **settings)
        out.update({f"{name}_{k}": v for k, v in _result_arrays(result).items()})
    return out


def quenched_gas(backend: str) -> dict:
    """A hot frictional gas (``jammed_start`` expanded 1.1×, random velocities and spins) compressed with
    ``quench_until_jamming``: every cycle before jamming starts at rest."""
    base = jammed_start(5)
    rng = np.random.default_rng(5)
    start = js.Packing(box=tuple(1.1 * b for b in base.box), positions=1.1 * base.positions, radii=base.radii,
                       velocities=0.05 * rng.normal(size=(16, 2)), omegas=0.05 * rng.normal(size=16))
    settings = dict(FAST, protocol="frictional", target_pressure=1.0, max_relax_steps=400, quench_until_jamming=True)
    return {**_result_arrays(js.compress(start, MODEL, backend=backend, **settings)),
            "start_kinetic_energy": np.array(0.5 * np.sum(start.masses * np.sum(start.velocities**2, axis=1))
                                             + 0.5 * np.sum(start.inertia * start.omegas**2))}


# name: (scenario, capabilities it needs)
SCENARIOS = {"first_cycle_overshoot": (first_cycle_overshoot, frozenset()),
             "stop_and_resume": (stop_and_resume, frozenset({"checkpoints", "bitwise_resume"})),
             "capped_relaxations": (capped_relaxations, frozenset({"capped_final_relax", "unrelaxed_jamming"})),
             "quenched_gas": (quenched_gas, frozenset({"quench"}))}


def scenarios_for(backend: str) -> dict:
    """{f"suite_{name}": fn() -> arrays} of the scenarios ``backend`` can run (for tests/cuda_scenarios.py)."""
    have = backends.get(backend).capabilities
    return {f"suite_{name}": (lambda engine, fn=fn: fn(engine)) for name, (fn, needs) in SCENARIOS.items()
            if needs <= have}
