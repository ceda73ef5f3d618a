"""CUDA engine (jamstress.cuda): parity with the numba engine and the naive reference, batches, protocol.

The CPU-only runs use numba's CUDA simulator, which numba enables only if NUMBA_ENABLE_CUDASIM=1
is set before numba is first imported: that cannot be switched on inside this test process
(numba is already imported, and the other tests need the real CPU compiler). So one subprocess
(``tests/cuda_scenarios.py``, started by conftest.py right after collection, beside the other
tests) runs every scenario on the simulated GPU and saves its arrays; the
tests below run the same scenarios with the numba engine here and compare (trackpy style: one
class, every engine). Sizes are tiny: the simulator runs each GPU thread as a Python thread.
Tests marked ``gpu`` need a real GPU with numba-cuda (``pytest -m gpu``).
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cuda_scenarios as scenarios
import jamstress as js
import naive
import protocol_suite as suite
from jamstress.protocols import settings_from
from conftest import simulator_environment

HERE = Path(__file__).parent
# the protocol scenarios cap their relaxations on purpose (they compare engines, not balance), so
# their final states are not relaxed and the protocol says so
pytestmark = pytest.mark.filterwarnings("ignore:.*final state not relaxed:RuntimeWarning")


@pytest.fixture(scope="session")
def on_numba():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = scenarios.SCENARIOS[name]("numba")
        return cache[name]

    return get


@pytest.fixture(params=["numba", "cuda"])
def engine_run(request, simulated, on_numba):
    """The scenario results of one engine: ``engine_run(name) -> dict``."""
    if request.param == "cuda":
        return lambda name: simulated[name]
    return on_numba


def _springs(state, prefix):
    rows = np.repeat(np.arange(len(state[prefix + "positions"])), np.diff(state[prefix + "_row_start"]))
    touch = state[prefix + "_touch"]
    return {(int(i), int(j)): s for i, j, s in zip(rows[touch], state[prefix + "_partner"][touch],
                                                    state[prefix + "_spring"][touch])}


class TestEngineParity:
    """Physics every engine must reproduce; the cuda engine on the simulator, bit for bit like numba."""

    @pytest.mark.parametrize("lever", ["seed", "lammps", "restitution"])
    def test_step_matches_naive_reference(self, engine_run, lever):
        """One step after 10: forces, torques and springs equal the O(N²) vector reference of DESIGN §2.2
        (§2.2b for "restitution")."""
        r = engine_run("forces")
        b, a = f"{lever}_before_", f"{lever}_after_"
        p = scenarios.overlapping_packing(n=30, seed=3)
        model = scenarios.FORCE_MODELS[lever]
        dt = 5e-5
        vel = r[b + "velocities"] + 0.5 * dt * r[b + "forces"] / p.masses[:, None]
        om = r[b + "omegas"] + 0.5 * dt * r[b + "torques"] / p.inertia
        pos = r[b + "positions"] + dt * vel
        f_ref, t_ref, s_ref = naive.all_forces(pos, vel, om, p.radii, p.masses, r[b + "box"], _springs(r, b), model, dt)
        assert np.abs(r[a + "forces"] - f_ref).max() <= 1e-11 * np.abs(f_ref).max()
        assert np.abs(r[a + "torques"] - t_ref).max() <= 1e-11 * np.abs(t_ref).max()
        s_engine = _springs(r, a)
        assert set(s_engine) == set(s_ref) and any(np.any(s != 0) for s in s_ref.values())
        assert max(np.abs(s_engine[k] - s_ref[k]).max() for k in s_ref) <= 1e-11 * max(
            np.abs(np.array(list(s_ref.values()))).max(), 1e-300)
        assert int(r[a + "step"]) == 11

    def test_history_survives_rebuilds(self, engine_run):
        """Tiny skin: many rebuilds; Newton's third law and the Coulomb bound hold, springs are carried."""
        r = engine_run("rebuilds")
        for k, model in enumerate(scenarios.REBUILD_MODELS):
            s = f"s{k}_"
            assert int(r[s + "rebuilds"]) >= 8
            assert np.abs(r[s + "forces"].sum(axis=0)).max() <= 1e-11 * np.abs(r[s + "forces"]).max()
            touch = r[s + "_touch"]
            assert touch.sum() > 10 and np.any(r[s + "_spring"][touch] != 0)
            rows = np.repeat(np.arange(len(r[s + "positions"])), np.diff(r[s + "_row_start"]))
            d = naive.min_image(r[s + "positions"][rows] - r[s + "positions"][r[s + "_partner"]], r[s + "box"])
            n = d / np.linalg.norm(d, axis=1)[:, None]
            f = r[s + "_pair_force"]
            fn = np.sum(f * n, axis=1)
            ft = np.linalg.norm(f - fn[:, None] * n, axis=1)
            assert np.all(ft[touch] <= model.mu * np.abs(fn[touch]) * (1 + 1e-12))

    def test_capacity_growth(self, engine_run):
        """A gas whose longest neighbor row grows from 1 to 3 partners: the lists follow (and on the device the
        slots grow from the bare minimum), every pair within reach is listed."""
        r = engine_run("growth")
        assert int(r["initial_need"]) == 1 and int(r["max_row"]) == 3
        assert int(r["rebuilds"]) >= 20
        rows = np.repeat(np.arange(len(r["positions"])), np.diff(r["_row_start"]))
        listed = set(zip(rows.tolist(), r["_partner"].tolist()))
        p = js.Packing.random(n=30, packing_fraction=0.5, seed=3)
        d = naive.min_image(r["positions"][:, None] - r["positions"][None], r["box"])
        touching = np.hypot(d[..., 0], d[..., 1]) < p.radii[:, None] + p.radii[None]
        i, j = np.nonzero(np.triu(touching, 1))
        assert set(zip(i.tolist(), j.tolist())) <= listed

    def test_protocol_reaches_target_like_protocols_py(self, engine_run):
        """Three systems, three protocols: cycles, jamming on a relaxed state, the target pressure."""
        r = engine_run("protocol")
        for k, s in enumerate(scenarios.PROTOCOL_SETTINGS):
            jammed = r[f"s{k}_log_jammed"].astype(bool)
            assert jammed[-1] and int(r[f"s{k}_jamming_cycle"]) >= 1
            pressure = r[f"s{k}_log_pressure"]
            assert pressure[np.argmax(jammed)] > 1e-4  # the jamming criterion of protocols.py
            assert np.all(pressure[~jammed] <= 1e-4)
            assert np.all(np.diff(r[f"s{k}_log_cycle"]) >= 0)
            assert np.all(r[f"s{k}_log_md_steps"] <= s["max_relax_steps"] + 1)
            assert np.all(r[f"s{k}_log_max_force"][r[f"s{k}_log_converged"]] < s["force_tol"])
        s0 = scenarios.PROTOCOL_SETTINGS[0]
        assert int(r["s0_settle_iterations"]) >= 1 and bool(r["s0_on_target"])
        assert abs(r["s0_log_pressure"][-1] - s0["target_pressure"]) <= s0["pressure_tolerance"] * s0["target_pressure"]

    def test_failed_settling_keeps_the_relaxed_overshoot(self, engine_run):
        """System 1 misses the band in 20 tries: its final state is the relaxed overshoot, bit for bit the
        end of the same run without settling, logged once more with 0 MD steps."""
        r = engine_run("protocol")
        assert int(r["s1_settle_iterations"]) == 20 and not bool(r["s1_on_target"])
        plain = js.compress(scenarios.protocol_start(*scenarios.PROTOCOL_STARTS[1]), js.HertzMindlin(),
                            **{**scenarios.PROTOCOL_SETTINGS[1], "settle": False})
        assert np.array_equal(r["s1_positions"], plain.packing.positions)
        assert np.array_equal(r["s1_velocities"], plain.packing.velocities)
        assert np.array_equal(r["s1_spring"], plain.packing.contacts.spring)
        assert np.array_equal(r["s1_box"], np.array(plain.packing.box))
        assert r["s1_log_md_steps"][-1] == 0 and len(r["s1_log_md_steps"]) == len(plain.log["md_steps"]) + 21
        overshoot = len(plain.log["md_steps"]) - 1
        assert r["s1_log_pressure"][-1] == r["s1_log_pressure"][overshoot] >= 1.0

    def test_agitation_kicks_until_jamming(self, engine_run):
        """System 2 (agitated): the kicks make it differ from plain frictional compression from cycle 0
        on; it stops at the target without settling."""
        r = engine_run("protocol")
        plain = js.compress(scenarios.protocol_start(*scenarios.PROTOCOL_STARTS[2]), js.HertzMindlin(),
                            **{**scenarios.PROTOCOL_SETTINGS[2], "protocol": "frictional"})
        assert r["s2_log_kinetic_energy"][0] != plain.log["kinetic_energy"][0]
        assert int(r["s2_jamming_cycle"]) == 4 and int(r["s2_settle_iterations"]) == 0
        assert r["s2_log_pressure"][-1] >= 1.0 > r["s2_log_pressure"][-2]


class TestCudaEqualsNumba:
    """The simulated GPU gives the numba engine's bits (except tree-summed log scalars) and ignores chunking."""

    @pytest.mark.parametrize("scenario", ["forces", "rebuilds", "growth", "ensemble", "overflow_in_rebuild"])
    def test_state_bitwise(self, simulated, on_numba, scenario):
        """``ensemble``: ``run_ensembles(backend="cuda")`` (one GPU batch) writes the numba workers' files."""
        gpu, cpu = simulated[scenario], on_numba(scenario)
        assert cpu and set(cpu) <= set(gpu), f"scenario {scenario}: nothing to compare, or arrays missing on the GPU"
        for name in cpu:
            assert np.array_equal(gpu[name], cpu[name]), name

    def test_slots_grew_on_device(self, simulated):
        """From one slot, the device grew to the longest full row it met (at least the CPU's longest half row, 3;
        4 since the engine-state change, with the trajectory still bitwise the CPU's: see test_state_bitwise)."""
        r = simulated["growth"]
        assert int(r["regrowths"]) >= 2 and int(r["slot_capacity"]) >= 3 and int(r["cell_capacity"]) > 1

    def test_slot_overflow_inside_a_rebuild_keeps_the_grid_together(self, simulated):
        """Disk 0 (thread 0) overflows its one slot inside a rebuild while thread 0 runs ahead after every
        barrier: every thread still passes every grid barrier of both launches (before the fix the others
        read the overflow flag that thread 0's rows had just set and left the kernel, 90 vs 91 barriers:
        on a GPU, a grid that waits forever at the next grid.sync)."""
        r = simulated["overflow_in_rebuild"]
        assert int(r["regrowths"]) == 1 and int(r["slot_capacity"]) == 6 and int(r["rebuilds"]) == 1
        barriers = r["grid_barriers"]
        assert barriers.shape == (2, 2) and np.all(barriers[:, 0] == barriers[:, 1]) and barriers.min() > 0

    def test_time_limit_holds_while_logs_are_full(self, simulated):
        """A 2-row log ends every launch; max_seconds = 0 still stops after the first launch, mid-protocol
        (before the fix: all 26 cycles to the end)."""
        r = simulated["time_limit_with_full_logs"]
        assert int(r["log_rows"]) == 1 and bool(r["running"])

    def test_protocol_log_and_final_state(self, simulated, on_numba):
        gpu, cpu = simulated["protocol"], on_numba("protocol")
        assert cpu and set(cpu) <= set(gpu), "protocol scenario: nothing to compare, or arrays missing on the GPU"
        for name in cpu:
            if name.endswith(("log_pressure", "log_kinetic_energy")):
                # virial and kinetic energy are fixed-shape tree sums on the device, serial sums on the CPU
                np.testing.assert_allclose(gpu[name], cpu[name], rtol=1e-13, atol=1e-16)
            else:
                assert np.array_equal(gpu[name], cpu[name]), name

    def test_scaling_rung_smoke_equals_the_cpu_engine(self, simulated):
        """benchmarks/gpu_scaling_rung.py --smoke: sample 0 of both protocols finishes as one simulated-GPU batch,
        equal to the numba engine's run of the same seed in every compared quantity, and is saved as a sample file."""
        r = simulated["scaling_rung_smoke"]
        assert int(r["finished"]) == int(r["systems"]) == 2
        assert r["differences"].size >= 10 and np.all(r["differences"] == 0)
        assert list(r["saved"]) == ["frictional/sample_000.h5", "frictionless-until-jamming/sample_000.h5"]

    def test_chunk_length_does_not_matter(self, simulated):
        """Relaunching every 3 steps and draining the log every 2 rows changes no bit."""
        whole, chunked = simulated["protocol"], simulated["protocol_small_chunks"]
        assert whole.keys() - {"seconds"} == chunked.keys() - {"seconds"} and len(whole) > 1
        for name in whole:
            if name != "seconds":
                assert np.array_equal(whole[name], chunked[name]), name


def test_backend_errors_are_one_line(tmp_path):
    p = js.Packing.random(n=20, packing_fraction=0.3, seed=0)
    with pytest.raises(js.JamstressError, match="backend = 'gpu'"):
        js.Simulation(p, js.HertzMindlin(), dt=1e-4, backend="gpu")
    with pytest.raises(js.JamstressError, match="checkpoint"):
        js.compress(p, js.HertzMindlin(), backend="cuda", checkpoint="x.h5")
    from jamstress.cuda.batch import DeviceBatch, compress_batch

    walled = js.Packing.random(n=20, packing_fraction=0.3, seed=0, walled=True)
    with pytest.raises(js.JamstressError, match=r"^packings\[0\].periodic = False: needs walls"):
        compress_batch([walled], js.HertzMindlin(), [{}])
    with pytest.raises(js.JamstressError, match=r"^simulations\[0\].walled = True: needs walls"):
        DeviceBatch([js.Simulation(walled, js.HertzMindlin(), dt=1e-4)])
    from jamstress.ensemble import ensemble_spec, run_ensembles

    spec = ensemble_spec(samples=1, packing={"n": 20, "walled": True}, compress={"protocol": "frictional"})
    with pytest.raises(js.JamstressError, match=r"^frictional.packing.walled = True: needs walls"):
        run_ensembles([spec], tmp_path / "ens", backend="cuda")
    assert not (tmp_path / "ens").exists()


@pytest.mark.gpu
class TestRealGPU:
    """On a real GPU (numba-cuda): FMA contraction allows last-bit differences from the CPU engine."""

    def test_parity_and_run_to_run_identity(self):
        from numba import cuda

        if not cuda.is_available():
            pytest.skip("no CUDA device")
        from jamstress.cuda import DeviceBatch

        p = scenarios.overlapping_packing(n=2000, seed=1)
        model = js.HertzMindlin(kn=2e5, gamma_n=5000.0, mu=0.5)  # strongly damped: rounding differences stay small
        cpu = js.Simulation(p, model, dt=5e-5, check_dt=False)
        cpu.run(200)
        runs = []
        for _ in range(2):
            sim = js.Simulation(p, model, dt=5e-5, check_dt=False)
            batch = DeviceBatch([sim])
            batch.run(200)
            batch.download()
            runs.append(sim)
        for name in ("positions", "velocities", "omegas", "forces", "torques", "spring"):
            assert np.array_equal(runs[0].checkpoint_arrays()[name], runs[1].checkpoint_arrays()[name]), name
        scale = np.abs(cpu.forces).max()
        assert np.abs(runs[0].forces - cpu.forces).max() <= 1e-9 * scale
        assert np.abs(naive.min_image(runs[0].positions - cpu.positions, cpu.box)).max() <= 1e-12

    def test_three_protocols_run_to_the_end(self):
        """The protocol scenario (settling, failed settling with the overshoot restored, agitation) on the
        hardware: twice the same bits; every system jammed at or above the target band."""
        from numba import cuda

        if not cuda.is_available():
            pytest.skip("no CUDA device")
        first, second = scenarios.protocol("cuda"), scenarios.protocol("cuda")
        for name in first:
            assert np.array_equal(first[name], second[name]), name
        for k, settings in enumerate(settings_from(**d) for d in scenarios.PROTOCOL_SETTINGS):
            assert first[f"s{k}_log_jammed"][-1]
            assert first[f"s{k}_log_pressure"][-1] >= (1 - settings.pressure_tolerance) * settings.target_pressure

    def test_finite_rate_protocol_runs_to_the_end(self):
        """The capped-relaxation suite scenario (final relaxations, jamming on a backbone) on the hardware: twice
        the same bits; both runs jammed, at or above the target band."""
        from numba import cuda

        if not cuda.is_available():
            pytest.skip("no CUDA device")
        first, second = suite.capped_relaxations("cuda"), suite.capped_relaxations("cuda")
        for name in first:
            assert np.array_equal(first[name], second[name]), name
        for name, (_, _, s) in suite.CAPPED_RUNS.items():
            assert first[f"{name}_log_jammed"][-1]
            assert first[f"{name}_pressure"] >= (1 - s["pressure_tolerance"]) * s["target_pressure"]


def test_gpu_verify_smoke(tmp_path):
    """benchmarks/gpu_verify.py end to end at tiny sizes on the simulator: every section reports, no errors,
    and the simulated GPU equals the CPU engine bit for bit and itself run to run."""
    run = subprocess.run([sys.executable, str(HERE.parent / "benchmarks" / "gpu_verify.py"), "--smoke",
                          "--out", str(tmp_path)], env=simulator_environment(), capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    record = json.loads((tmp_path / "gpu_verify.json").read_text())
    assert (tmp_path / "gpu_verify.md").read_text().startswith("| section |")
    sections = ("info", "kernel", "parity", "identity", "throughput", "protocol_1", "protocol_2")
    assert not [name for name in sections if "error" in record[name] or "skipped" in record[name]]
    assert record["failed_sections"] == [] and run.stdout.startswith("gpu_verify: CUDA simulator")
    assert record["info"]["versions"]["numpy"] == np.__version__
    for steps in ("1", "5"):
        parity = record["parity"][f"after_{steps}_steps"]
        assert parity["force_rel"] == 0.0 and parity["torque_rel"] == 0.0 and parity["position_rel_box"] == 0.0
        assert set(record["parity"][f"tolerance_after_{steps}_steps"].values()) == {0.0}  # no FMA on the simulator
    assert record["parity"]["within_tolerance"] and "fma.rn.f64" in record["parity"]["fma_note"]
    assert all(record["identity"]["bitwise_identical"].values())
    assert record["throughput"]["single_40"]["gpu_particle_steps_per_s"] > 0
    assert record["protocol_2"]["cycles_per_system"] >= 1 and record["protocol_2"]["packing_fraction_reached"] > 0.3
