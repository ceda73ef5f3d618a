"""The scaling campaign (``jamstress reproduce --preset scaling``): protocol convergence at N = 400 (Q1)
and the size ladder N = 1600 … 16000 (Q2), as resumable ensembles whose per-sample results are kept
as data (``docs/scaling.json``), so that every ensemble number can be recomputed without the packings.

A *cell* is one N and one protocol rung (strain step, relaxation cap, force tolerance), run for both
protocols with the same master seed (sample i of both starts from the same dilute packing). Cells
(``CELLS``) and the order and sample counts in which the campaign runs them (``PLAN``) are fixed
here; ``run_campaign`` runs them one after another on the ensemble machinery
(``jamstress.ensemble``: manifest, checkpoints, resumable samples), one ensemble directory per cell
under ``runs/<cell>``; processes may run different cells (``--cell``) into the same ``out`` and records file at
once (``records_lock``). ``record`` reads every finished sample file of a cell and writes its record
(one entry per cell and protocol) into the records file, atomically:

- per entry: protocol, N, the model, the compress settings (strain step, relaxation cap, force
  tolerance, dt …), the dilute start, master seed, the exact command, and the analysis parameters
  that make per-sample contributions additive: fixed log k-bin edges and radii per N (from the
  disks' area at φ 0.78 / 0.87, not from the samples), n_max, tol, ν and η fit ranges;
- per sample: index, seed, φ, φ_J, P, Z, Z (non-rattlers), MD steps, cycles, wall time, relaxed
  flag, the jamstress git commit that produced it, its S_P shell mean, mode count and mean |k|
  per k-bin (``sp``), and its within-sample variance of the circle-averaged pressure per radius
  together with its box pressure (``vp``: V_P's contribution is within + (P_s − ⟨P⟩)²);
- ``ensemble``: computed from the sample records alone by ``ensemble_from_records`` (S_P and V_P
  with errors over samples, S_P/⟨P⟩², ν and η with jackknife errors over samples when there are
  ≥ 3, means ± standard errors of φ, φ_J, Z, P, MD steps).

Analysis conventions are those of ``jamstress.analysis.analyze`` (16 log bins, n_max 64, tol
1e-10, Fourier V_P, ν over k ≤ 2π/(4 d̄), η over 2 d̄ ≤ R ≤ L/4), except that bin edges and radii are
fixed per N instead of taken from the ensemble's boxes. ``write_report`` turns the records alone
into ``scaling.md`` and the two figures.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .analysis import DEFAULTS as ANALYSIS_DEFAULTS
from .config import PackingConfig
from .errors import JamstressError, fail
from .report import PAPER
from .reproduce import PRESETS

RECORDS_VERSION = 1
# commit(paths, message): what records the samples in version control (the CLI passes a git commit)
Committer = Callable[[list, str], None]
PROTOCOL_NAMES = ("frictional", "frictionless-until-jamming")
MASTER_SEED = 1
START_PACKING_FRACTION = 0.5
JACKKNIFE_MIN_SAMPLES = 3  # fewer samples: ν carries its fit error
# the calibrated model of docs/calibration.md (kn and the rest at the library defaults)
MODEL = {"mu": 1.0, "gamma_n": 5e4}
DT = 1e-4
# protocol rungs: the quick preset's finite-rate protocol, an intermediate one, the paper's
RUNGS = {
    "r3e-4": {k: v for k, v in PRESETS["quick"]["compress"].items() if k != "target_pressure"},  # the quick preset's
    "r1e-4": {"strain_step": 1e-4, "max_relax_steps": 200_000, "force_tol": 1e-6,
              "final_relax_steps": 2_000_000, "jamming_requires_relaxed": False},
    "paper": {"strain_step": 2e-5, "max_relax_steps": 2_000_000, "force_tol": 1e-7,
              "final_relax_steps": None, "jamming_requires_relaxed": True},
}
# the size ladder's rung: the quick protocol, which the issue prescribes until Q1 shows a cheaper equivalent one
Q2_RUNG = "r3e-4"
CELLS = {f"n{n}-{rung}": {"n": n, "rung": rung, "question": "Q1" if n <= 800 else "Q2"}
         for n, rungs in ((400, RUNGS), (800, RUNGS), (1600, (Q2_RUNG,)), (3200, (Q2_RUNG,)),
                          (6400, (Q2_RUNG,)), (16000, (Q2_RUNG,)))
         for rung in rungs}
# the campaign's order: (cell, samples per protocol); a cell listed twice grows on its second visit
# n16000 gets JACKKNIFE_MIN_SAMPLES (the issue asks for at least 2): the fewest whose ν, η errors enter the trend
PLAN = [("n400-r3e-4", 4), ("n400-r1e-4", 4), ("n400-paper", 2), ("n1600-r3e-4", 8), ("n3200-r3e-4", 8),
        ("n6400-r3e-4", 8), ("n16000-r3e-4", JACKKNIFE_MIN_SAMPLES), ("n400-r3e-4", 8), ("n400-r1e-4", 8)]
# the analysis defaults, and the φ range of the packing-fraction figure
ANALYSIS = {**{k: ANALYSIS_DEFAULTS[k] for k in ("n_bins", "n_max", "tol", "n_radii")},
            "phi_low": 0.78, "phi_high": 0.87}
RADII = PackingConfig().radii  # the dilute start's two radii, half of each


def _num(x: float) -> str:
    """A constant as the docs write it: 1, 0.5, 5e4, 1e-4."""
    plain = f"{x:g}"
    return plain if len(plain) <= 4 else f"{x:.0e}".replace("e+0", "e").replace("e-0", "e-")


def _model():
    """The campaign's HertzMindlin (MODEL over the library defaults)."""
    from .model import HertzMindlin

    return HertzMindlin(**MODEL)


def _cell(cell: str) -> dict:
    if cell not in CELLS:
        raise fail("cell", cell, f"expected one of {', '.join(CELLS)}")
    return CELLS[cell]


def cell_command(cell: str, out: str = "runs/scaling", protocol: str | None = None,
                 sample_range: tuple[int, int] | None = None) -> str:
    """The command that runs (or resumes) ``cell`` (or one protocol and sample range of it)."""
    cmd = f"jamstress reproduce --preset scaling --cell {cell} --out {out}"
    if protocol is not None:
        cmd += f" --protocol {protocol}"
    if sample_range is not None:
        cmd += f" --sample-range {sample_range[0]}:{sample_range[1]}"
    return cmd


def cell_specs(cell: str, samples: int, threads: int = 1, checkpoint_interval: float = 300.0) -> list:
    """EnsembleSpecs (one per protocol) of ``cell`` with ``samples`` samples each."""
    from .ensemble import ensemble_spec

    c = _cell(cell)
    compress = {**RUNGS[c["rung"]], "dt": DT, "target_pressure": 72.0}
    return [ensemble_spec(samples=samples, master_seed=MASTER_SEED, threads=threads,
                          checkpoint_interval=checkpoint_interval,
                          packing={"n": c["n"], "packing_fraction": START_PACKING_FRACTION},
                          model=MODEL, compress={**compress, "protocol": proto})
            for proto in PROTOCOL_NAMES]


def analysis_parameters(n: int) -> dict:
    """Fixed k-bin edges, radii and fit ranges for N disks (the campaign's bidisperse 50:50 start).

    L_low/L_high: box sides at φ 0.87 / 0.78. Edges: 16 log bins from 2π/L_high to the largest complete
    shell 2π n_max/L_low (as ``analyze``); radii: 8 from one mean diameter to L_low/4."""
    a = ANALYSIS
    counts = np.floor(np.array([0.5, 0.5]) * n + 0.5)
    counts[-1] = n - counts[0]
    area = math.pi * float(np.sum(counts * np.square(RADII)))
    dbar = 2.0 * float(np.sum(counts * RADII)) / n
    l_small, l_big = math.sqrt(area / a["phi_high"]), math.sqrt(area / a["phi_low"])
    k_lo, k_hi = 2 * math.pi / l_big, 2 * math.pi * a["n_max"] / l_small
    edges = np.geomspace(k_lo * (1 - 1e-9), k_hi * (1 + 1e-9), a["n_bins"] + 1)
    return {"n_bins": a["n_bins"], "n_max": a["n_max"], "tol": a["tol"], "k_range": [k_lo, k_hi],
            "k_edges": [float(e) for e in edges],
            "radii": [float(r) for r in np.geomspace(dbar, l_small / 4, a["n_radii"])],
            "variance_method": "fourier", "nu_range": [0.0, 2 * math.pi / (4 * dbar)],
            "eta_range": [2 * dbar, l_small / 4], "mean_diameter": dbar}


# ---------------------------------------------------------------------------- per-sample records
def sample_contributions(packing, analysis: dict) -> dict:
    """One packing's additive parts of the ensemble S_P and V_P on the fixed bins and radii of ``analysis``.

    sp: S (shell mean of A|P_k|², None where the bin has no mode), counts (modes, ±k both), k (their
    mean |k|), one entry per k-bin; vp: within (⟨(X − ⟨X⟩_s)²⟩ over the circles of this sample, per
    radius) and mean (its box pressure, the k = 0 term)."""
    from . import stress as st

    sp = st.pressure_spectrum(packing, n_bins=analysis["n_bins"], n_max=analysis["n_max"], tol=analysis["tol"],
                              k_range=tuple(analysis["k_range"]))
    edges = np.asarray(analysis["k_edges"])
    nb = edges.size - 1
    S, counts, kmean = [None] * nb, [0] * nb, [None] * nb
    for k, s, c in zip(sp.k, sp.S, sp.counts):
        b = int(np.clip(np.searchsorted(edges, k, side="right") - 1, 0, nb - 1))
        S[b], counts[b], kmean[b] = float(s), int(c), float(k)
    vp = st.pressure_variance(packing, analysis["radii"], analysis["variance_method"])
    return {"sp": {"S": S, "counts": counts, "k": kmean},
            "vp": {"within": [float(v) for v in vp.contributions[0]], "mean": float(st.pressure(packing))}}


def sample_record(path, analysis: dict) -> dict:
    """The record of one finished sample file: its summary numbers and ``sample_contributions``."""
    from .packing import Packing

    pk = Packing.load(path)
    summary = pk.metadata.get("compression", {})
    ens = pk.metadata.get("ensemble", {})
    if not summary or not ens:
        raise JamstressError(f"{path}: not an ensemble sample (no compression/ensemble metadata)")
    parts = sample_contributions(pk, analysis)
    return {"index": int(ens["index"]), "seed": int(ens["seed"]), "file": str(path),
            "git_commit": ens.get("git_commit", "unknown"), **summary_numbers(summary, parts["vp"]["mean"]), **parts}


def summary_numbers(summary: dict, pressure: float) -> dict:
    """A sample record's numbers from its compression summary (``pressure``: the record's, from the packing)."""
    jam = summary.get("jamming") or {}
    return {"packing_fraction": float(summary["packing_fraction"]),
            "jamming_packing_fraction": None if jam.get("packing_fraction") is None else float(jam["packing_fraction"]),
            "pressure": pressure, "z": float(summary["z"]), "z_mechanical": float(summary["z_mechanical"]),
            "md_steps": int(summary["md_steps"]), "cycles": int(summary["cycles"]),
            "wall_time_s": float(summary["wall_time_s"]), "relaxed": bool(summary["relaxed"])}


# ---------------------------------------------------------------------------- ensemble numbers
def _mean_err(values) -> list:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return [None, None]
    return [float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else None]


def _nan_to_none(a) -> list:
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, dtype=float)]


def _spectrum_arrays(samples: list, nb: int):
    S = np.array([[np.nan if x is None else x for x in s["sp"]["S"]] for s in samples], dtype=float).reshape(-1, nb)
    C = np.array([s["sp"]["counts"] for s in samples], dtype=float).reshape(-1, nb)
    K = np.array([[0.0 if x is None else x for x in s["sp"]["k"]] for s in samples], dtype=float).reshape(-1, nb)
    return S, C, K


def _shell_mean(S: np.ndarray):
    """Mean over samples with modes in the bin and its standard error (ddof 1), as ``pressure_spectrum``."""
    fin = np.isfinite(S)
    nvalid = fin.sum(axis=0)
    mean = np.where(nvalid > 0, np.where(fin, S, 0.0).sum(axis=0) / np.maximum(nvalid, 1), np.nan)
    err = np.full(S.shape[1], np.nan)
    for b in range(S.shape[1]):
        if nvalid[b] >= 2:
            err[b] = np.std(S[fin[:, b], b], ddof=1) / math.sqrt(nvalid[b])
    return mean, err


def _jackknife(values: np.ndarray) -> float:
    s = values.size
    return float(math.sqrt((s - 1) / s * np.sum((values - values.mean()) ** 2)))


def ensemble_from_records(entry: dict) -> dict:
    """Every ensemble number of one cell entry, from its sample records and analysis parameters alone."""
    return _ensemble(entry)[0]


def leave_one_out_exponents(entry: dict) -> dict:
    """The jackknife's leave-one-out ν and η of one cell entry: ``indices`` (sample indices, ascending) and
    ``nu``, ``eta`` (arrays, the exponent without the sample of that index; None where the error is not a
    jackknife), the same fits and weights as ``ensemble_from_records``."""
    out, loo = _ensemble(entry)
    return {"indices": out["indices"], **loo}


def _ensemble(entry: dict) -> tuple[dict, dict]:
    """``ensemble_from_records``'s numbers and the leave-one-out ν and η behind its jackknife errors."""
    from . import stress as st

    samples = sorted(entry["samples"], key=lambda s: s["index"])
    a = entry["analysis"]
    nb = len(a["k_edges"]) - 1
    out = {"n_samples": len(samples), "indices": [s["index"] for s in samples],
           "relaxed_samples": sum(1 for s in samples if s["relaxed"])}
    loo = {"nu": None, "eta": None}
    for name in ("packing_fraction", "jamming_packing_fraction", "pressure", "z", "z_mechanical", "md_steps",
                 "wall_time_s"):
        out[name] = _mean_err([s[name] for s in samples])
    if not samples:
        return out, loo
    P = np.array([s["pressure"] for s in samples])
    P2 = float(P.mean()) ** 2
    # S_P: per-sample shell means, averaged with equal weight per sample
    S, C, K = _spectrum_arrays(samples, nb)
    mean, err = _shell_mean(S)
    counts = C.sum(axis=0)
    keep = counts > 0
    kbar = (K * C).sum(axis=0) / np.maximum(counts, 1)
    k, Sk, Se = kbar[keep], mean[keep], err[keep]
    out["sp"] = {"k": _nan_to_none(k), "k_lo": _nan_to_none(np.asarray(a["k_edges"][:-1])[keep]),
                 "k_hi": _nan_to_none(np.asarray(a["k_edges"][1:])[keep]), "counts": [int(c) for c in counts[keep]],
                 "S": _nan_to_none(Sk), "S_err": _nan_to_none(Se), "S_over_P2": _nan_to_none(Sk / P2),
                 "S_over_P2_err": _nan_to_none(Se / P2)}
    # ν: fit of the ensemble S_P; error: jackknife over samples (at least JACKKNIFE_MIN_SAMPLES), else the fit's
    yerr = Se if np.any(np.isfinite(Se)) else None
    out["nu"] = out["nu_err"] = None
    out["nu_error_kind"] = ""
    try:
        f = st.fit_exponent(k, Sk, yerr, tuple(a["nu_range"]))
        out["nu"], out["nu_err"], out["nu_error_kind"] = -f.slope, f.slope_err, "fit"
        if len(samples) >= JACKKNIFE_MIN_SAMPLES:
            slopes = []
            for s in range(len(samples)):
                m, _ = _shell_mean(np.delete(S, s, axis=0))
                slopes.append(st.fit_exponent(k, m[keep], yerr, tuple(a["nu_range"])).slope)
            loo["nu"] = -np.array(slopes)
            out["nu_err"], out["nu_error_kind"] = _jackknife(loo["nu"]), "jackknife"
    except JamstressError as exc:
        out["nu_note"] = str(exc)
    # V_P: within-sample variances plus the sample-to-sample spread of the box pressure
    R = np.asarray(a["radii"])
    within = np.array([s["vp"]["within"] for s in samples], dtype=float).reshape(-1, R.size)
    V, Ve, contrib, offsets = st.combine_samples(within, np.array([s["vp"]["mean"] for s in samples]))
    out["vp"] = {"R": _nan_to_none(R), "V": _nan_to_none(V), "V_err": _nan_to_none(Ve),
                 "V_over_P2": _nan_to_none(V / P2), "V_over_P2_err": _nan_to_none(Ve / P2)}
    out["eta"] = out["eta_err"] = None
    out["eta_error_kind"] = ""
    if len(samples) >= 2:
        var = st.Variance(R=R, V=V, stderr=Ve, truncation=np.zeros(R.size), n_samples=len(samples),
                          method=a["variance_method"], error_kind="samples", quantity="pressure",
                          contributions=contrib, offsets=offsets)
        try:
            e = st.fit_eta(var, tuple(a["eta_range"]))
            out["eta"], out["eta_err"], out["eta_error_kind"] = e.value, e.err, e.error_kind
            if e.leave_one_out:
                loo["eta"] = np.array(e.leave_one_out)
        except JamstressError as exc:
            out["eta_note"] = str(exc)
    return out, loo


# ---------------------------------------------------------------------------- the records file
def load_records(path) -> dict:
    path = Path(path)
    if not path.exists():
        return {"version": RECORDS_VERSION, "entries": {}}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise JamstressError(f"{path}: not valid JSON ({exc})") from None
    if data.get("version") != RECORDS_VERSION:
        raise fail(f"{path}: version", data.get("version"), f"expected {RECORDS_VERSION}")
    return data


def save_records(path, data: dict) -> None:
    """Write the records atomically (temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    os.replace(tmp, path)


@contextlib.contextmanager
def records_lock(path):
    """Hold an exclusive lock on the records file ``path`` (a ``.<name>.lock`` file beside it, ``flock``) while
    reading, changing, reporting and committing it, so that campaign processes running different cells into the
    same records file never lose each other's samples."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(f".{path.name}.lock"), "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)  # released when the handle closes
        yield


def entry_key(cell: str, protocol: str) -> str:
    return f"{cell}/{protocol}"


def _entry_header(cell: str, spec, out: str) -> dict:
    c = _cell(cell)
    compress = spec.compress.model_dump(mode="json")
    compress.pop("seed")
    return {"cell": cell, "question": c["question"], "protocol": spec.protocol, "n": c["n"], "rung": c["rung"],
            "strain_step": compress["strain_step"], "max_relax_steps": compress["max_relax_steps"],
            "force_tol": compress["force_tol"], "dt": compress["dt"], "master_seed": spec.master_seed,
            "model": spec.model.model_dump(mode="json"), "compress": compress,
            "packing": {k: v for k, v in spec.packing.model_dump(mode="json").items() if k != "seed"},
            "command": cell_command(cell, out), "analysis": analysis_parameters(c["n"])}


def record(runs: Path, records, cells=None, out_label: str | None = None) -> list[str]:
    """Record every finished, not yet recorded sample of ``cells`` (default: every cell with a run
    directory under ``runs``) into the records file; returns the keys of the new samples."""
    from .ensemble import Manifest

    runs = Path(runs)
    data = load_records(records)
    label = out_label or str(runs.parent)  # runs is OUT/runs
    new = []
    for cell in (cells or [c for c in CELLS if (runs / c / "manifest.json").exists()]):
        celldir = runs / cell
        if not (celldir / "manifest.json").exists():
            continue
        manifest = Manifest(celldir)
        for spec in cell_specs(cell, 1):
            key = entry_key(cell, spec.protocol)
            header = _entry_header(cell, spec, label)
            entry = data["entries"].get(key)
            if entry is None:
                entry = {**header, "samples": []}
            else:
                for field in ("model", "compress", "packing", "analysis", "master_seed"):
                    old, now = entry[field], header[field]
                    if isinstance(old, dict) and field != "analysis":  # a setting added since compares as absent
                        old, now = ({k: d[k] for k in old.keys() & now.keys()} for d in (old, now))
                    if not _same_up_to_roundoff(old, now):
                        raise fail(f"{records}: {key}.{field}", old, f"differs from this campaign's {now}")
                # new samples are measured on the entry's own bins and radii (another numpy may round them apart)
                header = {**header, "analysis": entry["analysis"]}
            have = {s["index"] for s in entry["samples"]}
            done = sorted(manifest.samples(spec.protocol, "done"), key=lambda s: s["index"])
            added = False
            for s in done:
                if s["index"] in have:
                    continue
                rec = sample_record(celldir / s["file"], header["analysis"])
                rec["file"] = str(Path(cell) / s["file"])  # relative to the runs directory (not in git)
                entry["samples"].append(rec)
                new.append(f"{key}/{s['index']:03d}")
                added = True
            if added or key not in data["entries"]:
                entry["samples"].sort(key=lambda r: r["index"])
                entry["ensemble"] = ensemble_from_records(entry)
                data["entries"][key] = entry
    if new or not Path(records).exists():
        save_records(records, data)
    return new


def _same_up_to_roundoff(a, b, rel: float = 1e-12) -> bool:
    """Equality of JSON-like values, floats to ``rel`` relative: the analysis bins are computed
    (logspace, sqrt), and another numpy or libm rounds their last bits differently."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_up_to_roundoff(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_up_to_roundoff(x, y, rel) for x, y in zip(a, b))
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b))
    if numbers and (isinstance(a, float) or isinstance(b, float)):
        return math.isclose(a, b, rel_tol=rel, abs_tol=0.0)
    return a == b


def _commit_message(records, new: list[str]) -> str:
    data = load_records(records)
    lines = []
    for key in new:
        entry_key_, idx = key.rsplit("/", 1)
        rec = next(s for s in data["entries"][entry_key_]["samples"] if s["index"] == int(idx))
        lines.append(f"{key}: φ {rec['packing_fraction']:.6f}, φ_J {rec['jamming_packing_fraction']}, "
                     f"Z {rec['z_mechanical']:.3f}, {rec['md_steps']} steps, {rec['wall_time_s']:.0f} s, "
                     f"relaxed {rec['relaxed']}, commit {rec['git_commit'][:10]}")
    return "docs/scaling.json: record " + ", ".join(new) + "\n\n" + "\n".join(lines)


def _report_files(md: Path) -> list[Path]:
    """The report ``md`` and its figures, as ``write_report`` writes them (what a records commit includes)."""
    return [md, *sorted((md.parent / "figures").glob("scaling_*.png"))]


def record_and_commit(runs, records, cells=None, commit: Committer | None = None, out_label: str | None = None,
                      report_always: bool = False) -> tuple[list[str], Path | None]:
    """``record``; when there are new samples (or ``report_always``), regenerate the report next to the records
    (``write_report``) and hand records, report and figures with a message to ``commit`` (the CLI's git commit;
    the library runs no git), all under ``records_lock``. Returns the new sample keys and the report written
    (None when none was)."""
    md = None
    with records_lock(records):
        new = record(runs, records, cells, out_label)
        if new or report_always:
            md = write_report(records, runs=runs)
            if commit is not None:
                commit([Path(records), *_report_files(md)], _commit_message(records, new) if new
                       else "docs/scaling.md: report regenerated from the records")
    return new, md


# ---------------------------------------------------------------------------- running
def parse_range(text: str | None) -> tuple[int, int] | None:
    """'a:b' -> (a, b), samples a..b-1."""
    if text is None:
        return None
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise fail("sample_range", text, "expected first:end, e.g. 0:4") from None
    if not 0 <= a < b:
        raise fail("sample_range", text, "expected 0 <= first < end")
    return a, b


def run_campaign(out, records=None, *, cell: str | None = None, protocol: str | None = None,
                 sample_range: tuple[int, int] | None = None, samples: int | None = None, commit: Committer | None = None,
                 workers: int = 1, threads: int = 1, checkpoint_interval: float = 300.0,
                 log: Callable[[str], None] | None = None,
                 progress: Callable[[dict], None] | None = None) -> None:
    """Run the campaign's PLAN (or one ``cell``; optionally one ``protocol`` and ``sample_range``) into
    ``out/runs/<cell>`` with ``workers`` samples at once (each its own process, ``threads`` numba threads;
    neither changes a sample's bits); after every finished sample record it into ``records``
    (and ``commit`` it). Resumable: rerunning continues where it stopped, and samples that ``records``
    already holds are not run again (so a fresh machine with an empty ``out`` goes on where the
    committed records end)."""
    from .ensemble import run_ensembles

    out = Path(out)
    if protocol is not None and protocol not in PROTOCOL_NAMES:
        raise fail("protocol", protocol, f"expected one of {', '.join(PROTOCOL_NAMES)}")
    if cell is None:
        if sample_range is not None or samples is not None or protocol is not None:
            raise fail("cell", None, "--protocol, --samples and --sample-range need --cell")
        plan = [(c, (0, n)) for c, n in PLAN]
    else:
        _cell(cell)
        plan = [(cell, sample_range or (0, samples or dict(PLAN).get(cell, 2)))]
    for c, (first, end) in plan:
        specs = [s for s in cell_specs(c, end, threads, checkpoint_interval)
                 if protocol is None or s.protocol == protocol]
        state = {"done": None, "t": 0.0}

        def on_progress(st, c=c):
            if records is not None and st["done"] != state["done"]:
                if state["done"] is not None:
                    _record_logged(out, records, c, commit, log)
                state["done"] = st["done"]
            if log and time.time() - state["t"] >= 60:
                state["t"] = time.time()
                eta = st["eta_s"]
                live = "; ".join(f"{r['key']} cycle {r.get('cycle', '?')} φ {r.get('packing_fraction', float('nan')):.4f} "
                                 f"P {r.get('pressure', float('nan')):.3g} {r.get('phase', '')} "
                                 f"{r.get('elapsed', 0.0):.0f} s" for r in st["running"])
                bound = "≥ " if st["eta_is_lower_bound"] else ""
                log(f"{c}: {st['done']}/{st['total']} done, eta {'?' if eta is None else f'{bound}{eta / 60:.0f} min'}; "
                    f"{live}")
            if progress:
                progress(st)

        skip = recorded_samples(records, c) if records is not None else frozenset()
        if log:
            log(f"{c}: samples {first}..{end - 1} of {', '.join(s.protocol for s in specs)}"
                + (f" ({len(skip)} already recorded, not rerun)" if skip else ""))
        run_ensembles(specs, out / "runs" / c, workers=workers, progress=on_progress, first=first, skip=skip,
                      typical_wall_s=recorded_wall_time(records, c) if records is not None else None)
        if records is not None:
            _record_logged(out, records, c, commit, log)


def _cell_records(records, cell: str) -> list[tuple[str, dict]]:
    """(protocol, sample record) of every sample of ``cell`` in the records file ``records`` (none if it does not exist)."""
    if not Path(records).exists():
        return []
    entries = load_records(records)["entries"]
    return [(protocol, s) for protocol in PROTOCOL_NAMES
            for s in entries.get(entry_key(cell, protocol), {}).get("samples", [])]


def recorded_samples(records, cell: str) -> frozenset:
    """The (protocol, index) pairs of ``cell`` that the records file ``records`` holds."""
    return frozenset((protocol, s["index"]) for protocol, s in _cell_records(records, cell))


def recorded_wall_time(records, cell: str) -> float | None:
    """The median wall time (s) of the samples of ``cell`` in ``records`` (both protocols; None if it holds
    none): the campaign's ETA before a sample of this machine has finished."""
    times = [s["wall_time_s"] for _, s in _cell_records(records, cell)]
    return float(np.median(times)) if times else None


def _record_logged(out: Path, records, cell: str, commit: Committer | None, log) -> None:
    """record_and_commit while samples run: a failure is logged (the samples go on; record later)."""
    try:
        new, _ = record_and_commit(out / "runs", records, [cell], commit, str(out))
    except Exception as exc:  # noqa: BLE001 - never stop a running campaign for its bookkeeping
        if log:
            log(f"recording failed ({type(exc).__name__}: {exc}); run --record-only later")
        return
    if new and log:
        log(f"recorded {', '.join(new)}")


def rerecord(out, records, cell: str, protocol: str, sample_range: tuple[int, int], commit: Committer | None = None,
             log=None) -> list[str]:
    """Run samples ``sample_range`` of one cell and protocol afresh into ``out`` and replace their records in
    ``records`` (after an engine change that alters bits on purpose); other samples keep their records."""
    if protocol not in PROTOCOL_NAMES:
        raise fail("protocol", protocol, f"--rerecord needs one of {', '.join(PROTOCOL_NAMES)}")
    data = load_records(records)
    key = entry_key(cell, protocol)
    if key not in data["entries"]:
        raise fail("cell", cell, f"{records} has no entry {key} to re-record; record it first")
    out = Path(out)
    for index in range(*sample_range):
        old = out / "runs" / cell / protocol / f"sample_{index:03d}.h5"
        if old.exists():
            raise fail("out", str(out), f"already holds {old.name} of {key}; re-record into a fresh directory")
    run_campaign(out, None, cell=cell, protocol=protocol, sample_range=sample_range, log=log)
    with records_lock(records):  # read again: another campaign process may have recorded meanwhile
        data = load_records(records)
        entry = data["entries"][key]
        done = []
        for index in range(*sample_range):
            path = out / "runs" / cell / protocol / f"sample_{index:03d}.h5"
            rec = sample_record(path, entry["analysis"])
            rec["file"] = str(Path(cell) / protocol / path.name)  # relative to the runs directory, as ``record``
            entry["samples"] = sorted([s for s in entry["samples"] if s["index"] != index] + [rec],
                                      key=lambda r: r["index"])
            done.append(f"{key}/{index:03d}")
        entry["ensemble"] = ensemble_from_records(entry)
        save_records(records, data)
        md = write_report(records)
        if commit is not None:
            commit([Path(records), *_report_files(md)],
                   _commit_message(records, done).replace(": record ", ": re-record ", 1))
    return done


def reproduce_scaling(out, *, records=None, cell=None, protocol=None, sample_range=None, samples=None,
                      commit: Committer | None = None, record_only=False, rerecord_samples=False, quiet=False,
                      overrides=None) -> Path:
    """``jamstress reproduce --preset scaling``: run (or resume) the plan or one cell, record every finished
    sample into ``records`` (default ``out/scaling.json``), then write the report from the records.
    ``rerecord_samples``: run ``cell``/``protocol``/``sample_range`` afresh and replace their records (``rerecord``)."""
    out = Path(out)
    fixed = {k: v for k, v in (overrides or {}).items() if v is not None}
    workers = fixed.pop("workers", 1)
    if fixed:
        name = next(iter(fixed))
        raise fail(name.replace("_", "-"), fixed[name], "the scaling preset fixes the model, N per cell and the "
                   "CPU backend (docs/scaling.md); choose a --cell instead")
    if workers < 1:
        raise fail("workers", workers, "expected at least 1 (samples run at once)")
    records = Path(records) if records is not None else out / "scaling.json"
    rng = parse_range(sample_range)

    def log(text):
        if not quiet:
            print(f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())} {text}", flush=True)

    if rerecord_samples:
        if cell is None or protocol is None or rng is None:
            raise fail("rerecord", True, "needs --cell, --protocol and --sample-range")
        _cell(cell)
        done = rerecord(out, records, cell, protocol, rng, commit, log)
        log(f"re-recorded {', '.join(done)}")
    elif record_only:
        if cell is not None:
            _cell(cell)
        new, md = record_and_commit(out / "runs", records, [cell] if cell else None, commit, str(out),
                                    report_always=True)
        log(f"recorded {', '.join(new) if new else 'nothing new'}; report {md}")
    else:
        record_and_commit(out / "runs", records, [cell] if cell else None, commit, str(out))
        run_campaign(out, records, cell=cell, protocol=protocol, sample_range=rng, samples=samples, commit=commit,
                     workers=workers, log=log)
    return records


# ---------------------------------------------------------------------------- the report (from the records alone)
Q1_RADII = (0, 4, 7)  # indices into the radii of an N: one diameter, the middle, L/4
Q1_QUANTITIES = ("packing_fraction", "jamming_packing_fraction", "z_mechanical", "sp0", "sp1", "sp2",
                 "vp0", "vp1", "vp2")
# the paper's frictional − frictionless-until-jamming differences of ν and η at N = 16000 (from report.PAPER)
PAPER_CONTRAST = {name: PAPER[PROTOCOL_NAMES[0]][name] - PAPER[PROTOCOL_NAMES[1]][name] for name in ("nu", "eta")}
SHORT = {"frictional": "frictional", "frictionless-until-jamming": "frictionless until jamming"}


def q1_values(entry: dict) -> dict:
    """The Q1 comparison quantities of one entry: name -> (label, value, error)."""
    e = entry["ensemble"]
    out = {"packing_fraction": ("φ", *e["packing_fraction"]),
           "jamming_packing_fraction": ("φ_J", *e["jamming_packing_fraction"]),
           "z_mechanical": ("Z (non-rattlers)", *e["z_mechanical"])}
    sp = e.get("sp")
    for i in range(3):
        if sp is not None and i < len(sp["k"]):
            out[f"sp{i}"] = (f"S_P/⟨P⟩² at k = {sp['k'][i]:.3g}", sp["S_over_P2"][i], sp["S_over_P2_err"][i])
        else:
            out[f"sp{i}"] = (f"S_P/⟨P⟩², bin {i}", None, None)
    vp = e.get("vp")
    for i, r in enumerate(Q1_RADII):
        if vp is not None:
            out[f"vp{i}"] = (f"V_P at R = {vp['R'][r]:.3g}", vp["V"][r], vp["V_err"][r])
        else:
            out[f"vp{i}"] = (f"V_P, radius {r}", None, None)
    return out


def difference_sigma(a, b, n_a: int, n_b: int):
    """(a − b)/σ of two (label, value, err) triples of ensembles of n_a and n_b samples; None without errors.

    σ = √(σa² + σb²) when both have standard errors. When one side is a single sample (no error) and the
    other has n ≥ 2, σ is the spread expected for one new sample of the other: sd·√(1 + 1/n), sd = err·√n
    (it assumes both rungs have the same sample-to-sample spread)."""
    if a[1] is None or b[1] is None:
        return None
    if a[2] is not None and b[2] is not None:
        s = math.hypot(a[2], b[2])
    elif a[2] is None and n_a == 1 and b[2] is not None and n_b >= 2:
        s = b[2] * math.sqrt(n_b) * math.sqrt(1 + 1 / n_b)
    elif b[2] is None and n_b == 1 and a[2] is not None and n_a >= 2:
        s = a[2] * math.sqrt(n_a) * math.sqrt(1 + 1 / n_a)
    else:
        return None
    return (a[1] - b[1]) / s if s > 0 else None


def _fmt(value, err, digits=4):
    """'value ± err' with the error to two significant digits and the value to the same decimal place
    (``digits`` significant digits where there is no error, or the error is outside 1e-4 … 100)."""
    if value is None:
        return "–"
    if err is None:
        return f"{value:.{digits}g}"
    if not 1e-4 <= err < 100:
        return f"{value:.{digits}g} ± {err:.2g}"
    decimals = max(0, 1 - math.floor(math.log10(err)))
    return f"{value:.{decimals}f} ± {err:.{decimals}f}"


def q1_comparison(data: dict, n: int = 400) -> list[dict]:
    """Every rung against the finest rung present (the paper's when it exists), per protocol and quantity."""
    rows = []
    for proto in PROTOCOL_NAMES:
        entries = {r: data["entries"].get(entry_key(f"n{n}-{r}", proto)) for r in RUNGS}
        entries = {r: e for r, e in entries.items() if e and e["samples"]}
        if len(entries) < 2:
            continue
        ref = [r for r in RUNGS if r in entries][-1]
        rv = q1_values(entries[ref])
        for rung, entry in entries.items():
            if rung == ref:
                continue
            v = q1_values(entry)
            for q in Q1_QUANTITIES:
                rows.append({"protocol": proto, "rung": rung, "reference": ref, "quantity": q, "label": v[q][0],
                             "value": v[q][1:], "reference_value": rv[q][1:],
                             "samples": (entry["ensemble"]["n_samples"], entries[ref]["ensemble"]["n_samples"]),
                             "sigma": difference_sigma(v[q], rv[q], entry["ensemble"]["n_samples"],
                                                       entries[ref]["ensemble"]["n_samples"])})
    return rows


def _trend(points):
    """Weighted least-squares slope of y against ln N, its error and σ-level; points: (N, y, err).

    With more than two N the error is scaled by √(χ²/dof) where that exceeds 1 (the Particle Data Group's
    scale factor), so points that scatter about the line beyond their errors do not give a sharp slope."""
    pts = [(n, y, e) for n, y, e in points if y is not None and e is not None and e > 0]
    if len(pts) < 2:
        return None
    x = np.log([p[0] for p in pts])
    y = np.array([p[1] for p in pts])
    w = 1.0 / np.array([p[2] for p in pts]) ** 2
    A = np.stack([np.ones_like(x), x], axis=1)
    cov = np.linalg.inv(A.T @ (w[:, None] * A))
    coef = cov @ (A.T @ (w * y))
    dof = len(pts) - 2
    chi2 = float(np.sum(w * (y - A @ coef) ** 2))
    scale = math.sqrt(max(1.0, chi2 / dof)) if dof > 0 else 1.0
    slope, err = float(coef[1]), scale * float(math.sqrt(cov[1, 1]))
    return {"slope_per_ln_n": slope, "err": err, "sigma": slope / err, "chi2": chi2, "dof": dof,
            "n_values": [int(p[0]) for p in pts]}


def _rung_settings(rung: str) -> str:
    """'strain step 3e-4, cap 2e4': a rung's strain step and relaxation cap, for titles."""
    r = RUNGS[rung]
    return f"strain step {r['strain_step']:.0e}, cap {r['max_relax_steps']:.0e}".replace("e-0", "e-").replace("e+0", "e")


def ladder(data: dict) -> dict:
    """Q2: per protocol, the Q2_RUNG entries by N (N = 400 included as the ladder's first rung)."""
    out = {}
    for proto in PROTOCOL_NAMES:
        rows = []
        for cell, c in CELLS.items():
            e = data["entries"].get(entry_key(cell, proto))
            if c["rung"] == Q2_RUNG and e and e["samples"]:
                rows.append((c["n"], e))
        out[proto] = sorted(rows, key=lambda r: r[0])
    return out


def _planned(cell: str) -> int:
    return max([n for c, n in PLAN if c == cell] or [0])


def _so_far(data: dict, question: str) -> str:
    """' (so far)' while a PLAN cell of ``question`` ("Q1" or "Q2") holds fewer samples of a protocol than planned."""
    short = any(len(data["entries"].get(entry_key(cell, proto), {}).get("samples", [])) < _planned(cell)
                for cell in dict(PLAN) if CELLS[cell]["question"] == question for proto in PROTOCOL_NAMES)
    return " (so far)" if short else ""


def write_figures(data: dict, figdir) -> list[Path]:
    """scaling_sp.png (S_P/⟨P⟩² for every N, both protocols, k⁻¹ guide) and scaling_exponents.png (ν, η vs N)."""
    from . import plotting  # noqa: F401 - selects the Agg backend
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    figdir = Path(figdir)
    figdir.mkdir(parents=True, exist_ok=True)
    lad = ladder(data)
    colors = {"frictional": plt.cm.Reds, "frictionless-until-jamming": plt.cm.Blues}
    fig, ax = plt.subplots(figsize=(6.0, 4.5))
    kall = []
    for proto, rows in lad.items():
        for j, (n, e) in enumerate(rows):
            sp = e["ensemble"].get("sp")
            if not sp:
                continue
            k = np.array(sp["k"], dtype=float)
            s = np.array(sp["S_over_P2"], dtype=float)
            err = np.array([np.nan if v is None else v for v in sp["S_over_P2_err"]], dtype=float)
            c = colors[proto](0.45 + 0.5 * (j + 1) / max(1, len(rows)))
            ax.errorbar(k, s, yerr=err, fmt="o-" if proto == "frictional" else "s--", ms=3, lw=1, color=c,
                        capsize=2, label=f"{SHORT[proto]}, N = {n} ({e['ensemble']['n_samples']})")
            kall.extend(k[np.isfinite(s)])
    if kall:
        k0 = np.geomspace(min(kall), max(kall), 20)
        ys = [v for rows in lad.values() for _, e in rows for v in (e["ensemble"].get("sp") or {}).get("S_over_P2", [])
              if v is not None]
        ax.plot(k0, 0.5 * max(ys) * k0[0] / k0, "k:", lw=1, label=r"$k^{-1}$ (paper, frictional)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"wavenumber $k$ (1/length, reduced units)")
    ax.set_ylabel(r"$S_P(k)/\langle P\rangle^2$ (area)")
    ax.set_title(f"pressure spectrum by N ({_rung_settings(Q2_RUNG)})", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    paths = [figdir / "scaling_sp.png"]
    fig.savefig(paths[0], dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.5))
    for ax, name, label in zip(axes, ("nu", "eta"), ("ν (S_P ∝ k^−ν)", "η (V_P ∝ R^−η)")):
        for proto, rows in lad.items():
            pts = [(n, e["ensemble"][name], e["ensemble"][f"{name}_err"]) for n, e in rows
                   if e["ensemble"].get(name) is not None]
            if pts:  # the frictionless points 5 % to the right, so equal values do not hide each other
                shift = 1.0 if proto == "frictional" else 1.05
                ax.errorbar([p[0] * shift for p in pts], [p[1] for p in pts],
                            yerr=[np.nan if p[2] is None else p[2] for p in pts],
                            fmt="o-" if proto == "frictional" else "s--", capsize=3,
                            color="tab:red" if proto == "frictional" else "tab:blue", label=SHORT[proto])
            ax.axhline(PAPER[proto][name], color="tab:red" if proto == "frictional" else "tab:blue", lw=0.8, ls=":")
        ax.set_xscale("log")
        ladder_n = sorted({n for rows in lad.values() for n, _ in rows})
        ax.set_xticks(ladder_n, [str(n) for n in ladder_n])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("N (disks)")
        ax.set_ylabel(label)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"exponents vs N (jackknife errors; fit errors below {JACKKNIFE_MIN_SAMPLES} samples; "
                 "dotted: the paper at N = 16000)", fontsize=9)
    fig.tight_layout()
    paths.append(figdir / "scaling_exponents.png")
    fig.savefig(paths[1], dpi=120)
    plt.close(fig)
    return paths


def running_samples(runs, records=None) -> list[dict]:
    """Samples of the run directories under ``runs`` that are not finished, and that the records file
    ``records`` (if given) does not hold (another run directory finished them): key, status, last progress."""
    from .ensemble import Manifest, sample_paths

    out = []
    for cell in CELLS:
        celldir = Path(runs) / cell
        if not (celldir / "manifest.json").exists():
            continue
        recorded = recorded_samples(records, cell) if records is not None else frozenset()
        for s in Manifest(celldir).samples():
            if s["status"] == "done" or (s["protocol"], s["index"]) in recorded:
                continue
            row = {"key": f"{cell}/{s['protocol']}/{s['index']:03d}", "status": s["status"]}
            path = sample_paths(celldir, s["protocol"], s["index"])["progress"]
            try:
                row.update(json.loads(path.read_text()))
            except (OSError, json.JSONDecodeError):
                pass
            out.append(row)
    return out


def write_report(records, md_path=None, figdir=None, runs=None) -> Path:
    """scaling.md (status, Q1 table and verdict, Q2 table and trend) and the two figures, from the records alone;
    with ``runs`` (the campaign's run directories) also how far the unfinished samples have got."""
    records = Path(records)
    data = load_records(records)
    md_path = Path(md_path) if md_path is not None else records.with_suffix(".md")
    figdir = Path(figdir) if figdir is not None else md_path.parent / "figures"
    figs = write_figures(data, figdir)
    L = ["# The scaling campaign: protocol convergence (Q1) and the size ladder (Q2)", "",
         f"Generated by `jamstress reproduce --preset scaling --record-only` from `{records.name}` alone "
         f"(the per-sample records; packing files are not in git). Model: μ {_num(_model().mu)}, γ_n "
         f"{_num(_model().gamma_n)}, dt {_num(DT)} (docs/calibration.md), kn {_num(_model().kn)}, target P 72, dilute start φ {START_PACKING_FRACTION}, master seed {MASTER_SEED} for both protocols "
         "(sample i of both starts from the same packing). Errors are standard errors over samples; ν and η errors "
         f"are jackknife over samples (≥ {JACKKNIFE_MIN_SAMPLES} samples), else fit errors.", "",
         "Run, resume and record (one worker unless `--workers`; rerunning resumes: finished samples are kept, interrupted ones "
         "continue from their checkpoints, samples the records hold are not run again, so an empty --out "
         "goes on where the records end; a cell, protocol and sample range can be run alone, and processes running "
         "different cells can share one --out and --records: the records file is locked while a sample is recorded; "
         "README: running it below interactive work, where `nice` alone does not):",
         "", "```bash",
         "jamstress reproduce --preset scaling --out runs/scaling --records docs/scaling.json --commit",
         "jamstress reproduce --preset scaling --cell n400-r1e-4 --protocol frictional --sample-range 0:2 --out runs/scaling",
         "jamstress reproduce --preset scaling --out runs/scaling --records docs/scaling.json --record-only --commit",
         "```", "", "Plan (cell: samples per protocol, in this order): " +
         ", ".join(f"{c}: {n}" for c, n in PLAN) + ". Rungs: " +
         "; ".join(f"{r} = strain step {v['strain_step']:g}, relaxations capped at {v['max_relax_steps']:g} steps, "
                   f"force tol {v['force_tol']:g}" for r, v in RUNGS.items()) + ".", "",
         "## Status", "", "| cell | protocol | strain step | relaxation cap | force tol | samples recorded / planned | "
         "relaxed | MD steps per sample | wall time per sample (s, one shared core) | commits |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for cell in CELLS:
        for proto in PROTOCOL_NAMES:
            e = data["entries"].get(entry_key(cell, proto))
            planned = _planned(cell)
            if e is None and not planned:
                continue
            r = RUNGS[CELLS[cell]["rung"]]
            got = e["ensemble"]["n_samples"] if e else 0
            commits = ", ".join(sorted({s["git_commit"][:8] for s in e["samples"]})) if e else ""
            steps, wall = (_fmt(*e["ensemble"][q], digits=3) if e and got else "–" for q in ("md_steps", "wall_time_s"))
            relaxed = f"{e['ensemble']['relaxed_samples']}/{got}" if e else "–"
            L.append(f"| {cell} | {SHORT[proto]} | {r['strain_step']:g} | {r['max_relax_steps']:g} | {r['force_tol']:g} "
                     f"| {got} / {planned} | {relaxed} | {steps} | {wall} | {commits} |")
    live = [r for r in running_samples(runs, records) if "cycle" in r] if runs is not None else []
    if live:
        L += ["", f"Unfinished samples with progress (at {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}):", ""]
        L += [f"- {r['key']}: cycle {r['cycle']}, φ {r['packing_fraction']:.4f}, P {r['pressure']:.3g} / "
              f"{r['target_pressure']:g}, {r['phase']}, {r['elapsed'] / 60:.0f} min of wall time" for r in live]
    L += ["", "## Q1: does the finite-rate protocol converge to the paper's? (N = 400)", ""]
    for proto in PROTOCOL_NAMES:
        entries = [(r, data["entries"].get(entry_key(f"n400-{r}", proto))) for r in RUNGS]
        entries = [(r, e) for r, e in entries if e and e["samples"]]
        if not entries:
            continue
        vals = [(r, q1_values(e), e["ensemble"]["n_samples"]) for r, e in entries]
        published = {"packing_fraction": PAPER[proto]["packing_fraction"]}
        L += [f"### {SHORT[proto]}", "", "| quantity | " + " | ".join(
            f"{r} ({RUNGS[r]['strain_step']:g}, cap {RUNGS[r]['max_relax_steps']:g}; {n} samples)" for r, _, n in vals)
            + " | published (the paper's N = 16000 figures) |", "|---|" + "---|" * (len(vals) + 1)]
        for q in Q1_QUANTITIES:
            L.append(f"| {vals[0][1][q][0]} | " + " | ".join(_fmt(v[q][1], v[q][2]) for _, v, _ in vals)
                     + f" | {published.get(q, '–')} |")
        L.append("")
    rows = q1_comparison(data)
    if rows:
        L += ["Differences (rung − reference)/σ, σ the two standard errors combined (a single-sample side: σ is "
              "the other's sample spread × √(1 + 1/n)); **bold**: beyond 2σ:", "",
              "| protocol | rung vs reference | " + " | ".join(q for q in Q1_QUANTITIES) + " |",
              "|---|---|" + "---|" * len(Q1_QUANTITIES)]
        pairs = sorted({(r["protocol"], r["rung"], r["reference"]) for r in rows}, key=lambda t: (t[0], t[1]))
        for proto, rung, ref in pairs:
            cells = []
            for q in Q1_QUANTITIES:
                s = next(r["sigma"] for r in rows if (r["protocol"], r["rung"], r["quantity"]) == (proto, rung, q))
                cells.append("–" if s is None else (f"**{s:+.1f}**" if abs(s) > 2 else f"{s:+.1f}"))
            L.append(f"| {SHORT[proto]} | {rung} vs {ref} | " + " | ".join(cells) + " |")
        L += ["", "Quantities: " + "; ".join(f"{q}: {lab}" for q, lab in
                                                 ((q, q1_values(data['entries'][entry_key('n400-r3e-4', PROTOCOL_NAMES[0])])[q][0])
                                                  for q in Q1_QUANTITIES)) + ".", ""]
        L += [f"**Q1 verdict{_so_far(data, 'Q1')}:** " + q1_verdict(rows), "", "**Q2's protocol:** " + q2_protocol_statement(rows),
              "", "φ at P = 72 minus the paper's published φ, by rung "
              "(fastest first): " + "; ".join(
                  f"{SHORT[proto]} " + ", ".join(f"{r} {d:+.4f}" for r, d in gaps) for proto, gaps in
                  ((p, published_gaps(data, p, PAPER[p]["packing_fraction"])) for p in PROTOCOL_NAMES) if gaps) + ".", ""]
    else:
        L += ["**Q1 verdict:** not yet measurable (fewer than two rungs with samples for a protocol).", ""]
    L += [f"## Q2: does the frictional ν rise and η fall with N? ({_rung_settings(Q2_RUNG)})", "",
          "| N | protocol | samples | φ | φ_J | Z (non-rattlers) | ν | η |", "|---|---|---|---|---|---|---|---|"]
    lad = ladder(data)
    for proto, rows_ in lad.items():
        for n, e in rows_:
            en = e["ensemble"]
            L.append(f"| {n} | {SHORT[proto]} | {en['n_samples']} | {_fmt(*en['packing_fraction'])} | "
                     f"{_fmt(*en['jamming_packing_fraction'])} | {_fmt(*en['z_mechanical'])} | "
                     f"{_fmt(en['nu'], en['nu_err'], 3)}{_fit_mark(en, 'nu')} | "
                     f"{_fmt(en['eta'], en['eta_err'], 3)}{_fit_mark(en, 'eta')} |")
    diffs = protocol_differences(lad)
    if diffs:
        L += ["", "Frictional − frictionless until jamming (the paper: "
              f"Δν ≈ {_signed(PAPER_CONTRAST['nu'])}, Δη ≈ {_signed(PAPER_CONTRAST['eta'])} at N = 16000). "
              "Sample i of both protocols starts from the same packing, so the error of Δ is the jackknife over "
              "sample pairs (pair i left out of both protocols at once), which holds any correlation the shared "
              "start brings; the quadrature sum of the two protocols' errors, which assumes none, is beside it. "
              "Where both have jackknife errors but not the same samples the error is the quadrature sum "
              "(marked q), as it is with fit errors. The trend below uses the same errors.", "",
              "| N | Δν | σ | quadrature error | Δη | σ | quadrature error |", "|---|---|---|---|---|---|---|"]
        for d in diffs:
            L.append(f"| {d['n']} | " + " | ".join(_difference_cells(d, name) for name in ("nu", "eta")) + " |")
    L += ["", f"(fit): fewer than {JACKKNIFE_MIN_SAMPLES} samples, so the error is the fit's, from the per-bin "
          "spread of one or two samples; it understates the error and is left out of the trend below.",
          "", f"![S_P by N]({figs[0].relative_to(md_path.parent)})", "",
          f"![nu and eta by N]({figs[1].relative_to(md_path.parent)})", ""]
    trends = q2_trends(lad)
    every = sorted({n for t in trends for n in (t["all"] or {}).get("n_values", [])})
    n_small = min(c["n"] for c in CELLS.values())
    small = analysis_parameters(n_small)
    k_lo, k_hi = max(small["nu_range"][0], small["k_range"][0]), small["nu_range"][1]
    L += ["Trend with N: weighted least-squares slope against ln N, its error scaled by √(χ²/dof) where that "
          f"exceeds 1. Below N = {Q2_COMPARABLE_N} the fit ranges are too short to compare (N = {n_small}: ν "
          f"over k {k_lo:.2g}–{k_hi:.2g}, η over R {small['eta_range'][0]:.2g}–{small['eta_range'][1]:.2g}), so "
          "the slope is also given over the larger N alone. The paper needs Δν to grow to ≈ "
          f"{_signed(PAPER_CONTRAST['nu'])} and Δη to fall to ≈ {_signed(PAPER_CONTRAST['eta'])} by N = 16000.", "",
          f"| quantity | slope over N = {', '.join(map(str, every))} (jackknife errors) | slope over N ≥ {Q2_COMPARABLE_N} |",
          "|---|---|---|"]
    L += [f"| {r['label']} | {_trend_cell(r['all'])} | {_trend_cell(r['large'])} |" for r in trends]
    L += ["", f"**Q2 verdict{_so_far(data, 'Q2')}:** " + q2_verdict(trends), ""]
    md_path.write_text("\n".join(L) + "\n")
    return md_path


def _jackknifed(ensemble: dict, name: str) -> bool:
    """Whether the ensemble's ``name`` (ν or η) error is the jackknife over samples, not a fit error."""
    return ensemble.get(f"{name}_error_kind") == "jackknife"


def protocol_differences(lad: dict) -> list[dict]:
    """Per N with both protocols: frictional − frictionless-until-jamming ν and η as (Δ, error, σ-level).
    The error is the paired jackknife (``paired_difference_errors``: sample i of both protocols starts from
    the same packing) where both protocols hold the same samples with jackknife errors, else the two
    protocols' errors in quadrature; ``quadrature``: name -> that sum; ``paired``: name -> whether the error
    is the paired one; ``jackknife``: name -> both protocols' errors are jackknife."""
    by_n = [dict(rows) for rows in (lad[p] for p in PROTOCOL_NAMES)]
    out = []
    for n in sorted(by_n[0].keys() & by_n[1].keys()):
        paired = paired_difference_errors(by_n[0][n], by_n[1][n])
        row = {"n": n, "jackknife": {name: all(_jackknifed(by[n]["ensemble"], name) for by in by_n)
                                     for name in ("nu", "eta")},
               "paired": {name: paired[name] is not None for name in paired}, "quadrature": {}}
        for name in ("nu", "eta"):
            (a, ea), (b, eb) = ((e["ensemble"][name], e["ensemble"][f"{name}_err"]) for e in (by_n[0][n], by_n[1][n]))
            ok = None not in (a, b, ea, eb)
            row["quadrature"][name] = math.hypot(ea, eb) if ok else None
            err = paired[name] if paired[name] is not None else row["quadrature"][name]
            row[name] = (a - b if ok else None, err, (a - b) / err if ok and err > 0 else None)
        out.append(row)
    return out


def paired_difference_errors(entry_a: dict, entry_b: dict) -> dict:
    """name (ν, η) -> the jackknife error of ``entry_a``'s minus ``entry_b``'s exponent over sample pairs:
    pair i (sample i of both; both protocols start sample i from the same packing) is left out of both
    ensembles at once, so it holds whatever correlation the shared start brings, where the quadrature sum
    assumes none. None unless both entries hold the same indices and have jackknife errors."""
    a, b = leave_one_out_exponents(entry_a), leave_one_out_exponents(entry_b)
    same = a["indices"] == b["indices"]
    return {name: _jackknife(a[name] - b[name]) if same and a[name] is not None and b[name] is not None else None
            for name in ("nu", "eta")}


def published_gaps(data: dict, protocol: str, published: float, n: int = 400) -> list[tuple[str, float]]:
    """(rung, mean φ − ``published``) for the N = ``n`` rungs of ``protocol`` that have samples, fastest rung first."""
    out = []
    for rung in RUNGS:
        e = data["entries"].get(entry_key(f"n{n}-{rung}", protocol))
        if e and e["samples"]:
            out.append((rung, e["ensemble"]["packing_fraction"][0] - published))
    return out


def q1_verdict(rows: list[dict]) -> str:
    parts = []
    for proto in PROTOCOL_NAMES:
        for rung in RUNGS:
            sel = [r for r in rows if r["protocol"] == proto and r["rung"] == rung and r["sigma"] is not None]
            if not sel:
                continue
            worst = max(sel, key=lambda r: abs(r["sigma"]))
            beyond = [r["quantity"] for r in sel if abs(r["sigma"]) > 2]
            parts.append(f"{SHORT[proto]} {rung} vs {worst['reference']}: {len(beyond)} of {len(sel)} quantities beyond "
                         f"2σ (largest {worst['sigma']:+.1f}σ, {worst['label']})")
    return "; ".join(parts) + "." if parts else "no comparison with errors yet."


def q1_equivalent_rung(rows: list[dict]) -> str | None:
    """The fastest rung that Q1 finds equal to its reference in every protocol: compared in each of
    PROTOCOL_NAMES, every quantity with an error and none beyond 2σ. None when no rung is."""
    for rung in RUNGS:
        by_protocol = [[r for r in rows if r["protocol"] == proto and r["rung"] == rung] for proto in PROTOCOL_NAMES]
        if all(sel and all(r["sigma"] is not None and abs(r["sigma"]) <= 2 for r in sel) for sel in by_protocol):
            return rung
    return None


def q2_protocol_statement(rows: list[dict]) -> str:
    """Which rung Q1 supports for the size ladder, against the rung the ladder runs (Q2_RUNG)."""
    rung = q1_equivalent_rung(rows)
    references = {r["reference"] for r in rows}  # per protocol, the finest rung it has
    ref = f"the {references.pop()} rung" if len(references) == 1 else "the finest rung"
    if rung == Q2_RUNG:
        return (f"Q1 finds {Q2_RUNG} within 2σ of {ref} in every quantity of both protocols, so the ladder's "
                f"verdict stands for {ref}'s protocol within Q1's errors.")
    if rung is not None:
        return (f"Q1 finds {rung} the fastest rung within 2σ of {ref} in every quantity of both protocols; the "
                f"ladder runs {Q2_RUNG}, which is not, so its verdict is about {Q2_RUNG}'s finite-rate packings.")
    return (f"Q1 finds no rung within 2σ of {ref} in every quantity of both protocols, so the ladder uses the quick "
            f"protocol ({Q2_RUNG}), as the issue directs: its verdict is about those finite-rate packings, which "
            f"at N = 400 differ from {ref}'s (table above).")


GREEK = {"nu": "ν", "eta": "η"}
Q2_COMPARABLE_N = 1600  # below it the ν and η fit ranges are too short to compare (the report prints N = 400's)


def q2_trends(lad: dict) -> list[dict]:
    """Each protocol's ν and η, and their frictional − frictionless differences, against ln N: per quantity
    its label, the paper's sign of the slope (None where the paper has no size trend), and ``_trend`` over
    every N and over N ≥ Q2_COMPARABLE_N. The paper's claim is the contrast, and a fit-range effect that
    both protocols share cancels in it. Only jackknife errors enter: with fewer than JACKKNIFE_MIN_SAMPLES
    samples the fit error rests on per-bin spreads of one or two samples and understates the error."""
    rows = [(f"{SHORT[proto]} {GREEK[name]}", None, [(n, e["ensemble"][name], e["ensemble"][f"{name}_err"])
                                                     for n, e in r if _jackknifed(e["ensemble"], name)])
            for proto, r in lad.items() for name in ("nu", "eta")]
    diffs = protocol_differences(lad)
    rows += [(f"Δ{GREEK[name]} (frictional − frictionless)", math.copysign(1.0, PAPER_CONTRAST[name]),
              [(d["n"], *d[name][:2]) for d in diffs if d["jackknife"][name]]) for name in ("nu", "eta")]
    return [{"label": label, "paper_sign": sign, "all": _trend(pts),
             "large": _trend([p for p in pts if p[0] >= Q2_COMPARABLE_N])} for label, sign, pts in rows]


def _difference_cells(d: dict, name: str) -> str:
    """A Δ table's three cells for ``name`` of the ``protocol_differences`` row ``d``: Δ ± error, σ, quadrature error."""
    value, err, sig = d[name]
    fit = "" if d["jackknife"][name] or sig is None else " (fit)"
    quadrature = d["quadrature"][name]
    unpaired = d["jackknife"][name] and not d["paired"][name]
    return (f"{_fmt(value, err, 3)}{' (q)' if unpaired else ''} | "
            f"{'–' if sig is None else f'{sig:+.1f}'}{fit} | {'–' if quadrature is None else f'{quadrature:.2g}'}")


def _fit_mark(ensemble: dict, name: str) -> str:
    """' (fit)' after a Q2 table's ν or η whose error is a fit error (fewer than JACKKNIFE_MIN_SAMPLES samples)."""
    return "" if ensemble.get(name) is None or _jackknifed(ensemble, name) else " (fit)"


def _signed(value: float) -> str:
    """``value`` with its sign, as the report prints it (+1, −1)."""
    return f"{value:+g}".replace("-", "−")


def _trend_cell(t) -> str:
    if t is None:
        return "–"
    fit = f", χ²/dof {t['chi2']:.1f}/{t['dof']}" if t["dof"] > 0 else ""
    return f"{t['slope_per_ln_n']:+.3f} ± {t['err']:.3f} ({t['sigma']:+.1f}σ{fit})"


def q2_verdict(trends: list[dict]) -> str:
    """One line: does the frictional − frictionless contrast grow with N the paper's way, over N ≥ 1600?"""
    parts = []
    for row in trends:
        if row["paper_sign"] is None:
            continue
        t = row["large"]
        if t is None:
            parts.append(f"{row['label']}: fewer than two N ≥ {Q2_COMPARABLE_N} with jackknife errors")
            continue
        way = ("grows the paper's way" if t["sigma"] * row["paper_sign"] > 2 else
               "moves against the paper's way" if t["sigma"] * row["paper_sign"] < -2 else "no trend beyond 2σ")
        parts.append(f"{row['label']} {way} ({t['sigma']:+.1f}σ over N = {', '.join(map(str, t['n_values']))})")
    return "; ".join(parts) + "."
