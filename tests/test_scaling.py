"""The scaling campaign's records (docs/scaling.json): ensemble numbers from per-sample records alone."""

import json
import math
import multiprocessing
import time
from pathlib import Path

import numpy as np
import pytest

from jamstress import scaling
from jamstress import stress as st
from jamstress.errors import JamstressError
from jamstress.stress import synthetic

RECORDS = Path(__file__).resolve().parents[1] / "docs" / "scaling.json"


def _analysis(packings, n_bins=6, n_radii=5):
    """Fixed bins and radii for the synthetic packings (as analysis_parameters does for a campaign N)."""
    lmin = min(min(p.box) for p in packings)
    lmax = max(max(p.box) for p in packings)
    k_range = [2 * math.pi / lmax, 2 * math.pi * 16 / lmin]
    edges = np.geomspace(k_range[0] * (1 - 1e-9), k_range[1] * (1 + 1e-9), n_bins + 1)
    return {"n_bins": n_bins, "n_max": 16, "tol": 1e-10, "k_range": k_range, "k_edges": list(edges),
            "radii": list(np.geomspace(1.0, lmin / 4, n_radii)), "variance_method": "fourier",
            "nu_range": [0.0, 3.0], "eta_range": [1.5, lmin / 4]}


def test_ensemble_numbers_from_records_equal_the_stress_api_on_the_packings():
    # four force-balanced random packings with different boxes: the per-sample parts recombine into
    # exactly what jamstress.stress computes on the whole ensemble (S_P, V_P, errors, ν, η and jackknife)
    packings = [synthetic.balanced_contacts(150, density, seed) for density, seed in
                ((1.2, 1), (1.25, 2), (1.18, 3), (1.22, 4))]
    a = _analysis(packings)
    recs = []
    for s, p in enumerate(packings):
        parts = scaling.sample_contributions(p, a)
        recs.append({"index": s, "pressure": parts["vp"]["mean"], "relaxed": True, "packing_fraction": 0.8,
                     "jamming_packing_fraction": None, "z": 4.0, "z_mechanical": 4.0, "md_steps": 1,
                     "wall_time_s": 1.0, **parts})
    e = scaling.ensemble_from_records({"samples": recs[::-1], "analysis": a})  # order does not matter
    kw = {"n_bins": a["n_bins"], "n_max": a["n_max"], "tol": a["tol"], "k_range": tuple(a["k_range"])}
    sp = st.pressure_spectrum(packings, **kw)
    assert np.allclose(e["sp"]["k"], sp.k, rtol=1e-13, atol=0)
    assert np.allclose(e["sp"]["S"], sp.S, rtol=1e-13, atol=0)
    assert np.allclose(np.array(e["sp"]["S_err"], dtype=float), sp.stderr, rtol=1e-12, atol=0, equal_nan=True)
    P = np.mean([st.pressure(p) for p in packings])
    assert np.allclose(e["sp"]["S_over_P2"], sp.S / P**2, rtol=1e-13, atol=0)
    vp = st.pressure_variance(packings, a["radii"], "fourier")
    assert np.allclose(e["vp"]["V"], vp.V, rtol=1e-9, atol=0)  # box pressure exact, the NUFFT's k = 0 to 1e-10
    assert np.allclose(e["vp"]["V_err"], vp.stderr, rtol=1e-8, atol=0)
    eta = st.fit_eta(vp, tuple(a["eta_range"]))
    assert e["eta_error_kind"] == "jackknife" == eta.error_kind
    assert e["eta"] == pytest.approx(eta.value, rel=1e-8)
    assert e["eta_err"] == pytest.approx(eta.err, rel=1e-6)
    nu = st.fit_nu(sp, tuple(a["nu_range"]))
    assert e["nu"] == pytest.approx(nu.value, rel=1e-12)
    # ν's jackknife: the same weighted fit of every leave-one-out ensemble, spectra recomputed on 3 packings
    loo = np.array([-st.fit_exponent(sp.k, st.pressure_spectrum(packings[:s] + packings[s + 1:], **kw).S,
                                     sp.stderr, tuple(a["nu_range"])).slope for s in range(4)])
    assert e["nu_error_kind"] == "jackknife"
    assert e["nu_err"] == pytest.approx(math.sqrt(3 / 4 * np.sum((loo - loo.mean()) ** 2)), rel=1e-10)


def _close(a, b, path=""):
    """Recursive equality; floats to 1e-12 relative (the numbers are recomputed, not copied)."""
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys {sorted(set(a) ^ set(b))}"
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), f"{path}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, (int, float)):
        assert b == pytest.approx(a, rel=1e-12, abs=0), path
    else:
        assert a == b, path


def test_every_ensemble_number_in_docs_scaling_json_is_recomputed_from_its_sample_records():
    data = scaling.load_records(RECORDS)
    recorded = {k: e for k, e in data["entries"].items() if e["samples"]}
    assert recorded, f"{RECORDS} holds no recorded sample"
    for key, entry in recorded.items():
        cell = scaling.CELLS[entry["cell"]]
        assert key == scaling.entry_key(entry["cell"], entry["protocol"])
        # the header is this campaign's: model constants, rung and the fixed analysis of its N
        assert entry["n"] == cell["n"] and entry["rung"] == cell["rung"]
        assert entry["model"]["mu"] == scaling.MODEL["mu"] and entry["model"]["gamma_n"] == scaling.MODEL["gamma_n"]
        for name, value in scaling.RUNGS[cell["rung"]].items():
            assert entry["compress"][name] == value, f"{key}: compress.{name}"
        assert entry["dt"] == scaling.DT and entry["master_seed"] == scaling.MASTER_SEED
        _close(scaling.analysis_parameters(entry["n"]), entry["analysis"], f"{key}.analysis")
        assert [s["index"] for s in entry["samples"]] == sorted({s["index"] for s in entry["samples"]})
        _close(entry["ensemble"], json.loads(json.dumps(scaling.ensemble_from_records(entry))), f"{key}.ensemble")


def test_scaling_preset_refuses_unknown_cells_and_model_overrides(tmp_path):
    with pytest.raises(JamstressError, match="cell = 'n401'"):
        scaling.reproduce_scaling(tmp_path, cell="n401", quiet=True)
    with pytest.raises(JamstressError, match="mu = 0.5"):
        scaling.reproduce_scaling(tmp_path, overrides={"mu": 0.5}, quiet=True)
    with pytest.raises(JamstressError, match="workers = 0"):
        scaling.reproduce_scaling(tmp_path, cell="n400-r3e-4", overrides={"workers": 0}, quiet=True)
    with pytest.raises(JamstressError, match="sample_range = '3:1'"):
        scaling.reproduce_scaling(tmp_path, cell="n400-r3e-4", sample_range="3:1", quiet=True)
    assert not (tmp_path / "runs").exists()


def _fake_entry(cell, protocol, phi, rng, samples=4):
    """A records entry with made-up per-sample numbers (S_P ∝ 1/k, V_P ∝ R⁻²) and its ensemble."""
    c = scaling.CELLS[cell]
    a = scaling.analysis_parameters(c["n"])
    nb, R = len(a["k_edges"]) - 1, np.asarray(a["radii"])
    kc = np.sqrt(np.array(a["k_edges"][:-1]) * np.array(a["k_edges"][1:]))
    recs = []
    for i in range(samples):
        recs.append({"index": i, "pressure": 72.0 + rng.normal(0, 0.3), "relaxed": True,
                     "packing_fraction": phi + rng.normal(0, 1e-3), "jamming_packing_fraction": phi - 0.02,
                     "z": 3.7, "z_mechanical": 3.75 + rng.normal(0, 0.01), "md_steps": 1000, "wall_time_s": 1.0,
                     "git_commit": "0" * 40, "sp": {"S": list(1e3 / kc * rng.lognormal(0, 0.2, nb)),
                                                    "counts": [8] * nb, "k": list(kc)},
                     "vp": {"within": list(300 / R**2 * rng.lognormal(0, 0.1, R.size)), "mean": 72.0}})
    entry = {"cell": cell, "protocol": protocol, "n": c["n"], "rung": c["rung"], "analysis": a, "samples": recs}
    entry["ensemble"] = json.loads(json.dumps(scaling.ensemble_from_records(entry)))
    return entry


def test_report_flags_a_rung_whose_packing_fraction_differs_beyond_two_sigma(tmp_path):
    rng = np.random.default_rng(5)
    entries = {}
    for cell, phi_frictional in (("n400-r3e-4", 0.825), ("n400-r1e-4", 0.815), ("n1600-r3e-4", 0.824)):
        for proto, phi in (("frictional", phi_frictional), ("frictionless-until-jamming", 0.854)):
            entries[scaling.entry_key(cell, proto)] = _fake_entry(cell, proto, phi, rng)
    records = tmp_path / "scaling.json"
    scaling.save_records(records, {"version": scaling.RECORDS_VERSION, "entries": entries})
    md = scaling.write_report(records).read_text()
    rows = scaling.q1_comparison(scaling.load_records(records))
    phi = {r["protocol"]: r["sigma"] for r in rows if r["quantity"] == "packing_fraction"}
    assert phi["frictional"] > 5  # 0.010 apart with errors of 5e-4
    assert abs(phi["frictionless-until-jamming"]) < 3
    assert f"**{phi['frictional']:+.1f}**" in md
    assert "frictional r3e-4 vs r1e-4: " in md and "N = 400, 1600" in md
    assert scaling.q1_equivalent_rung(rows) is None  # r3e-4's frictional φ is beyond 2σ of r1e-4's
    assert "**Q2's protocol:** " + scaling.q2_protocol_statement(rows) in md and "no rung within 2σ of the r1e-4 rung" in md
    assert (tmp_path / "figures" / "scaling_sp.png").stat().st_size > 0
    assert (tmp_path / "figures" / "scaling_exponents.png").stat().st_size > 0
    # φ against the paper's published φ (0.819 frictional), per rung, fastest first
    data = scaling.load_records(records)
    gaps = scaling.published_gaps(data, "frictional", 0.819)
    assert [r for r, _ in gaps] == ["r3e-4", "r1e-4"]
    assert gaps[0][1] == data["entries"]["n400-r3e-4/frictional"]["ensemble"]["packing_fraction"][0] - 0.819
    assert f"frictional r3e-4 {gaps[0][1]:+.4f}, r1e-4 {gaps[1][1]:+.4f};" in md
    # the protocol difference per N: both protocols' ν (and η) and errors, combined in quadrature
    (d400, d1600) = scaling.protocol_differences(scaling.ladder(data))
    fr, fl = (data["entries"][scaling.entry_key("n1600-r3e-4", p)]["ensemble"] for p in scaling.PROTOCOL_NAMES)
    assert (d400["n"], d1600["n"]) == (400, 1600)
    # both protocols hold samples 0-3 with jackknife errors: the error is the paired jackknife
    paired = scaling.paired_difference_errors(*(data["entries"][scaling.entry_key("n1600-r3e-4", p)]
                                                for p in scaling.PROTOCOL_NAMES))
    delta, err, sigma = d1600["eta"]
    assert delta == fr["eta"] - fl["eta"] and err == paired["eta"] and d1600["paired"] == {"nu": True, "eta": True}
    quadrature = d1600["quadrature"]
    assert quadrature["eta"] == math.hypot(fr["eta_err"], fl["eta_err"]) != err
    nu, nu_err, nu_sigma = d1600["nu"]
    assert sigma == delta / err and nu == fr["nu"] - fl["nu"] and nu_err == paired["nu"]
    assert (f"| 1600 | {scaling.report._fmt(nu, nu_err, 3)} | {nu_sigma:+.1f} | {quadrature['nu']:.2g} | "
            f"{scaling.report._fmt(delta, err, 3)} | {sigma:+.1f} | {quadrature['eta']:.2g} |") in md
    # the trend table: one row per protocol and exponent and per contrast, then the verdict from the contrasts
    trends = scaling.q2_trends(scaling.ladder(data))
    assert [t["label"] for t in trends][-2:] == ["Δν (frictional − frictionless)", "Δη (frictional − frictionless)"]
    for t in trends:
        assert f"| {t['label']} | {scaling.report._trend_cell(t['all'])} | {scaling.report._trend_cell(t['large'])} |" in md
    assert "**Q2 verdict (so far):** " + scaling.q2_verdict(trends) in md
    assert scaling.report._so_far(data, "Q2") == " (so far)"  # the PLAN wants 8 samples at N = 1600; this has 4
    full = {"entries": {scaling.entry_key(cell, p): {"samples": [{}] * n} for cell, n in scaling.PLAN
                        for p in scaling.PROTOCOL_NAMES}}
    assert scaling.report._so_far(full, "Q1") == scaling.report._so_far(full, "Q2") == ""


def test_report_lists_unfinished_samples_with_progress_except_those_the_records_hold(tmp_path):
    """A run directory's manifest can list a sample as unfinished that another run directory finished and
    recorded: the report's progress list leaves it out."""
    from jamstress import ensemble

    rng = np.random.default_rng(6)
    records = tmp_path / "scaling.json"
    entry = _fake_entry("n400-r3e-4", "frictional", 0.825, rng, samples=1)
    scaling.save_records(records, {"version": scaling.RECORDS_VERSION,
                                   "entries": {scaling.entry_key("n400-r3e-4", "frictional"): entry}})
    celldir = tmp_path / "runs" / "n400-r3e-4"
    samples = {}
    for i, cycle in ((0, 11), (1, 22)):
        samples[ensemble.sample_key("frictional", i)] = {"protocol": "frictional", "index": i, "status": "pending"}
        progress = ensemble.sample_paths(celldir, "frictional", i)["progress"]
        progress.parent.mkdir(parents=True, exist_ok=True)
        progress.write_text(json.dumps({"cycle": cycle, "packing_fraction": 0.8, "pressure": 1e-3,
                                        "target_pressure": 72.0, "phase": "compress", "elapsed": 120.0}))
    (celldir / "manifest.json").write_text(json.dumps({"version": ensemble.MANIFEST_VERSION, "ensembles": {},
                                                       "samples": samples}))
    assert [r["key"] for r in scaling.running_samples(tmp_path / "runs")] == [
        "n400-r3e-4/frictional/000", "n400-r3e-4/frictional/001"]
    md = scaling.write_report(records, runs=tmp_path / "runs").read_text()
    assert "- n400-r3e-4/frictional/001: cycle 22, φ 0.8000, P 0.001 / 72, compress, 2 min of wall time" in md
    assert "n400-r3e-4/frictional/000" not in md  # sample 0 is in the records


def test_an_n_with_fit_errors_only_is_marked_and_left_out_of_the_trend(tmp_path):
    """With fewer than JACKKNIFE_MIN_SAMPLES samples ν and η carry fit errors (from one or two samples' per-bin
    spreads), which understate the error: the report marks them and the trend leaves that N out."""
    rng = np.random.default_rng(8)
    entries = {}
    for cell, samples in (("n1600-r3e-4", 4), ("n3200-r3e-4", 4), ("n6400-r3e-4", 2)):
        for proto, phi in (("frictional", 0.824), ("frictionless-until-jamming", 0.854)):
            entries[scaling.entry_key(cell, proto)] = _fake_entry(cell, proto, phi, rng, samples)
    records = tmp_path / "scaling.json"
    scaling.save_records(records, {"version": scaling.RECORDS_VERSION, "entries": entries})
    md = scaling.write_report(records).read_text()
    lad = scaling.ladder(scaling.load_records(records))
    assert [e["ensemble"]["nu_error_kind"] for _, e in lad["frictional"]] == ["jackknife", "jackknife", "fit"]
    trends = scaling.q2_trends(lad)
    assert all(t["all"]["n_values"] == [1600, 3200] for t in trends)
    d6400 = scaling.protocol_differences(lad)[-1]
    assert d6400["n"] == 6400 and d6400["jackknife"] == {"nu": False, "eta": False}
    assert f"| 6400 | {scaling.report._fmt(*d6400['nu'][:2], 3)} | {d6400['nu'][2]:+.1f} (fit) |" in md
    e6400 = lad["frictional"][-1][1]["ensemble"]
    assert f"{scaling.report._fmt(e6400['nu'], e6400['nu_err'], 3)} (fit) |" in md
    assert "| quantity | slope over N = 1600, 3200 (jackknife errors) |" in md


def test_paired_jackknife_cancels_what_both_protocols_share_and_needs_the_same_samples():
    """The Δ error leaves pair i out of both protocols at once: a frictionless ensemble whose samples are
    the frictional ones scaled by one constant (identical fluctuations, so every leave-one-out exponent is
    the same) has a paired error of zero, where the quadrature sum is √2 × the jackknife error. The
    leave-one-out values are those of the ensemble's own jackknife; unmatched samples fall back to the
    quadrature sum, marked (q)."""
    rng = np.random.default_rng(11)
    fr = _fake_entry("n1600-r3e-4", "frictional", 0.824, rng, samples=5)
    fl = json.loads(json.dumps(fr))
    fl["protocol"] = "frictionless-until-jamming"
    for s in fl["samples"]:
        s["sp"]["S"] = [2.5 * v for v in s["sp"]["S"]]
        s["vp"]["within"] = [2.5 * v for v in s["vp"]["within"]]
    fl["ensemble"] = scaling.ensemble_from_records(fl)
    loo = scaling.leave_one_out_exponents(fr)
    assert loo["indices"] == [0, 1, 2, 3, 4]
    for name in ("nu", "eta"):
        assert scaling.statistics._jackknife(loo[name]) == pytest.approx(fr["ensemble"][f"{name}_err"], rel=1e-12)
    lad = {"frictional": [(1600, fr)], "frictionless-until-jamming": [(1600, fl)]}
    (d,) = scaling.protocol_differences(lad)
    for name in ("nu", "eta"):
        assert d["quadrature"][name] == pytest.approx(math.sqrt(2) * fr["ensemble"][f"{name}_err"], rel=1e-9)
        assert d["quadrature"][name] > 0.01 and d["paired"][name] and d[name][1] == pytest.approx(0.0, abs=1e-9)
    fl["samples"] = fl["samples"][1:]  # pairs no longer complete: no paired error, the quadrature sum instead
    fl["ensemble"] = scaling.ensemble_from_records(fl)
    assert scaling.paired_difference_errors(fr, fl) == {"nu": None, "eta": None}
    (d,) = scaling.protocol_differences(lad)
    assert d["paired"] == {"nu": False, "eta": False}
    assert d["nu"][1] == d["quadrature"]["nu"] == math.hypot(fr["ensemble"]["nu_err"], fl["ensemble"]["nu_err"])
    assert scaling.report._difference_cells(d, "nu").startswith(f"{scaling.report._fmt(*d['nu'][:2], 3)} (q) | ")


# The recorded sample that the bitwise test reruns: the cheapest N = 400 sample of the campaign.
# When an engine change alters bits on purpose, re-record it (one command, then commit docs/scaling.*):
#   jamstress scaling rerecord --cell n400-r3e-4 --protocol frictional --sample-range 0:1 \
#       --out /tmp/rerecord --records docs/scaling.json
# It reruns a whole compression (8.1e6 MD steps, about 2-7 min on one shared core), so it is a validation test:
#   python -m pytest -m validation tests/test_scaling.py
RERUN = ("n400-r3e-4", "frictional", 0)


@pytest.mark.validation
def test_recorded_n400_sample_rerun_with_its_command_gives_its_phi_bit_for_bit(tmp_path):
    import shlex
    import subprocess
    import sys

    cell, protocol, index = RERUN
    entry = scaling.load_records(RECORDS)["entries"][scaling.entry_key(cell, protocol)]
    rec = next(s for s in entry["samples"] if s["index"] == index)
    command = scaling.cell_command(cell, str(tmp_path), protocol, (index, index + 1))
    src = Path(scaling.__file__).resolve().parents[2]  # the src directory of the jamstress that runs
    done = subprocess.run([sys.executable, "-m", "jamstress.cli", *shlex.split(command)[1:]], capture_output=True,
                          text=True, env={**__import__("os").environ, "PYTHONPATH": str(src)})
    assert done.returncode == 0, done.stderr[-2000:]
    new = next(s for s in scaling.load_records(tmp_path / "scaling.json")["entries"][
        scaling.entry_key(cell, protocol)]["samples"] if s["index"] == index)
    how = (f"{cell}/{protocol}/{index:03d}, recorded by commit {rec['git_commit'][:10]}, rerun with `{command}`; "
           "if the engine changed bits on purpose, re-record it (see RERUN above)")
    assert new["md_steps"] == rec["md_steps"], how
    assert new["packing_fraction"] == rec["packing_fraction"], how  # bit for bit: JSON keeps every float exactly
    assert new["pressure"] == rec["pressure"] and new["z_mechanical"] == rec["z_mechanical"], how


def test_difference_sigma_of_one_sample_against_an_ensemble_uses_the_ensemble_spread():
    # an ensemble of 4 with standard error 0.1 has sample spread 0.2; one new sample's σ is 0.2·√(1 + 1/4)
    assert scaling.difference_sigma(("x", 1.0, None), ("x", 0.0, 0.1), 1, 4) == pytest.approx(1 / (0.2 * math.sqrt(1.25)))
    assert scaling.difference_sigma(("x", 1.0, 0.3), ("x", 0.0, 0.4), 4, 4) == pytest.approx(2.0)
    assert scaling.difference_sigma(("x", 1.0, None), ("x", 0.0, None), 1, 1) is None


SUMMARY = {"packing_fraction": 0.82, "z": 3.6, "z_mechanical": 3.7, "md_steps": 123, "cycles": 4,
           "wall_time_s": 5.0, "relaxed": True, "jamming": {"packing_fraction": 0.80}}


def _finished_sample(runs, cell, index=1):
    """One finished frictional sample of ``cell`` in the ensemble layout (a force-balanced random packing
    standing in for a compression); returns (manifest, packing)."""
    from jamstress.ensemble import Manifest, sample_paths

    manifest = Manifest(runs / cell)
    for spec in scaling.cell_specs(cell, 2):
        manifest.add(spec)
    path = sample_paths(runs / cell, "frictional", index)["file"]
    path.parent.mkdir(parents=True)
    packing = synthetic.balanced_contacts(400, 1.2, 7)
    packing.save(path, metadata={"compression": SUMMARY, "ensemble": {
        "protocol": "frictional", "index": index, "seed": 99, "master_seed": 1, "git_commit": "abc"}})
    manifest.data["samples"][f"frictional/{index:03d}"].update(status="done")
    manifest.save()
    return manifest, packing


def test_record_reads_finished_sample_files_once_and_refuses_other_settings(tmp_path):
    from jamstress.ensemble import sample_paths

    runs, cell = tmp_path / "runs", "n400-r3e-4"
    manifest, packing = _finished_sample(runs, cell)
    records = tmp_path / "scaling.json"
    assert scaling.record(runs, records) == ["n400-r3e-4/frictional/001"]
    assert scaling.record(runs, records) == []  # recorded once
    data = scaling.load_records(records)
    assert set(data["entries"]) == {"n400-r3e-4/frictional", "n400-r3e-4/frictionless-until-jamming"}
    entry = data["entries"]["n400-r3e-4/frictional"]
    (rec,) = entry["samples"]
    assert (rec["index"], rec["seed"], rec["git_commit"], rec["md_steps"]) == (1, 99, "abc", 123)
    assert rec["jamming_packing_fraction"] == 0.80 and rec["file"] == "n400-r3e-4/frictional/sample_001.h5"
    assert rec["pressure"] == st.pressure(packing)
    assert (entry["strain_step"], entry["max_relax_steps"], entry["force_tol"], entry["dt"]) == (3e-4, 20000, 1e-6, 1e-4)
    assert entry["command"] == f"jamstress scaling run --cell n400-r3e-4 --out {tmp_path}"
    assert entry["ensemble"]["packing_fraction"] == [0.82, None]
    entry["compress"]["strain_step"] = 1e-3  # records made with other settings are not extended
    scaling.save_records(records, data)
    manifest.data["samples"]["frictional/000"].update(status="done")
    packing.save(sample_paths(runs / cell, "frictional", 0)["file"], metadata={"compression": SUMMARY,
                 "ensemble": {"protocol": "frictional", "index": 0, "seed": 98, "master_seed": 1}})
    manifest.save()
    with pytest.raises(JamstressError, match="compress"):
        scaling.record(runs, records)


def test_record_accepts_analysis_bins_that_differ_by_roundoff_and_keeps_the_entry_s_own(tmp_path):
    """Another numpy rounds the computed bins' last bits differently (it did: 4e-16 in k_edges at N = 6400 on
    a fresh machine): a new sample is recorded on the entry's own bins; a real difference is refused."""
    from jamstress.ensemble import sample_paths

    runs, cell = tmp_path / "runs", "n400-r3e-4"
    manifest, packing = _finished_sample(runs, cell)
    records = tmp_path / "scaling.json"
    scaling.record(runs, records)
    data = scaling.load_records(records)
    stored = data["entries"]["n400-r3e-4/frictional"]["analysis"]
    stored["k_edges"] = [np.nextafter(k, np.inf) for k in stored["k_edges"]]
    stored["radii"][1] *= 1 + 4e-16
    assert stored != scaling.analysis_parameters(400)
    scaling.save_records(records, data)
    manifest.data["samples"]["frictional/000"].update(status="done")
    packing.save(sample_paths(runs / cell, "frictional", 0)["file"], metadata={"compression": SUMMARY,
                 "ensemble": {"protocol": "frictional", "index": 0, "seed": 98, "master_seed": 1}})
    manifest.save()
    assert scaling.record(runs, records) == ["n400-r3e-4/frictional/000"]
    entry = scaling.load_records(records)["entries"]["n400-r3e-4/frictional"]
    assert entry["analysis"] == stored and [s["index"] for s in entry["samples"]] == [0, 1]
    a, b = (s["sp"] for s in entry["samples"])  # the same packing twice: the same contributions
    assert a == b
    data = scaling.load_records(records)
    data["entries"]["n400-r3e-4/frictional"]["analysis"]["k_edges"][2] *= 1 + 1e-9
    scaling.save_records(records, data)
    with pytest.raises(JamstressError, match="analysis"):
        scaling.record(runs, records)


def _record_slowly(runs, records, cell):
    # a slow sample analysis widens the window between reading and writing the records file
    real = scaling.sample_record
    scaling.sample_record = lambda *a: (time.sleep(1.0), real(*a))[1]
    scaling.record_and_commit(runs, records, [cell], commit=None)


def test_record_only_records_finished_samples_and_writes_the_report_even_when_nothing_is_new(tmp_path):
    out, records = tmp_path / "out", tmp_path / "scaling.json"
    _finished_sample(out / "runs", "n400-r3e-4")
    scaling.reproduce_scaling(out, records=records, cell="n400-r3e-4", record_only=True, quiet=True)
    assert scaling.recorded_samples(records, "n400-r3e-4") == {("frictional", 1)}
    report = records.parent / "scaling.md"
    report.unlink()
    scaling.reproduce_scaling(out, records=records, record_only=True, quiet=True)
    assert report.exists()
    assert scaling.recorded_samples(records, "n400-r3e-4") == {("frictional", 1)}


def test_campaign_processes_recording_different_cells_into_one_records_file_lose_no_sample(tmp_path):
    """Two campaign processes (one per cell) that finish a sample at the same moment both end up in the
    records: records_lock serialises read, change and write of the records file."""
    runs, records = tmp_path / "runs", tmp_path / "scaling.json"
    cells = ("n400-r3e-4", "n400-r1e-4")
    for cell in cells:
        _finished_sample(runs, cell)
    spawn = multiprocessing.get_context("spawn")  # fork could inherit locked thread pools of earlier tests
    workers = [spawn.Process(target=_record_slowly, args=(runs, records, cell)) for cell in cells]
    for w in workers:
        w.start()
    for w in workers:
        w.join(120)
    assert [w.exitcode for w in workers] == [0, 0]
    entries = scaling.load_records(records)["entries"]
    assert sorted(k for k, e in entries.items() if e["samples"]) == [f"{c}/frictional" for c in sorted(cells)]


def test_a_campaign_on_an_empty_out_does_not_rerun_recorded_samples(tmp_path, monkeypatch):
    """A fresh machine (empty out) goes on where the committed records end: recorded samples are skipped."""
    calls = []
    monkeypatch.setattr("jamstress.ensemble.run_ensembles", lambda specs, outdir, **kw: calls.append(kw["skip"]))
    recorded = scaling.recorded_samples(RECORDS, "n400-r3e-4")
    assert ("frictional", 0) in recorded and ("frictionless-until-jamming", 3) in recorded
    scaling.run_campaign(tmp_path, RECORDS, cell="n400-r3e-4", samples=4)
    assert calls == [recorded]
    calls.clear()  # --workers reaches the ensemble machinery
    monkeypatch.setattr("jamstress.ensemble.run_ensembles", lambda specs, outdir, **kw: calls.append(kw["workers"]))
    scaling.reproduce_scaling(tmp_path, records=RECORDS, cell="n400-r3e-4", samples=4, quiet=True,
                              overrides={"workers": 2})
    assert calls == [2]
    assert scaling.recorded_samples(tmp_path / "none.json", "n400-r3e-4") == frozenset()


def test_trend_slope_and_error_match_numpy_polyfit_and_scatter_beyond_the_errors_widens_the_error():
    n = np.array([400, 1600, 3200, 6400])
    err = np.array([0.03, 0.06, 0.04, 0.05])
    x = np.log(n)
    for y, scaled in ((0.1 + 0.2 * x + np.array([0.01, -0.02, 0.01, 0.0]), False),  # χ²/dof < 1: errors as given
                      (0.1 + 0.2 * x + np.array([0.2, -0.3, 0.25, -0.1]), True)):  # χ²/dof ≫ 1: scaled
        t = scaling.report._trend(list(zip(n, y, err)))
        coef, cov = np.polyfit(x, y, 1, w=1 / err, cov=True if scaled else "unscaled")
        assert math.isclose(t["slope_per_ln_n"], coef[0], rel_tol=1e-10)
        assert math.isclose(t["err"], math.sqrt(cov[0, 0]), rel_tol=1e-10)
        assert t["dof"] == 2 and (t["chi2"] > 2) == scaled
    assert scaling.report._trend([(400, 1.0, 0.1)]) is None  # one N: no slope
    assert scaling.report._trend([(400, 1.0, 0.1), (1600, 2.0, None)]) is None  # a point without an error is left out


def test_the_equivalent_rung_is_the_fastest_within_two_sigma_in_every_quantity_of_both_protocols():
    def rows(rung, sigmas_by_protocol):
        return [{"protocol": proto, "rung": rung, "reference": "paper", "sigma": s}
                for proto, sigmas in zip(scaling.PROTOCOL_NAMES, sigmas_by_protocol) for s in sigmas]

    close, far = [0.5, -1.9], [0.5, 2.1]
    assert scaling.q1_equivalent_rung(rows("r3e-4", [far, close]) + rows("r1e-4", [close, close])) == "r1e-4"
    assert scaling.q1_equivalent_rung(rows("r3e-4", [close, close]) + rows("r1e-4", [close, close])) == "r3e-4"
    assert scaling.q1_equivalent_rung(rows("r3e-4", [close, [None]])) is None  # a quantity without an error
    assert scaling.q1_equivalent_rung([r for r in rows("r3e-4", [close, close]) if r["protocol"] == "frictional"]) is None
    assert scaling.q1_equivalent_rung(rows("r3e-4", [far, far]) + rows("r1e-4", [far, close])) is None
    statement = scaling.q2_protocol_statement(rows("r3e-4", [far, close]) + rows("r1e-4", [close, close]))
    assert statement.startswith("Q1 finds r1e-4 the fastest rung") and "finite-rate packings" in statement
    assert "stands for the paper rung's protocol" in scaling.q2_protocol_statement(rows("r3e-4", [close, close]))


def test_q2_verdict_reads_the_contrast_slopes_over_the_larger_n_against_the_paper_sign():
    def row(label, sign, sigma):
        return {"label": label, "paper_sign": sign, "all": None,
                "large": {"slope_per_ln_n": sigma, "err": 1.0, "sigma": sigma, "chi2": 0.0, "dof": 0,
                          "n_values": [1600, 3200]}}

    text = scaling.q2_verdict([row("frictional ν", None, 9.0), row("Δν", +1, 2.5), row("Δη", -1, 2.5)])
    assert text == ("Δν grows the paper's way (+2.5σ over N = 1600, 3200); "
                    "Δη moves against the paper's way (+2.5σ over N = 1600, 3200).")
    assert "no trend beyond 2σ" in scaling.q2_verdict([row("Δη", -1, -1.9)])
    assert scaling.q2_verdict([{"label": "Δν", "paper_sign": 1, "all": None, "large": None}]).startswith(
        "Δν: fewer than two N")
