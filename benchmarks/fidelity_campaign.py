"""The fidelity campaign (issue 30): φ_J(μ) and the calibration scan on the paper's quasi-static rung.

Cells are (N, rung, model); each runs both protocols (or one) with the ensemble machinery (resumable:
rerun the same command to continue, finished samples are kept, running ones resume from their
checkpoints) into ``runs/fidelity/<cell>``. ``record`` writes each finished sample's record, in the
scaling records' per-sample format (``scaling.sample_record``: summary numbers, additive S_P / V_P
contributions), into ``docs/fidelity.json`` under its cell, with the cell's full model and settings.

    python benchmarks/fidelity_campaign.py run n200-paper-mu1-e0.3 --protocol frictional --samples 1
    python benchmarks/fidelity_campaign.py record            # every finished sample of every cell
    python benchmarks/fidelity_campaign.py queue n200-paper-mu0.5-e0.3 n200-paper-mu0.1-e0.3 --protocol frictional \
        --samples 1 --commit                                  # cells one after another, recorded and committed
    python benchmarks/fidelity_campaign.py work --commit     # the PLAN in order; one per core, on any machine
    python benchmarks/fidelity_campaign.py report            # docs/fidelity.md from the records alone
    python benchmarks/fidelity_campaign.py list              # the cells and their commands
    python benchmarks/fidelity_campaign.py status            # the PLAN's progress and every sample in flight
    python benchmarks/fidelity_campaign.py seed CELL SOURCE_CELL CKPT  # start from a checkpoint where the runs agree

Run it below interactive work, as README's scaling section says (setsid + autogroup + nice).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json

import numpy as np
import subprocess
import sys
import time
from pathlib import Path

from jamstress import scaling
from jamstress.ensemble import ensemble_spec, run_ensembles, sample_paths

RECORDS = Path("docs/fidelity.json")
RUNS = Path("runs/fidelity")
# the calibrated model of docs/calibration.md (μ 1, γ_n 5e4, dt 1e-4), and the restitution family at μ = 1
# and e = 0.3: LAMMPS' coeff_restitution gave 0.300 at every impact speed from 1e-2 to 1e-5 (issue 30)
MODELS = {
    "mu1-visco": {"mu": 1.0, "gamma_n": 5e4},
    "mu0.5-visco": {"mu": 0.5, "gamma_n": 5e4},
    "mu0.1-visco": {"mu": 0.1, "gamma_n": 5e4},
    "mu0-visco": {"mu": 0.0, "gamma_n": 5e4},
    "mu1-e0.3": {"mu": 1.0, "damping": "coeff_restitution", "restitution": 0.3},
    "mu1-e0.1": {"mu": 1.0, "damping": "coeff_restitution", "restitution": 0.1},  # the e-scan at μ = 1
    "mu1-e0.7": {"mu": 1.0, "damping": "coeff_restitution", "restitution": 0.7},
    "mu1-e0.9": {"mu": 1.0, "damping": "coeff_restitution", "restitution": 0.9},
    "mu0.5-e0.3": {"mu": 0.5, "damping": "coeff_restitution", "restitution": 0.3},
    "mu0.1-e0.3": {"mu": 0.1, "damping": "coeff_restitution", "restitution": 0.3},
    "mu0-e0.3": {"mu": 0.0, "damping": "coeff_restitution", "restitution": 0.3},
    "mu10-visco": {"mu": 10.0, "gamma_n": 5e4},  # Silbert's last row (0.767), if it is cheap
    "mu10-e0.3": {"mu": 10.0, "damping": "coeff_restitution", "restitution": 0.3},
    # the rest of item 4's scan at μ = 1: no tangential damping (γ_t = 0), and a 10× softer normal spring (the depth
    # P/k_n at P = 72 grows ~4.6×; dt 1e-4 stays below the stability bound, which grows as k_n^−1/2)
    "mu1-visco-gt0": {"mu": 1.0, "gamma_n": 5e4, "tangential_damping": False},
    "mu1-visco-kn2e4": {"mu": 1.0, "gamma_n": 5e4, "kn": 2e4},
    # and a 10× stiffer one, the only lever found toward the friction-off target 0.846 (below the frictionless φ_J
    # at P = 72 with k_n 2e5: docs/calibration.md); at e 0.3, whose restitution does not depend on k_n as the
    # viscoelastic one does
    "mu1-e0.3-kn2e6": {"mu": 1.0, "damping": "coeff_restitution", "restitution": 0.3, "kn": 2e6},
}
# the time step where a model needs its own: the Verlet bound at a given overlap scales as k_n^−1/2 (model.py)
MODEL_DT = {"mu1-e0.3-kn2e6": scaling.DT / 10 ** 0.5}
# protocol variants (a suffix of the cell name), each a departure from the seed's NVE until jamming, then the paper's
# NVE: "vd10" damps every velocity at γ = 10 (a cold dilute phase: with it, contacts survive below jamming, issue 30;
# about 20× the MD steps per gas cycle); "vd1" at γ = 1, whose creep is 10× faster (under vd10 the μ 1 network
# needs 1.9e7 MD steps to relax at a fixed box, 9.6× the cap: docs/calibration.md); "quench" sets every velocity and
# spin to zero after each relaxation, so that each cycle starts at rest as a minimiser's does (no extra MD steps);
# "vd10c1": γ = 10, then 1 from the first relaxation that stops at the cap (creep_damping): the γ 10 gas is cold
# enough to build the network, and at γ 1 the gas stays hot, but the network relaxes 10× sooner, to the same state
VARIANTS = {"": {}, "-vd10": {"viscous_damping": 10.0, "viscous_damping_until_jamming": True},
            "-vd1": {"viscous_damping": 1.0, "viscous_damping_until_jamming": True},
            "-vd10c1": {"viscous_damping": 10.0, "viscous_damping_until_jamming": True, "creep_damping": 1.0},
            "-quench": {"quench_until_jamming": True}}
CELLS = {f"n{n}-{rung}-{name}{suffix}": {"n": n, "rung": rung, "model": model, "dt": MODEL_DT.get(name, scaling.DT),
                                         "compress": variant}
         for n in (200, 400) for rung in ("paper",) for name, model in MODELS.items()
         for suffix, variant in VARIANTS.items()
         if not suffix.startswith("-vd") or name.startswith("mu1-") or name == "mu0-visco"}


def specs(cell: str, samples: int, protocols=scaling.PROTOCOL_NAMES) -> list:
    c = CELLS[cell]
    compress = {**scaling.RUNGS[c["rung"]], "dt": c["dt"], "target_pressure": 72.0, **c["compress"]}
    return [ensemble_spec(samples=samples, master_seed=scaling.MASTER_SEED, threads=1, checkpoint_interval=300.0,
                          packing={"n": c["n"], "packing_fraction": scaling.START_PACKING_FRACTION},
                          model=c["model"], compress={**compress, "protocol": p}) for p in protocols]


def _progress(row: dict) -> None:
    running = ", ".join(f"{r.get('key', '?')} φ {r.get('packing_fraction', float('nan')):.4f} "
                        f"P {r.get('pressure', float('nan')):.3g}" for r in row.get("running", []))
    print(f"{row['done']}/{row['total']} done; {running}", flush=True)


def recorded(cell: str) -> frozenset:
    """(protocol, index) of the samples of ``cell`` that docs/fidelity.json holds."""
    data = json.loads(RECORDS.read_text()) if RECORDS.exists() else {"cells": {}}
    return frozenset((e["protocol"], int(i)) for e in data["cells"].values() if e["cell"] == cell for i in e["samples"])


def run(cell: str, samples: int, protocol: str | None) -> None:
    """Run (or resume) the cell's samples; the recorded ones are skipped, so that a fresh machine (its runs/ gone)
    goes on where the records end."""
    protocols = (protocol,) if protocol else scaling.PROTOCOL_NAMES
    last = {"t": 0.0}

    def throttled(row):
        if time.time() - last["t"] >= 600:  # one line every 10 minutes in the log
            last["t"] = time.time()
            _progress(row)

    run_ensembles(specs(cell, samples, protocols), RUNS / cell, workers=1, progress=throttled, skip=recorded(cell))


# the campaign's order of work (issue 30): (cell, protocol, samples), first things first; `work` takes it in order
PLAN = (
    # the γ 10 network relaxed at γ 1 from its first capped relaxation, and its μ 0 control (both seeded from the
    # vd10 cells' checkpoints before their first capped relaxation: `seed`)
    ("n200-paper-mu1-visco-vd10c1", "frictional", 1),
    ("n200-paper-mu0-visco-vd10c1", "frictional", 1),
    ("n200-paper-mu1-visco-vd10", "frictional", 1),  # the colder, overdamped dilute phase: clusters persist
    ("n200-paper-mu1-visco", "frictional", 2),  # item 3's errors, from μ 1 and μ 0 of both families on
    ("n200-paper-mu1-e0.9", "frictional", 1),
    ("n200-paper-mu0-visco", "frictional", 2),
    ("n200-paper-mu1-e0.3", "frictional", 2),
    ("n200-paper-mu0-e0.3", "frictional", 2),
    ("n200-paper-mu0.5-visco", "frictional", 2),
    ("n200-paper-mu0.1-visco", "frictional", 2),
    ("n200-paper-mu0.5-e0.3", "frictional", 2),
    ("n200-paper-mu0.1-e0.3", "frictional", 2),
    # the global damping 10× weaker: does the network still form, and do its relaxations end within the cap?
    ("n200-paper-mu1-visco-vd1", "frictional", 1),
    # vd10 at μ 0, its control (do the clusters need friction?), after item 3: from φ 0.81 on its relaxations near
    # the 2e6 cap, about 3 core-hours to its jamming
    ("n200-paper-mu0-visco-vd10", "frictional", 1),
    # the calibration table's other protocol (item 4: φ and φ_J of both protocols) for both families at μ 1
    ("n200-paper-mu1-visco", "frictionless-until-jamming", 1),
    ("n200-paper-mu1-e0.3", "frictionless-until-jamming", 1),
    ("n200-paper-mu1-e0.3-kn2e6", "frictionless-until-jamming", 1),
    ("n200-paper-mu1-e0.3-kn2e6", "frictional", 1),
    ("n200-paper-mu1-visco-vd10", "frictional", 2),
    ("n200-paper-mu1-e0.7", "frictional", 2),
    ("n200-paper-mu1-visco-quench", "frictional", 2),
    ("n200-paper-mu1-visco-gt0", "frictional", 1),
    ("n200-paper-mu1-visco-kn2e4", "frictional", 1),
    ("n200-paper-mu10-visco", "frictional", 1),
    ("n200-paper-mu10-e0.3", "frictional", 1),
)


def seed(cell: str, source_cell: str, checkpoint: Path, protocol: str = "frictional", index: int = 0) -> Path:
    """Start sample ``index`` of ``cell`` from ``checkpoint``, a checkpoint of the same sample of ``source_cell``,
    where the two runs are the same so far, bit for bit: the same model and start, settings that differ only in
    ``creep_damping``, and no relaxation in the checkpoint's log that stopped at the cap (where creep_damping would
    have acted). The copy carries ``cell``'s settings; ``run``/``work`` resume it. Refuses in one line otherwise."""
    import h5py

    from jamstress.ensemble import sample_start
    from jamstress.protocols import CompressSettings, branch_checkpoint

    mine, theirs = (sample_start(specs(c, index + 1, (protocol,))[0], index)[1] for c in (cell, source_cell))
    if CELLS[cell]["model"] != CELLS[source_cell]["model"] or CELLS[cell]["n"] != CELLS[source_cell]["n"]:
        raise SystemExit(f"error: {cell} and {source_cell} differ in model or N")
    if mine.model_copy(update={"creep_damping": None}) != theirs.model_copy(update={"creep_damping": None}):
        raise SystemExit(f"error: {cell} and {source_cell} differ in more than creep_damping")
    target = sample_paths(RUNS / cell, protocol, index)
    if target["file"].exists() or target["checkpoint"].exists():
        raise SystemExit(f"error: {target['checkpoint']}: sample {index} of {cell} has begun already")
    with h5py.File(checkpoint, "r") as f:
        if CompressSettings.model_validate_json(f["protocol"].attrs["settings"]) != theirs:
            raise SystemExit(f"error: {checkpoint}: not sample {index} of {source_cell} ({protocol})")
        if not np.all(f["compression_log/converged"][:]):
            raise SystemExit(f"error: {checkpoint}: a relaxation stopped at the cap; the runs part there")
    return branch_checkpoint(checkpoint, target["checkpoint"], creep_damping=mine.creep_damping)


def _held(lock: Path) -> bool:
    """Whether a process holds ``lock`` (a sample's or a cell's flock) now; a missing one is not held."""
    if not lock.exists():
        return False
    with open(lock) as probe:
        try:
            fcntl.flock(probe, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(probe, fcntl.LOCK_UN)
        return False


@contextlib.contextmanager
def _claim(cell: str):
    """Yields True while this process holds the cell (a flock on runs/fidelity/.<cell>.claim, and none of its samples
    held by another process, a `run` or `queue` for instance); False if another holds it."""
    RUNS.mkdir(parents=True, exist_ok=True)
    with open(RUNS / f".{cell}.claim", "w") as claim:
        try:
            fcntl.flock(claim, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        yield not any(_held(lock) for lock in (RUNS / cell).glob("*/sample_*.lock"))


def work(commit: bool) -> None:
    """Run the PLAN's cells in order, skipping those recorded in full and those another process holds; each
    finished cell is recorded and reported (and committed). One `work` per core shares the plan, on any machine."""
    for cell, protocol, samples in PLAN:
        if {(protocol, i) for i in range(samples)} <= recorded(cell):
            continue
        with _claim(cell) as mine:
            if not mine:
                print(f"{cell}: held by another process, next", flush=True)
                continue
            print(f"{cell} {protocol}: {samples} samples", flush=True)
            run_and_record(cell, samples, protocol, commit)


def run_and_record(cell: str, samples: int, protocol: str | None, commit: bool) -> None:
    """Run (or resume) a cell, then record its finished samples, rewrite the report and (with ``commit``) commit."""
    run(cell, samples, protocol)
    record()
    report()
    if commit:
        commit_records(f"docs/fidelity.json: record {cell}" + (f" ({protocol})" if protocol else ""))


def status() -> list[str]:
    """The PLAN's items with their recorded sample counts (the next one to run marked), then every sample in flight
    under runs/fidelity (a progress file and no finished record): held by a process now or idle (resumable), its
    cycle, φ and P at its last progress report, and whether it has jammed."""
    lines, next_marked = [], False
    for cell, protocol, samples in PLAN:
        done = sum(1 for p, _ in recorded(cell) if p == protocol)
        locks = [RUNS / f".{cell}.claim", *(RUNS / cell / protocol).glob("sample_*.lock")]
        held = any(_held(lock) for lock in locks)
        mark = "running" if held else ""
        if done < samples and not held and not next_marked:
            mark, next_marked = "next", True
        lines.append(f"{cell} {protocol}: {min(done, samples)}/{samples} recorded {mark}".rstrip())
    for path in sorted(RUNS.glob("*/*/sample_*.progress.json")):
        row = json.loads(path.read_text())
        lock = path.with_name(path.name.replace(".progress.json", ".lock"))
        state = "held" if _held(lock) else "idle"
        lines.append(f"  {path.parent.parent.name}/{path.parent.name}/{lock.stem} ({state}): cycle {row['cycle']}, "
                     f"φ {row['packing_fraction']:.4f}, P {row['pressure']:.3g}, "
                     f"{'jammed' if row['jammed'] else 'not jammed'}")
    return lines


REGIMES = ("gas (φ < 0.75)", "dense gas (φ < φ_J − 0.01)", "fragile (the last 0.01 before jamming)", "jammed")


def log_summaries(path, jamming_pressure: float) -> dict:
    """What a sample's record keeps of its compression log (LOG_SUMMARIES), the log and the packing read once:
    ``regimes`` (_regime_costs), ``gas`` (_gas_state), ``at_jamming`` (_jamming_state), ``capped``
    (_capped_relaxations), ``approach`` (_approach) and ``unrelaxed_jamming`` (_unrelaxed_jamming)."""
    from jamstress import Packing, read_compression_log

    log = {k: np.asarray(v) for k, v in read_compression_log(path).items()}
    packing = Packing.load(path)
    phi_j = (packing.metadata["compression"].get("jamming") or {}).get("packing_fraction", np.inf)
    return {"regimes": _regime_costs(log, phi_j), "gas": _gas_state(log, len(packing.radii)),
            "at_jamming": _jamming_state(log), "capped": _capped_relaxations(log),
            "approach": _approach(log, len(packing.radii)),
            "unrelaxed_jamming": _unrelaxed_jamming(log, jamming_pressure)}


LOG_SUMMARIES = frozenset({"regimes", "gas", "at_jamming", "capped", "approach", "unrelaxed_jamming"})


def _regime_costs(log: dict, phi_j: float) -> dict:
    """Cycles and MD steps of one sample by regime of its log (REGIMES), for the cost table."""
    phi, steps, jammed = log["packing_fraction"], log["md_steps"].astype(np.int64), log["jammed"].astype(bool)
    masks = (phi < 0.75, (phi >= 0.75) & (phi < phi_j - 0.01) & ~jammed, (phi >= phi_j - 0.01) & ~jammed, jammed)
    return {name: {"cycles": int(m.sum()), "md_steps": int(steps[m].sum())} for name, m in zip(REGIMES, masks)}


GAS_WINDOWS = (0.60, 0.70, 0.75, 0.80)  # φ at which the dilute phase is read, each over [φ, φ + 0.005)


def _gas_state(log: dict, n: int) -> dict:
    """The dilute phase of one sample: at each φ of GAS_WINDOWS, the median kinetic energy per disk and the mean Z
    at the end of the cycles' relaxations (before a quench), below jamming."""
    phi, ke, z, jammed = log["packing_fraction"], log["kinetic_energy"] / n, log["z"], log["jammed"].astype(bool)
    out = {}
    for a in GAS_WINDOWS:
        m = (phi >= a) & (phi < a + 0.005) & ~jammed
        if m.any():
            out[f"{a:.2f}"] = {"kinetic_energy_per_disk": float(np.median(ke[m])), "z": float(z[m].mean())}
    return out


APPROACH_BIN = 0.005  # width in φ of the bins of the approach to jamming (_approach)


def _approach(log: dict, n: int) -> dict:
    """The approach to jamming of one sample, in bins of φ of width APPROACH_BIN over the cycles before the first
    jammed state: each bin's left edge, the mean Z (contacts per disk), Z of the non-rattlers, rattler fraction and
    fraction of capped relaxations, and the median kinetic energy per disk, at the end of the relaxations."""
    jammed = log["jammed"].astype(bool)
    first = int(np.argmax(jammed)) if jammed.any() else len(jammed)
    before = {k: np.asarray(v[:first], float) for k, v in log.items()}
    bins = np.floor(before["packing_fraction"] / APPROACH_BIN).astype(np.int64)
    means = ("z", "z_mechanical", "rattler_fraction")
    out = {"packing_fraction": [], "kinetic_energy_per_disk": [], "capped_fraction": [], **{k: [] for k in means}}
    for b in np.unique(bins):
        m = bins == b
        out["packing_fraction"].append(round(float(b * APPROACH_BIN), 6))
        out["kinetic_energy_per_disk"].append(float(np.median(before["kinetic_energy"][m]) / n))
        out["capped_fraction"].append(float(1.0 - before["converged"][m].mean()))
        for k in means:
            out[k].append(float(before[k][m].mean()))
    return out


def _jamming_state(log: dict) -> dict:
    """The first jammed state of one sample's log: Z (non-rattlers), the rattler and sliding fractions, P; {} if it
    never jammed."""
    jammed = log["jammed"].astype(bool)
    if not jammed.any():
        return {}
    first = int(np.argmax(jammed))
    return {name: float(log[name][first]) for name in ("z_mechanical", "rattler_fraction", "sliding_fraction",
                                                        "pressure")}


def _unrelaxed_jamming(log: dict, jamming_pressure: float) -> dict:
    """The first cycle whose pressure exceeds ``jamming_pressure`` with fewer than half of the disks rattlers, relaxed
    or stopped at the cap: where ``jamming_requires_relaxed=False`` would put jamming (protocols.py). The paper's
    rung counts relaxed states only; the two differ where the relaxations near jamming stop at the cap. Its φ, whether
    it was relaxed, and the cycles from it to the first relaxed jammed state (None if that never came); {} if none."""
    relaxed, jammed = log["converged"].astype(bool), log["jammed"].astype(bool)
    over = (log["pressure"] > jamming_pressure) & (relaxed | (log["rattler_fraction"] < 0.5))
    if not over.any():
        return {}
    first = int(np.argmax(over))
    return {"packing_fraction": float(log["packing_fraction"][first]), "relaxed": bool(relaxed[first]),
            "cycles_to_relaxed_jamming": int(np.argmax(jammed)) - first if jammed.any() else None}


def _capped_relaxations(log: dict) -> dict:
    """The cycles whose relaxation stopped at max_relax_steps, not at the force tolerance: how many of the cycles
    before the first jammed state, how many after it, and φ of the first (None if none). The paper relaxes every
    cycle to the tolerance; a capped cycle is compressed again while it still moves."""
    capped, jammed = ~log["converged"].astype(bool), log["jammed"].astype(bool)
    first_jammed = int(np.argmax(jammed)) if jammed.any() else len(jammed)
    before = capped[:first_jammed]
    return {"before_jamming": int(before.sum()), "cycles_before_jamming": first_jammed,
            "after_jamming": int(capped[first_jammed:].sum()),
            "first_packing_fraction": float(log["packing_fraction"][np.argmax(capped)]) if capped.any() else None}


def record() -> None:
    """Every finished, not yet recorded sample into docs/fidelity.json, under a lock (queues share the file)."""
    with scaling.records_lock(RECORDS):
        _record_unlocked()


def _record_unlocked() -> None:
    data = json.loads(RECORDS.read_text()) if RECORDS.exists() else {"version": 1, "cells": {}}
    for cell, c in CELLS.items():
        for spec in specs(cell, 1):
            entry_key = f"{cell}/{spec.protocol}"
            found = sorted((RUNS / cell / spec.protocol).glob("sample_*.h5")) if (RUNS / cell).exists() else []
            found = [f for f in found if not f.name.endswith(".ckpt.h5")]
            if not found:
                continue
            entry = data["cells"].setdefault(entry_key, {
                "cell": cell, "protocol": spec.protocol, "n": c["n"], "rung": c["rung"],
                "model": spec.model.model_dump(mode="json"), "compress": spec.compress.model_dump(mode="json"),
                "packing": spec.packing.model_dump(mode="json"), "master_seed": spec.master_seed,
                "command": f"python benchmarks/fidelity_campaign.py run {cell} --protocol {spec.protocol}",
                "analysis": scaling.analysis_parameters(c["n"]), "samples": {}})
            for path in found:
                index = int(path.stem.split("_")[1])
                if str(index) in entry["samples"]:  # a record of an older run: what it lacks of the log's summaries
                    rec = entry["samples"][str(index)]
                    if not LOG_SUMMARIES <= rec.keys():
                        rec.update({k: v for k, v in log_summaries(path, entry["compress"]["jamming_pressure"]).items()
                                    if k not in rec})
                    continue
                assert path == sample_paths(RUNS / cell, spec.protocol, index)["file"]
                rec = scaling.sample_record(path, entry["analysis"])
                rec["file"] = str(path)
                rec.update(log_summaries(path, entry["compress"]["jamming_pressure"]))
                entry["samples"][str(index)] = rec
                print(f"recorded {entry_key}/{index:03d}: φ {rec['packing_fraction']:.5f} "
                      f"φ_J {rec['jamming_packing_fraction']} MD steps {rec['md_steps']:.3g}")
    scaling.save_records(RECORDS, data)


def record_probe(name: str, path: Path, source: str, command: str) -> dict:
    """A finished run outside the cells (a branch of a cell's checkpoint, say) into docs/fidelity.json's "probes"
    under ``name``: the per-sample record and log summaries of the cells, what it started from (``source``) and the
    command that reruns it (``command``)."""
    from jamstress import Packing

    packing = Packing.load(path)
    summary, settings = packing.metadata["compression"], packing.metadata["settings"]
    parts = scaling.sample_contributions(packing, scaling.analysis_parameters(len(packing.radii)))
    with scaling.records_lock(RECORDS):
        data = json.loads(RECORDS.read_text()) if RECORDS.exists() else {"version": 1, "cells": {}}
        rec = {"source": source, "command": command, "n": len(packing.radii), "compress": settings, "file": str(path),
               **scaling.summary_numbers(summary, parts["vp"]["mean"]), **parts,
               **log_summaries(path, settings["jamming_pressure"])}
        data.setdefault("probes", {})[name] = rec
        scaling.save_records(RECORDS, data)
    return rec


def _probes(data: dict) -> list:
    """Lines of the report's table of probes (docs/fidelity.json "probes")."""
    probes = data.get("probes", {})
    if not probes:
        return []
    lines = ["", "## Probes", "",
             "Runs outside the cells, each from a cell's checkpoint; their records are in docs/fidelity.json "
             "(\"probes\"), with the command that reruns them.", "",
             "| probe | N | from | φ_J | φ at P = 72 | Z at P = 72 | Z at φ_J | MD steps | command |", "|" + "---|" * 9]
    for name, r in sorted(probes.items()):
        at_jamming = r.get("at_jamming", {}).get("z_mechanical")
        lines.append(f"| {name} | {r['n']} | {r['source']} | {_mean_err([r['jamming_packing_fraction']])} "
                     f"| {r['packing_fraction']:.4f} | {r['z_mechanical']:.3f} "
                     f"| {'—' if at_jamming is None else f'{at_jamming:.3f}'} | {r['md_steps']:.3g} | `{r['command']}` |")
    return lines


# Silbert, Soft Matter 6, 2918 (2010), Table I, 2D, as transcribed in a third-party repository (issue 30)
SILBERT_PHI_J = {0.0: 0.843, 0.1: 0.836, 0.2: 0.827, 0.5: 0.801, 1.0: 0.779, 10.0: 0.767}
REPORT = Path("docs/fidelity.md")


def _mean_err(values: list) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.4f} (1)"
    a = np.asarray(values, float)
    return f"{a.mean():.4f} ± {a.std(ddof=1) / np.sqrt(len(a)):.4f} ({len(a)})"


def _cell_samples(key: str, data: dict, scaling_data: dict | None = None) -> list:
    """The per-sample records of a fidelity cell "cell/protocol" or a scaling cell "scaling:cell/protocol"."""
    if key.startswith("scaling:"):
        return list((scaling_data or {}).get(key.removeprefix("scaling:"), {}).get("samples", []))
    return list(data["cells"].get(key, {}).get("samples", {}).values())


def phi_j_figure(data: dict, n: int, families: dict) -> Path:
    """docs/figures/fidelity_phij_n<N>.png: φ_J against μ for each damping family (every sample, and the mean with its
    standard error where there are ≥ 2), beside Silbert's values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(f"docs/figures/fidelity_phij_n{n}.png")
    fig, ax = plt.subplots(figsize=(4.8, 3.6))
    mus = sorted(SILBERT_PHI_J)
    ax.plot(mus[:-1], [SILBERT_PHI_J[m] for m in mus[:-1]], "ks--", label="Silbert 2010, Table I (2D)")
    for c, (fam, name) in enumerate(families.items()):
        labelled = False
        for mu in (0.0, 0.1, 0.5, 1.0):
            rec = _cell_samples(f"n{n}-paper-mu{mu:g}-{fam}/frictional", data)
            phi = [r["jamming_packing_fraction"] for r in rec if r["jamming_packing_fraction"] is not None]
            if not phi:
                continue
            ax.plot([mu] * len(phi), phi, "o", color=f"C{c}", mfc="none", ms=4)
            err = np.std(phi, ddof=1) / np.sqrt(len(phi)) if len(phi) > 1 else 0.0
            ax.errorbar(mu, np.mean(phi), err, fmt="o", color=f"C{c}", ms=6, label=None if labelled else name)
            labelled = True
    ax.set(xlabel="μ", ylabel="φ_J", title=f"paper rung, N = {n}, frictional")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _friction_effect(data: dict, n: int, families: dict) -> list:
    """Lines of a table: Δφ_J = φ_J(μ = 1) − φ_J(μ = 0) of each family recorded at both (± the combined standard
    error where both have ≥ 2 samples), beside Silbert's."""
    rows = []
    for fam, name in families.items():
        rec = {mu: [r for r in _cell_samples(f"n{n}-paper-mu{mu:g}-{fam}/frictional", data)
                    if r["jamming_packing_fraction"] is not None]  # a sample that never jammed has none
               for mu in (0.0, 1.0)}
        if rec[0.0] and rec[1.0]:
            rows.append(f"| {name} | {_mean_err([r['jamming_packing_fraction'] for r in rec[0.0]])} | "
                        f"{_mean_err([r['jamming_packing_fraction'] for r in rec[1.0]])} | "
                        f"{_difference(rec[0.0], rec[1.0], 'jamming_packing_fraction')} | "
                        f"{_difference(rec[0.0], rec[1.0], 'packing_fraction')} |")
    if not rows:
        return []
    return ["How much the friction is felt: φ_J from μ = 0 to μ = 1, and Δ = mean at μ 1 − mean at μ 0 (± the combined "
            "standard error where both have ≥ 2 samples).", "",
            "| model | φ_J, μ = 0 | φ_J, μ = 1 | Δφ_J | Δφ at P = 72 |", "|---|---|---|---|---|",
            f"| Silbert 2010 | {SILBERT_PHI_J[0.0]:.3f} | {SILBERT_PHI_J[1.0]:.3f} | "
            f"{SILBERT_PHI_J[1.0] - SILBERT_PHI_J[0.0]:+.3f} | |", *rows, ""]


SCALING_RECORDS = Path("docs/scaling.json")
# what one change of model, protocol or size does to φ_J and φ at P = 72: (lever, from, to), each a fidelity cell
# "cell/protocol" or a scaling cell "scaling:cell/protocol" (docs/scaling.json, the same model as mu1-visco);
# μ 0 → 1 of each family is the report's friction-effect table (_friction_effect)
LEVERS = (
    ("damping viscoelastic → e 0.3 (μ 1)", "n200-paper-mu1-visco/frictional", "n200-paper-mu1-e0.3/frictional"),
    ("e 0.3 → 0.1 (μ 1)", "n200-paper-mu1-e0.3/frictional", "n200-paper-mu1-e0.1/frictional"),
    ("e 0.3 → 0.7 (μ 1)", "n200-paper-mu1-e0.3/frictional", "n200-paper-mu1-e0.7/frictional"),
    ("e 0.3 → 0.9 (μ 1)", "n200-paper-mu1-e0.3/frictional", "n200-paper-mu1-e0.9/frictional"),
    ("quench until jamming (viscoelastic, μ 1)", "n200-paper-mu1-visco/frictional",
     "n200-paper-mu1-visco-quench/frictional"),
    ("viscous damping 10 until jamming (viscoelastic, μ 1)", "n200-paper-mu1-visco/frictional",
     "n200-paper-mu1-visco-vd10/frictional"),
    ("viscous damping 10, then 1 from the first capped relaxation (viscoelastic, μ 1)",
     "n200-paper-mu1-visco-vd10/frictional", "n200-paper-mu1-visco-vd10c1/frictional"),
    ("viscous damping 10 → 1 until jamming (viscoelastic, μ 1)", "n200-paper-mu1-visco-vd10/frictional",
     "n200-paper-mu1-visco-vd1/frictional"),
    ("γ_t 0 (viscoelastic, μ 1)", "n200-paper-mu1-visco/frictional", "n200-paper-mu1-visco-gt0/frictional"),
    ("k_n 2e5 → 2e4 (viscoelastic, μ 1)", "n200-paper-mu1-visco/frictional", "n200-paper-mu1-visco-kn2e4/frictional"),
    ("k_n 2e5 → 2e6, dt 1e-4 → 3.2e-5 (e 0.3, μ 1)", "n200-paper-mu1-e0.3/frictional",
     "n200-paper-mu1-e0.3-kn2e6/frictional"),
    ("k_n 2e5 → 2e6, dt 1e-4 → 3.2e-5 (e 0.3, μ 1, friction off until jamming)",
     "n200-paper-mu1-e0.3/frictionless-until-jamming", "n200-paper-mu1-e0.3-kn2e6/frictionless-until-jamming"),
    ("N 200 → 400 (viscoelastic, μ 1)", "n200-paper-mu1-visco/frictional", "scaling:n400-paper/frictional"),
    ("rung paper → strain step 1e-4, force tol 1e-6 (N 400)", "scaling:n400-paper/frictional",
     "scaling:n400-r1e-4/frictional"),
    ("rung paper → quick, 3e-4, capped (N 400)", "scaling:n400-paper/frictional", "scaling:n400-r3e-4/frictional"),
    ("friction on → off until jamming (viscoelastic, μ 1)", "n200-paper-mu1-visco/frictional",
     "n200-paper-mu1-visco/frictionless-until-jamming"),
    ("friction on → off until jamming (e 0.3, μ 1)", "n200-paper-mu1-e0.3/frictional",
     "n200-paper-mu1-e0.3/frictionless-until-jamming"),
    ("friction on → off until jamming (paper rung, N 400)", "scaling:n400-paper/frictional",
     "scaling:n400-paper/frictionless-until-jamming"),
)


def _difference(a: list, b: list, field: str) -> str:
    """mean(b) − mean(a) of a per-sample field, ± the combined standard error where both have ≥ 2 samples."""
    a = [r[field] for r in a if r.get(field) is not None]
    b = [r[field] for r in b if r.get(field) is not None]
    if not a or not b:
        return "—"
    d = np.mean(b) - np.mean(a)
    if len(a) > 1 and len(b) > 1:
        err = np.hypot(np.std(a, ddof=1) / np.sqrt(len(a)), np.std(b, ddof=1) / np.sqrt(len(b)))
        return f"{d:+.4f} ± {err:.4f}"
    return f"{d:+.4f}"


def _levers(data: dict) -> list:
    """Lines of the table of what moves φ (LEVERS), for the levers whose two cells both have samples."""
    scaling_data = json.loads(SCALING_RECORDS.read_text())["entries"] if SCALING_RECORDS.exists() else {}
    rows = []
    for name, base, changed in LEVERS:
        a, b = _cell_samples(base, data, scaling_data), _cell_samples(changed, data, scaling_data)
        if a and b:
            rows.append(f"| {name} | {_difference(a, b, 'jamming_packing_fraction')} | "
                        f"{_difference(a, b, 'packing_fraction')} | {len(a)} + {len(b)} |")
    if not rows:
        return []
    return ["", "## What moves φ", "",
            "One change at a time, against the cell it changes (paper rung unless named; frictional protocol unless "
            "named). Δ = mean of the changed cell − mean of the base; ± the combined standard error where both have "
            "≥ 2 samples. The scaling cells (docs/scaling.json) have the viscoelastic γ_n 5e4, μ 1 model.", "",
            "| change | Δφ_J | Δφ at P = 72 | samples (base + changed) |", "|---|---|---|---|", *rows]


def _dilute_phase(entries: list) -> list:
    """Lines of the table of the dilute phase (``gas`` of the records): KE per disk and Z at each φ of GAS_WINDOWS."""
    rows = [(e, r) for e in entries for r in e["samples"].values() if r.get("gas")]
    if not rows:
        return []
    head = " | ".join(f"φ {a:.2f}: KE/N, Z" for a in GAS_WINDOWS)
    lines = ["", "## The dilute phase", "",
             "At the end of each cycle's relaxation (before a quench), median kinetic energy per disk and mean Z over "
             "the cycles with φ in [φ, φ + 0.005), below jamming. The relaxation stops once every |F|, |τ| < 1e-7, "
             "so in a gas it stops when the last collision ends, and the kinetic energy it leaves is carried on.", "",
             f"| cell | sample | φ_J | {head} |", "|" + "---|" * (3 + len(GAS_WINDOWS))]
    for e, r in rows:
        cells = [f"{g['kinetic_energy_per_disk']:.2g}, {g['z']:.3f}" if (g := r["gas"].get(f"{a:.2f}")) else "—"
                 for a in GAS_WINDOWS]
        phi_j = r["jamming_packing_fraction"]
        lines.append(f"| {e['cell']}/{e['protocol']} | {r['index']:03d} | "
                     f"{'—' if phi_j is None else f'{phi_j:.4f}'} | " + " | ".join(cells) + " |")
    return lines


def approach_figure(entries: list) -> Path | None:
    """docs/figures/fidelity_approach.png: the approach to jamming of every frictional sample with an ``approach``
    record: Z, the non-rattler fraction and the kinetic energy per disk against φ, up to its first jammed state,
    coloured by what comes before jamming (NVE as in the seed, a quench, or viscous damping) and μ."""
    rows = [(e, r) for e in entries for r in e["samples"].values()
            if r.get("approach") and e["protocol"] == "frictional"]
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def group(e):
        c = e["compress"]
        before = ("viscous damping until jamming" if c.get("viscous_damping_until_jamming") and c.get("viscous_damping")
                  else "quench until jamming" if c.get("quench_until_jamming") else "NVE until jamming")
        return f"{before}, μ {e['model']['mu']:g}" if before != "NVE until jamming" else f"{before}, every μ and damping"

    colours, labelled = {}, set()
    path = Path("docs/figures/fidelity_approach.png")
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    for e, r in rows:
        a, name = r["approach"], group(e)
        colour = colours.setdefault(name, "0.6" if name.startswith("NVE") else f"C{len(colours)}")
        label = None if name in labelled else name
        labelled.add(name)
        phi = np.asarray(a["packing_fraction"]) + APPROACH_BIN / 2
        axes[0].plot(phi, a["z"], color=colour, lw=1, label=label)
        axes[1].plot(phi, 1.0 - np.asarray(a["rattler_fraction"]), color=colour, lw=1)
        axes[2].semilogy(phi, np.maximum(a["kinetic_energy_per_disk"], 1e-20), color=colour, lw=1)
    axes[0].set(xlabel="φ", ylabel="Z (contacts per disk)")
    axes[1].set(xlabel="φ", ylabel="non-rattler fraction")
    axes[2].set(xlabel="φ", ylabel="kinetic energy per disk")
    axes[0].legend(fontsize=7)
    fig.suptitle("paper rung, frictional protocol: the approach to jamming (end of each relaxation)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def report() -> Path:
    """docs/fidelity.md: φ_J(μ) on the paper's rung for both damping families beside Silbert's values, what moves
    φ, the dilute phase and the cost of a sample, from the records alone (docs/fidelity.json, and docs/scaling.json
    for the levers that compare with its cells)."""
    data = json.loads(RECORDS.read_text()) if RECORDS.exists() else {"cells": {}}
    every_family = {"visco": "viscoelastic, γ_n 5e4", "e0.3": "coeff_restitution, e 0.3",
                    "visco-quench": "viscoelastic, quenched until jamming",
                    "visco-vd10": "viscoelastic, viscous damping 10 until jamming",
                    "visco-vd1": "viscoelastic, viscous damping 1 until jamming",
                    "visco-vd10c1": "viscoelastic, viscous damping 10, then 1 from the first capped relaxation, "
                                    "until jamming"}
    lines = ["# The fidelity campaign: φ_J(μ) on the paper's rung", "",
             "Frictional protocol, the paper's rung (strain step 2e-5, every |F|, |τ| < 1e-7, P = 72), dt 1e-4, "
             "k_n 2e5, the scaling preset's dilute start (φ 0.5, master seed 1). φ_J: the first relaxed state with P > 1e-4. "
             "Mean ± standard error over samples (their number in brackets). The cost is MD steps and wall time of "
             "one sample on one core of a 2-core machine shared with other work (niced). Every number comes from "
             "the per-sample records in `docs/fidelity.json` (`python benchmarks/fidelity_campaign.py report`).", ""]
    for n in sorted({c["n"] for c in CELLS.values()}):
        families = {fam: name for fam, name in every_family.items()  # the columns of the families recorded at N
                    if any(_cell_samples(f"n{n}-paper-mu{mu:g}-{fam}/frictional", data) for mu in SILBERT_PHI_J)}
        rows = []
        for mu in (0.0, 0.1, 0.5, 1.0, 10.0):
            cells = {fam: f"n{n}-paper-mu{mu:g}-{fam}" for fam in families}
            rec = {fam: _cell_samples(f"{cell}/frictional", data) for fam, cell in cells.items()}
            if not any(rec.values()):
                continue
            rows.append([f"{mu:g}", f"{SILBERT_PHI_J[mu]:.3f}"] +
                        [_mean_err([r["jamming_packing_fraction"] for r in rec[f]]) for f in families] +
                        [_mean_err([r["packing_fraction"] for r in rec[f]]) for f in families] +
                        [" / ".join(f"{np.mean([r['md_steps'] for r in rec[f]]):.3g} steps, "
                                    f"{np.mean([r['wall_time_s'] for r in rec[f]]) / 60:.0f} min" if rec[f] else "—"
                                    for f in families)])
        if not rows:
            continue
        names = list(families.values())
        head = (["μ", "Silbert φ_J"] + [f"φ_J, {f}" for f in names] + [f"φ at P = 72, {f}" for f in names] +
                [f"cost of a sample ({' / '.join(families)})"])
        lines += [f"## N = {n}", "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * (3 + 2 * len(names))]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines += ["", f"![φ_J(μ), N = {n}]({phi_j_figure(data, n, families).relative_to('docs')})", ""]
        lines += _friction_effect(data, n, families)
    if not any(line.startswith("## N = ") for line in lines):
        lines.append("No sample recorded yet.")
    entries = sorted(data["cells"].values(), key=lambda e: (e["n"], e["cell"], e["protocol"]))
    lines += _levers(data)
    lines += _dilute_phase(entries)
    if figure := approach_figure(entries):
        lines += ["", "The approach to jamming of every frictional sample whose record has it (bins of φ of width "
                  f"{APPROACH_BIN}, up to the first jammed state): Z, non-rattler fraction and kinetic energy per disk.",
                  "", f"![the approach to jamming]({figure.relative_to('docs')})"]
    costed = [(e, r) for e in entries for r in e["samples"].values() if "regimes" in r]
    if costed:
        lines += ["", "## Where a sample's MD steps go", "",
                  "MD steps per cycle and share of the sample's MD steps, by regime of its log (φ_J: the sample's own). "
                  "Capped: the cycles before the first jammed state whose relaxation stopped at the cap "
                  "(max_relax_steps) instead of the force tolerance, so that the packing was compressed again while "
                  "it still moved, and φ of the first (where recorded).",
                  "", "| cell | sample | " + " | ".join(REGIMES) + " | capped before φ_J |",
                  "|" + "---|" * (3 + len(REGIMES))]
        for e, r in costed:
            total = sum(v["md_steps"] for v in r["regimes"].values())
            cells = [f"{v['md_steps'] / max(v['cycles'], 1):.3g} per cycle ({100 * v['md_steps'] / total:.0f} %)"
                     for v in (r["regimes"][name] for name in REGIMES)]
            if (c := r.get("capped")) is None:
                capped = "—"
            else:
                capped = (f"{c['before_jamming']} of {c['cycles_before_jamming']} cycles at cap "
                          f"{e['compress']['max_relax_steps']:.0e}"
                          + (f", first at φ {c['first_packing_fraction']:.4f}" if c["before_jamming"] else ""))
            lines.append(f"| {e['cell']}/{e['protocol']} | {r['index']:03d} | " + " | ".join(cells) + f" | {capped} |")
    if entries:
        lines += ["", "## Every scanned cell", "",
                  "The calibration targets on this rung: φ = 0.819 (frictional) and 0.846 (friction off until jamming) "
                  "at P = 72 (the paper).", "",
                  "Z: non-rattlers, at P = 72 and at the first jammed state (where recorded).", "",
                  "φ_J, capped states counted: the first state with P above the jamming threshold and fewer than "
                  "half of the disks rattlers, relaxed or stopped at the cap (`jamming_requires_relaxed=False`; "
                  "where recorded).", "",
                  "| cell | protocol | model | protocol change | φ_J | φ_J, capped states counted | φ at P = 72 | Z "
                  "| Z at φ_J | MD steps | wall min |",
                  "|" + "---|" * 11]
        for e in entries:
            rec = list(e["samples"].values())
            change = {k: v for k, v in e["compress"].items() if k in ("viscous_damping", "viscous_damping_until_jamming",
                                                                      "creep_damping", "quench_until_jamming") and v}
            if e["compress"]["dt"] != scaling.DT:
                change["dt"] = e["compress"]["dt"]
            lines.append(f"| {e['cell']} | {e['protocol']} | {json.dumps(e['model'])} | {json.dumps(change) if change else '—'} "
                         f"| {_mean_err([r['jamming_packing_fraction'] for r in rec])} "
                         f"| {_mean_err([r.get('unrelaxed_jamming', {}).get('packing_fraction') for r in rec])} "
                         f"| {_mean_err([r['packing_fraction'] for r in rec])} "
                         f"| {_mean_err([r['z_mechanical'] for r in rec])} "
                         f"| {_mean_err([r.get('at_jamming', {}).get('z_mechanical') for r in rec])} "
                         f"| {np.mean([r['md_steps'] for r in rec]):.3g} | {np.mean([r['wall_time_s'] for r in rec]) / 60:.0f} |")
    lines += _probes(data)
    REPORT.write_text("\n".join(lines) + "\n")
    return REPORT


def commit_records(message: str, retries: int = 10) -> bool:
    """``git commit --only docs/fidelity.json docs/fidelity.md`` (other staged or changed files are left alone),
    retried while another git process holds the index."""
    for _ in range(retries):
        paths = [str(RECORDS), str(REPORT), *map(str, Path("docs/figures").glob("fidelity_*.png"))]
        subprocess.run(["git", "add", *paths], capture_output=True)  # the first time: untracked
        done = subprocess.run(["git", "commit", "-q", "--only", *paths, "-m", message], capture_output=True, text=True)
        if done.returncode == 0:
            return True
        if "nothing to commit" in done.stdout + done.stderr or "no changes" in done.stdout + done.stderr:
            return False
        time.sleep(3)
    print(f"git commit failed: {done.stderr.strip()}", flush=True)
    return False


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run")
    r.add_argument("cell", choices=sorted(CELLS))
    r.add_argument("--samples", type=int, default=2)
    r.add_argument("--protocol", choices=scaling.PROTOCOL_NAMES)
    q = sub.add_parser("queue")
    q.add_argument("cells", nargs="+", choices=sorted(CELLS))
    q.add_argument("--samples", type=int, default=2)
    q.add_argument("--protocol", choices=scaling.PROTOCOL_NAMES)
    q.add_argument("--commit", action="store_true", help="git-commit docs/fidelity.json after every cell")
    w = sub.add_parser("work", help="the PLAN's cells in order, sharing them with other `work` processes")
    w.add_argument("--commit", action="store_true", help="git-commit docs/fidelity.json after every cell")
    sub.add_parser("record")
    sub.add_parser("report")
    sub.add_parser("list")
    sub.add_parser("status", help="the PLAN's progress and every sample in flight")
    pr = sub.add_parser("probe", help="record a finished run outside the cells (docs/fidelity.json \"probes\")")
    pr.add_argument("name")
    pr.add_argument("path", type=Path, help="its result file (.h5)")
    pr.add_argument("--source", required=True, help="what it started from (a cell's checkpoint and its commit)")
    pr.add_argument("--command", required=True, help="the command that reruns it")
    sd = sub.add_parser("seed", help="start a cell's sample from another cell's checkpoint where their runs agree")
    sd.add_argument("cell", choices=sorted(CELLS))
    sd.add_argument("source_cell", choices=sorted(CELLS))
    sd.add_argument("checkpoint", type=Path)
    sd.add_argument("--protocol", choices=scaling.PROTOCOL_NAMES, default="frictional")
    sd.add_argument("--index", type=int, default=0)
    a = ap.parse_args(argv)
    if a.what == "run":
        run(a.cell, a.samples, a.protocol)
    elif a.what == "queue":
        for cell in a.cells:
            run_and_record(cell, a.samples, a.protocol, a.commit)
    elif a.what == "work":
        work(a.commit)
    elif a.what == "report":
        print(report())
    elif a.what == "record":
        record()
    elif a.what == "status":
        print("\n".join(status()))
    elif a.what == "probe":
        rec = record_probe(a.name, a.path, a.source, a.command)
        print(f"{a.name}: φ {rec['packing_fraction']:.4f}, φ_J {rec['jamming_packing_fraction']}")
    elif a.what == "seed":
        print(seed(a.cell, a.source_cell, a.checkpoint, a.protocol, a.index))
    else:
        for cell, c in CELLS.items():
            print(cell, json.dumps(c["model"]))
    return 0


if __name__ == "__main__":
    from jamstress.interrupts import Interrupted

    try:
        sys.exit(main())
    except Interrupted as stop:  # SIGINT / SIGTERM: the running sample checkpointed; rerun the command to resume
        print(f"interrupted by {stop.name}: {stop.detail}; rerun the same command to resume", flush=True)
        sys.exit(stop.exit_status)
