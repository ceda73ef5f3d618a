"""The scaling ladder's largest rung on a GPU (issue 16, item 5): its samples as one ``compress_batch``.

The second device call after ``gpu_verify.py``. Runs the first ``--samples`` samples of both protocols
of ``--cell`` (``scaling.cell_specs``: the seeds, model and finite-rate settings of the CPU records in
docs/scaling.json) as one batch, for what is left of ``--budget`` seconds (counted from process start,
imports and the kernel's JIT included), and writes gpu_scaling_rung.json and .md to ``--out``:

- throughput: MD steps per second of each system (all advance together) and particle-steps/s of the
  batch; the batch time this gives for the MD steps that the CPU samples needed, per sample, beside the
  CPU's recorded wall time per sample (one core);
- each system's progress: rows, cycle, MD steps, φ, P, jammed, finished;
- each finished sample beside the CPU record of the same seed: φ, φ_J, P, Z, MD steps, cycles, and the
  difference in units of the CPU samples' spread. On a GPU the trajectory leaves the CPU's at the first
  FMA-contracted step, so a sample is compared as a draw from the same ensemble, not bit for bit; on the
  simulator (``--smoke``: 16 disks, the CPU reference run here) the differences are zero.

Finished samples are saved as ensemble sample files under ``--out``/runs (``scaling.sample_record`` reads them
back here for S_P and V_P). The backend has no checkpoints: systems still running at the deadline are given up.

    python benchmarks/gpu_scaling_rung.py [--cell n16000-r3e-4] [--samples 2] [--budget 270] [--out DIR]
    NUMBA_ENABLE_CUDASIM=1 python benchmarks/gpu_scaling_rung.py --smoke --out /tmp/x   # logic check
"""

import time

PROCESS_START = time.perf_counter()  # the budget counts from here

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import jamstress as js  # noqa: E402
from jamstress import ensemble, scaling  # noqa: E402
from jamstress.cuda import compress_batch  # noqa: E402

RECORDS = Path(__file__).resolve().parents[1] / "docs" / "scaling.json"
# --smoke: 16 disks, large strain steps, loose tolerance, short caps (a few thousand MD steps per system)
SMOKE = {"n": 16, "compress": {"strain_step": 0.008, "force_tol": 1e-2, "max_relax_steps": 20,
                               "final_relax_steps": 100, "target_pressure": 1.0, "pressure_tolerance": 0.05}}
QUANTITIES = ("packing_fraction", "jamming_packing_fraction", "pressure", "z_mechanical", "md_steps", "cycles")
SAVE_MARGIN_S = 30.0  # left after the batch for saving the finished samples and writing the report


def rung_specs(cell: str, samples: int, smoke: bool) -> list:
    """The cell's EnsembleSpecs (one per protocol); with ``smoke`` the same at SMOKE's size and settings."""
    specs = scaling.cell_specs(cell, samples)
    if not smoke:
        return specs
    return [ensemble.ensemble_spec(**{**s.model_dump(), "packing": {**s.packing.model_dump(), "n": SMOKE["n"]},
                                      "compress": {**s.compress.model_dump(), **SMOKE["compress"]}}) for s in specs]


def numbers(summary: dict) -> dict:
    """The compared quantities and the wall time of one compression summary, as docs/scaling.json records them
    (the pressure: the summary's, the last log row's)."""
    record = scaling.summary_numbers(summary, summary["pressure"])
    return {q: record[q] for q in (*QUANTITIES, "wall_time_s")}


def cpu_reference(cell: str, specs: list, records: Path, smoke: bool) -> dict:
    """{protocol: {index: numbers}}: the CPU records of the cell, or (smoke) the numba engine run here."""
    if smoke:
        ref = {}
        for spec in specs:
            for i in range(spec.samples):
                packing, settings = ensemble.sample_start(spec, i)
                result = js.compress(packing, spec.model.build(), **settings.model_dump())
                ref.setdefault(spec.protocol, {})[i] = numbers(result.summary)
        return ref
    data = scaling.load_records(records)
    ref = {}
    for spec in specs:
        entry = data["entries"].get(scaling.entry_key(cell, spec.protocol)) or {"samples": []}
        ref[spec.protocol] = {s["index"]: {**{q: s[q] for q in QUANTITIES}, "wall_time_s": s["wall_time_s"]}
                              for s in entry["samples"]}
    return ref


def compare(gpu: dict, twin: dict | None, spread: dict) -> dict:
    """One finished sample against its CPU twin (None: not recorded): per quantity GPU, CPU, difference and
    difference / the CPU samples' spread."""
    out = {}
    for q in QUANTITIES:
        g, c = gpu[q], None if twin is None else twin[q]
        diff = None if g is None or c is None else float(g) - float(c)
        s = spread.get(q)
        out[q] = {"gpu": g, "cpu": c, "difference": diff,
                  "in_cpu_spreads": None if diff is None or not s else diff / s}
    return out


def spreads(by_index: dict) -> dict:
    """Sample standard deviation of each quantity over the CPU samples (None with fewer than two)."""
    out = {}
    for q in QUANTITIES:
        values = [float(r[q]) for r in by_index.values() if r.get(q) is not None]
        out[q] = float(np.std(values, ddof=1)) if len(values) >= 2 else None
    return out


def warm_up() -> float:
    """Compile the device kernel on a 16-disk batch (the same argument types as any batch); returns seconds."""
    t0 = time.perf_counter()
    packing = js.Packing.random(n=16, packing_fraction=0.5, seed=0)
    compress_batch([packing], js.HertzMindlin(), [{"max_relax_steps": 1}], chunk_steps=1, max_seconds=0.0)
    return time.perf_counter() - t0


def write(outdir: Path, record: dict) -> None:
    """gpu_scaling_rung.json (everything) and .md (the tables), each written to a temporary file, then renamed."""
    lines = [f"# The {record['cell']} rung on {record.get('card', '?')}", "",
             f"{record.get('systems', '?')} systems ({record['samples']} samples per protocol), "
             f"batch {record.get('batch_s', float('nan')):.1f} s after a {record.get('jit_s', float('nan')):.1f} s "
             f"kernel JIT; {record.get('finished', 0)} finished.", ""]
    t = record.get("throughput")
    if t:
        lines += ["| protocol | MD steps/s per system | CPU MD steps per sample | batch s for them | per sample (s) | "
                  "CPU wall s per sample (one core) | CPU cores one GPU batch matches |", "|---|---|---|---|---|---|---|"]
        for proto, r in t["by_protocol"].items():
            lines.append(f"| {proto} | {r['md_steps_per_s_per_system']:.4g} | {_g(r['cpu_md_steps'])} | "
                         f"{_g(r['batch_s_for_cpu_steps'])} | {_g(r['s_per_sample'])} | {_g(r['cpu_wall_s'])} | "
                         f"{_g(r['cpu_cores_matched'])} |")
        lines += ["", f"Batch: {t['particle_steps_per_s']:.4g} particle-steps/s.", ""]
    lines += ["| system | protocol | sample | rows | cycle | MD steps | φ | P | jammed | finished |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for s in record.get("progress", []):
        lines.append(f"| {s['system']} | {s['protocol']} | {s['index']} | {s['rows']} | {s['cycle']} | {s['md_steps']} | "
                     f"{_g(s['packing_fraction'])} | {_g(s['pressure'])} | {s['jammed']} | {s['finished']} |")
    for key, comp in record.get("comparison", {}).items():
        lines += ["", f"{key} against the CPU sample of the same seed:", "",
                  "| quantity | GPU | CPU | difference | in CPU spreads |", "|---|---|---|---|---|"]
        lines += [f"| {q} | {_g(v['gpu'])} | {_g(v['cpu'])} | {_g(v['difference'])} | {_g(v['in_cpu_spreads'])} |"
                  for q, v in comp.items()]
    for name, text in (("gpu_scaling_rung.json", json.dumps(record, indent=1, default=float)),
                       ("gpu_scaling_rung.md", "\n".join(lines) + "\n")):
        tmp = outdir / f".{name}.tmp"
        tmp.write_text(text)
        os.replace(tmp, outdir / name)


def _g(value) -> str:
    return "–" if value is None else f"{value:.6g}" if isinstance(value, float) else str(value)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", default="n16000-r3e-4", choices=sorted(scaling.CELLS))
    ap.add_argument("--samples", type=int, default=2, help="samples per protocol (sample 0 on)")
    ap.add_argument("--budget", type=float, default=270.0, help="seconds for everything, from process start")
    ap.add_argument("--records", type=Path, default=RECORDS, help="the CPU records (docs/scaling.json)")
    ap.add_argument("--out", type=Path, default=Path(os.environ.get("OUT", ".")))
    ap.add_argument("--smoke", action="store_true", help="16 disks, the CPU reference run here (for the simulator)")
    a = ap.parse_args(argv)
    if a.samples < 1:
        ap.error(f"--samples = {a.samples}: expected at least 1")
    a.out.mkdir(parents=True, exist_ok=True)
    deadline = PROCESS_START + a.budget
    specs = rung_specs(a.cell, a.samples, a.smoke)
    runs = [(spec, i) for spec in specs for i in range(a.samples)]
    record = {"cell": a.cell, "samples": a.samples, "smoke": a.smoke, "budget_s": a.budget, "systems": len(runs)}
    from numba import config, cuda

    if config.ENABLE_CUDASIM:
        from jamstress.cuda.compat import yielding_simulator

        yielding_simulator()
    name = "CUDA simulator" if config.ENABLE_CUDASIM else cuda.get_current_device().name
    record["card"] = name.decode() if isinstance(name, bytes) else str(name)
    reference = cpu_reference(a.cell, specs, a.records, a.smoke)
    record["jit_s"] = warm_up()
    write(a.out, record)

    starts = [ensemble.sample_start(spec, i) for spec, i in runs]
    steps, rows, last, printed = [0] * len(runs), [0] * len(runs), [None] * len(runs), [time.perf_counter()]

    def progress(system, row):
        steps[system] += row["md_steps"]
        rows[system] += 1
        last[system] = row
        if time.perf_counter() - printed[0] >= 30.0:
            printed[0] = time.perf_counter()
            print(f"{printed[0] - PROCESS_START:.0f} s: " + "; ".join(
                f"{b} φ {r['packing_fraction']:.4f} P {r['pressure']:.3g}" for b, r in enumerate(last) if r), flush=True)

    t0 = time.perf_counter()
    seconds = max(0.0, deadline - SAVE_MARGIN_S - t0)
    results = compress_batch([p for p, _ in starts], [spec.model.build() for spec, _ in runs],
                             [s for _, s in starts], progress=progress, max_seconds=seconds)
    record["batch_s"] = batch_s = time.perf_counter() - t0
    record["finished"] = sum(r is not None for r in results)
    record["progress"] = [{"system": b, "protocol": spec.protocol, "index": i, "rows": rows[b],
                           "cycle": None if row is None else row["cycle"], "md_steps": steps[b],
                           "packing_fraction": None if row is None else row["packing_fraction"],
                           "pressure": None if row is None else row["pressure"],
                           "jammed": None if row is None else row["jammed"], "finished": results[b] is not None}
                          for b, ((spec, i), row) in enumerate(zip(runs, last))]
    n = specs[0].packing.n
    record["throughput"] = {"particle_steps_per_s": sum(steps) * n / batch_s, "by_protocol": {}}
    for spec in specs:
        members = [b for b, (s, _) in enumerate(runs) if s is spec]
        rate = float(np.mean([steps[b] for b in members])) / batch_s
        cpu = reference.get(spec.protocol, {})
        cpu_steps = float(np.mean([r["md_steps"] for r in cpu.values()])) if cpu else None
        cpu_wall = float(np.median([r["wall_time_s"] for r in cpu.values()])) if cpu else None
        batch_for = None if cpu_steps is None or rate == 0 else cpu_steps / rate
        per_sample = None if batch_for is None else batch_for / len(runs)
        record["throughput"]["by_protocol"][spec.protocol] = {
            "md_steps_per_s_per_system": rate, "cpu_md_steps": cpu_steps, "batch_s_for_cpu_steps": batch_for,
            "s_per_sample": per_sample, "cpu_wall_s": cpu_wall,
            "cpu_cores_matched": None if per_sample is None or cpu_wall is None else cpu_wall / per_sample}
    record["comparison"] = {}
    for b, ((spec, i), result) in enumerate(zip(runs, results)):
        if result is None:
            continue
        paths = ensemble.sample_paths(a.out / "runs", spec.protocol, i)
        ensemble.save_sample(result, spec, i, paths)
        cpu = reference.get(spec.protocol, {})
        record["comparison"][ensemble.sample_key(spec.protocol, i)] = compare(numbers(result.summary), cpu.get(i),
                                                                             spreads(cpu))
    record["total_s"] = time.perf_counter() - PROCESS_START
    write(a.out, record)
    print((a.out / "gpu_scaling_rung.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
