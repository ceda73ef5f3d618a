"""The scaling campaign (``jamstress reproduce --preset scaling``): protocol convergence at N = 400 (Q1)
and the size ladder N = 1600 … 16000 (Q2), as resumable ensembles whose per-sample results are kept
as data (``docs/scaling.json``), so that every ensemble number can be recomputed without the packings.

A *cell* is one N and one protocol rung (strain step, relaxation cap, force tolerance), run for both
protocols with the same master seed (sample i of both starts from the same dilute packing). Cells
(``CELLS``) and the order and sample counts in which the campaign runs them (``PLAN``) are fixed
here; ``run_campaign`` runs them one after another on the ensemble machinery
(``jamstress.ensemble``: manifest, checkpoints, resumable samples), one ensemble directory per cell
under ``runs/<cell>``. ``record`` reads every finished sample file of a cell and writes its record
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

import json
import math
import os
import subprocess
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import JamstressError, fail

RECORDS_VERSION = 1
PROTOCOL_NAMES = ("frictional", "frictionless-until-jamming")
MASTER_SEED = 1
START_PACKING_FRACTION = 0.5
# the calibrated model of docs/calibration.md (kn and the rest at the library defaults)
MODEL = {"mu": 1.0, "gamma_n": 5e4}
DT = 1e-4
# protocol rungs: the quick preset's finite-rate protocol, an intermediate one, the paper's
RUNGS = {
    "r3e-4": {"strain_step": 3e-4, "max_relax_steps": 20_000, "force_tol": 1e-6,
              "final_relax_steps": 2_000_000, "jamming_requires_relaxed": False},
    "r1e-4": {"strain_step": 1e-4, "max_relax_steps": 200_000, "force_tol": 1e-6,
              "final_relax_steps": 2_000_000, "jamming_requires_relaxed": False},
    "paper": {"strain_step": 2e-5, "max_relax_steps": 2_000_000, "force_tol": 1e-7,
              "final_relax_steps": None, "jamming_requires_relaxed": True},
}
CELLS = {f"n{n}-{rung}": {"n": n, "rung": rung, "question": "Q1" if n <= 800 else "Q2"}
         for n, rungs in ((400, RUNGS), (800, RUNGS), (1600, ("r3e-4",)), (3200, ("r3e-4",)),
                          (6400, ("r3e-4",)), (16000, ("r3e-4",)))
         for rung in rungs}
# the campaign's order: (cell, samples per protocol); a cell listed twice grows on its second visit
PLAN = [("n400-r3e-4", 4), ("n400-r1e-4", 4), ("n400-paper", 2), ("n1600-r3e-4", 8), ("n3200-r3e-4", 8),
        ("n6400-r3e-4", 8), ("n16000-r3e-4", 2), ("n400-r3e-4", 8), ("n400-r1e-4", 8)]
ANALYSIS = {"n_bins": 16, "n_max": 64, "tol": 1e-10, "n_radii": 8, "phi_low": 0.78, "phi_high": 0.87}
RADII = (0.35, 0.49)  # the dilute start's two radii, half of each (PackingConfig defaults)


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
def sample_record(path, analysis: dict) -> dict:
    """The record of one finished sample file: summary numbers and its S_P / V_P contributions."""
    from . import stress as st
    from .packing import Packing

    pk = Packing.load(path)
    summary = pk.metadata.get("compression", {})
    ens = pk.metadata.get("ensemble", {})
    if not summary or not ens:
        raise JamstressError(f"{path}: not an ensemble sample (no compression/ensemble metadata)")
    sp = st.pressure_spectrum(pk, n_bins=analysis["n_bins"], n_max=analysis["n_max"], tol=analysis["tol"],
                              k_range=tuple(analysis["k_range"]))
    edges = np.asarray(analysis["k_edges"])
    nb = edges.size - 1
    S, counts, kmean = [None] * nb, [0] * nb, [None] * nb
    for k, s, c in zip(sp.k, sp.S, sp.counts):
        b = int(np.clip(np.searchsorted(edges, k, side="right") - 1, 0, nb - 1))
        S[b], counts[b], kmean[b] = float(s), int(c), float(k)
    vp = st.pressure_variance(pk, analysis["radii"], analysis["variance_method"])
    jam = summary.get("jamming") or {}
    return {"index": int(ens["index"]), "seed": int(ens["seed"]), "file": str(path),
            "git_commit": ens.get("git_commit", "unknown"),
            "packing_fraction": float(summary["packing_fraction"]),
            "jamming_packing_fraction": None if jam.get("packing_fraction") is None else float(jam["packing_fraction"]),
            "pressure": float(st.pressure(pk)), "z": float(summary["z"]), "z_mechanical": float(summary["z_mechanical"]),
            "md_steps": int(summary["md_steps"]), "cycles": int(summary["cycles"]),
            "wall_time_s": float(summary["wall_time_s"]), "relaxed": bool(summary["relaxed"]),
            "sp": {"S": S, "counts": counts, "k": kmean},
            "vp": {"within": [float(v) for v in vp.contributions[0]], "mean": float(st.pressure(pk))}}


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
    from . import stress as st

    samples = sorted(entry["samples"], key=lambda s: s["index"])
    a = entry["analysis"]
    nb = len(a["k_edges"]) - 1
    out = {"n_samples": len(samples), "indices": [s["index"] for s in samples],
           "relaxed_samples": sum(1 for s in samples if s["relaxed"])}
    for name in ("packing_fraction", "jamming_packing_fraction", "pressure", "z", "z_mechanical", "md_steps",
                 "wall_time_s"):
        out[name] = _mean_err([s[name] for s in samples])
    if not samples:
        return out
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
    # ν: fit of the ensemble S_P; error: jackknife over samples (>= 3), else the fit's
    yerr = Se if np.any(np.isfinite(Se)) else None
    out["nu"] = out["nu_err"] = None
    out["nu_error_kind"] = ""
    try:
        f = st.fit_exponent(k, Sk, yerr, tuple(a["nu_range"]))
        out["nu"], out["nu_err"], out["nu_error_kind"] = -f.slope, f.slope_err, "fit"
        if len(samples) >= 3:
            loo = []
            for s in range(len(samples)):
                m, _ = _shell_mean(np.delete(S, s, axis=0))
                loo.append(-st.fit_exponent(k, m[keep], yerr, tuple(a["nu_range"])).slope)
            out["nu_err"], out["nu_error_kind"] = _jackknife(np.array(loo)), "jackknife"
    except JamstressError as exc:
        out["nu_note"] = str(exc)
    # V_P: within-sample variances plus the sample-to-sample spread of the box pressure
    R = np.asarray(a["radii"])
    within = np.array([s["vp"]["within"] for s in samples], dtype=float).reshape(-1, R.size)
    x0 = np.array([s["vp"]["mean"] for s in samples])
    offsets = np.repeat((x0 - x0.mean())[:, None], R.size, axis=1)
    contrib = within + offsets**2
    V = contrib.mean(axis=0)
    Ve = contrib.std(axis=0, ddof=1) / math.sqrt(len(samples)) if len(samples) >= 2 else np.full(R.size, np.nan)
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
        except JamstressError as exc:
            out["eta_note"] = str(exc)
    return out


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
    label = out_label or str(runs)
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
                    if entry[field] != header[field]:
                        raise fail(f"{records}: {key}.{field}", entry[field],
                                   f"differs from this campaign's {header[field]}")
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


def commit_records(records, message: str, retries: int = 10) -> bool:
    """``git add`` + ``git commit -- records`` in the records file's repository (only that file is
    committed; other staged changes stay staged). Retries while another git holds the index lock."""
    records = Path(records).resolve()
    repo = records.parent
    for attempt in range(retries):
        add = subprocess.run(["git", "-C", str(repo), "add", "--", records.name], capture_output=True, text=True)
        if add.returncode == 0:
            done = subprocess.run(["git", "-C", str(repo), "commit", "-q", "-m", message, "--", records.name],
                                  capture_output=True, text=True)
            if done.returncode == 0:
                return True
            if "nothing to commit" in done.stdout + done.stderr or "no changes added" in done.stdout:
                return False
            err = done.stderr
        else:
            err = add.stderr
        if "index.lock" not in err:
            raise JamstressError(f"git commit of {records} failed: {err.strip()}")
        time.sleep(3.0 * (attempt + 1))
    raise JamstressError(f"git commit of {records}: the index stayed locked")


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


def record_and_commit(runs, records, cells=None, commit: bool = True, out_label: str | None = None) -> list[str]:
    new = record(runs, records, cells, out_label)
    if new and commit:
        commit_records(records, _commit_message(records, new))
    return new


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
                 sample_range: tuple[int, int] | None = None, samples: int | None = None, commit: bool = False,
                 threads: int = 1, checkpoint_interval: float = 300.0, log: Callable[[str], None] | None = None,
                 progress: Callable[[dict], None] | None = None) -> None:
    """Run the campaign's PLAN (or one ``cell``; optionally one ``protocol`` and ``sample_range``) into
    ``out/runs/<cell>`` with one worker; after every finished sample record it into ``records``
    (and ``commit`` it). Resumable: rerunning continues where it stopped."""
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
                log(f"{c}: {st['done']}/{st['total']} done, eta {'?' if eta is None else f'{eta / 60:.0f} min'}; {live}")
            if progress:
                progress(st)

        if log:
            log(f"{c}: samples {first}..{end - 1} of {', '.join(s.protocol for s in specs)}")
        run_ensembles(specs, out / "runs" / c, workers=1, progress=on_progress, first=first)
        if records is not None:
            _record_logged(out, records, c, commit, log)


def _record_logged(out: Path, records, cell: str, commit: bool, log) -> None:
    """record_and_commit while samples run: a failure is logged (the samples go on; record later)."""
    try:
        new = record_and_commit(out / "runs", records, [cell], commit, str(out))
    except Exception as exc:  # noqa: BLE001 - never stop a running campaign for its bookkeeping
        if log:
            log(f"recording failed ({type(exc).__name__}: {exc}); run --record-only later")
        return
    if new and log:
        log(f"recorded {', '.join(new)}")


def reproduce_scaling(out, *, records=None, cell=None, protocol=None, sample_range=None, samples=None,
                      commit=False, record_only=False, quiet=False, overrides=None) -> Path:
    """``jamstress reproduce --preset scaling``: run (or resume) the plan or one cell, record every finished
    sample into ``records`` (default ``out/scaling.json``), then write the report from the records."""
    out = Path(out)
    fixed = {k: v for k, v in (overrides or {}).items() if v is not None}
    if fixed:
        name = next(iter(fixed))
        raise fail(name.replace("_", "-"), fixed[name], "the scaling preset fixes the model, N per cell and one "
                   "CPU worker (docs/scaling.md); choose a --cell instead")
    records = Path(records) if records is not None else out / "scaling.json"
    rng = parse_range(sample_range)

    def log(text):
        if not quiet:
            print(f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())} {text}", flush=True)

    if record_only:
        if cell is not None:
            _cell(cell)
        new = record_and_commit(out / "runs", records, [cell] if cell else None, commit, str(out))
        log(f"recorded {', '.join(new) if new else 'nothing new'}")
    else:
        record_and_commit(out / "runs", records, [cell] if cell else None, commit, str(out))
        run_campaign(out, records, cell=cell, protocol=protocol, sample_range=rng, samples=samples, commit=commit,
                     log=log)
    return records
