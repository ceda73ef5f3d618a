"""The shear campaign (issue 34): quasi-static pure shear of jammed packings of both compression protocols.

Each sample is one compression with the ensemble machinery (the scaling campaign's calibrated model and its
quick rung, N = 1600 by default: ``runs/shear/n1600/<protocol>/sample_XXX.h5``, resumable), then one
quasi-static shear of its result at constant area (``js.shear``: strain step 1e-4 to γ = 0.1, every
|F|, |τ| < 1e-6 as the quick rung's compression, at most 2e5 MD steps per relaxation;
``sample_XXX.sheared.h5``, checkpointed and resumed bit for bit). Samples run in index order, both protocols
of an index before the next index, so that partial results compare like with like.

``record`` writes each finished sample into ``docs/shear.json``: the compression's summary, the whole shear log
(the stress–strain curve with its plastic drops) and the per-sample analysis of the compressed and of the sheared
packing (sector spectra, V_P, V_τ,sum: ``jamstress.stress.directional_record``), so that every number of
``report`` (docs/shear_results.md and its figures) is recomputable from git alone.

    python benchmarks/shear_campaign.py run --samples 4 [--n 1600] [--commit]   # resumable; records as it goes
    python benchmarks/shear_campaign.py run --first 2 --samples 4               # a second process: samples 2, 3
    python benchmarks/shear_campaign.py record                                 # every finished sample
    python benchmarks/shear_campaign.py report                                 # docs/shear_results.md + figures

Run it below interactive work, as README's scaling section says (setsid + autogroup + nice).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import jamstress as js
from jamstress import scaling
from jamstress.ensemble import ensemble_spec, run_ensembles, sample_paths
from jamstress.h5 import load_metadata, load_model

RUNS = Path("runs/shear")
RECORDS = Path("docs/shear.json")
# the shear: the quick rung's tolerance (a paper-rung relaxation of a P = 72 packing takes ~1e6 MD steps per cycle)
SHEAR = {"strain_step": 1e-4, "max_strain": 0.1, "force_tol": 1e-6, "max_relax_steps": 200_000}
N_SECTORS = 4  # sectors centred on 0, π/4, π/2, 3π/4: k along x (stretched), the diagonals, k along y (compressed)
SECTOR_BINS = 8
LOG_FIELDS = ("strain", "md_steps", "packing_fraction", "pressure", "deviatoric_stress", "shear_stress", "z",
              "sliding_fraction", "energy_drop", "converged")
REPORT = Path("docs/shear_results.md")
FIGURES = (Path("docs/figures/shear_stress_strain.png"), Path("docs/figures/shear_sectors.png"),
           Path("docs/figures/shear_drops.png"))
STATES = ("isotropic", "sheared")
SECTOR_NAMES = ("k ∥ x (stretched)", "diagonal θ = π/4", "k ∥ y (compressed)", "diagonal θ = 3π/4")


def specs(n: int, samples: int) -> list:
    compress = {**scaling.RUNGS[scaling.Q2_RUNG], "dt": scaling.DT, "target_pressure": 72.0}
    return [ensemble_spec(samples=samples, master_seed=scaling.MASTER_SEED, threads=1, checkpoint_interval=300.0,
                          packing={"n": n, "packing_fraction": scaling.START_PACKING_FRACTION},
                          model=scaling.MODEL, compress={**compress, "protocol": p}) for p in scaling.PROTOCOL_NAMES]


def sheared_path(compressed: Path) -> Path:
    return compressed.with_name(compressed.stem + ".sheared.h5")


def shear_sample(compressed: Path) -> Path:
    """Shear one compressed sample (resuming its checkpoint if there is one); returns the sheared file."""
    out = sheared_path(compressed)
    if out.exists():
        return out
    ckpt = Path(f"{out}.ckpt.h5")
    if ckpt.exists():
        result = js.resume_shear(ckpt)
    else:
        model = js.HertzMindlin.from_dict(load_model(compressed))
        dt = load_metadata(compressed)["settings"]["dt"]
        result = js.shear(js.Packing.load(compressed), model, checkpoint=ckpt, dt=dt, **SHEAR)
    result.save(out)
    ckpt.unlink(missing_ok=True)
    return out


def analysis_parameters(n: int) -> dict:
    """The scaling campaign's fixed bins, radii and fit ranges for N disks, and 8 log bins for the sector spectra
    up to the largest complete shell of the sheared box (L_x grows by e^γ)."""
    a = scaling.analysis_parameters(n)
    k_lo, k_hi = a["k_range"]
    edges = np.geomspace(k_lo, k_hi * np.exp(-SHEAR["max_strain"]), SECTOR_BINS + 1)
    return {**a, "n_sectors": N_SECTORS, "sector_edges": [float(e) for e in edges]}


def _listed(a: np.ndarray) -> list:
    return [[None if not np.isfinite(v) else float(v) for v in row] for row in np.asarray(a)]


def packing_contributions(packing, analysis: dict) -> dict:
    """One packing's additive parts of the ensemble analysis: each quantity's sector shell means (B × sectors,
    None where empty) and its V(R) parts (within: the circle variance of this sample per radius; mean: the box
    value, the k = 0 term), for the pressure and the torque density."""
    from jamstress import stress as st

    out = {}
    for q, variance in (("pressure", st.pressure_variance), ("torque", st.torque_variance)):
        sec = st.sector_spectrum(packing, q, n_sectors=analysis["n_sectors"], n_max=analysis["n_max"],
                                 tol=analysis["tol"], k_edges=analysis["sector_edges"])
        v = variance(packing, analysis["radii"], analysis["variance_method"])
        box = st.box_stress(packing)
        mean = -0.5 * float(np.trace(box)) if q == "pressure" else 0.5 * float(box[0, 1] - box[1, 0])
        out[q] = {"sectors": _listed(sec.per_sample[0]), "within": [float(x) for x in v.contributions[0]],
                  "mean": mean}
    return out


def sample_record(compressed: Path, analysis: dict) -> dict:
    """The record of one finished sample: compression numbers, shear summary and log, and the analysis of the
    compressed and of the sheared packing."""
    from jamstress.scaling.records import summary_numbers
    from jamstress.shearing import read_shear_log

    start, sheared_file = js.Packing.load(compressed), sheared_path(compressed)
    sheared = js.Packing.load(sheared_file)
    ens = start.metadata["ensemble"]
    log = read_shear_log(sheared_file)
    return {"index": int(ens["index"]), "seed": int(ens["seed"]), "git_commit": ens.get("git_commit", "unknown"),
            "compression": summary_numbers(start.metadata["compression"], float(js.stress.pressure(start))),
            "shear": {k: v for k, v in sheared.metadata["shear"].items() if k != "box"},
            "shear_log": {name: [bool(x) if name == "converged" else float(f"{x:.9g}") for x in log[name]]
                          for name in LOG_FIELDS},  # 9 significant digits: the curves, not the bits
            "isotropic": packing_contributions(start, analysis), "sheared": packing_contributions(sheared, analysis)}


def record(n: int = 1600, *, then=None) -> None:
    """Every finished, not yet recorded sample of runs/shear/n<N> into docs/shear.json (atomic), under a lock that
    two campaign processes share; ``then`` (e.g. the report and its commit) runs under the same lock."""
    with open(RECORDS.with_name(f".{RECORDS.name}.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        _record_unlocked(n)
        if then is not None:
            then()


def _record_unlocked(n: int) -> None:
    data = json.loads(RECORDS.read_text()) if RECORDS.exists() else {"version": 1, "cells": {}}
    for spec in specs(n, 1):
        key = f"n{n}/{spec.protocol}"
        found = sorted(path for part in (f"n{n}", f"n{n}-from*")  # every part (``run --first``)
                       for path in RUNS.glob(f"{part}/{spec.protocol}/sample_*.sheared.h5"))
        if not found:
            continue
        entry = data["cells"].setdefault(key, {
            "n": n, "protocol": spec.protocol, "model": spec.model.model_dump(mode="json"),
            "compress": spec.compress.model_dump(mode="json"), "packing": spec.packing.model_dump(mode="json"),
            "master_seed": spec.master_seed, "shear": SHEAR, "analysis": analysis_parameters(n),
            "command": f"python benchmarks/shear_campaign.py run --n {n}", "samples": {}})
        for path in found:
            compressed = path.with_name(path.name.replace(".sheared.h5", ".h5"))
            index = int(compressed.stem.split("_")[1])
            if str(index) not in entry["samples"]:
                entry["samples"][str(index)] = sample_record(compressed, entry["analysis"])
                print(f"recorded {key}/{index:03d}", flush=True)
    tmp = RECORDS.with_name(f".{RECORDS.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, separators=(",", ":"), allow_nan=False) + "\n")  # compact: ~1000 log rows a sample
    os.replace(tmp, RECORDS)


def replace_row(path: Path, row: dict, key) -> None:
    """Write ``row`` into the JSON-lines file ``path`` (atomically) in place of the rows with the same ``key(row)``:
    a rerun replaces its row (the side runs' records, docs/shear_walled.jsonl and docs/shear_photoelastic.jsonl)."""
    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in [*(r for r in rows if key(r) != key(row)), row]))
    tmp.replace(path)


def commit_records(message: str, retries: int = 10) -> None:
    """git commit docs/shear.json, the report and its figures only (other changes are left alone), retried while
    another git process (the other campaign process, a fidelity queue) holds the index."""
    paths = [str(p) for p in (RECORDS, REPORT, *FIGURES) if p.exists()]
    for _ in range(retries):
        subprocess.run(["git", "add", *paths], capture_output=True)
        done = subprocess.run(["git", "commit", "-q", "--only", *paths, "-m", message], capture_output=True, text=True)
        if done.returncode == 0 or "nothing" in done.stdout + done.stderr or "no changes" in done.stdout + done.stderr:
            return
        time.sleep(3)
    print(f"git commit failed: {done.stderr.strip()}", flush=True)


def ensemble(entry: dict, state: str) -> dict:
    """The ensemble analysis of one cell's ``state`` ("isotropic" | "sheared") from its records alone: sector spectra
    (SectorSpectrum, S/⟨P⟩²), V(R) of the pressure and torque (Variance, window averages) and the exponents."""
    from jamstress import stress as st

    a = entry["analysis"]
    rec = [entry["samples"][k] for k in sorted(entry["samples"], key=int)]
    P = np.array([r[state]["pressure"]["mean"] for r in rec])
    edges, R = np.asarray(a["sector_edges"]), np.asarray(a["radii"])
    out = {"n_samples": len(rec), "pressure": P.mean()}
    for q in ("pressure", "torque"):
        per = np.array([[[np.nan if v is None else v for v in row] for row in r[state][q]["sectors"]] for r in rec])
        per = per / P.mean() ** 2
        S, err = st.combine_sector_samples(per)
        sec = st.SectorSpectrum(k=np.sqrt(edges[:-1] * edges[1:]), k_lo=edges[:-1], k_hi=edges[1:],
                                theta=np.arange(a["n_sectors"]) * np.pi / a["n_sectors"], S=S, stderr=err,
                                counts=np.zeros(S.shape, np.int64), per_sample=per, quantity=q, error_kind="samples")
        V, Verr, contrib, offsets = st.combine_samples([r[state][q]["within"] for r in rec],
                                                       [r[state][q]["mean"] for r in rec])
        average = st.Variance(R=R, V=V, stderr=Verr, truncation=np.zeros(R.size), n_samples=len(rec),
                              method=a["variance_method"], error_kind="samples", quantity=q, contributions=contrib,
                              offsets=offsets)
        summed = average.window_sums()
        out[q] = {"sectors": sec, "nu": _fitted(st.fit_sector_exponents, sec, a["nu_range"]) or (None,) * sec.theta.size,
                  "variance": average, "summed": summed, "eta": _fitted(st.fit_eta, average, a["eta_range"]),
                  "growth": _fitted(st.fit_growth, summed, a["eta_range"])}
    return out


def _fitted(fit, *args):
    """``fit(*args)``, or None where the fit range holds too few points (small N)."""
    from jamstress import JamstressError

    try:
        return fit(*args)
    except JamstressError:
        return None


def _exp(e) -> str:
    return "—" if e is None else f"{e.value:.2f} ± {e.err:.2f}"


def report() -> Path:
    """docs/shear_results.md and its two figures from docs/shear.json alone."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    data = json.loads(RECORDS.read_text()) if RECORDS.exists() else {"cells": {}}
    cells = sorted(data["cells"].values(), key=lambda e: (e["n"], e["protocol"]))
    lines = ["# Quasi-static pure shear: stress–strain, direction-resolved spectra, the window-torque law", "",
             "Written by `python benchmarks/shear_campaign.py report` from the per-sample records in `docs/shear.json` "
             "alone (the protocol: docs/shear.md). Each sample is compressed with the scaling campaign's calibrated "
             "model (μ 1, γ_n 5e4, k_n 2e5, dt 1e-4) on its quick rung (strain step 3e-4, P = 72), then sheared at "
             f"constant area by ε = {SHEAR['strain_step']:g} per cycle to γ = {SHEAR['max_strain']:g}, every cycle "
             f"relaxed until |F|, |τ| < {SHEAR['force_tol']:g} (at most {SHEAR['max_relax_steps']:.0e} MD steps). "
             "x is stretched, y compressed; the deviatoric stress is (σ_xx − σ_yy)/2 of the tension-positive σ̄.", ""]
    if not cells:
        REPORT.write_text("\n".join(lines + ["No sample recorded yet."]) + "\n")
        return REPORT
    lines += ["## Stress–strain", "", f"![stress–strain]({FIGURES[0].relative_to('docs')})", "",
              "| N | protocol | samples | P at γ = 0 | P at the end | (σxx − σyy)/2 at the end | Z start → end | "
              "largest energy drop | unconverged cycles | MD steps | shear wall min |",
              "|" + "---|" * 11]
    for e in cells:
        rec = list(e["samples"].values())
        logs = [r["shear_log"] for r in rec]
        m = lambda xs: f"{np.mean(xs):.4g} ± {np.std(xs, ddof=1) / np.sqrt(len(xs)):.2g}" if len(xs) > 1 else f"{xs[0]:.4g}"  # noqa: E731
        lines.append(f"| {e['n']} | {e['protocol']} | {len(rec)} | {m([lg['pressure'][0] for lg in logs])} | "
                     f"{m([lg['pressure'][-1] for lg in logs])} | {m([lg['deviatoric_stress'][-1] for lg in logs])} | "
                     f"{m([lg['z'][0] for lg in logs])} → {m([lg['z'][-1] for lg in logs])} | "
                     f"{m([r['shear']['largest_energy_drop'] for r in rec])} | "
                     f"{m([r['shear']['unconverged_cycles'] for r in rec])} | {m([r['shear']['md_steps'] for r in rec])} | "
                     f"{m([r['shear']['wall_time_s'] / 60 for r in rec])} |")
    fig, ax = plt.subplots(3, len(cells), figsize=(5 * len(cells), 9), sharex=True, squeeze=False)
    for c, e in enumerate(cells):
        for r in e["samples"].values():
            lg = r["shear_log"]
            ax[0, c].plot(lg["strain"], lg["pressure"], lw=0.8)
            ax[1, c].plot(lg["strain"], lg["deviatoric_stress"], lw=0.8)
            released = np.asarray(lg["energy_drop"][1:])
            ax[2, c].semilogy(np.asarray(lg["strain"][1:])[released > 0], released[released > 0], ".", ms=1.5)
        ax[0, c].set_title(f"N = {e['n']}, {e['protocol']}")
        ax[0, c].set_ylabel("P")
        ax[1, c].set_ylabel("(σxx − σyy)/2")
        ax[2, c].set_ylabel("energy released per cycle (> 0)")
        ax[2, c].set_xlabel("strain γ")
    fig.tight_layout()
    fig.savefig(FIGURES[0], dpi=110)
    plt.close(fig)
    lines += ["", "## Exponents, isotropic against sheared", "",
              "Window averages over disks of radius R: V_P(R) ∝ R^−η. Window sums: V_X,sum(R) = (πR²)² V_X(R) ∝ R^a "
              "(the window-torque law predicts a_τ = d − 1 = 1: each disk's net torque vanishes, so only the contacts "
              "cut by the window's boundary contribute). Sector spectra S_X(k, θ)/⟨P⟩² ∝ k^−ν over "
              "the lowest k-bins (k ≤ 2π/(4 d̄)); ν_τ < 0 means the torque is hyperuniform in that sector. Errors: "
              "jackknife over samples from 3 samples on, else the fit's. Fit ranges: the scaling campaign's.", "",
              "| N | protocol | state | samples | η_P | a_P,sum | a_τ,sum | " +
              " | ".join(f"ν_P {name}" for name in SECTOR_NAMES) + " | " +
              " | ".join(f"ν_τ {name}" for name in SECTOR_NAMES) + " |", "|" + "---|" * (7 + 2 * N_SECTORS)]
    ensembles = {}
    for e in cells:
        for state in STATES:
            ens = ensemble(e, state)
            ensembles[(e["protocol"], state)] = ens
            lines.append(f"| {e['n']} | {e['protocol']} | {state} | {ens['n_samples']} | {_exp(ens['pressure']['eta'])} | "
                         f"{_exp(ens['pressure']['growth'])} | {_exp(ens['torque']['growth'])} | " +
                         " | ".join(_exp(x) for x in ens["pressure"]["nu"]) + " | " +
                         " | ".join(_exp(x) for x in ens["torque"]["nu"]) + " |")
    fig, ax = plt.subplots(2, 2 * len(cells), figsize=(4.5 * 2 * len(cells), 8), squeeze=False)
    for c, e in enumerate(cells):
        for s, state in enumerate(STATES):
            ens = ensembles[(e["protocol"], state)]
            for row, q in enumerate(("pressure", "torque")):
                sec = ens[q]["sectors"]
                axis = ax[row, 2 * c + s]
                for a, name in enumerate(SECTOR_NAMES):
                    axis.errorbar(sec.k, sec.S[:, a], sec.stderr[:, a], marker="o", ms=3, lw=1, label=name)
                axis.set_xscale("log")
                axis.set_yscale("log")
                axis.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
                axis.set_title(f"{e['protocol']}, {state}", fontsize=9)
                axis.set_xlabel("k")
                axis.set_ylabel("S_P(k, θ)/⟨P⟩²" if q == "pressure" else "S_τ(k, θ)/⟨P⟩²")
    ax[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(FIGURES[1], dpi=110)
    plt.close(fig)
    lines += ["", "## Direction-resolved spectra", "", f"![sector spectra]({FIGURES[1].relative_to('docs')})", ""]
    lines += plastic_events(cells, plt)
    REPORT.write_text("\n".join(lines) + "\n")
    return REPORT


def plastic_events(cells: list, plt) -> list:
    """The stress drops of the shear logs (cycles whose (σxx − σyy)/2 falls, in units of the sample's mean P):
    their number per unit strain, the largest, and their size distribution (figure); the report's lines."""
    lines = ["## Plastic events", "",
             "A stress drop is a cycle whose deviatoric stress (σxx − σyy)/2 falls; its size is the fall over the "
             "sample's mean pressure. Counted over γ > 0.02, past the initial loading.", "",
             "| N | protocol | drops per unit strain | median size | largest | drops above 0.01 ⟨P⟩ per unit strain |",
             "|" + "---|" * 6]
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for e in cells:
        sizes, strain = [], 0.0
        for r in e["samples"].values():
            lg = r["shear_log"]
            g, dev = np.asarray(lg["strain"]), np.asarray(lg["deviatoric_stress"])
            fall = -np.diff(dev) / np.mean(lg["pressure"])
            past = g[1:] > 0.02
            sizes += list(fall[past & (fall > 0)])
            strain += g[-1] - 0.02
        sizes = np.asarray(sizes)
        if sizes.size == 0:
            continue
        lines.append(f"| {e['n']} | {e['protocol']} | {sizes.size / strain:.3g} | {np.median(sizes):.3g} | "
                     f"{sizes.max():.3g} | {np.sum(sizes > 0.01) / strain:.3g} |")
        edges = np.geomspace(max(sizes.min(), 1e-6), sizes.max() * 1.0001, 25)
        counts, _ = np.histogram(sizes, edges)
        seen = counts > 0
        ax.loglog(np.sqrt(edges[:-1] * edges[1:])[seen], (counts / np.diff(edges) / strain)[seen], "o-", ms=3,
                  label=f"N = {e['n']}, {e['protocol']}")
    ax.set(xlabel="stress drop / ⟨P⟩", ylabel="drops per unit strain and unit size")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(FIGURES[2], dpi=110)
    plt.close(fig)
    return lines + ["", f"![stress drops]({FIGURES[2].relative_to('docs')})", ""]


def recorded(n: int) -> set:
    """(protocol, index) of every sample of N disks that docs/shear.json already holds."""
    data = json.loads(RECORDS.read_text()) if RECORDS.exists() else {"cells": {}}
    return {(e["protocol"], int(i)) for e in data["cells"].values() if e["n"] == n for i in e["samples"]}


def run(n: int, samples: int, commit: bool, first: int = 0) -> None:
    """Compress and shear samples first … samples − 1 of both protocols, index by index; the recorded ones are
    skipped, so that a fresh machine (its runs/ gone) goes on where the records end. ``first`` > 0 runs in its own
    directory (runs/shear/n<N>-from<first>), so that two processes can share a campaign (the sample seeds are the
    ensemble's, whatever the directory)."""
    outdir = RUNS / (f"n{n}" if first == 0 else f"n{n}-from{first}")
    done = recorded(n)
    for index in range(first, samples):
        todo = [p for p in scaling.PROTOCOL_NAMES if (p, index) not in done]
        if not todo:
            continue
        run_ensembles(specs(n, index + 1), outdir, workers=1, first=index, skip=frozenset(done))
        for protocol in todo:
            t = time.time()
            out = shear_sample(sample_paths(outdir, protocol, index)["file"])
            print(f"sheared {out} ({time.time() - t:.0f} s)", flush=True)
        if commit:
            record(n, then=lambda: (report(), commit_records(f"docs/shear.json: record n{n} sample {index}")))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run")
    r.add_argument("--n", type=int, default=1600)
    r.add_argument("--samples", type=int, default=4)
    r.add_argument("--first", type=int, default=0, help="the first sample index (a second process: its own directory)")
    r.add_argument("--commit", action="store_true", help="record and git-commit after every sample index")
    rec = sub.add_parser("record")
    rec.add_argument("--n", type=int, default=1600)
    sub.add_parser("report")
    a = ap.parse_args(argv)
    if a.what == "run":
        run(a.n, a.samples, a.commit, a.first)
    elif a.what == "record":
        record(a.n)
    else:
        print(report())
    return 0


if __name__ == "__main__":
    sys.exit(main())
