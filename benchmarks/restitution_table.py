"""Restitution against impact speed for both damping families (issue 30 item 2).

Two small disks (R 0.35, ρ 1: the bidisperse packings' small species) collide head-on in a large periodic
box, without spin; the coefficient of restitution is −v_n(after)/v_n(before), read once they are apart.
kn 2e5 and dt 1e-4 as in the calibrated model (docs/calibration.md). Writes docs/restitution.md (the table)
and docs/figures/restitution.png, and prints the table.

    python benchmarks/restitution_table.py          # about a minute
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import jamstress as js

SPEEDS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
MODELS = {
    "viscoelastic, γ_n 5000 (default)": js.HertzMindlin(gamma_n=5000.0, mu=0.0),
    "viscoelastic, γ_n 5e4 (calibrated)": js.HertzMindlin(gamma_n=5e4, mu=0.0),
    "coeff_restitution, e 0.1": js.HertzMindlin(damping="coeff_restitution", restitution=0.1, mu=0.0),
    "coeff_restitution, e 0.3": js.HertzMindlin(damping="coeff_restitution", restitution=0.3, mu=0.0),
    "coeff_restitution, e 0.7": js.HertzMindlin(damping="coeff_restitution", restitution=0.7, mu=0.0),
    "coeff_restitution, e 0.9": js.HertzMindlin(damping="coeff_restitution", restitution=0.9, mu=0.0),
}
RADIUS = 0.35
DT = 1e-4


def restitution(model: js.HertzMindlin, speed: float) -> tuple[float, int]:
    """(e, MD steps in contact) of a head-on collision at relative speed ``speed``."""
    box = (20.0, 20.0)
    gap = 0.25 * speed * DT  # they touch within the first step
    x = np.array([[10.0 - RADIUS - gap, 10.0], [10.0 + RADIUS + gap, 10.0]])
    v = np.array([[0.5 * speed, 0.0], [-0.5 * speed, 0.0]])
    p = js.Packing(box=box, positions=x, radii=np.full(2, RADIUS), velocities=v)
    sim = js.Simulation(p, model, dt=DT, check_dt=False, sort="off")
    steps, chunk = 0, 10
    while True:
        sim.run(chunk)
        steps += chunk
        d = sim.positions[1, 0] - sim.positions[0, 0]
        if d > 2 * RADIUS and sim.velocities[1, 0] - sim.velocities[0, 0] > 0 or steps > 5e7:
            break
        chunk = min(10 * chunk, 100_000)
    return float((sim.velocities[1, 0] - sim.velocities[0, 0]) / speed), steps


def main() -> int:
    rows = {name: [restitution(m, v) for v in SPEEDS] for name, m in MODELS.items()}
    head = "| damping | " + " | ".join(f"v = {v:g}" for v in SPEEDS) + " |"
    lines = [head, "|" + "---|" * (len(SPEEDS) + 1)]
    lines += [f"| {name} | " + " | ".join(f"{e:.3f}" for e, _ in r) + " |" for name, r in rows.items()]
    table = "\n".join(lines)
    print(table)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    for name, r in rows.items():
        ax.semilogx(SPEEDS, [e for e, _ in r], "o-" if name.startswith("visco") else "s--", label=name)
    ax.set_xlabel("impact speed v (relative, head-on)")
    ax.set_ylabel("coefficient of restitution")
    ax.set_ylim(0, 1)
    ax.set_title("Two small disks, kn 2e5, dt 1e-4")
    ax.legend(fontsize=8)
    out = Path("docs/figures/restitution.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    page = Path("docs/restitution.md")
    page.write_text(
        "# Restitution against impact speed\n\n"
        "Head-on collision of two small disks (R 0.35, ρ 1, no spin), kn 2e5, dt 1e-4; e = −v_n(after)/v_n(before)"
        " read once the disks are apart. Regenerate with `python benchmarks/restitution_table.py`.\n\n"
        f"{table}\n\n![restitution](figures/restitution.png)\n\n"
        "The viscoelastic family (gran/hertz/history's m_eff γ_n v_n √(δR*)) bounces more the slower the impact: "
        "a slowly compressed gas keeps its energy. The restitution family (pair granular's coeff_restitution) gives "
        "e at every speed.\n")
    print(f"wrote {page} and {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
