"""The jamstress tutorial as one script (docs/tutorial.md shows it): about a minute on one core.

    .venv/bin/python docs/tutorial.py [OUT_DIR]        # default: tutorial-output/

1. compress one packing with the frictional protocol, 2. analyse its stress, 3. plot it,
4. import a packing from LAMMPS dump files, 5. render and solve a photoelastic image of it.
Run from the repository root (step 4 reads tests/data/lammps_small, made by LAMMPS itself).
"""

import json
import sys
from pathlib import Path

import numpy as np

import jamstress as js
from jamstress import photoelastic as pe
from jamstress import plotting

out = Path(sys.argv[1] if len(sys.argv) > 1 else "tutorial-output")
out.mkdir(parents=True, exist_ok=True)

# 1. Compress: a random contact-free start of 64 disks (radii 0.35 / 0.49), then cycles of one strain step
#    and an NVE relaxation until every |F|, |τ| < 1e-6, to the paper's target pressure P = 72.
start = js.Packing.random(n=64, packing_fraction=0.5, seed=1)
model = js.HertzMindlin(mu=0.5)  # LAMMPS gran/hertz/history with kn 2e5, γn 5000 (the defaults)
result = js.compress(start, model, "frictional", strain_step=1e-3, force_tol=1e-6, target_pressure=72.0)
s = result.summary
print(f"1. compressed: φ = {s['packing_fraction']:.4f}, P = {s['pressure']:.2f}, Z = {s['z']:.2f}, "
      f"φ_J = {s['jamming']['packing_fraction']:.4f}, {s['cycles']} cycles, relaxed: {s['relaxed']}")
packing = result.packing
result.save(out / "packing.h5")  # HDF5 with the model, the settings and the per-cycle log

# 2. Analyse: pressure from the contacts, S_P(k), S_τ(k) and V_P(R) (exact Hardy stress in Fourier space)
pressure = js.stress.pressure(packing)
sp = js.stress.pressure_spectrum(packing, n_bins=8, n_max=16)
st = js.stress.torque_spectrum(packing, n_bins=8, n_max=16)
vp = js.stress.pressure_variance(packing, [0.5, 1.0, 2.0])
print(f"2. P = {pressure:.2f}; S_P at the lowest k = {sp.k[0]:.2f}: {sp.S[0]:.3g}; "
      f"S_τ/S_P there: {st.S[0] / sp.S[0]:.2g} (torque hyperuniformity: S_τ → 0 as k → 0); "
      f"V_P(R = 2) = {vp.V[-1]:.3g}")

# 3. Plot: the spectrum with its k⁻¹ guide and the force chains, as PNG (and PDF)
plotting.save_figure(plotting.plot_pressure_spectrum(sp, label="64 disks"), out / "pressure_spectrum")
plotting.save_figure(plotting.force_chains(packing), out / "force_chains")
print(f"3. figures: {out / 'pressure_spectrum.png'}, {out / 'force_chains.png'}")

# 4. Import from LAMMPS: a data file, an atoms dump and a pair dump (compute property/local patom1 patom2 and
#    pair/local dist force fx fy fz p1 p2 p3, named here because that dump does not name its columns); the
#    springs are solved from LAMMPS' tangential forces with the model LAMMPS ran (lever arm "lammps")
lammps = Path("tests/data/lammps_small")
lammps_model = js.HertzMindlin(kn=2e5, gamma_n=40.0, mu=0.5, lever_arm="lammps")
imported = js.io.read_lammps(data=lammps / "in.data", dump=lammps / "atoms.dump", pairs=lammps / "pairs.dump",
                             model=lammps_model, pair_columns="patom1 patom2 dist force fx fy fz p1 p2 p3")
# LAMMPS' compute pressure NULL virial at step 50; the pair dump's damping parts mix full- and half-step velocities
# after step 0 (a LAMMPS fact, docs/physics.md), so the two agree to about 1e-4 here and to round-off at step 0
lammps_pressure = json.loads((lammps / "pressure.json").read_text())["50"]
print(f"4. imported {imported.n} disks and {len(imported.contacts.i)} contacts at step 50; P = "
      f"{js.stress.pressure(imported):.10g}, LAMMPS' own {lammps_pressure:.10g}")

# 5. Photoelastic: render the compressed packing through a circular polariscope (about 40 pixels per small
#    diameter, a whole number of pixels across the periodic box, a 1-pixel PSF, 1 % noise), with a fringe
#    value f_σ that puts about 1.5 fringes at the centre of a small disk squeezed by the largest contact
#    force (Δσ = 8F/(πd) there), then solve the contact forces back from the image and the positions alone
ppu = round(packing.box[0] * 40 / 0.7) / packing.box[0]
f_sigma = 8 * np.hypot(*packing.contacts.force.T).max() / (np.pi * 0.7) / 1.5
image = pe.render(packing, ppu, f_sigma, psf_sigma=1.0, noise=0.01, seed=2)
pe.write_image(out / "photoelastic.png", image)
geometry_only = packing.replace(contacts=js.Contacts(i=packing.contacts.i, j=packing.contacts.j))
solution = pe.solve(image, geometry_only, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=1.0, pixel_stride=2)
true, fitted = packing.contacts.force, solution.packing.contacts.force
big = np.hypot(*true.T) > np.hypot(*true.T).mean()
error = np.median(np.hypot(*(fitted - true).T)[big] / np.hypot(*true.T)[big])
print(f"5. image {out / 'photoelastic.png'} {image.shape}; solved forces of the strong contacts within "
      f"{100 * error:.1f} % (median)")
