"""``docs/scaling.md`` and its figures from the records alone: Q1 σ-levels, Q2 trends and verdicts."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from ..report import PAPER
from .plan import (analysis_parameters, CELLS, DT, JACKKNIFE_MIN_SAMPLES, MASTER_SEED, _model, _num, PLAN,
                   PROTOCOL_NAMES, Q2_RUNG, RUNGS, START_PACKING_FRACTION)
from .records import entry_key, load_records, recorded_samples
from .statistics import _jackknife, leave_one_out_exponents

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
    from .. import plotting  # noqa: F401 - selects the Agg backend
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
    from ..ensemble import Manifest, sample_paths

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
         f"Generated by `jamstress scaling record` (or `jamstress scaling report`) from `{records.name}` alone "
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
         "jamstress scaling run --out runs/scaling --records docs/scaling.json --commit",
         "jamstress scaling run --cell n400-r1e-4 --protocol frictional --sample-range 0:2 --out runs/scaling",
         "jamstress scaling record --out runs/scaling --records docs/scaling.json --commit",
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
