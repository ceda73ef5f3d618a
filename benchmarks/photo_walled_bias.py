"""The experimental pipeline's bias on S_P, V_P, ν and η: a DEM packing as a walled frame, rendered and inverted.

    python benchmarks/photo_walled_bias.py PACKING.h5 OUT.json [--px-per-diameter 100] [--stride 1] [--workers 2]

The periodic packing (N >= 2000, relaxed at P = 72: benchmarks/photo_packings.py) becomes a walled
frame: the frame is the box grown by r_max on every side (positions shifted by r_max, so every
disk lies inside it); a contact that crosses the periodic boundary becomes two wall contacts, one
on each disk, at its rim point, carrying its force (the walls hold what the periodic images did).
That frame is rendered (densest disk 1.5 fringes at its centre, 1 px PSF, 2 % noise), solved with
the PSF modelled, and both the true and the inverted frame are analysed like an experiment
(jamstress.stress on walled packings: windowed S_P(k) on the analysis region, V_P(R) from
circles inside it): S_P, V_P, ν and η from each and their ratios are printed and written as JSON.
``python benchmarks/photo_walled_bias.py --plot OUT.json FIGURE.png`` draws S_P(k) and V_P(R), true and
inverted, with their ratios.
"""

import argparse
import json
import time

import numpy as np

from jamstress import Contacts, JamstressError, Packing, WallContacts
from jamstress import stress as st
from jamstress.photoelastic import _kernels as K
from jamstress.photoelastic import render, rim_loads, solve


def as_walled_frame(p: Packing) -> Packing:
    rmax = float(p.radii.max())
    box = np.array(p.box)
    c = p.contacts
    d = p.positions[c.j] - p.positions[c.i]
    crossing = np.any(np.abs(d) > 0.5 * box, axis=1)
    d -= box * np.rint(d / box)
    n = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    pos = p.positions + rmax
    keep = ~crossing
    wi = np.concatenate([c.i[crossing], c.j[crossing]])
    wp = np.concatenate([pos[c.i[crossing]] + p.radii[c.i[crossing], None] * n[crossing],
                         pos[c.j[crossing]] - p.radii[c.j[crossing], None] * n[crossing]])
    wf = np.concatenate([c.force[crossing], -c.force[crossing]])
    return Packing(box=tuple(box + 2 * rmax), positions=pos, radii=p.radii, periodic=False,
                   contacts=Contacts(i=c.i[keep], j=c.j[keep], force=c.force[keep]),
                   wall_contacts=WallContacts(i=wi, point=wp, force=wf), metadata={"source": "periodic packing as frame"})


def analyse(p: Packing, radii):
    spec = st.pressure_spectrum(p, n_bins=12, n_max=32)
    var = st.pressure_variance(p, radii, method="circles", n_circles=4000, seed=1)
    dbar = 2 * float(p.radii.mean())
    region = st.analysis_region(p)
    return spec, var, _exponent(st.fit_nu, spec, (0.0, 2 * np.pi / (4 * dbar))), \
        _exponent(st.fit_eta, var, (2 * dbar, min(region.size) / 4))


def _exponent(fit, data, window):
    """[value, error] of the fit, or [None, reason] when the frame is too small for the window."""
    try:
        e = fit(data, window)
    except JamstressError as exc:
        return [None, str(exc)]
    return [e.value, e.err]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("packing")
    ap.add_argument("out")
    ap.add_argument("--px-per-diameter", type=float, default=100.0)
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    periodic = Packing.load(args.packing)
    frame = as_walled_frame(periodic)
    ppu = args.px_per_diameter / (2 * frame.radii.min())
    loads = rim_loads(frame)
    ds0 = np.array([K.stress_difference_at(0.0, 0.0, loads.offsets, loads.forces, loads.start[i], loads.start[i + 1])
                    for i in range(frame.n)])
    f_sigma = ds0.max() / 1.5
    image = render(frame, ppu, f_sigma, psf_sigma=1.0, noise=0.02, seed=1)
    blind = frame.replace(contacts=Contacts(i=frame.contacts.i, j=frame.contacts.j),
                          wall_contacts=WallContacts(i=frame.wall_contacts.i, point=frame.wall_contacts.point,
                                                     force=np.zeros((len(frame.wall_contacts), 2))))
    t0 = time.perf_counter()
    sol = solve(image, blind, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=1.0, workers=args.workers,
                pixel_stride=args.stride, progress=True)
    seconds = time.perf_counter() - t0
    dbar = 2 * float(frame.radii.mean())
    region = st.analysis_region(frame)
    radii = np.geomspace(dbar, min(region.size) / 2.2, 10)
    truth, inverted = analyse(frame, radii), analyse(sol.packing, radii)
    f, g = frame.contacts.force, sol.packing.contacts.force
    mag, err = np.hypot(*f.T), np.hypot(*(g - f).T)
    out = {"n": frame.n, "contacts": len(f), "wall_contacts": len(frame.wall_contacts), "ppu": ppu,
           "stride": args.stride, "solve_seconds": seconds, "workers": args.workers,
           "cpu_s_per_disk": float(sol.cpu_seconds.mean()),
           "ok_fraction": float(np.mean(err <= 0.05 * (mag + 0.4 * mag.mean()))),
           "median_rel_err_above_mean": float(np.median((err / mag)[mag > mag.mean()])),
           "k": truth[0].k.tolist(), "S_true": truth[0].S.tolist(), "S_inverted": inverted[0].S.tolist(),
           "R": truth[1].R.tolist(), "V_true": truth[1].V.tolist(), "V_inverted": inverted[1].V.tolist(),
           "nu_true": truth[2], "nu_inverted": inverted[2],
           "eta_true": truth[3], "eta_inverted": inverted[3]}
    out["S_ratio"] = (np.array(out["S_inverted"]) / np.array(out["S_true"])).tolist()
    out["V_ratio"] = (np.array(out["V_inverted"]) / np.array(out["V_true"])).tolist()
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    print(json.dumps({k: v for k, v in out.items() if k not in ("k", "R", "S_true", "S_inverted", "V_true", "V_inverted")}))


def plot(path, figure):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    d = json.load(open(path))
    fig, ax = plt.subplots(2, 2, figsize=(8, 5), sharex="col", gridspec_kw={"height_ratios": [3, 1.3]})
    for col, (x, a, b, label, xl) in enumerate([("k", "S_true", "S_inverted", "S_P(k)", "k"),
                                                ("R", "V_true", "V_inverted", "V_P(R)", "R")]):
        ax[0, col].loglog(d[x], d[a], "o-", ms=4, label="true forces")
        ax[0, col].loglog(d[x], d[b], "x--", ms=5, label="inverted from the image")
        ax[0, col].set(ylabel=label)
        ax[0, col].legend(fontsize=7)
        ax[1, col].semilogx(d[x], np.array(d[b]) / np.array(d[a]), "o-", ms=4, color="k")
        ax[1, col].axhline(1.0, color="k", lw=0.5, ls=":")
        ax[1, col].set(xlabel=xl, ylabel="inverted / true", ylim=(0.99, 1.01))
        ax[1, col].xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    nu, nu_i, eta, eta_i = d["nu_true"], d["nu_inverted"], d["eta_true"], d["eta_inverted"]
    fig.suptitle(f"N = {d['n']} walled frame, 1.5 fringes, 1 px PSF, 2 % noise, stride {d['stride']}: "
                 f"ν {nu[0]:.3f}±{nu[1]:.3f} → {nu_i[0]:.3f}±{nu_i[1]:.3f}, "
                 f"η {eta[0]:.3f}±{eta[1]:.3f} → {eta_i[0]:.3f}±{eta_i[1]:.3f}", fontsize=8)
    fig.tight_layout()
    fig.savefig(figure, dpi=120)


if __name__ == "__main__":
    import sys

    if len(sys.argv) > 1 and sys.argv[1] == "--plot":
        plot(sys.argv[2], sys.argv[3])
    else:
        main()
