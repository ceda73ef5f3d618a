"""``jamstress reproduce``: ensembles of both protocols, their analysis, and the report (paper Figs. 1–6).

Presets (``PRESETS``; every value can be overridden):

- ``quick``: the README's main job, sized to finish in ≤ 20 minutes on a 2-core machine. It keeps
  the paper's model, friction, target pressure and the two protocols, but uses a small N, a
  coarser strain step, a looser force tolerance and capped relaxations (values and reasons in
  ``PRESETS``).
- ``paper``: the paper's protocol (N = 16000, strain step 2e-5, |F|, |τ| < 1e-7, P = 72) with
  16 samples per protocol (the paper does not state its count); long, resumable, meant for a
  cluster (``--scheduler``) or a GPU.

Layout of ``out``: ``runs/`` (the ensemble directory with its manifest, see ``jamstress.ensemble``),
``analysis/<protocol>.h5`` (``jamstress.analysis.analyze``), and the report files
(``index.html``, ``report.md``, ``results.json``, ``figures/``). Rerunning the command resumes:
finished samples are kept, interrupted ones continue from their checkpoints.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from .config import ModelConfig
from .errors import fail
from .protocols import PROTOCOLS

PRESETS = {
    # quick: N = 400 and a 15x coarser strain step; each relaxation is capped at 20000 MD steps
    # (4 time units: a finite-rate compression of ≈ 7.5e-5 per unit time, because near jamming the
    # pure-NVE relaxations of the frictional gas take 10^6 steps and more), the final state is
    # relaxed to the tolerance (up to 2e6 steps), and jamming is read from the capped states.
    # 8 samples per protocol: with 6, the verdict on η was a fluctuation of the sample set. Its wall time is
    # in the README (measured from a fresh clone).
    "quick": {"n": 400, "samples": 8, "packing_fraction": 0.5,
              "protocols": ["frictional", "frictionless-until-jamming"],
              "compress": {"strain_step": 3e-4, "force_tol": 1e-6, "target_pressure": 72.0,
                           "max_relax_steps": 20_000, "final_relax_steps": 2_000_000,
                           "jamming_requires_relaxed": False}, "model": {}},
    # paper: every compress setting at its default, which is the paper's protocol
    "paper": {"n": 16000, "samples": 16, "packing_fraction": 0.3,
              "protocols": ["frictional", "frictionless-until-jamming"], "compress": {}, "model": {}},
}
TOP_LEVEL = ("n", "samples", "packing_fraction", "protocols")
MODEL_KEYS = tuple(ModelConfig.model_fields)


def preset_parameters(preset: str, **overrides) -> dict:
    """The preset's parameters with the non-None ``overrides`` applied: n, samples, packing_fraction,
    protocols at the top, HertzMindlin parameters (kn, gamma_n, mu, …) into its model, anything else
    into its compress settings (validated by EnsembleSpec)."""
    if preset not in PRESETS:
        raise fail("preset", preset, f"expected one of {', '.join(PRESETS)}")
    base = PRESETS[preset]
    params = {**base, "compress": dict(base["compress"]), "model": dict(base["model"])}
    for key, value in overrides.items():
        if value is None:
            continue
        if key in TOP_LEVEL:
            params[key] = value
        elif key in MODEL_KEYS:
            params["model"][key] = value
        else:
            params["compress"][key] = value
    bad = [p for p in params["protocols"] if p not in PROTOCOLS]
    if bad:
        raise fail("protocols", bad[0], f"expected one of {', '.join(PROTOCOLS)}")
    return params


def specs_from(params: dict, master_seed: int, threads: int = 1, checkpoint_interval: float = 300.0):
    from .ensemble import ensemble_spec

    return [ensemble_spec(samples=params["samples"], master_seed=master_seed, threads=threads,
                          checkpoint_interval=checkpoint_interval,
                          packing={"n": params["n"], "packing_fraction": params["packing_fraction"]},
                          model=params["model"], compress={**params["compress"], "protocol": proto})
            for proto in params["protocols"]]


def reproduce(out, preset: str = "quick", *, master_seed: int = 1, workers: int | None = None,
              scheduler: str | None = None, threads: int = 1, checkpoint_interval: float = 300.0,
              backend: str = "numba", command: str = "", progress: Callable[[dict], None] | None = None,
              **overrides) -> dict:
    """Run the ensembles, analyse each protocol, write the report into ``out``; returns the results dict.
    ``backend="cuda"`` runs every sample in one GPU batch (the paper preset; the quick preset's capped
    relaxations are CPU-only)."""
    from .analysis import analyze, load_analysis
    from .ensemble import run_ensembles
    from .report import write_report

    out = Path(out)
    params = preset_parameters(preset, **overrides)
    specs = specs_from(params, master_seed, threads, checkpoint_interval)
    manifest = run_ensembles(specs, out / "runs", workers=workers, scheduler=scheduler, progress=progress,
                             backend=backend)
    analyses, summaries, first = {}, {}, {}
    (out / "analysis").mkdir(parents=True, exist_ok=True)
    for spec in specs:
        files = manifest.files(spec.protocol)[: spec.samples]
        path = analyze(files, out / "analysis" / f"{spec.protocol}.h5")
        analyses[spec.protocol] = load_analysis(path)
        summaries[spec.protocol] = [s["summary"] for s in sorted(manifest.samples(spec.protocol, "done"),
                                                                  key=lambda s: s["index"])][: spec.samples]
        first[spec.protocol] = files[0]
    parameters = {"preset": preset, "master_seed": master_seed, **params,
                  "ensembles": {s.protocol: s.model_dump(mode="json") for s in specs}}
    return write_report(out, analyses=analyses, summaries=summaries, first_packings=first, command=command,
                        parameters=parameters)
