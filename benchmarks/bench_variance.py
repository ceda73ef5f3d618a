"""pressure_variance (Fourier method) against the per-mode sum it replaced, side by side in one run.

V_P(R) = Σ_{k≠0} |P_k|² w_R(k)² (+ the sample-to-sample term) on the grid |n| ≤ n_max, n_max chosen
so that K·R_min ≥ 64 (1024 here). The reference evaluates w_R(k)² = (2J₁(kR)/(kR))² on every mode
for every radius (the code before this benchmark); ``pressure_variance`` sums the power per |k|
class and weighs each class once per radius. Both start from the same Fourier field (timed
apart). Prints wall and CPU seconds (all threads of this process), the ratios and the largest relative difference of V and its error. Not a test.

    .venv/bin/python benchmarks/bench_variance.py [--n 16000] [--radii 50]
"""

import argparse
import time

import numpy as np

import jamstress.stress as st
from jamstress.stress._circles import disk_window
from jamstress.stress._densities import density_fields, half_plane
from jamstress.stress._variance import _auto_nmax


def per_mode_variance(packing, R, n_max, tol):
    """The per-mode reference: V (nR,) and the single-sample error (nR,), one w_R² per mode and radius."""
    kx, ky, X, _ = density_fields(packing, n_max, ("pressure",), tol)
    X = X["pressure"]
    K = np.hypot(*np.meshgrid(kx, ky))
    power = np.abs(X) ** 2
    power_nz = power.copy()
    power_nz[n_max, n_max] = 0.0
    half = half_plane(n_max, n_max)
    v, mv = np.empty(R.size), np.empty(R.size)
    for t, r in enumerate(R):
        w2 = disk_window(K, r) ** 2
        v[t] = np.sum(power_nz * w2)
        mv[t] = np.sum(2.0 * (w2[half] * power[half]) ** 2)
    return v, np.sqrt(mv)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--radii", type=int, default=50)
    ap.add_argument("--tol", type=float, default=1e-8)
    args = ap.parse_args(argv)
    # disks of radius 0.42 at φ ≈ 0.84 with a contact for every pair closer than a diameter (Z ≈ 3.3)
    density = 0.84 / (np.pi * 0.42**2)
    p = st.synthetic.random_contacts(args.n, density, 3, reach=0.84, radius=0.42)
    R = np.geomspace(1.0, min(p.box) / 4, args.radii)
    n_max = _auto_nmax(p.box, R.min())
    print(f"N = {args.n}, {len(p.contacts)} contacts, box {p.box[0]:.1f}, {args.radii} radii {R[0]:.2f}..{R[-1]:.2f}, "
          f"n_max = {n_max}, tol = {args.tol:g}")
    def timed(fn):
        """(result, wall seconds, CPU seconds of this process: all its threads, so a fairer cost on a busy machine)."""
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        return out, time.perf_counter() - w, time.process_time() - c

    _, t_field, c_field = timed(lambda: density_fields(p, n_max, ("pressure",), args.tol))
    (v_ref, err_ref), t_ref, c_ref = timed(lambda: per_mode_variance(p, R, n_max, args.tol))
    var, t_new, c_new = timed(lambda: st.pressure_variance(p, R, tol=args.tol))
    dv = np.max(np.abs(var.V - v_ref) / v_ref)
    de = np.max(np.abs(var.stderr - err_ref) / err_ref)
    print("                         wall s    CPU s")
    print(f"Fourier field alone      {t_field:7.2f}  {c_field:7.2f}")
    print(f"per-mode reference       {t_ref:7.2f}  {c_ref:7.2f}")
    print(f"pressure_variance        {t_new:7.2f}  {c_new:7.2f}   ratio {t_ref / t_new:.1f}x wall, {c_ref / c_new:.1f}x CPU")
    print(f"max relative difference  V {dv:.2e}   stderr {de:.2e}")


if __name__ == "__main__":
    main()
