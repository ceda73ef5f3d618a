"""Contact forces from a photoelastic image: a least-squares fit of every disk (Majmudar & Behringer 2005).

Per disk i with K rim loads (its contacts and wall contacts; β, the rim point, fixed by the
packing's geometry), the unknowns are each load's normal (inward, ≥ 0) and tangential
components, F_k = f_n,k (−n̂_k) + f_t,k t̂_k, t̂_k = ẑ × n̂_k — the same two degrees of freedom
as PeGS' magnitude and angle α, but linear in the stress and without an angle wrap.
``scipy.optimize.least_squares`` (trust region reflective, analytic Jacobian) minimises

    Σ_pixels (PSF ∗ I_model − I_image)²  +  w² n_pix [ |Σ_k F_k|² + (Σ_k a_k × F_k / R)² ] / F_1²

over the disk's fit pixels: the pixels it owns at least ``margin_px`` inside its rim (the blurred
light of neighbours and the aliased fringes at the contacts stay out). F_1 = π R f_σ / 4 is the
diametral load of one fringe at the centre; ``balance_weight`` w sets the soft force- and
torque-balance rows. The PSF is modelled: the disk's own model image is blurred with the same
Gaussian before it is compared. Fringe branches, in two steps:

1. per disk, the cost is scanned (``_starts``) over force-balanced normal-load patterns x mean
   loads from 0.02 F_1 to ``max_fringes`` F_1 (every 0.1 F_1 above 0.5); the best ``starts``
   distinct scan points (and the G² estimate when a calibration is given) each start a fit; the
   lowest final cost wins;
2. across disks (``_refine``): a disk left on a wrong branch leaves whole fringes unmatched, so its
   rms residual stands out; it is refitted from the forces its well-fitted neighbours found on the
   shared contacts, its other loads swept one at a time, for up to ``refine_passes`` rounds.

The two sides of a contact are reconciled by a weighted mean, F = (w_i F_i←j − w_j F_j←i)/(w_i + w_j)
with w the inverse mean squared pixel residual of each disk's fit; their disagreement is kept.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from ..errors import fail
from ..packing import Contacts, Packing, WallContacts
from . import _kernels as K
from .forward import check_non_negative, check_packing, check_positive, check_ppu, pixel_owners, rim_loads
from .gsquared import check_image

FLAG_NOT_CONVERGED = 1      # least_squares stopped without meeting its tolerances
FLAG_LOST_CONTACT = 2       # a normal force ended at its lower bound 0
FLAG_UNBALANCED = 4         # |Σ F| > 0.1 Σ |F| after the fit
FLAG_NO_CONTACTS = 8        # nothing to fit
FLAG_FEW_PIXELS = 16        # fewer fit pixels than 10 x the unknowns: not fitted
FLAG_NAMES = {FLAG_NOT_CONVERGED: "not converged", FLAG_LOST_CONTACT: "a contact fitted to zero force",
              FLAG_UNBALANCED: "force balance off by > 10 %", FLAG_NO_CONTACTS: "no contacts",
              FLAG_FEW_PIXELS: "too few pixels"}


@dataclass
class DiskProblem:
    """Everything one disk's fit needs (arrays in the disk's patch of the image)."""

    index: int
    radius: float
    offsets: np.ndarray      # (K, 2) rim points relative to the centre
    basis: np.ndarray        # (K, 2, 2): inward normal, tangent
    xs: np.ndarray           # (P,) own pixel centres relative to the disk centre
    ys: np.ndarray
    own_rows: np.ndarray     # (P,) own pixels in patch coordinates
    own_cols: np.ndarray
    fit_index: np.ndarray    # (Q,) own pixels that enter the fit
    data: np.ndarray         # (Q,) image values at the fit pixels
    shape: tuple             # patch shape
    guess: float | None      # G² estimate of the mean normal force, or None
    starts: list | None = None   # explicit starting points (the refinement pass), or None: the scan
    vary: np.ndarray | None = None  # loads the refinement's sweeps may move (bool (K,)), or None


@dataclass
class DiskFit:
    index: int
    params: np.ndarray       # (2K,) normal and tangential components
    forces: np.ndarray       # (K, 2) force on the disk at each load
    cost: float              # ½ Σ pixel residuals² (balance rows excluded)
    rms: float               # root mean square pixel residual
    flags: int
    evaluations: int
    pixels: int
    cpu_seconds: float = 0.0


@dataclass(frozen=True)
class SolveOptions:
    pixels_per_unit: float
    f_sigma: float
    psf_sigma: float = 0.0
    bright_field: bool = False
    balance_weight: float = 0.3
    margin_px: float | None = None
    max_fringes: float = 6.0
    starts: int = 2
    scan_step: float = 0.1
    scan_patterns: int = 24
    start_separation: float = 0.1
    scan_subsample: int = 3
    sweeps: int = 0
    refine_passes: int = 8
    refit_factor: float = 1.5
    refit_floor: float = 0.01
    tolerance: float = 1e-6
    pixel_stride: int = 1

    @property
    def margin(self) -> float:
        return 2.0 + 3.0 * self.psf_sigma if self.margin_px is None else self.margin_px


@dataclass
class Solution:
    """What ``solve`` returns.

    packing        : the input packing with ``contacts.force`` (on i from j) and wall forces filled
    residual       : (N,) root-mean-square pixel residual of each disk's fit (NaN: not fitted)
    flags          : (N,) bit flags (``FLAG_*``; ``flag_names`` spells them out)
    side_forces    : (M, 2, 2) force on i from j as fitted on disk i [:, 0] and on disk j [:, 1]
    mismatch       : (M,) |F_i←j + F_j←i| / max(|F_i←j|, |F_j←i|)
    seconds        : wall time of the fits;  evaluations: (N,) model evaluations per disk
    cpu_seconds    : (N,) process time of each disk's fit (in its worker)
    """

    packing: Packing
    residual: np.ndarray
    flags: np.ndarray
    side_forces: np.ndarray
    mismatch: np.ndarray
    seconds: float
    evaluations: np.ndarray
    cpu_seconds: np.ndarray
    info: dict = field(default_factory=dict)

    def flag_names(self, i: int) -> list:
        return [name for bit, name in FLAG_NAMES.items() if self.flags[i] & bit]


# ---------------------------------------------------------------------------------------------
# problem set-up
# ---------------------------------------------------------------------------------------------


def _disk_problems(image, packing: Packing, opts: SolveOptions, owners, guesses) -> list:
    nrow, ncol = image.shape
    ppu = opts.pixels_per_unit
    h = int(4.0 * opts.psf_sigma + 0.5) if opts.psf_sigma > 0 else 0
    loads = rim_loads(packing, np.zeros((len(packing.contacts), 2)), np.zeros((len(packing.wall_contacts), 2)))
    background = 1.0 if opts.bright_field else 0.0
    problems = []
    for i in range(packing.n):
        k0, k1 = loads.start[i], loads.start[i + 1]
        off = loads.offsets[k0:k1]
        radius = float(packing.radii[i])
        normal = -off / radius
        tangent = np.stack([-normal[:, 1], normal[:, 0]], axis=1)
        basis = np.ascontiguousarray(np.stack([normal, tangent], axis=1))
        cx = packing.positions[i, 0] * ppu - 0.5
        cy = packing.positions[i, 1] * ppu - 0.5
        rp = radius * ppu
        r0, r1 = int(math.ceil(cy - rp)), int(math.floor(cy + rp))
        c0, c1 = int(math.ceil(cx - rp)), int(math.floor(cx + rp))
        past = max(-r0, -c0, r1 - nrow + 1, c1 - ncol + 1, 0) if not packing.periodic else 0
        if past > 0.1 * rp + 1:  # a detected disk may touch the frame's edge; one beyond it is an error
            raise fail(f"positions[{i}]", tuple(float(v) for v in packing.positions[i]),
                       f"disk of radius {radius:g} reaches {past} px outside the {nrow} x {ncol} image at {ppu:g} px per unit")
        r0, r1, c0, c1 = r0 - h, r1 + h, c0 - h, c1 + h
        rr = np.arange(r0, r1 + 1)
        cc = np.arange(c0, c1 + 1)
        if packing.periodic:
            ri, ci = rr % nrow, cc % ncol
            patch = image[np.ix_(ri, ci)]
            own = owners[np.ix_(ri, ci)] == i
        else:
            rin = np.clip(rr, 0, nrow - 1)
            cin = np.clip(cc, 0, ncol - 1)
            patch = image[np.ix_(rin, cin)]
            own = owners[np.ix_(rin, cin)] == i
            outside = ((rr < 0) | (rr >= nrow))[:, None] | ((cc < 0) | (cc >= ncol))[None, :]
            patch = np.where(outside, background, patch)
            own &= ~outside
        orow, ocol = np.nonzero(own)
        xs = (cc[ocol] + 0.5) / ppu - packing.positions[i, 0]
        ys = (rr[orow] + 0.5) / ppu - packing.positions[i, 1]
        fit = np.nonzero((np.hypot(xs, ys) < radius - opts.margin / ppu) & (rr[orow] % opts.pixel_stride == 0)
                         & (cc[ocol] % opts.pixel_stride == 0))[0]
        problems.append(DiskProblem(index=i, radius=radius, offsets=np.ascontiguousarray(off), basis=basis,
                                    xs=xs, ys=ys, own_rows=orow.astype(np.int64), own_cols=ocol.astype(np.int64),
                                    fit_index=fit.astype(np.int64), data=np.ascontiguousarray(patch[orow[fit], ocol[fit]]),
                                    shape=patch.shape, guess=None if guesses is None else float(guesses[i])))
    return problems


# ---------------------------------------------------------------------------------------------
# one disk
# ---------------------------------------------------------------------------------------------


def fit_disk(prob: DiskProblem, opts: SolveOptions) -> DiskFit:
    """Least-squares forces of one disk (module docstring); ``cpu_seconds`` is its process time."""
    start = time.process_time()
    fit = _fit_disk(prob, opts)
    fit.cpu_seconds = time.process_time() - start
    return fit


def _fit_disk(prob: DiskProblem, opts: SolveOptions) -> DiskFit:
    nk = prob.offsets.shape[0]
    npar = 2 * nk
    nfit = prob.fit_index.shape[0]
    if nk == 0:
        return DiskFit(prob.index, np.zeros(0), np.zeros((0, 2)), 0.0, float("nan"), FLAG_NO_CONTACTS, 0, nfit)
    if nfit < 10 * npar:
        return DiskFit(prob.index, np.zeros(npar), np.zeros((nk, 2)), 0.0, float("nan"), FLAG_FEW_PIXELS, 0, nfit)
    phase = math.pi / opts.f_sigma
    weights = K.gaussian_weights(opts.psf_sigma) if opts.psf_sigma > 0 else np.ones(1)
    background = 1.0 if opts.bright_field else 0.0
    f_one = math.pi * prob.radius * opts.f_sigma / 4.0
    wb = opts.balance_weight * math.sqrt(nfit) / f_one
    # balance rows B p: Σ F_x, Σ F_y, Σ (a × F)/R — linear in p
    bal = np.zeros((3, npar))
    for k in range(nk):
        for m in range(2):
            bal[0, 2 * k + m] = prob.basis[k, m, 0]
            bal[1, 2 * k + m] = prob.basis[k, m, 1]
            a = prob.offsets[k]
            bal[2, 2 * k + m] = (a[0] * prob.basis[k, m, 1] - a[1] * prob.basis[k, m, 0]) / prob.radius
    bal *= wb
    count = [0]

    def evaluate(p, want_jac):
        count[0] += 1
        return K.patch_residual(p, prob.xs, prob.ys, prob.own_rows, prob.own_cols, prob.fit_index, prob.data,
                                prob.offsets, prob.basis, phase, opts.bright_field, weights, prob.shape[0],
                                prob.shape[1], background, want_jac)

    cache = {}

    def fun(p):
        res, _ = evaluate(p, False)
        return np.concatenate([res, bal @ p])

    def jac(p):
        if "p" not in cache or not np.array_equal(cache["p"], p):
            cache["p"], cache["jac"] = p.copy(), evaluate(p, True)[1]
        return np.vstack([cache["jac"], bal])

    best = None
    lower = np.full(npar, -np.inf)
    lower[0::2] = 0.0
    for x0 in (_starts(prob, opts, phase, bal, f_one) if prob.starts is None
               else _refit_starts(prob, opts, phase, bal, f_one)):
        # Levenberg–Marquardt (MINPACK) first: a few QR steps; the trust-region reflective method
        # with the bound f_n >= 0 only when LM ends on a pulling contact
        out = least_squares(fun, x0, jac=jac, method="lm", x_scale=np.full(npar, f_one), xtol=opts.tolerance,
                            ftol=opts.tolerance, gtol=opts.tolerance, max_nfev=50 * (npar + 1))
        if np.any(out.x[0::2] < 0):
            x1 = out.x.copy()
            x1[0::2] = np.maximum(x1[0::2], 1e-6 * f_one)
            out = least_squares(fun, x1, jac=jac, bounds=(lower, np.full(npar, np.inf)), method="trf",
                                x_scale=np.full(npar, f_one), xtol=opts.tolerance, ftol=opts.tolerance,
                                gtol=opts.tolerance, max_nfev=100)
        if best is None or out.cost < best.cost:
            best = out
    p = best.x
    res, _ = evaluate(p, False)
    forces = p[0::2, None] * prob.basis[:, 0] + p[1::2, None] * prob.basis[:, 1]
    flags = 0
    if best.status <= 0:
        flags |= FLAG_NOT_CONVERGED
    if np.any(p[0::2] <= 1e-9 * f_one):
        flags |= FLAG_LOST_CONTACT
    if np.hypot(*forces.sum(axis=0)) > 0.1 * np.hypot(forces[:, 0], forces[:, 1]).sum():
        flags |= FLAG_UNBALANCED
    return DiskFit(prob.index, p, forces, 0.5 * float(res @ res), float(math.sqrt(res @ res / nfit)), flags,
                   count[0], nfit)


def _balanced_directions(prob: DiskProblem, count: int) -> np.ndarray:
    """Normal-force patterns f ≥ 0 (mean 1) with Σ f_k n̂_k = 0: the uniform one projected onto the
    balanced subspace and ``count`` random ones (fixed seed), those that stay non-negative."""
    nk = prob.offsets.shape[0]
    a = prob.basis[:, 0, :].T  # (2, K) inward normals
    project = np.eye(nk) - np.linalg.pinv(a) @ a
    rng = np.random.default_rng(12345 + nk)
    trial = np.vstack([np.ones(nk), rng.dirichlet(np.ones(nk), size=count)])
    out = []
    for u in trial:
        f = project @ u
        if f.mean() <= 0:
            continue
        f = f / f.mean()
        if f.min() >= 0.05:
            out.append(f)
    if not out:  # no balanced pattern with all contacts loaded (e.g. contacts on one side): uniform
        out.append(np.ones(nk))
    return np.array(out)


def _stress_basis(xs, ys, offsets, basis):
    """(P, 2K) matrices GA, GB with σxx − σyy = GA p and σxy = GB p at pixels (xs, ys) (relative
    to the centre) for the parameters p (normal, tangential component per load; as ``disk_model``)."""
    dx = xs[:, None] - offsets[None, :, 0]
    dy = ys[:, None] - offsets[None, :, 1]
    r2 = dx * dx + dy * dy
    q = -(2.0 / math.pi) / (r2 * r2)
    d = dx * dx - dy * dy
    ax, ay = q * dx * d, q * dy * d
    bx, by = q * dx * dx * dy, q * dx * dy * dy
    nk = offsets.shape[0]
    ga = np.empty((xs.shape[0], 2 * nk))
    gb = np.empty((xs.shape[0], 2 * nk))
    for m in range(2):
        ga[:, m::2] = ax * basis[None, :, m, 0] + ay * basis[None, :, m, 1]
        gb[:, m::2] = bx * basis[None, :, m, 0] + by * basis[None, :, m, 1]
    return ga, gb


def scan_levels(max_fringes: float, step: float) -> np.ndarray:
    """Mean normal loads of the scan, in units of F_1: geometric from 0.02 to 0.5, then every ``step``."""
    high = np.arange(0.5, max_fringes + 0.5 * step, step)
    return np.concatenate([np.geomspace(0.02, 0.5, 6)[:-1], high])


def _scan_costs(ga, gb, data, balance, params, phase, bright) -> np.ndarray:
    """Cost (pixels, PSF left out, plus balance rows) of each row of ``params`` (C, n), the stress
    being σxx − σyy = ga p and σxy = gb p at the scan pixels."""
    costs = np.empty(params.shape[0])
    batch = max(1, 2_000_000 // max(1, data.shape[0]))
    for b0 in range(0, params.shape[0], batch):
        x = params[b0:b0 + batch].T
        ds = np.sqrt((ga @ x) ** 2 + 4.0 * (gb @ x) ** 2)
        model = np.cos(phase * ds) ** 2 if bright else np.sin(phase * ds) ** 2
        res = model - data[:, None]
        bx = balance @ x
        costs[b0:b0 + batch] = np.einsum("pc,pc->c", res, res) + np.einsum("bc,bc->c", bx, bx)
    return costs


def _scanner(prob: DiskProblem, opts: SolveOptions, phase: float, bal: np.ndarray, normal_only: bool):
    """cost(params (C, n)) on every ``scan_subsample``-th fit pixel, PSF left out; n = K normal loads
    (``normal_only``) or the 2K parameters."""
    sub = prob.fit_index[::opts.scan_subsample]
    ga, gb = _stress_basis(prob.xs[sub], prob.ys[sub], prob.offsets, prob.basis)
    data = prob.data[::opts.scan_subsample]
    balance = bal * math.sqrt(data.shape[0] / prob.fit_index.shape[0])  # weigh as on all pixels
    if normal_only:
        ga, gb, balance = ga[:, 0::2], gb[:, 0::2], balance[:, 0::2]
    return lambda params: _scan_costs(ga, gb, data, balance, params, phase, opts.bright_field)


def _sweep(cost, x, columns, grid, passes):
    """``passes`` rounds of one-coordinate scans: each column of ``x`` in ``columns`` in turn takes
    the value of ``grid`` with the lowest cost, the others held."""
    x = x.copy()
    for _ in range(passes):
        for k in columns:
            trial = np.repeat(x[None, :], grid.shape[0], axis=0)
            trial[:, k] = grid
            x[k] = grid[int(np.argmin(cost(trial)))]
    return x


def _refit_starts(prob: DiskProblem, opts: SolveOptions, phase: float, bal: np.ndarray, f_one: float) -> list:
    """The refinement's start: the given point or, when some loads may vary, whichever of it and
    its swept copy (its ``vary`` normal loads swept ``sweeps`` rounds, at least one, over
    0 … 1.5 max_fringes F_1) has the lower scan cost."""
    x = np.array(prob.starts[0], dtype=float)
    columns = 2 * np.nonzero(prob.vary)[0] if prob.vary is not None else np.zeros(0, np.int64)
    if not columns.size:
        return [x]
    cost = _scanner(prob, opts, phase, bal, normal_only=False)
    grid = f_one * np.arange(0.0, 1.5 * opts.max_fringes + 0.5 * opts.scan_step, opts.scan_step)
    swept = _sweep(cost, x, columns, grid, max(1, opts.sweeps))
    c = cost(np.stack([swept, x]))
    return [swept if c[0] < c[1] else x]


def _starts(prob: DiskProblem, opts: SolveOptions, phase: float, bal: np.ndarray, f_one: float) -> list:
    """Starting points from a scan of the cost (every ``scan_subsample``-th fit pixel, PSF left out):

    1. balanced normal-force patterns x mean loads ``scan_levels(max_fringes, scan_step)``;
    2. the ``starts`` best that lie in different basins (max |Δp| > ``start_separation`` F_1);
    3. each refined by ``sweeps`` rounds of one-contact scans: every normal load in turn over
       0 … 1.5 max_fringes F_1 in steps of ``scan_step`` F_1, the others held;
    and the G² guess. The stress is linear in the loads: each batch of candidates is two matrix products."""
    nk = prob.offsets.shape[0]
    cost = _scanner(prob, opts, phase, bal, normal_only=True)
    directions = _balanced_directions(prob, opts.scan_patterns)
    levels = f_one * scan_levels(opts.max_fringes, opts.scan_step)
    normal = (levels[None, :, None] * directions[:, None, :]).reshape(-1, nk)
    order = np.argsort(cost(normal), kind="stable")
    chosen = []
    for k in order:
        x = normal[k]
        if all(np.abs(x - y).max() > opts.start_separation * f_one for y in chosen):
            chosen.append(x)
        if len(chosen) == opts.starts:
            break
    if opts.sweeps > 0:
        grid = f_one * np.arange(0.0, 1.5 * opts.max_fringes + 0.5 * opts.scan_step, opts.scan_step)
        chosen = [_sweep(cost, x, range(nk), grid, opts.sweeps) for x in chosen]
    out = []
    for x in chosen:
        p = np.zeros(2 * nk)
        p[0::2] = x
        out.append(p)
    if prob.guess is not None and prob.guess > 0:
        x = np.zeros(2 * nk)
        x[0::2] = prob.guess
        out.append(x)
    return out


def _fit_chunk(args):
    """Fits of a list of disks, with BLAS on one thread (its threads only compete for the cores
    over these small SVDs: 80x slower measured on a loaded 2-core machine)."""
    from threadpoolctl import threadpool_limits

    problems, opts = args
    with threadpool_limits(limits=1):
        return [fit_disk(p, opts) for p in problems]


# ---------------------------------------------------------------------------------------------
# the whole image
# ---------------------------------------------------------------------------------------------


def solve(image, packing: Packing, *, pixels_per_unit: float, f_sigma: float, psf_sigma: float = 0.0,
          bright_field: bool = False, balance_weight: float = 0.3, margin_px: float | None = None,
          max_fringes: float = 6.0, starts: int = 2, pixel_stride: int = 1, tolerance: float = 1e-6,
          g2_calibration=None, refine_passes: int = 8, workers: int = 1, progress=None,
          chunk: int = 8) -> Solution:
    """Contact forces of ``packing`` fitted to ``image`` (module docstring).

    Uses only the packing's geometry (box, positions, radii, periodic), ``contacts.i/j`` and
    ``wall_contacts.i/point``; their forces are ignored.

    image           : (rows, columns) intensities in [0, 1], the packing's box at ``pixels_per_unit``
    f_sigma         : stress-fringe value (force per length, the packing's units)
    psf_sigma       : Gaussian PSF of the image in pixels, modelled in the fit
    margin_px       : fit pixels lie this far inside the rim (default 2 + 3 psf_sigma)
    starts          : fits started from the best points of the scan (the lowest cost wins)
    pixel_stride    : fit only pixels whose row and column are multiples of it (2: 4x fewer, faster)
    tolerance       : least_squares' ftol, xtol and gtol
    g2_calibration  : a ``G2Calibration``; its estimate of each disk's load joins the starts
    refine_passes   : rounds of refits of the disks left on a wrong fringe branch, started from their
                      neighbours' fits (``_refine``; 0: none)
    workers         : processes (disks are independent: the result does not depend on it)
    progress        : callable(done, total) after each chunk of disks, or True for a progress bar
    """
    packing = check_packing(packing)
    ppu = check_ppu(pixels_per_unit)
    opts = SolveOptions(pixels_per_unit=ppu, f_sigma=check_positive("f_sigma", f_sigma),
                        psf_sigma=check_non_negative("psf_sigma", psf_sigma), bright_field=bool(bright_field),
                        balance_weight=check_non_negative("balance_weight", balance_weight),
                        margin_px=None if margin_px is None else check_non_negative("margin_px", margin_px),
                        max_fringes=check_positive("max_fringes", max_fringes), starts=int(starts),
                        pixel_stride=int(pixel_stride), tolerance=check_positive("tolerance", tolerance),
                        refine_passes=int(refine_passes))
    if opts.starts < 1:
        raise fail("starts", starts, "need at least one start")
    if opts.pixel_stride < 1:
        raise fail("pixel_stride", pixel_stride, "must be an integer >= 1")
    if int(workers) < 1:
        raise fail("workers", workers, "need at least one worker")
    if opts.refine_passes < 0:
        raise fail("refine_passes", refine_passes, "must be an integer >= 0")
    img = check_image(image, packing, ppu)
    owners = pixel_owners(packing, ppu)
    guesses = None
    if g2_calibration is not None:
        from .gsquared import disk_g2

        ncontact = np.bincount(np.concatenate([packing.contacts.i, packing.contacts.j, packing.wall_contacts.i]),
                               minlength=packing.n)
        # the calibration's diametral load F gives Σ|F| = 2F; spread evenly over the disk's contacts
        guesses = 2.0 * g2_calibration.force(disk_g2(img, packing, ppu)) / np.maximum(ncontact, 1)
    problems = _disk_problems(img, packing, opts, owners, guesses)
    t0 = time.perf_counter()
    fits = _run(problems, opts, int(workers), progress, max(1, int(chunk)))
    refine = {"rounds": 0, "refits": 0, "replaced": 0}
    if opts.refine_passes:
        fits, refine = _refine(packing, problems, fits, opts, int(workers), max(1, int(chunk)))
    seconds = time.perf_counter() - t0
    sol = _assemble(packing, problems, fits, seconds, opts)
    sol.info["refine"] = refine
    return sol


def _refine(packing: Packing, problems: list, fits: list, opts: SolveOptions, workers: int, chunk: int) -> list:
    """Wrong fringe branches, fixed from the neighbours: up to ``refine_passes`` rounds, refit each
    disk whose rms pixel residual exceeds max(``refit_factor`` x the 10th percentile over the fitted
    disks, ``refit_floor``) — a fit on a wrong branch leaves whole fringes unmatched — starting from
    the forces its good neighbours found on the shared contacts (its own fit for wall contacts and
    contacts with a bad neighbour, whose normal loads are then swept as in the scan). A refit
    replaces the fit only when its pixel cost is lower; ``cpu_seconds`` and ``evaluations`` add up.
    Returns the fits and {"rounds", "refits", "replaced"}."""
    m, mw = len(packing.contacts), len(packing.wall_contacts)
    loads = rim_loads(packing, np.zeros((m, 2)), np.zeros((mw, 2)))
    disk_of = np.repeat(np.arange(packing.n), np.diff(loads.start))
    partner = np.full(disk_of.shape[0], -1, np.int64)
    rows = {(int(c), int(sd)): r for r, (c, sd) in enumerate(zip(loads.source, loads.side)) if c >= 0}
    for (c, sd), r in rows.items():
        partner[r] = rows[(c, -sd)]
    fits = list(fits)
    tried = {}
    stats = {"rounds": 0, "refits": 0, "replaced": 0}
    for _ in range(opts.refine_passes):
        rms = np.array([f.rms if f.forces.shape[0] and np.isfinite(f.rms) and not f.flags & FLAG_FEW_PIXELS
                        else np.nan for f in fits])
        fitted = np.isfinite(rms)
        if fitted.sum() < 2:
            break
        threshold = max(opts.refit_factor * float(np.quantile(rms[fitted], 0.1)), opts.refit_floor)
        good = fitted & (rms <= threshold)
        force = np.concatenate([f.forces for f in fits]) if disk_of.shape[0] else np.zeros((0, 2))
        refits = []
        for d in np.nonzero(fitted & ~good)[0]:
            prob = problems[d]
            r = np.arange(loads.start[d], loads.start[d + 1])
            informed = (partner[r] >= 0) & good[disk_of[np.maximum(partner[r], 0)]]
            start_force = np.where(informed[:, None], -force[np.maximum(partner[r], 0)], force[r])
            x = np.empty(2 * r.shape[0])
            x[0::2] = np.einsum("kd,kd->k", start_force, prob.basis[:, 0])
            x[1::2] = np.einsum("kd,kd->k", start_force, prob.basis[:, 1])
            x[0::2] = np.maximum(x[0::2], 0.0)
            if not informed.any() or (d in tried and np.allclose(tried[d], x)):
                continue
            tried[d] = x
            refits.append(replace(prob, starts=[x], vary=~informed))
        if not refits:
            break
        stats["rounds"] += 1
        stats["refits"] += len(refits)
        improved = 0
        for new in _run(refits, opts, workers, None, chunk):
            old = fits[new.index]
            total_cpu, total_eval = old.cpu_seconds + new.cpu_seconds, old.evaluations + new.evaluations
            if new.cost < old.cost:
                fits[new.index] = new
                improved += 1
            fits[new.index].cpu_seconds, fits[new.index].evaluations = total_cpu, total_eval
        stats["replaced"] += improved
        if improved == 0:
            break
    return fits, stats


def _run(problems, opts, workers, progress, chunk):
    bar = None
    if progress is True:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        bar = Progress("solving disks", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), transient=True)
        bar.start()
        task = bar.add_task("fit", total=len(problems))
        progress = lambda done, total: bar.update(task, completed=done)  # noqa: E731
    chunks = [problems[k:k + chunk] for k in range(0, len(problems), chunk)]
    fits, done = [], 0
    try:
        if workers == 1:
            for c in chunks:
                fits.extend(_fit_chunk((c, opts)))
                done += len(c)
                if progress:
                    progress(done, len(problems))
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for c, out in zip(chunks, pool.map(_fit_chunk, [(c, opts) for c in chunks])):
                    fits.extend(out)
                    done += len(c)
                    if progress:
                        progress(done, len(problems))
    finally:
        if bar is not None:
            bar.stop()
    return fits


def _assemble(packing, problems, fits, seconds, opts) -> Solution:
    m, mw = len(packing.contacts), len(packing.wall_contacts)
    loads = rim_loads(packing, np.zeros((m, 2)), np.zeros((mw, 2)))
    side = np.full((m, 2, 2), np.nan)
    wall = np.zeros((mw, 2))
    residual = np.full(packing.n, np.nan)
    weight = np.zeros(packing.n)
    flags = np.zeros(packing.n, np.int64)
    evaluations = np.zeros(packing.n, np.int64)
    cpu = np.zeros(packing.n)
    for fit in fits:
        cpu[fit.index] = fit.cpu_seconds
        i = fit.index
        residual[i] = fit.rms
        flags[i] = fit.flags
        evaluations[i] = fit.evaluations
        weight[i] = 0.0 if not np.isfinite(fit.rms) or fit.flags & FLAG_FEW_PIXELS else 1.0 / max(fit.rms**2, 1e-12)
        k0 = loads.start[i]
        for k in range(fit.forces.shape[0]):
            src, sd = loads.source[k0 + k], loads.side[k0 + k]
            if src < 0:
                wall[-1 - src] = fit.forces[k]
            elif sd > 0:
                side[src, 0] = fit.forces[k]
            else:
                side[src, 1] = -fit.forces[k]
    c = packing.contacts
    wi, wj = weight[c.i][:, None], weight[c.j][:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        force = np.where(wi + wj > 0, (wi * side[:, 0] + wj * side[:, 1]) / (wi + wj), 0.5 * (side[:, 0] + side[:, 1]))
        a = np.hypot(side[:, 0, 0], side[:, 0, 1])
        b = np.hypot(side[:, 1, 0], side[:, 1, 1])
        mismatch = np.hypot(*(side[:, 0] - side[:, 1]).T) / np.maximum(a, b)
    force = np.nan_to_num(force)
    contacts = Contacts(i=c.i, j=c.j, force=force)
    walls = WallContacts(i=packing.wall_contacts.i, point=packing.wall_contacts.point, force=wall)
    meta = dict(packing.metadata)
    meta["photoelastic"] = {"pixels_per_unit": opts.pixels_per_unit, "f_sigma": opts.f_sigma,
                            "psf_sigma": opts.psf_sigma, "balance_weight": opts.balance_weight,
                            "margin_px": opts.margin, "bright_field": opts.bright_field,
                            "pixel_stride": opts.pixel_stride, "flagged_disks": int(np.count_nonzero(flags)),
                            "median_residual": float(np.nanmedian(residual)) if np.isfinite(residual).any() else None}
    solved = packing.replace(contacts=contacts, wall_contacts=walls if not packing.periodic else None, metadata=meta)
    return Solution(packing=solved, residual=residual, flags=flags, side_forces=side, mismatch=np.nan_to_num(mismatch),
                    seconds=seconds, evaluations=evaluations, cpu_seconds=cpu,
                    info={"disks": packing.n, "seconds_per_disk": seconds / max(packing.n, 1),
                          "cpu_seconds_per_disk": float(cpu.mean())})
