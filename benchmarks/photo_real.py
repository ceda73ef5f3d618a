"""End to end on a real photograph: detection, contacts, forces, residuals, balance, overlay figure.

    python benchmarks/photo_real.py PHOTO.jpg OUT_DIR [--f-sigma F] [--frame x0,y0,x1,y1]

Made for PeGS' example picture DATA/test/Step09-0001.jpg (github.com/jekollmer/PEGS; "a set of
disks under uniaxial compression", (c) Jonathan Kollmer): one colour photograph whose red channel
shows the disks and whose green channel shows the fringes. The picture is not redistributed here;
pass its path. Steps: crop to the frame (file pixels, y down; default: the walls of that picture),
red channel -> detect_packing, green channel -> intensity scaled to [0, 1] between its median on
the disks (dark level) and its 99.5th percentile (the brightest fringe) -> solve. f_σ is in
"intensity-scaled" units: forces come out in units of f_σ x small diameter (no calibration photo
exists for this picture). Writes OUT_DIR/solved.h5, OUT_DIR/real_overlay.png, OUT_DIR/real.json.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

# where the picture comes from (recorded in real.json with its file name, never a local path)
PHOTO_SOURCE = "PeGS (github.com/jekollmer/PEGS), DATA/test/Step09-0001.jpg, (c) Jonathan Kollmer"

from jamstress.io import force_balance
from jamstress.photoelastic.commands import save_solution
from jamstress.photoelastic.detect import detect_packing
from jamstress.photoelastic.images import read_image
from jamstress.photoelastic import solve


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("photo")
    ap.add_argument("out")
    ap.add_argument("--f-sigma", type=float, default=1.0)
    ap.add_argument("--frame", default="58,106,812,792", help="x0,y0,x1,y1 in file pixels (y down)")
    ap.add_argument("--radii", default="40,80")
    ap.add_argument("--psf", type=float, default=1.0)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    x0, y0, x1, y1 = (int(v) for v in args.frame.split(","))
    red, green = (read_image(args.photo, k) for k in (0, 1))
    nrow = red.shape[0]
    # read_image flips rows (rows along +y): file rows y0..y1 are array rows nrow-y1..nrow-y0
    crop = (slice(nrow - y1, nrow - y0), slice(x0, x1))
    normal, fringe = red[crop], green[crop]
    t0 = time.perf_counter()
    det = detect_packing(normal, fringe, radii_px=tuple(float(v) for v in args.radii.split(",")))
    t_detect = time.perf_counter() - t0
    inside = np.zeros(fringe.shape, bool)
    rows, cols = np.indices(fringe.shape)
    for c, r in zip(det.centres_px, det.radii_px):
        inside |= (cols + 0.5 - c[0]) ** 2 + (rows + 0.5 - c[1]) ** 2 < (0.9 * r) ** 2
    dark, top = np.median(fringe[inside]), np.quantile(fringe[inside], 0.995)
    image = np.clip((fringe - dark) / (top - dark), 0.0, 1.0)
    t0 = time.perf_counter()
    sol = solve(image, det.packing, pixels_per_unit=det.pixels_per_unit, f_sigma=args.f_sigma, psf_sigma=args.psf,
                progress=True)
    t_solve = time.perf_counter() - t0
    save_solution(out / "solved.h5", sol.packing, sol)
    bal = force_balance(sol.packing)
    p = sol.packing
    frame_net = bal.net_force.sum(axis=0)
    wall = p.wall_contacts.force
    result = {
        "photo": Path(args.photo).name, "photo_source": PHOTO_SOURCE, "frame_px": [x0, y0, x1, y1], "detection": det.summary(),
        "pixels_per_unit": det.pixels_per_unit, "intensity_levels": [float(dark), float(top)],
        "f_sigma": args.f_sigma, "psf_sigma": args.psf, "seconds_detect": t_detect, "seconds_solve": t_solve,
        "disks": [{"index": i, "x_px": float(det.centres_px[i, 0]), "y_px": float(det.centres_px[i, 1]),
                   "r_px": float(det.radii_px[i]), "residual": float(sol.residual[i]), "flags": sol.flag_names(i),
                   "net_force": bal.net_force[i].tolist(), "sum_abs_force": float(bal.force_scale[i]),
                   "relative_imbalance": None if not np.isfinite(bal.relative[i]) else float(bal.relative[i]),
                   "net_torque": float(bal.net_torque[i])} for i in range(p.n)],
        "balance_summary": bal.summary(),
        "frame": {"net_wall_force": wall.sum(axis=0).tolist(), "sum_abs_wall_force": float(np.hypot(*wall.T).sum()),
                  "net_force_all_disks": frame_net.tolist(),
                  "wall_force_by_side": _by_side(p)},
        "median_residual": float(np.nanmedian(sol.residual)), "missed": det.missed, "doubtful": det.doubtful,
        "duplicates": det.duplicates,
    }
    (out / "real.json").write_text(json.dumps(result, indent=1))
    overlay(normal, fringe, det, sol, out / "real_overlay.png")
    print(json.dumps({k: v for k, v in result.items() if k != "disks"}, indent=1))


def _by_side(p):
    """Wall forces summed per frame side (left, right, bottom, top)."""
    w = p.wall_contacts
    rel = w.point - p.positions[w.i]
    sides = {"left": rel[:, 0] < -0.5 * p.radii[w.i], "right": rel[:, 0] > 0.5 * p.radii[w.i],
             "bottom": rel[:, 1] < -0.5 * p.radii[w.i], "top": rel[:, 1] > 0.5 * p.radii[w.i]}
    return {k: w.force[m].sum(axis=0).tolist() for k, m in sides.items()}


def overlay(normal, fringe, det, sol, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = sol.packing
    ppu = det.pixels_per_unit
    fig, ax = plt.subplots(figsize=(8, 8 * normal.shape[0] / normal.shape[1]))
    rgb = np.stack([normal, fringe, np.zeros_like(normal)], axis=-1)
    ax.imshow(np.clip(rgb / rgb.max(), 0, 1), origin="lower")
    for k, (c, r) in enumerate(zip(det.centres_px, det.radii_px)):
        ax.add_patch(plt.Circle((c[0] - 0.5, c[1] - 0.5), r, fill=False, color="w", lw=0.8))
        ax.text(c[0] - 0.5, c[1] - 0.5, f"{k}\n{sol.residual[k]:.2f}", color="w", fontsize=6, ha="center", va="center")
    f = np.hypot(*p.contacts.force.T)
    scale = 6.0 / max(f.max(), 1e-30)
    for a, b, fa in zip(p.contacts.i, p.contacts.j, f):
        xa, xb = p.positions[a] * ppu - 0.5, p.positions[b] * ppu - 0.5
        ax.plot([xa[0], xb[0]], [xa[1], xb[1]], color="cyan", lw=0.5 + fa * scale, alpha=0.8)
    fw = np.hypot(*p.wall_contacts.force.T)
    for i, pt, fa in zip(p.wall_contacts.i, p.wall_contacts.point, fw):
        xa, xb = p.positions[i] * ppu - 0.5, pt * ppu - 0.5
        ax.plot([xa[0], xb[0]], [xa[1], xb[1]], color="yellow", lw=0.5 + fa * scale, alpha=0.8)
    ax.set_title("detected disks (index, rms residual), contact forces (cyan: width ~ |F|), walls (yellow)", fontsize=8)
    ax.set_axis_off()
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
