"""GPU engine check for one device call: parity, run-to-run identity, throughput, protocol rate.

Writes gpu_verify.json and gpu_verify.md to $OUT (or --out), rewritten after every section, so
a run cut short still leaves what it measured. Sections start only while the time budget
(--budget seconds, default 480 = a 9-minute device call minus start-up) leaves room for them.

1. versions (numpy, numba, numba-cuda), card, CPU cores: printed at once, before anything compiles;
2. the compiled ``advance`` kernel on this card: registers, local memory, shared memory, the
   cooperative block cap (blocks that can be resident at once) and the occupancy it gives; JIT time;
3. parity with the CPU engine at N = 16000 after 1 and 1000 steps (max relative error of forces,
   torques, positions), asserted against PARITY_TOLERANCE: NVVM contracts a·b + c into FMA
   (fma.rn.f64, one rounding instead of two), so the GPU's bits differ from the CPU's from the
   first step; on the simulator (no FMA) the tolerance is zero;
4. run-to-run identity of two GPU runs (bitwise);
5. particle-steps/s of one N = 16000 system, a batch of 64 × 16000 and one N = 10⁶ system, and
   of the numba CPU engine on all of this machine's cores (timed over fewer steps);
6. the frictional protocol (paper settings) for 60 s from a dilute start, 1 system then 64:
   cycles/s and the time per sample extrapolated to the issue's 2.5·10⁴ cycles (a lower bound:
   the dilute cycles timed here are the cheapest ones).

Exit status 1 when a section failed (its error is in the table), 0 otherwise. The default budget fits
one 9-minute device call with the wheel install before it (../shared/gpu/README.md); ``pytest -m gpu``
(about two more minutes with its JIT, not measured on a GPU yet) goes in a second call, or give both one
call with ``--budget 360``. Rehearse first without a GPU: ``python benchmarks/gpu_rehearsal.py``.

    python benchmarks/gpu_verify.py [--out DIR] [--budget 480]
    NUMBA_ENABLE_CUDASIM=1 python benchmarks/gpu_verify.py --smoke --out /tmp/x   # logic check, tiny sizes
"""

import time

PROCESS_START = time.perf_counter()  # the budget counts from here: imports and numba's CPU JIT included

import argparse  # noqa: E402
import importlib.metadata  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

import jamstress as js  # noqa: E402
from jamstress.cuda import DeviceBatch  # noqa: E402

SIZES = {
    "full": dict(n=16000, batch=64, big=1_000_000, parity_steps=1000, gpu_steps=2000, batch_steps=300,
                 big_steps=100, cpu_steps=100, cpu_big_steps=5, protocol_seconds=60.0, protocol_batch=64,
                 protocol_chunk=1000),
    "smoke": dict(n=40, batch=2, big=120, parity_steps=5, gpu_steps=4, batch_steps=3, big_steps=2, cpu_steps=4,
                  cpu_big_steps=2, protocol_seconds=1.0, protocol_batch=2, protocol_chunk=4),
}
FULL_PROTOCOL_CYCLES = 25_000  # the estimate for the paper's protocol at N = 16000
# largest relative differences from the CPU engine that FMA contraction explains (forces and torques
# relative to their largest value, positions to the box): after one step the contracted roundings alone
# (a few ulp per pair term, ~1e-14 of max|F|); after many steps what they grow to in this strongly
# damped packing. A wrong force term gives O(1). The simulator does not contract: zero there.
PARITY_TOLERANCE = {"1": {"force_rel": 1e-11, "torque_rel": 1e-11, "position_rel_box": 1e-14},
                    "many": {"force_rel": 1e-6, "torque_rel": 1e-6, "position_rel_box": 1e-9}}
MODEL = js.HertzMindlin(kn=2e5, gamma_n=5000.0, mu=0.5, lever_arm="seed")
DT = 5e-5


def dense_packing(n: int, seed: int) -> js.Packing:
    """Random disks squeezed affinely from φ = 0.45 to 0.84 (overlapping, ~5 contacts each), sorted along cells."""
    p = js.Packing.random(n=n, packing_fraction=0.45, seed=seed)
    f = np.sqrt(0.45 / 0.84)
    v = 0.01 * np.random.default_rng(seed).normal(size=(n, 2))
    return js.Packing(box=(p.box[0] * f, p.box[1] * f), positions=p.positions * f, radii=p.radii,
                      velocities=v).spatially_sorted()


def cpu_simulation(packing):
    return js.Simulation(packing, MODEL, dt=DT, check_dt=False, threads=numba.config.NUMBA_NUM_THREADS)


def relative_error(a, b, scale=None):
    scale = np.abs(b).max() if scale is None else scale
    return float(np.abs(a - b).max() / scale) if scale > 0 else float(np.abs(a - b).max())


def position_error(a, b, box):
    d = a - b
    d -= np.asarray(box) * np.round(d / np.asarray(box))
    return float(np.abs(d).max() / max(box))


def section_info(size, out):
    from numba import cuda

    versions = {}
    for dist in ("numba", "numba-cuda", "numpy", "llvmlite"):
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = None
    if numba.config.ENABLE_CUDASIM:
        name, capability = "CUDA simulator", []
    else:
        device = cuda.get_current_device()
        name = device.name.decode() if isinstance(device.name, bytes) else str(device.name)
        capability = list(device.compute_capability)
    out.update(versions=versions, card=name, compute_capability=capability,
               simulator=bool(numba.config.ENABLE_CUDASIM), cpu_cores=os.cpu_count(),
               numba_threads=numba.config.NUMBA_NUM_THREADS)
    print(f"gpu_verify: {name} {capability}, " + ", ".join(f"{k} {v}" for k, v in versions.items())
          + f", {os.cpu_count()} CPU cores", flush=True)


def section_kernel(size, out):
    """The ``advance`` kernel as compiled for this card (JIT included): registers, memory, cooperative cap."""
    from numba import cuda

    from jamstress.cuda import kernels as K

    out["block"] = K.BLOCK
    if numba.config.ENABLE_CUDASIM:
        out["note"] = "simulator: nothing is compiled (python -m jamstress.cuda.ptx compiles for sm_90 without a GPU)"
        return
    batch = DeviceBatch([cpu_simulation(dense_packing(size["n"], seed=1))])
    args = [np.int64(0), np.int64(0)] + batch._kernel_args()
    t = time.perf_counter()
    kernel = K.advance.compile(tuple(numba.typeof(a) for a in args))
    out["compile_s"] = time.perf_counter() - t
    device = cuda.get_current_device()
    cap = kernel.max_cooperative_grid_blocks(K.BLOCK)
    sms = device.MULTIPROCESSOR_COUNT
    out.update(registers_per_thread=kernel.regs_per_thread, local_bytes_per_thread=kernel.local_mem_per_thread,
               shared_bytes_per_block=kernel.shared_mem_per_block, cooperative_block_cap=cap, multiprocessors=sms,
               resident_blocks_per_sm=cap / sms,
               occupancy=cap * K.BLOCK / (sms * device.MAX_THREADS_PER_MULTI_PROCESSOR),
               blocks_for_one_system=-(-size["n"] // K.BLOCK))


def section_parity(size, out):
    n, steps = size["n"], size["parity_steps"]
    p = dense_packing(n, seed=1)
    cpu = cpu_simulation(p)
    gpu = cpu_simulation(p)
    batch = DeviceBatch([gpu])
    t = time.perf_counter()
    batch.run(1)
    out["first_launch_s"] = time.perf_counter() - t
    batch.download()
    cpu.run(1)
    out["n"] = n
    out["fma_note"] = ("NVVM contracts a*b + c into fma.rn.f64 (one rounding, not two): the GPU's bits differ "
                       "from the CPU's from the first step; the tolerance bounds what that explains")
    exceeded = []
    for label, done in (("1", 1), (str(steps), steps)):
        if done > 1:
            cpu.run(steps - 1)
            batch.run(steps - 1)
            batch.download()
        errors = {"force_rel": relative_error(gpu.forces, cpu.forces),
                  "torque_rel": relative_error(gpu.torques, cpu.torques),
                  "position_rel_box": position_error(gpu.positions, cpu.positions, cpu.box)}
        tolerance = {k: 0.0 for k in errors} if numba.config.ENABLE_CUDASIM else \
            PARITY_TOLERANCE["1" if done == 1 else "many"]
        out[f"after_{label}_steps"] = {**errors, "bitwise_forces": bool(np.array_equal(gpu.forces, cpu.forces)),
                                       "rebuilds_cpu_gpu": [cpu.rebuilds, gpu.rebuilds]}
        out[f"tolerance_after_{label}_steps"] = tolerance
        exceeded += [f"{k} = {v:.3g} > {tolerance[k]:.3g} after {label} steps" for k, v in errors.items()
                     if not v <= tolerance[k]]
    out["contacts_per_particle"] = 2 * len(cpu.contacts) / n
    out["within_tolerance"] = not exceeded
    if exceeded:  # the section fails (exit status 1); the identity section still compares the runs
        out["error"] = "AssertionError: GPU differs from the CPU engine by more than FMA contraction explains: " + \
            "; ".join(exceeded)
    return gpu


def section_identity(size, out, first):
    p = dense_packing(size["n"], seed=1)
    again = cpu_simulation(p)
    batch = DeviceBatch([again])
    batch.run(size["parity_steps"])
    batch.download()
    out["bitwise_identical"] = {name: bool(np.array_equal(first.checkpoint_arrays()[name], again.checkpoint_arrays()[name]))
                                for name in ("positions", "velocities", "omegas", "forces", "torques", "spring")}


def gpu_rate(packings, steps):
    from numba import cuda

    batch = DeviceBatch([cpu_simulation(p) for p in packings])
    batch.run(5)  # warm-up (compiled already by the parity section)
    cuda.synchronize()
    t = time.perf_counter()
    batch.run(steps, chunk_steps=steps)
    cuda.synchronize()
    elapsed = time.perf_counter() - t
    return sum(p.n for p in packings) * steps / elapsed, elapsed


def cpu_rate(packing, steps):
    sim = cpu_simulation(packing)
    sim.run(2)
    t = time.perf_counter()
    sim.run(steps)
    elapsed = time.perf_counter() - t
    return packing.n * steps / elapsed, elapsed


def section_throughput(size, out, deadline):
    single = dense_packing(size["n"], seed=2)
    rate, secs = gpu_rate([single], size["gpu_steps"])
    cpu, cpu_secs = cpu_rate(single, size["cpu_steps"])
    out[f"single_{size['n']}"] = {"gpu_particle_steps_per_s": rate, "gpu_s": secs, "cpu_particle_steps_per_s": cpu,
                                  "cpu_s": cpu_secs, "speedup": rate / cpu}
    if time.perf_counter() < deadline - 120:
        batch = [dense_packing(size["n"], seed=10 + k) for k in range(size["batch"])]
        rate, secs = gpu_rate(batch, size["batch_steps"])
        out[f"batch_{size['batch']}x{size['n']}"] = {"gpu_particle_steps_per_s": rate, "gpu_s": secs,
                                                      "speedup_vs_cpu_single": rate / cpu}
    if time.perf_counter() < deadline - 150:
        big = dense_packing(size["big"], seed=3)
        rate, secs = gpu_rate([big], size["big_steps"])
        cpu_big, cpu_big_secs = cpu_rate(big, size["cpu_big_steps"])
        out[f"single_{size['big']}"] = {"gpu_particle_steps_per_s": rate, "gpu_s": secs,
                                        "cpu_particle_steps_per_s": cpu_big, "cpu_s": cpu_big_secs,
                                        "speedup": rate / cpu_big}


def section_protocol(size, out, systems, deadline):
    settings = js.CompressSettings(protocol="frictional")  # paper: strain 2e-5, |F|, |τ| < 1e-7, P = 72
    model = js.HertzMindlin()
    sims = [js.Simulation(js.Packing.random(n=size["n"], packing_fraction=0.3, seed=100 + k), model, settings.dt)
            for k in range(systems)]
    batch = DeviceBatch(sims)
    t = time.perf_counter()
    seconds = size["protocol_seconds"] if size is SIZES["smoke"] else \
        max(1.0, min(size["protocol_seconds"], deadline - t - 15))  # the set-up may have used the margin
    batch.compress([settings] * systems, [model] * systems, chunk_steps=size["protocol_chunk"], max_seconds=seconds)
    elapsed = time.perf_counter() - t
    cycles = [len(log) for log in batch.logs]
    steps = [sum(row["md_steps"] for row in log) for log in batch.logs]
    per_system = np.mean(cycles) / elapsed
    last = [log[-1] for log in batch.logs if log]
    out.update(systems=systems, seconds=elapsed, cycles_per_system=float(np.mean(cycles)),
               cycles_per_s_per_system=per_system, cycles_per_s_total=per_system * systems,
               md_steps_per_system=float(np.mean(steps)),
               particle_steps_per_s=float(np.sum(steps)) * size["n"] / elapsed,
               packing_fraction_reached=float(np.mean([row["packing_fraction"] for row in last])) if last else None,
               extrapolated_s_per_sample=FULL_PROTOCOL_CYCLES / per_system / systems if per_system else None)


def write(outdir: Path, record: dict) -> None:
    (outdir / "gpu_verify.json").write_text(json.dumps(record, indent=2, default=float))
    lines = ["| section | quantity | value |", "|---|---|---|"]
    for section, values in record.items():
        if not isinstance(values, dict):
            lines.append(f"| {section} | | {values} |")
            continue
        for key, value in values.items():
            if key == "traceback":  # in the JSON only
                continue
            if isinstance(value, dict):
                value = ", ".join(f"{k} = {_fmt(v)}" for k, v in value.items())
            lines.append(f"| {section} | {key} | {_fmt(value)} |")
    (outdir / "gpu_verify.md").write_text("\n".join(lines) + "\n")


def _fmt(value):
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(os.environ.get("OUT", ".")))
    ap.add_argument("--budget", type=float, default=480.0, help="seconds for all sections together")
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (for the CUDA simulator)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    size = SIZES["smoke" if a.smoke else "full"]
    start = PROCESS_START
    deadline = start + a.budget
    record = {"mode": "smoke" if a.smoke else "full", "sizes": dict(size)}

    def run(name, needed_s, fn, *args):
        """Run one section if the budget leaves ``needed_s``; record its numbers or its error, then write."""
        t0 = time.perf_counter()
        if t0 + needed_s > deadline and not a.smoke:
            record[name] = {"skipped": f"needs ~{needed_s:.0f} s, {deadline - t0:.0f} s left"}
            write(a.out, record)
            return None
        record[name] = {}
        result = None
        try:
            result = fn(size, record[name], *args)
        except Exception as exc:  # a failed section is reported, the next ones still run
            record[name]["error"] = "".join(traceback.format_exception_only(exc)).strip()
            record[name]["traceback"] = traceback.format_exc()[-2000:]
        record[name]["section_s"] = time.perf_counter() - t0
        write(a.out, record)
        return result

    run("info", 5, section_info)
    run("kernel", 60, section_kernel)
    first_gpu = run("parity", 60, section_parity)
    if first_gpu is not None:
        run("identity", 20, section_identity, first_gpu)
    run("throughput", 60, section_throughput, deadline)
    for systems in (1, size["protocol_batch"]):
        run(f"protocol_{systems}", size["protocol_seconds"] + 30 + systems, section_protocol, systems, deadline)
    record["total_s"] = time.perf_counter() - start
    failed = [name for name, values in record.items() if isinstance(values, dict) and "error" in values]
    record["failed_sections"] = failed
    write(a.out, record)
    print((a.out / "gpu_verify.md").read_text())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
