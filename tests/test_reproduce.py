"""``reproduce``: ensembles → analysis → report; the report's HTML is well formed and every image exists."""

import json
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import jamstress as js
from jamstress.errors import JamstressError
from jamstress.report import (FIGURES, _relaxation_warning, effect_verdicts, protocol_effect, protocol_table,
                              table_rows)
from jamstress.reproduce import PRESETS, preset_parameters, reproduce, specs_from

VOID = {"meta", "img", "br", "hr", "link", "input"}


class StrictHTML(HTMLParser):
    """Records images and checks that every opened element is closed in order."""

    def __init__(self):
        super().__init__()
        self.stack, self.images, self.errors = [], [], []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append(dict(attrs))
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1] if self.stack else 'nothing'}")
        else:
            self.stack.pop()


def test_reproduce_tiny_run_writes_the_whole_report(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from jamstress import plotting

    off_canvas = {}  # every file the report saves: the texts that leave the canvas, as saved
    savefig = Figure.savefig

    def checked(self, fname, *args, **kwargs):
        off_canvas[Path(str(fname)).name] = plotting.texts_off_canvas(self)
        return savefig(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", checked)
    out = tmp_path / "report"
    results = reproduce(out, "quick", workers=2, command="jamstress reproduce (test)", n=32, samples=2,
                        strain_step=5e-3, target_pressure=1.0, force_tol=1e-6)
    assert len(off_canvas) == 2 * len(FIGURES) and all(v == [] for v in off_canvas.values()), off_canvas
    html = (out / "index.html").read_text()
    assert html.startswith("<!DOCTYPE html>")
    parser = StrictHTML()
    parser.feed(html)
    parser.close()
    assert parser.errors == [] and parser.stack == []
    sources = [img["src"] for img in parser.images]
    assert [Path(s).stem for s in sources] == list(FIGURES)
    for src in sources:
        data = (out / src).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        assert (out / src).with_suffix(".pdf").exists()
        assert f"({src})" in (out / "report.md").read_text()
    assert "jamstress reproduce (test)" in html
    # the table is the mean of the sample files
    stored = json.loads((out / "results.json").read_text())
    for proto in ("frictional", "frictionless-until-jamming"):
        files = sorted((out / "runs" / proto).glob("sample_???.h5"))
        assert len(files) == 2
        phi = np.mean([js.Packing.load(f).packing_fraction for f in files])
        assert stored["table"][proto]["packing_fraction"][0] == pytest.approx(phi, rel=1e-12)
        assert results["table"][proto]["samples"] == 2 and (out / "analysis" / f"{proto}.h5").exists()
        assert results["table"][proto]["relaxed_samples"] == 2
    assert "not relaxed" not in html
    # the comparison the issue asks for is computed (this tiny run is far too small to show it)
    assert set(results["effect"]) >= {"sp_ratio", "sp_ratio_err", "eta_frictional", "eta_frictionless",
                                      "amplitude_shown", "decay_shown"}
    # two verdicts, each with its σ-level, and the settings against the paper's, in the report
    amplitude, decay = results["verdicts"]
    assert amplitude.startswith("Amplitude (frictional packings fluctuate more): ") and "σ" in amplitude
    assert decay.startswith("Decay (their fluctuations decay more slowly, smaller η): ") and "σ" in decay
    assert results["settings"].startswith("Settings against the paper's: N = ") and "(paper 16000)" in results["settings"]
    md = (out / "report.md").read_text()
    assert amplitude in md and decay in md and results["settings"] in md


def _analysis(S, err, eta, eta_err):
    k = np.array([0.3, 0.6, 1.2])
    spectrum = SimpleNamespace(k=k, S=np.asarray(S, float), stderr=np.asarray(err, float))
    return {"pressure_spectrum": spectrum, "exponents": {"eta": eta, "eta_err": eta_err}}


def test_protocol_effect_gives_amplitude_and_decay_their_own_verdicts():
    table = {p: {"pressure": (2.0, 0.0), "eta": (eta, 0.1)} for p, eta in
             (("frictional", 1.0), ("frictionless-until-jamming", 2.0))}
    clear = {"frictional": _analysis([12.0, 6, 3], [1.0, 1, 1], 1.0, 0.1),
             "frictionless-until-jamming": _analysis([4.0, 4, 3], [1.0, 1, 1], 2.0, 0.1)}
    e = protocol_effect(clear, table)
    assert e["sp_ratio"] == pytest.approx(3.0) and e["k_min"] == 0.3
    assert e["sp_difference_sigma"] == pytest.approx(8 / np.sqrt(2) / 1.0)
    assert e["eta_difference_sigma"] == pytest.approx(1.0 / np.hypot(0.1, 0.1))
    assert e["amplitude_shown"] and e["decay_shown"] and e["shown"]
    noisy = {"frictional": _analysis([12.0, 6, 3], [6.0, 1, 1], 1.0, 0.1),
             "frictionless-until-jamming": _analysis([4.0, 4, 3], [3.0, 1, 1], 2.0, 0.1)}
    e = protocol_effect(noisy, table)  # the amplitude within its errors, the decay still apart
    assert not e["amplitude_shown"] and e["decay_shown"] and not e["shown"]
    amplitude, decay = effect_verdicts(e)
    assert amplitude.startswith("Amplitude (frictional packings fluctuate more): NOT shown beyond 2σ")
    e2 = dict(e, amplitude_shown_by=["V_P(R)"], vp_ratio=1.7, vp_ratio_err=0.3, vp_difference_sigma=2.6, r_max=4.1)
    assert effect_verdicts(e2)[0].startswith("Amplitude (frictional packings fluctuate more): shown by V_P(R) only "
                                             "beyond 2σ") and "(2.6σ)" in effect_verdicts(e2)[0]
    assert decay.startswith("Decay (their fluctuations decay more slowly, smaller η): shown beyond 2σ")
    assert f"({e['sp_difference_sigma']:.1f}σ)" in amplitude and f"{e['eta_difference_sigma']:.1f}σ" in decay
    assert protocol_effect({"frictional": clear["frictional"]}, table) is None


def test_unrelaxed_final_states_are_counted_and_the_report_warns():
    def summary(relaxed):
        return {"n_particles": 32, "packing_fraction": 0.84, "jamming": {"packing_fraction": 0.83}, "z": 4.0,
                "z_mechanical": 4.1, "pressure": 72.0, "wall_time_s": 1.0, "md_steps": 10, "relaxed": relaxed}
    protocols = ("frictional", "frictionless-until-jamming")
    analyses = {p: {"exponents": {}} for p in protocols}
    table = protocol_table({"frictional": [summary(True), summary(False), summary(False)],
                            "frictionless-until-jamming": [summary(True), summary(True)]}, analyses)
    assert [table[p]["relaxed_samples"] for p in protocols] == [1, 2]
    assert _relaxation_warning(table).startswith("Warning: final states not relaxed to the force tolerance "
                                                 "(2 of 3 frictional);")
    row = next(r for r in table_rows(table) if r[0] == "relaxed final states")
    assert row == ["relaxed final states", "1 of 3", "2 of 2", "all", "all"]
    relaxed = protocol_table({p: [summary(True)] for p in protocols}, analyses)
    assert _relaxation_warning(relaxed) == ""


def test_presets_and_overrides():
    paper = specs_from(preset_parameters("paper"), master_seed=1)
    assert [s.protocol for s in paper] == ["frictional", "frictionless-until-jamming"]
    c = paper[0].compress
    assert paper[0].packing.n == 16000 and c.strain_step == 2e-5 and c.force_tol == 1e-7
    assert c.target_pressure == 72.0 and c.viscous_damping == 0.0 and c.jamming_requires_relaxed
    quick = preset_parameters("quick", samples=3, n=None, strain_step=1e-3)
    assert quick["samples"] == 3 and quick["n"] == PRESETS["quick"]["n"]
    assert quick["compress"]["strain_step"] == 1e-3 and PRESETS["quick"]["compress"]["strain_step"] == 3e-4
    with pytest.raises(JamstressError, match="preset = 'fast': expected one of quick, paper"):
        preset_parameters("fast")
    # HertzMindlin parameters go to the model of every protocol's spec, the rest stays at its default
    calibrated = preset_parameters("quick", mu=1.0, gamma_n=2e4, dt=1e-4)
    assert calibrated["model"] == {"mu": 1.0, "gamma_n": 2e4} and calibrated["compress"]["dt"] == 1e-4
    specs = specs_from(calibrated, master_seed=1)
    assert all(s.model.build() == js.HertzMindlin(mu=1.0, gamma_n=2e4) for s in specs)
    assert PRESETS["quick"]["model"] == {} and specs_from(quick, 1)[0].model.build() == js.HertzMindlin()
    with pytest.raises(JamstressError, match=r"^model\.mu = -1\.0: "):
        specs_from(preset_parameters("quick", mu=-1.0), master_seed=1)
    with pytest.raises(JamstressError, match="protocols = 'sheared'"):
        preset_parameters("quick", protocols=["sheared"])
