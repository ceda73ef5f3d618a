"""The documentation site builds in strict mode (a broken link, page or API reference fails), and the tutorial
script runs and gives the numbers its page promises."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_site_builds_strict_with_the_api_from_the_docstrings(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install -e '.[docs]')")
    pytest.importorskip("mkdocstrings")
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(site)], cwd=ROOT,
                          capture_output=True, text=True, env={"NO_MKDOCS_2_WARNING": "1", "PATH": ""})
    assert done.returncode == 0, done.stdout + done.stderr
    for page in ("index.html", "getting-started.html", "physics.html", "tutorial.html", "scaling.html",
                 "benchmarks.html", "api/core.html", "api/stress.html"):
        assert (site / page).exists(), page
    core = (site / "api" / "core.html").read_text()
    assert "HertzMindlin" in core and "coeff_restitution" in core and "kernel_damping" in core
    assert "pressure_spectrum" in (site / "api" / "stress.html").read_text()
    assert "The jamstress tutorial as one script" in (site / "tutorial.html").read_text()  # the script, included


def test_the_tutorial_runs_and_every_step_gives_what_its_page_shows(tmp_path):
    done = subprocess.run([sys.executable, "docs/tutorial.py", str(tmp_path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert [line[:2] for line in lines] == ["1.", "2.", "3.", "4.", "5."]
    assert "relaxed: True" in lines[0] and re.search(r"P = 7[12]\.\d\d", lines[0])
    p, lammps = map(float, re.search(r"P = ([\d.]+), LAMMPS' own ([\d.]+)", lines[3]).groups())
    assert abs(p / lammps - 1) < 1e-4
    assert float(re.search(r"within ([\d.]+) %", lines[4]).group(1)) < 5.0
    for name in ("packing.h5", "pressure_spectrum.png", "force_chains.png", "photoelastic.png"):
        assert (tmp_path / name).exists(), name
