"""jamstress.photoelastic.solve against pepe-granular's forceOptimize on the same synthetic image.

    /tmp/pepe-venv/bin/python benchmarks/photo_vs_pepe.py IMAGE.npz OUT.json [--disks 8]   (pepe side)
    python benchmarks/photo_vs_pepe.py --make PACKING.h5 IMAGE.npz                          (jamstress side)

pepe-granular (PyPI, MIT) is a comparison only, never a dependency: it runs in its own venv
(/tmp/pepe-venv: pip install pepe-granular numpy numba scipy matplotlib lmfit
opencv-contrib-python-headless alphashape rawpy scikit-image scikit-learn). ``--make`` renders the
packing (no PSF, 2 % noise, densest disk 1.5 fringes, 100 px per small diameter), solves it with
jamstress and stores image, geometry, true and solved forces and the per-disk CPU time in the .npz.
The pepe side fits the first ``--disks`` disks with ``forceOptimize`` (its defaults: Nelder–Mead on
magnitudes and α, forces started at the truth x 0.8 with α = 0 and β at the true contact angles,
force balance weighting 0.2), and compares force magnitudes (convention-free) with the truth.
The image depends on F/f_σ only, so pepe gets forces and f_σ divided by the mean true force (its
default bounds and tolerances are made for forces of order 1 N; with forces of order 100 it stays
at its starting point).
pepe's β: contact at row offset R cos β, column offset R sin β (its evaluateStress), checked here by
rendering a diametral load with pepe's genSyntheticResponse against the jamstress image.
"""

import json
import sys
import time

import numpy as np


def make(packing_path, out):
    from jamstress import Contacts, Packing
    from jamstress.photoelastic import _kernels as K
    from jamstress.photoelastic import render, rim_loads, solve

    p = Packing.load(packing_path)
    ppu = round(p.box[0] * 100 / 0.7) / p.box[0]
    loads = rim_loads(p)
    ds0 = np.array([K.stress_difference_at(0.0, 0.0, loads.offsets, loads.forces, loads.start[i], loads.start[i + 1])
                    for i in range(p.n)])
    f_sigma = ds0.max() / 1.5
    image = render(p, ppu, f_sigma, noise=0.02, seed=1)
    sol = solve(image, p.replace(contacts=Contacts(i=p.contacts.i, j=p.contacts.j)), pixels_per_unit=ppu,
                f_sigma=f_sigma)
    solved = rim_loads(sol.packing)
    np.savez(out, image=image, ppu=ppu, f_sigma=f_sigma, centres=p.positions, radii=p.radii, start=loads.start,
             offsets=loads.offsets, forces=loads.forces, solved=solved.forces, cpu=sol.cpu_seconds)


def pepe_side(npz, out, ndisks):
    from pepe.analysis.ForceSolve import forceOptimize
    from pepe.simulate import genSyntheticResponse

    d = np.load(npz)
    image, ppu, f_sigma = d["image"], float(d["ppu"]), float(d["f_sigma"])
    unit = float(np.mean(np.hypot(d["forces"][:, 0], d["forces"][:, 1])))
    f_sigma /= unit  # forces below are in units of the mean force
    rows = []
    done = 0
    for i in range(len(d["radii"])):
        k0, k1 = d["start"][i], d["start"][i + 1]
        if k1 - k0 < 2:
            continue
        off, true, ours = d["offsets"][k0:k1], d["forces"][k0:k1] / unit, d["solved"][k0:k1] / unit
        beta = np.arctan2(off[:, 0], off[:, 1])
        radius_px = float(d["radii"][i] * ppu)
        centre = [d["centres"][i, 1] * ppu - 0.5, d["centres"][i, 0] * ppu - 0.5]  # [row, col]
        mag = np.hypot(true[:, 0], true[:, 1])
        if done == 0:  # convention check: pepe's image of the true magnitudes (α from the true directions)
            n_in = -off / np.hypot(off[:, 0], off[:, 1])[:, None]
            alpha_true = np.arctan2(n_in[:, 0] * true[:, 1] - n_in[:, 1] * true[:, 0], (n_in * true).sum(axis=1))
            synth = genSyntheticResponse(mag, alpha_true, beta, f_sigma, radius_px, ppu, False,
                                         imageSize=image.shape, center=np.array(centre))
            mask = synth > 0
            check = {"pepe_render_vs_image_rms": float(np.sqrt(np.mean((synth[mask] - image[mask]) ** 2))),
                     "alpha_sign_flipped_rms": float(np.sqrt(np.mean((genSyntheticResponse(
                         mag, -alpha_true, beta, f_sigma, radius_px, ppu, False, imageSize=image.shape,
                         center=np.array(centre))[mask] - image[mask]) ** 2)))}
        t0 = time.process_time()
        res = forceOptimize(0.8 * mag, beta, np.zeros(len(mag)), radius_px, centre, image, f_sigma, ppu, False,
                            allowAddForces=False, allowRemoveForces=False, forceBounds=(0, 5 * mag.max()))
        cpu = time.process_time() - t0
        f_pepe = np.asarray(res[0])
        rows.append({"disk": i, "contacts": int(k1 - k0), "pepe_cpu_s": cpu, "jamstress_cpu_s": float(d["cpu"][i]),
                     "pepe_rel_err": (np.abs(f_pepe - mag) / mag).tolist(),
                     "jamstress_rel_err": (np.abs(np.hypot(ours[:, 0], ours[:, 1]) - mag) / mag).tolist()})
        print(json.dumps(rows[-1]), flush=True)
        done += 1
        if done == ndisks:
            break
    pe_err = np.concatenate([r["pepe_rel_err"] for r in rows])
    js_err = np.concatenate([r["jamstress_rel_err"] for r in rows])
    summary = {"disks": len(rows), "contacts": int(pe_err.size), **check,
               "pepe_median_rel_err": float(np.median(pe_err)), "jamstress_median_rel_err": float(np.median(js_err)),
               "pepe_p90_rel_err": float(np.quantile(pe_err, 0.9)), "jamstress_p90_rel_err": float(np.quantile(js_err, 0.9)),
               "pepe_cpu_s_per_disk": float(np.mean([r["pepe_cpu_s"] for r in rows])),
               "jamstress_cpu_s_per_disk": float(np.mean([r["jamstress_cpu_s"] for r in rows]))}
    with open(out, "w") as fh:
        json.dump({"summary": summary, "disks": rows}, fh, indent=1)
    print(json.dumps(summary))


if __name__ == "__main__":
    if sys.argv[1] == "--make":
        make(sys.argv[2], sys.argv[3])
    else:
        pepe_side(sys.argv[1], sys.argv[2], int(sys.argv[sys.argv.index("--disks") + 1]) if "--disks" in sys.argv else 8)
