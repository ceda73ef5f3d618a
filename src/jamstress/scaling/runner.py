"""Running the campaign: cells one after another on the ensemble machinery, recording as samples finish."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable


from ..errors import fail
from .plan import _cell, cell_specs, Committer, PLAN, PROTOCOL_NAMES
from .records import (entry_key, load_records, record, recorded_samples, recorded_wall_time, records_lock,
                      sample_record, save_records)
from .report import write_report
from .statistics import ensemble_from_records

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
    from ..ensemble import run_ensembles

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


def _record_logged(out: Path, records, cell: str, commit: Committer | None, log) -> None:
    """record_and_commit while samples run: a failure is logged (the samples go on; record later)."""
    try:
        new, _ = record_and_commit(out / "runs", records, [cell], commit, str(out))
    except Exception as exc:  # noqa: BLE001 - never stop a running campaign for its bookkeeping
        if log:
            log(f"recording failed ({type(exc).__name__}: {exc}); run `jamstress scaling record` later")
        return
    if new and log:
        log(f"recorded {', '.join(new)}")


def rerecord(out, records, cell: str, protocol: str, sample_range: tuple[int, int], commit: Committer | None = None,
             log=None) -> list[str]:
    """Run samples ``sample_range`` of one cell and protocol afresh into ``out`` and replace their records in
    ``records`` (after an engine change that alters bits on purpose); other samples keep their records."""
    if protocol not in PROTOCOL_NAMES:
        raise fail("protocol", protocol, f"rerecord needs one of {', '.join(PROTOCOL_NAMES)}")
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
    """``jamstress scaling run|record|rerecord``: run (or resume) the plan or one cell, record every finished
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


