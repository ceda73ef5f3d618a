"""Scenarios of the CUDA engine tests, each runnable by both engines ("numba" or "cuda").

The test process runs them with the numba engine; ``python tests/cuda_scenarios.py OUT.npz``
runs them all with the cuda engine (under ``NUMBA_ENABLE_CUDASIM=1`` on a machine without a GPU)
and saves every returned array as ``<scenario>/<name>``. Sizes are tiny: the simulator executes
each GPU thread as a Python thread.
"""

import contextlib
import functools
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import jamstress as js  # noqa: E402
import protocol_suite  # noqa: E402
from conftest import overlapping_packing  # noqa: E402

STATE = ("positions", "velocities", "omegas", "forces", "torques", "_spring", "_partner", "_row_start",
         "_pair_force", "_touch", "box")


def _state(sim, prefix=""):
    """The engine arrays under the names of STATE (in the packing's order: the scenarios that compare with
    naive references or fixed capacities run with ``sort="off"``)."""
    arrays = sim.checkpoint_arrays()
    out = {prefix + name: np.asarray(arrays[name.lstrip("_")]).copy() for name in STATE}
    out[prefix + "rebuilds"] = np.array(sim.rebuilds)
    out[prefix + "step"] = np.array(sim.step)
    return out


FORCE_MODELS = {"seed": js.HertzMindlin(kn=2e5, gamma_n=30.0, mu=0.3, lever_arm="seed"),
                "lammps": js.HertzMindlin(kn=2e5, gamma_n=30.0, mu=0.3, lever_arm="lammps"),
                "restitution": js.HertzMindlin(kn=2e5, mu=0.3, lever_arm="lammps", damping="coeff_restitution",
                                               restitution=0.4)}


def forces(engine):
    """Two lever-arm conventions and the restitution family: 10 steps, snapshot, one more step (the tests redo
    it with naive.py)."""
    out = {}
    p = overlapping_packing(n=30, seed=3)
    for lever, model in FORCE_MODELS.items():
        sim = js.Simulation(p, model, dt=5e-5, check_dt=False, backend=engine, sort="off")
        sim.run(10)
        out.update(_state(sim, f"{lever}_before_"))
        sim.run(1)
        out.update(_state(sim, f"{lever}_after_"))
    return out


REBUILD_MODELS = (js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5),
                  js.HertzMindlin(kn=2e5, mu=0.5, damping="coeff_restitution", restitution=0.2))


def rebuilds(engine):
    """A hot dense packing with a tiny skin (a rebuild every few steps), two systems in one batch, chunks of 7 steps;
    the second system in the restitution family."""
    packings = [overlapping_packing(n=30, seed=7, v_scale=2.0), overlapping_packing(n=24, seed=8, v_scale=2.0)]
    sims = [js.Simulation(p, model, dt=5e-5, check_dt=False, skin=0.005, sort="off")
            for p, model in zip(packings, REBUILD_MODELS)]
    if engine == "cuda":
        from jamstress.cuda import DeviceBatch

        batch = DeviceBatch(sims)
        batch.run(40, chunk_steps=7)
        batch.download()
    else:
        for sim in sims:
            sim.run(40)
    out = {}
    for k, sim in enumerate(sims):
        out.update(_state(sim, f"s{k}_"))
    return out


def growth(engine):
    """A fast gas whose longest neighbor row grows from 1 to 3; capacities start at the bare minimum
    (1 cell slot, slots = current need, no margin) and must grow on the device."""
    p = js.Packing.random(n=30, packing_fraction=0.5, seed=3)
    p = p.replace(velocities=20.0 * np.random.default_rng(3).normal(size=(30, 2)))
    model = js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5)
    sim = js.Simulation(p, model, dt=2e-4, check_dt=False, skin=0.05, sort="off")
    out = {"initial_need": np.array(int(np.bincount(np.concatenate([
        np.repeat(np.arange(p.n), np.diff(sim.engine_state.pairs.row_start)), sim.engine_state.pairs.partner]),
        minlength=p.n).max()))}
    if engine == "cuda":
        from jamstress.cuda import DeviceBatch

        batch = DeviceBatch([sim], slot_capacity=1, cell_capacity=1, growth_margin=0)
        batch.run(60, chunk_steps=60)
        batch.download()
        out.update(regrowths=np.array(batch.regrowths), slot_capacity=np.array(batch.slot_capacity),
                   cell_capacity=np.array(batch.cell_capacity))
    else:
        sim.run(60)
    out.update(_state(sim))
    out["max_row"] = np.array(int(np.bincount(np.concatenate([
        np.repeat(np.arange(p.n), np.diff(sim.engine_state.pairs.row_start)), sim.engine_state.pairs.partner]),
        minlength=p.n).max()))
    return out


# relaxed states at jamming (the protocols.py criterion needs one). System 0 settles onto the band in two
# tries; system 1 cannot (16 disks unjam when strain is given back): after 20 tries the relaxed overshoot
# is restored; system 2 is agitated (kicks every 2 cycles until it jams at cycle 4)
PROTOCOL_BASE = dict(target_pressure=1.0, strain_step=0.004, force_tol=3e-2, max_relax_steps=100)
PROTOCOL_SETTINGS = [
    dict(PROTOCOL_BASE, protocol="frictionless-until-jamming", pressure_tolerance=0.2),
    dict(PROTOCOL_BASE, protocol="frictional", pressure_tolerance=0.05),
    dict(PROTOCOL_BASE, protocol="agitated", agitation_amplitude=0.01, agitation_every=2, seed=5, settle=False),
]
PROTOCOL_STARTS = [(4, 1.01), (9, 1.01), (2, 1.02)]


@functools.lru_cache(maxsize=None)
def protocol_start(seed, expand):
    """A 16-disk frictionless packing compressed to P ≈ 0.5, then expanded: a few cycles from jamming."""
    model = js.HertzMindlin(mu=0.0)
    p = js.Packing.random(n=16, packing_fraction=0.5, seed=seed)
    q = js.compress(p, model, target_pressure=0.5, strain_step=0.009, force_tol=1e-3, max_relax_steps=300,
                    settle=False).packing
    return js.Packing(box=(q.box[0] * expand, q.box[1] * expand), positions=q.positions * expand, radii=q.radii)


def protocol(engine, chunk_steps=1000, log_capacity=256, kick_capacity=16):
    """Three systems, three protocols: compress → relax → (jam, friction on / kicks off) → target → settle
    (on the band, or failed and the overshoot restored) → done."""
    packings = [protocol_start(*start) for start in PROTOCOL_STARTS]
    model = js.HertzMindlin()
    if engine == "cuda":
        from jamstress.cuda import compress_batch

        results = compress_batch(packings, model, PROTOCOL_SETTINGS, chunk_steps=chunk_steps,
                                 log_capacity=log_capacity, kick_capacity=kick_capacity)
    else:
        results = [js.compress(p, model, **s) for p, s in zip(packings, PROTOCOL_SETTINGS)]
    out = {}
    for k, r in enumerate(results):
        for name, values in r.log.items():
            out[f"s{k}_log_{name}"] = np.asarray(values)
        q = r.packing
        out.update({f"s{k}_positions": q.positions, f"s{k}_velocities": q.velocities, f"s{k}_omegas": q.omegas,
                    f"s{k}_spring": q.contacts.spring, f"s{k}_contact_i": q.contacts.i,
                    f"s{k}_box": np.array(q.box),
                    f"s{k}_cycles": np.array(r.summary["cycles"]),
                    f"s{k}_settle_iterations": np.array(r.summary["settle_iterations"]),
                    f"s{k}_on_target": np.array(r.summary["on_target"]),
                    f"s{k}_jamming_cycle": np.array(r.summary["jamming"].get("cycle", -1))})
    return out


def protocol_small_chunks(engine):
    """The protocol scenario relaunched every 3 steps, every 2 log rows and every kick (cuda only): must not
    change anything."""
    return protocol(engine, chunk_steps=3, log_capacity=2, kick_capacity=1)


def ensemble(engine):
    """``run_ensembles(backend=...)``: one sample per protocol from dilute starts, files read back."""
    import tempfile

    from jamstress.ensemble import ensemble_spec, run_ensembles

    specs = [ensemble_spec(samples=1, master_seed=2, packing={"n": 16, "packing_fraction": 0.54},
                           compress={**PROTOCOL_BASE, "strain_step": 0.009, "settle": False, "protocol": p})
             for p in ("frictional", "frictionless-until-jamming")]
    with tempfile.TemporaryDirectory() as tmp:
        manifest = run_ensembles(specs, tmp, workers=1, backend=engine)
        out = {}
        for spec in specs:
            (path,) = manifest.files(spec.protocol)
            q = js.Packing.load(path)
            out.update({f"{spec.protocol}_positions": q.positions, f"{spec.protocol}_omegas": q.omegas,
                        f"{spec.protocol}_spring": q.contacts.spring, f"{spec.protocol}_box": np.array(q.box)})
        out["done"] = np.array([s["status"] == "done" for s in manifest.samples()])
    return out


@contextlib.contextmanager
def leader_first_schedule():
    """The simulator runs thread 0 of the block alone up to its next barrier (or its end) after every
    barrier, then the others; each launch records how many grid-wide barriers (grid.sync) each thread passed.

    This is a schedule a GPU may produce (one block or warp runs ahead to the next barrier). There, a
    thread that leaves the kernel while others wait at grid.sync hangs the grid; the simulator releases
    a barrier once every *live* thread waits, so it would not hang: the unequal counts show it instead.
    Yields the list of (fewest, most) barriers passed by a thread, one entry per launch.
    """
    from numba.cuda.simulator import kernel as sim_kernel
    from numba.cuda.simulator import kernelapi

    thread_type, manager_type, grid_type = sim_kernel.BlockThread, sim_kernel.BlockManager, kernelapi.GridGroup
    originals = (thread_type.run, thread_type.syncthreads, manager_type.__init__, manager_type.run, grid_type.sync)
    run, syncthreads, manager_init, manager_run, grid_sync = originals
    launches = []

    def leader_ahead(manager, passed):
        return manager.leader_arrivals > passed or manager.leader_done

    def patched_manager_init(self, *args, **kwargs):
        manager_init(self, *args, **kwargs)
        self.turn = threading.Condition()
        self.leader_arrivals = 0
        self.leader_done = False
        self.grid_barriers = []

    def patched_manager_run(self, *args):
        manager_run(self, *args)
        launches.append((min(self.grid_barriers), max(self.grid_barriers)))

    def patched_run(self):
        manager = self._manager
        self.barriers_passed = 0
        self.grid_passed = 0
        if self.thread_id != 0:
            with manager.turn:
                manager.turn.wait_for(lambda: leader_ahead(manager, 0))
        try:
            run(self)
        finally:
            with manager.turn:
                manager.grid_barriers.append(self.grid_passed)
                if self.thread_id == 0:
                    manager.leader_done = True
                    manager.turn.notify_all()

    def patched_syncthreads(self):
        manager = self._manager
        if self.thread_id == 0:
            with manager.turn:
                manager.leader_arrivals += 1
                manager.turn.notify_all()
        syncthreads(self)
        self.barriers_passed += 1
        if self.thread_id != 0:
            with manager.turn:
                manager.turn.wait_for(lambda: leader_ahead(manager, self.barriers_passed))

    def patched_grid_sync(self):
        threading.current_thread().grid_passed += 1
        grid_sync(self)

    thread_type.run, thread_type.syncthreads = patched_run, patched_syncthreads
    manager_type.__init__, manager_type.run, grid_type.sync = patched_manager_init, patched_manager_run, patched_grid_sync
    try:
        yield launches
    finally:
        (thread_type.run, thread_type.syncthreads, manager_type.__init__, manager_type.run, grid_type.sync) = originals


def closing_ring():
    """Six disks closing in on a seventh, each 1.4 from it (R = 0.5, skin 0.3: no neighbors yet, one slot
    allocated): the rebuild after ~30 steps needs 6 slots for disk 0 (thread 0) and 3 for the others."""
    angles = np.arange(6) * np.pi / 3
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    positions = np.vstack([[0.0, 0.0], 1.4 * ring]) + 5.0
    velocities = np.vstack([[0.0, 0.0], -1.0 * ring])
    return js.Packing(box=(10.0, 10.0), positions=positions, radii=np.full(7, 0.5), velocities=velocities)


def overflow_in_rebuild(engine):
    """The closing ring for 40 steps of 5e-3; on the device the slots overflow inside a rebuild, with the
    leader-first schedule: every thread must pass every grid barrier of every launch."""
    sim = js.Simulation(closing_ring(), js.HertzMindlin(), dt=5e-3, check_dt=False, skin=0.3, sort="off")
    out = {}
    if engine == "cuda":
        from jamstress.cuda import DeviceBatch

        batch = DeviceBatch([sim], growth_margin=0)
        with leader_first_schedule() as launches:
            batch.run(40)
        batch.download()
        out.update(regrowths=np.array(batch.regrowths), slot_capacity=np.array(batch.slot_capacity),
                   grid_barriers=np.array(launches))
    else:
        sim.run(40)
    out.update(_state(sim))
    return out


def time_limit_with_full_logs(engine):
    """compress with a log of 2 rows (every launch ends because it is full) and max_seconds = 0 (cuda only):
    it must stop after the first launch, mid-protocol, instead of running to the end."""
    from jamstress.cuda import DeviceBatch
    from jamstress.cuda import kernels as K
    from jamstress.protocols import settings_from

    settings = settings_from(**PROTOCOL_SETTINGS[1])
    sim = js.Simulation(protocol_start(*PROTOCOL_STARTS[1]), js.HertzMindlin(), settings.dt, skin=settings.skin)
    batch = DeviceBatch([sim], log_capacity=2)
    batch.compress([settings], [js.HertzMindlin()], max_seconds=0.0)
    phase = batch.d["sys_int"].copy_to_host()[0, K.I_PHASE]
    return {"log_rows": np.array(len(batch.logs[0])), "running": np.array(phase in (K.PH_CYCLE_STEP, K.PH_RELAX))}


def scaling_rung_smoke(engine):
    """``benchmarks/gpu_scaling_rung.py --smoke --samples 1`` (cuda only): the rung's two protocols as one batch
    of 16-disk systems, compared with the numba engine's runs of the same seeds; the sample files it saved."""
    import json
    import tempfile

    from benchmark_scripts import load_benchmark

    module = load_benchmark("gpu_scaling_rung")
    with tempfile.TemporaryDirectory() as tmp:
        assert module.main(["--smoke", "--samples", "1", "--budget", "1e9", "--out", tmp]) == 0
        record = json.loads((Path(tmp) / "gpu_scaling_rung.json").read_text())
        saved = sorted(str(f.relative_to(Path(tmp) / "runs")) for f in (Path(tmp) / "runs").rglob("*.h5"))
    compared = [v for comparison in record["comparison"].values() for v in comparison.values()]
    return {"systems": np.array(record["systems"]), "finished": np.array(record["finished"]),
            "differences": np.array([v["difference"] for v in compared if v["difference"] is not None]),
            "saved": np.array(saved)}


SCENARIOS = {"forces": forces, "rebuilds": rebuilds, "growth": growth, "protocol": protocol,
             "protocol_small_chunks": protocol_small_chunks, "ensemble": ensemble,
             "overflow_in_rebuild": overflow_in_rebuild, "time_limit_with_full_logs": time_limit_with_full_logs,
             "scaling_rung_smoke": scaling_rung_smoke,
             **protocol_suite.scenarios_for("cuda")}  # the backend-parametrised suite's share


def run_all(engine: str, path: Path) -> None:
    arrays = {}
    for name, scenario in SCENARIOS.items():
        t0 = time.perf_counter()
        for key, value in scenario(engine).items():
            arrays[f"{name}/{key}"] = value
        arrays[f"{name}/seconds"] = np.array(time.perf_counter() - t0)
    np.savez(path, **arrays)


if __name__ == "__main__":
    from jamstress.cuda.compat import yielding_simulator

    yielding_simulator()
    run_all("cuda", Path(sys.argv[1]))
