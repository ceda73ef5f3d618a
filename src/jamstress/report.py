"""The report of ``jamstress reproduce``: figures equivalent to the paper's Figs. 1–6, a table, index.html and report.md.

Simulation panels only (the paper's experimental panels need photoelastic data: ``jamstress
import pegs`` then ``jamstress analyze``). Figures (PNG, and PDF next to them):

1. ``fig1_pressure_spectrum``: S_P(k) of the frictional ensemble with a k⁻¹ guide (paper Fig. 1b).
2. ``fig2_torque_spectrum``: S_τ(k) of the frictional ensemble with a k² guide (Fig. 2).
3. ``fig3_pressure_variance``: V_P(R) of the frictional ensemble, R⁻¹ and R⁻² guides (Fig. 3b).
4. ``fig4_force_chains``: force chains of frictional sample 0 (Fig. 4b).
5. ``fig5_frictionless_until_jamming``: force chains, V_P(R), S_P(k) of that protocol (Fig. 5).
6. ``fig6_protocol_comparison``: S_P/⟨P⟩², V_P/⟨P⟩² and S_τ/⟨P⟩² of every protocol on common
   axes (the comparison the paper makes between Figs. 1–3 and 5–6).

Uncertainties: sample means carry the standard error over samples; S_P, S_τ and V_P carry
the standard errors stored by ``analyze``; ν carries its fit error, η its jackknife error over
samples (``stress.fit_eta``). The paper's two claims get one verdict each, with its σ-level
(the difference in standard errors): the **amplitude** (frictional packings fluctuate more: the
ratio of S_P/⟨P⟩² in the lowest k bin, frictional over frictionless-until-jamming, and the ratio of
V_P/⟨P⟩² at the largest R; "shown" when both are beyond two standard errors, "shown by … only" when
one is) and the
**decay** (their fluctuations decay more slowly: η of the frictional packings below the other's by
more than two standard errors). The report also says where the run's settings stand against the
paper's (N, rung, model).
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np

from .errors import JamstressError

PAPER = {  # the seed paper's values (N = 16000 simulations); None: not given there
    "frictional": {"packing_fraction": 0.819, "nu": 1.0, "eta": 1.0, "nu_plus_eta": 2.0},
    "frictionless-until-jamming": {"packing_fraction": 0.846, "nu": 0.0, "eta": 2.0, "nu_plus_eta": 2.0},
    "agitated": {"packing_fraction": None, "nu": 0.0, "eta": 2.0, "nu_plus_eta": 2.0},
}
COLORS = {"frictional": "tab:red", "frictionless-until-jamming": "tab:blue", "agitated": "tab:green"}
FIGURES = ("fig1_pressure_spectrum", "fig2_torque_spectrum", "fig3_pressure_variance", "fig4_force_chains",
           "fig5_frictionless_until_jamming", "fig6_protocol_comparison")


def _mean_err(values) -> tuple[float, float]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan


def protocol_table(summaries: dict, analyses: dict) -> dict:
    """Per protocol: sample means ± standard errors of φ, φ_J, Z, Z (non-rattlers), P, wall time, and ν, η;
    ``relaxed_samples``: how many final states met the force tolerance."""
    table = {}
    for proto, rows in summaries.items():
        ex = analyses[proto]["exponents"]
        t = {"samples": len(rows), "n": rows[0].get("n_particles"),
             "relaxed_samples": sum(1 for s in rows if s.get("relaxed"))}
        for name, get in (("packing_fraction", lambda s: s["packing_fraction"]),
                          ("jamming_packing_fraction", lambda s: s["jamming"].get("packing_fraction")),
                          ("z", lambda s: s["z"]), ("z_mechanical", lambda s: s["z_mechanical"]),
                          ("pressure", lambda s: s["pressure"]), ("wall_time_s", lambda s: s["wall_time_s"]),
                          ("md_steps", lambda s: s["md_steps"])):
            t[name] = _mean_err([get(s) for s in rows])
        for name in ("nu", "eta", "nu_plus_eta"):
            t[name] = (float(ex.get(name, math.nan)), float(ex.get(f"{name}_err", math.nan)))
        table[proto] = t
    return table


def protocol_effect(analyses: dict, table: dict) -> dict | None:
    """Small-k S_P ratio and η of frictional vs frictionless-until-jamming (None if one is missing)."""
    a, b = "frictional", "frictionless-until-jamming"
    if a not in analyses or b not in analyses:
        return None
    sa, sb = analyses[a]["pressure_spectrum"], analyses[b]["pressure_spectrum"]
    pa, pb = table[a]["pressure"][0], table[b]["pressure"][0]
    ia, ib = int(np.nanargmin(np.where(np.isfinite(sa.S), sa.k, np.inf))), int(np.nanargmin(np.where(np.isfinite(sb.S), sb.k, np.inf)))
    ra, rb = sa.S[ia] / pa**2, sb.S[ib] / pb**2
    ea, eb = sa.stderr[ia] / pa**2, sb.stderr[ib] / pb**2
    ratio = ra / rb
    ratio_err = ratio * math.hypot(ea / ra, eb / rb)
    diff_sigma = (ra - rb) / math.hypot(ea, eb) if math.hypot(ea, eb) > 0 else math.nan
    (eta_a, eta_ea), (eta_b, eta_eb) = table[a]["eta"], table[b]["eta"]
    eta_sigma = (eta_b - eta_a) / math.hypot(eta_ea, eta_eb) if math.hypot(eta_ea, eta_eb) > 0 else math.nan
    va, vb = analyses[a].get("pressure_variance"), analyses[b].get("pressure_variance")
    vp = {}
    if va is not None and vb is not None and len(va.R) and len(vb.R):
        xa, xb = va.V[-1] / pa**2, vb.V[-1] / pb**2
        exa, exb = va.stderr[-1] / pa**2, vb.stderr[-1] / pb**2
        vp = {"r_max": float(va.R[-1]), "vp_ratio": float(xa / xb),
              "vp_ratio_err": float(xa / xb * math.hypot(exa / xa, exb / xb)),
              "vp_difference_sigma": float((xa - xb) / math.hypot(exa, exb))}
    beyond = {"S_P(k)": bool(diff_sigma > 2)}
    if vp:
        beyond["V_P(R)"] = bool(vp["vp_difference_sigma"] > 2)
    amplitude = all(beyond.values())
    decay = bool(eta_sigma > 2)
    return {"k_min": float(sa.k[ia]), "sp_ratio": float(ratio), "sp_ratio_err": float(ratio_err),
            "sp_difference_sigma": float(diff_sigma), "eta_frictional": eta_a, "eta_frictionless": eta_b,
            "eta_difference_sigma": float(eta_sigma), **vp,
            "amplitude_shown": amplitude, "amplitude_shown_by": [k for k, v in beyond.items() if v],
            "decay_shown": decay, "shown": amplitude and decay}


# ---------------------------------------------------------------------------- figures
def _scaled(obj, field, scale):
    return np.asarray(getattr(obj, field), float) / scale


def write_figures(figdir: Path, analyses: dict, table: dict, first_packings: dict) -> list[Path]:
    """The six figures (module doc) as PNG and PDF in ``figdir``; returns the PNG paths in order."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    from . import plotting
    from .packing import Packing

    figdir.mkdir(parents=True, exist_ok=True)
    pngs = []

    def save(fig_or_ax, name):
        paths = plotting.save_figure(fig_or_ax, figdir / name)
        pngs.append(paths[0])

    def n_of(proto):
        return f"{table[proto]['samples']} samples, N = {table[proto]['n']}"

    fr = "frictional" if "frictional" in analyses else next(iter(analyses))
    ex = table[fr]
    ax = plotting.plot_pressure_spectrum(analyses[fr]["pressure_spectrum"], label=f"{fr} ({n_of(fr)})")
    ax.set_title(f"Fig. 1: pressure spectrum, {fr}; ν = {ex['nu'][0]:.2f} ± {ex['nu'][1]:.2f} (paper: ν ≈ 1)",
                 fontsize=9)
    save(ax, FIGURES[0])
    ax = plotting.plot_torque_spectrum(analyses[fr]["torque_spectrum"], label=f"{fr} ({n_of(fr)})")
    ax.set_title(f"Fig. 2: torque-density spectrum, {fr}: S_τ → 0 as k → 0 (hyperuniform)", fontsize=9)
    save(ax, FIGURES[1])
    ax = plotting.plot_pressure_variance(analyses[fr]["pressure_variance"], label=f"{fr} ({n_of(fr)})")
    ax.set_title(f"Fig. 3: pressure variance, {fr}; η = {ex['eta'][0]:.2f} ± {ex['eta'][1]:.2f} (paper: η ≈ 1)",
                 fontsize=9)
    save(ax, FIGURES[2])
    pk = Packing.load(first_packings[fr])
    ax = plotting.force_chains(pk, title=f"Fig. 4: force chains, {fr} sample 0, φ = {pk.packing_fraction:.3f}, "
                                         f"N = {pk.n} (paper: φ = 0.819)")
    save(ax, FIGURES[3])

    fl = "frictionless-until-jamming"
    fig = plt.figure(figsize=(15, 4.6))
    if fl in analyses:
        t = table[fl]
        pk = Packing.load(first_packings[fl])
        plotting.force_chains(pk, ax=fig.add_subplot(131),
                              title=f"(a) force chains, sample 0, φ = {pk.packing_fraction:.3f} (paper: 0.846)")
        ax = plotting.plot_pressure_variance(analyses[fl]["pressure_variance"], ax=fig.add_subplot(132),
                                             label=f"{fl} ({n_of(fl)})")
        ax.set_title(f"(b) V_P(R): η = {t['eta'][0]:.2f} ± {t['eta'][1]:.2f} (paper: η ≈ 2)", fontsize=9)
        ax = plotting.plot_pressure_spectrum(analyses[fl]["pressure_spectrum"], ax=fig.add_subplot(133),
                                             label=f"{fl} ({n_of(fl)})")
        ax.set_title(f"(c) S_P(k): ν = {t['nu'][0]:.2f} ± {t['nu'][1]:.2f} (paper: S_P → const)", fontsize=9)
        fig.suptitle("Fig. 5: friction switched off until jamming", fontsize=10)
    else:
        fig.text(0.5, 0.5, "protocol frictionless-until-jamming not in this run", ha="center")
    save(fig, FIGURES[4])

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    for proto, res in analyses.items():
        p2 = table[proto]["pressure"][0] ** 2
        color = COLORS.get(proto)
        for ax, name, field_x in ((axes[0], "pressure_spectrum", "k"), (axes[1], "pressure_variance", "R"),
                                  (axes[2], "torque_spectrum", "k")):
            obj = res[name]
            y_field = "V" if name == "pressure_variance" else "S"
            plotting.errorbar(ax, getattr(obj, field_x), _scaled(obj, y_field, p2), _scaled(obj, "stderr", p2),
                               f"{proto} ({n_of(proto)})", color=color)
    ref = analyses[fr]
    p2 = table[fr]["pressure"][0] ** 2
    plotting.guide_line(axes[0], ref["pressure_spectrum"].k, _scaled(ref["pressure_spectrum"], "S", p2), -1.0,
                    r"$\propto k^{-1}$", color="0.4")
    plotting.guide_line(axes[1], ref["pressure_variance"].R, _scaled(ref["pressure_variance"], "V", p2), -1.0,
                    r"$\propto R^{-1}$", factor=1.5, color="0.3")
    plotting.guide_line(axes[1], ref["pressure_variance"].R, _scaled(ref["pressure_variance"], "V", p2), -2.0,
                    r"$\propto R^{-2}$", factor=1 / 1.5, color="0.6")
    plotting.guide_line(axes[2], ref["torque_spectrum"].k, _scaled(ref["torque_spectrum"], "S", p2), 2.0,
                    r"$\propto k^{2}$", anchor=0.2, color="0.4")
    labels = ((plotting.K_LABEL, r"$S_P(k)/\langle P\rangle^2$ (length$^2$)", "(a) pressure spectrum"),
              (plotting.R_LABEL, r"$V_P(R)/\langle P\rangle^2$", "(b) pressure variance"),
              (plotting.K_LABEL, r"$S_\tau(k)/\langle P\rangle^2$ (length$^2$)", "(c) torque-density spectrum"))
    for ax, (xl, yl, title) in zip(axes, labels):
        plotting.log_axes(ax, xl, yl, legend_size=7)
        ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels of short log ranges overlap
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(title, fontsize=9)
    fig.suptitle("Fig. 6: protocol comparison at the same pressure (normalised by ⟨P⟩²)", fontsize=10)
    save(fig, FIGURES[5])
    return pngs


# ---------------------------------------------------------------------------- table and documents
def _fmt(value, err=None, digits=3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if err is None or not math.isfinite(err):
        return f"{value:.{digits}g}" if abs(value) >= 1e4 else f"{value:.{digits}f}"
    return f"{value:.{digits}f} ± {err:.{digits}f}"


def table_rows(table: dict) -> list[list[str]]:
    rows = [["quantity", *[f"{p} (measured)" for p in table], *[f"{p} (paper)" for p in table]]]
    fields = (("samples × N", None), ("relaxed final states", "relaxed_samples"), ("φ", "packing_fraction"),
              ("φ_J", "jamming_packing_fraction"),
              ("Z", "z"), ("Z (non-rattlers)", "z_mechanical"), ("P", "pressure"), ("ν", "nu"), ("η", "eta"),
              ("ν + η", "nu_plus_eta"), ("wall time per sample (s)", "wall_time_s"), ("MD steps per sample", "md_steps"))
    for label, key in fields:
        if key is None:
            row = [label, *[f"{t['samples']} × {t['n']}" for t in table.values()],
                   *["? × 16000" for _ in table]]
        elif key == "relaxed_samples":
            row = [label, *[f"{t[key]} of {t['samples']}" for t in table.values()], *["all" for _ in table]]
        else:
            digits = 0 if key in ("wall_time_s", "md_steps") else 3
            row = [label, *[_fmt(*t[key], digits=digits) if digits else f"{t[key][0]:.3g}" for t in table.values()],
                   *[_fmt(PAPER.get(p, {}).get(key)) for p in table]]
        rows.append(row)
    return rows


def _relaxation_warning(table: dict) -> str:
    """A warning sentence when some final states did not meet the force tolerance, else ""."""
    bad = [f"{t['samples'] - t['relaxed_samples']} of {t['samples']} {p}" for p, t in table.items()
           if t["relaxed_samples"] < t["samples"]]
    if not bad:
        return ""
    return ("Warning: final states not relaxed to the force tolerance (" + ", ".join(bad) + "); their "
            "stresses are not those of mechanically balanced packings (see max_force in the sample files).")


def _shown(flag: bool) -> str:
    return "shown" if flag else "NOT shown"


def effect_verdicts(effect: dict | None) -> list[str]:
    """The two verdicts (amplitude, decay), each one sentence with its σ-levels."""
    if effect is None:
        return ["The protocol effect needs both the frictional and the frictionless-until-jamming ensembles."]
    vp = (f" and V_P/⟨P⟩² at the largest R = {effect['r_max']:.2f} is {effect['vp_ratio']:.2f} ± "
          f"{effect['vp_ratio_err']:.2f} times ({effect['vp_difference_sigma']:.1f}σ)" if "vp_ratio" in effect else "")
    by = effect.get("amplitude_shown_by", [])
    amplitude = ("shown" if effect["amplitude_shown"] else f"shown by {' and '.join(by)} only" if by else "NOT shown")
    return [f"Amplitude (frictional packings fluctuate more): {amplitude} beyond 2σ: "
            f"S_P/⟨P⟩² at the lowest k = {effect['k_min']:.3f} is {effect['sp_ratio']:.2f} ± "
            f"{effect['sp_ratio_err']:.2f} times that of the frictionless-until-jamming packings "
            f"({effect['sp_difference_sigma']:.1f}σ){vp}.",
            f"Decay (their fluctuations decay more slowly, smaller η): {_shown(effect['decay_shown'])} beyond 2σ: "
            f"η = {effect['eta_frictional']:.2f} (frictional) vs {effect['eta_frictionless']:.2f} (frictionless "
            f"until jamming), {effect['eta_difference_sigma']:.1f}σ (the paper: η ≈ 1 against a faster decay)."]


# the seed paper's settings (N, rung); its model constants are in PRB 103, 054110, not known here
PAPER_SETTINGS = {"n": 16000, "strain_step": 2e-5, "force_tol": 1e-7}


def settings_text(parameters: dict) -> str:
    """Where the run's N, rung and model stand against the paper's (one sentence)."""
    from .model import HertzMindlin
    from .protocols import CompressSettings

    c = CompressSettings(**{k: v for k, v in parameters.get("compress", {}).items() if k != "protocol"})
    m = HertzMindlin(**parameters.get("model", {}))
    n = parameters.get("n")
    capped = (f"relaxations capped at {c.max_relax_steps:g} MD steps" +
              (" (the final state relaxed to the tolerance)" if c.final_relax_steps else ""))
    rung = ("the paper's rung" if (c.strain_step, c.force_tol) == (PAPER_SETTINGS["strain_step"],
                                                                   PAPER_SETTINGS["force_tol"])
            else f"a finite-rate rung: strain step {c.strain_step:g}, |F|, |τ| < {c.force_tol:g}, {capped}")
    damping = (f"γ_n {m.gamma_n:g}" if m.damping == "viscoelastic" else f"restitution e = {m.restitution:g}")
    return (f"Settings against the paper's: N = {n} (paper {PAPER_SETTINGS['n']}); {rung} (paper: strain step "
            f"{PAPER_SETTINGS['strain_step']:g}, every relaxation to |F|, |τ| < {PAPER_SETTINGS['force_tol']:g}); model "
            f"μ {m.mu:g}, k_n {m.kn:g}, {m.damping} damping ({damping}), dt {c.dt:g} (the paper's constants are in "
            "PRB 103, 054110, not known here; docs/calibration.md, docs/damping.md).")


def write_report(outdir, *, analyses: dict, summaries: dict, first_packings: dict, command: str,
                 parameters: dict) -> dict:
    """Figures, ``report.md``, ``index.html`` and ``results.json`` in ``outdir``; returns the results dict.

    analyses       : protocol -> ``load_analysis`` dict;  summaries : protocol -> list of compression summaries
    first_packings : protocol -> path of the packing drawn as force chains
    command, parameters : recorded verbatim in the report
    """
    outdir = Path(outdir)
    if not analyses:
        raise JamstressError("report: no analysed protocol")
    table = protocol_table(summaries, analyses)
    effect = protocol_effect(analyses, table)
    pngs = write_figures(outdir / "figures", analyses, table, first_packings)
    rows = table_rows(table)
    verdicts = effect_verdicts(effect)
    settings = settings_text(parameters)
    statements = [s for s in (_relaxation_warning(table), *verdicts) if s]  # the report's opening paragraphs
    results = {"table": table, "effect": effect, "verdicts": verdicts, "settings": settings, "command": command,
               "parameters": parameters,
               "figures": [str(p.relative_to(outdir)) for p in pngs]}
    (outdir / "results.json").write_text(json.dumps(results, indent=1, default=str))
    captions = {
        FIGURES[0]: "S_P(k) of the frictional packings; dashed: k⁻¹ (paper Fig. 1b).",
        FIGURES[1]: "S_τ(k) of the frictional packings; dashed: k² (torque hyperuniformity, paper Fig. 2).",
        FIGURES[2]: "V_P(R) of the frictional packings; dashed: R⁻¹ and R⁻² (paper Fig. 3b).",
        FIGURES[3]: "Force chains (|F| ≥ mean) of frictional sample 0 (paper Fig. 4b).",
        FIGURES[4]: "Friction switched off until jamming: force chains, V_P(R), S_P(k) (paper Fig. 5).",
        FIGURES[5]: "Both protocols at the same pressure, normalised by ⟨P⟩² (paper Figs. 1–3 vs 5).",
    }
    md = ["# jamstress reproduce: protocol dependence of stress correlations", "",
          f"Command: `{command}`", "", *[line for v in statements for line in (v, "")], settings, "",
          "| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    md += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    md += ["", "Errors: standard error over samples; ν: fit error, η: jackknife over samples "
           "(ranges in the analysis files). "
           "Paper values: N = 16000 simulations of the seed paper; sample counts are not given there.", ""]
    for png in pngs:
        md += [f"![{png.stem}](figures/{png.name})", "", captions[png.stem], ""]
    md += ["## Parameters", "", "```json", json.dumps(parameters, indent=1, default=str), "```", ""]
    (outdir / "report.md").write_text("\n".join(md))

    esc = html.escape
    h = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
         "<title>jamstress reproduce</title>",
         "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
         "td,th{border:1px solid #999;padding:3px 8px}img{max-width:100%}figure{margin:1em 0}</style>",
         "</head>", "<body>", "<h1>jamstress reproduce: protocol dependence of stress correlations</h1>",
         f"<p>Command: <code>{esc(command)}</code></p>",
         *[f"<p>{esc(v)}</p>" for v in statements],
         f"<p>{esc(settings)}</p>", "<table>",
         "<tr>" + "".join(f"<th>{esc(c)}</th>" for c in rows[0]) + "</tr>"]
    h += ["<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows[1:]]
    h += ["</table>", "<p>Errors: standard error over samples; ν: fit error, η: jackknife over samples. "
          "Paper values: N = 16000 simulations of the seed paper.</p>"]
    for png in pngs:
        h += [f'<figure><img src="figures/{esc(png.name)}" alt="{esc(png.stem)}">'
              f"<figcaption>{esc(captions[png.stem])}</figcaption></figure>"]
    h += ["<h2>Parameters</h2>", f"<pre>{esc(json.dumps(parameters, indent=1, default=str))}</pre>", "</body>",
          "</html>"]
    (outdir / "index.html").write_text("\n".join(h))
    return results
