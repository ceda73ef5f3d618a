"""Per-sample records, the records file (atomic, under a lock) and recording finished samples into it."""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
from pathlib import Path

import numpy as np

from ..errors import JamstressError, fail
from .plan import analysis_parameters, _cell, cell_command, cell_specs, CELLS, PROTOCOL_NAMES, RECORDS_VERSION
from .statistics import ensemble_from_records

# ---------------------------------------------------------------------------- per-sample records
def sample_contributions(packing, analysis: dict) -> dict:
    """One packing's additive parts of the ensemble S_P and V_P on the fixed bins and radii of ``analysis``.

    sp: S (shell mean of A|P_k|², None where the bin has no mode), counts (modes, ±k both), k (their
    mean |k|), one entry per k-bin; vp: within (⟨(X − ⟨X⟩_s)²⟩ over the circles of this sample, per
    radius) and mean (its box pressure, the k = 0 term)."""
    from .. import stress as st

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
    from ..packing import Packing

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
    from ..ensemble import Manifest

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
