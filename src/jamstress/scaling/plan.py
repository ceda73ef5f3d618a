"""The campaign's plan: its constants, the cells (N × protocol rung), their ensemble specs and commands,
and the analysis parameters per N."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..analysis import DEFAULTS as ANALYSIS_DEFAULTS
from ..config import PackingConfig
from ..errors import fail
from ..reproduce import PRESETS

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
    from ..model import HertzMindlin

    return HertzMindlin(**MODEL)


def _cell(cell: str) -> dict:
    if cell not in CELLS:
        raise fail("cell", cell, f"expected one of {', '.join(CELLS)}")
    return CELLS[cell]


def cell_command(cell: str, out: str = "runs/scaling", protocol: str | None = None,
                 sample_range: tuple[int, int] | None = None) -> str:
    """The command that runs (or resumes) ``cell`` (or one protocol and sample range of it)."""
    cmd = f"jamstress scaling run --cell {cell} --out {out}"
    if protocol is not None:
        cmd += f" --protocol {protocol}"
    if sample_range is not None:
        cmd += f" --sample-range {sample_range[0]}:{sample_range[1]}"
    return cmd


def cell_specs(cell: str, samples: int, threads: int = 1, checkpoint_interval: float = 300.0) -> list:
    """EnsembleSpecs (one per protocol) of ``cell`` with ``samples`` samples each."""
    from ..ensemble import ensemble_spec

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


