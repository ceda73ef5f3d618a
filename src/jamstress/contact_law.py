"""The pair contact law as one scalar function (DESIGN.md §2.2, §2.2b, §2.11).

``hertz_mindlin_pair`` sees only scalars, so the same source compiles under ``numba.njit`` (the
CPU engine) and ``numba.cuda.jit(device=True)`` (a GPU engine). It has two damping families:

* ``DAMPING_VISCOELASTIC`` follows LAMMPS ``pair_style gran/hertz/history`` step by step; the only
  deliberate difference is that the Hertz factor is written in the pair-symmetric form
  ``δ·(R_i R_j)/(R_i+R_j)``, so that the pair (j, i) gives exactly the negated force of (i, j)
  (LAMMPS: ``(δ·R_i)·R_j/(R_i+R_j)``, which differs by at most one rounding).
* ``DAMPING_RESTITUTION`` follows LAMMPS ``pair_style granular`` with ``hertz k_n e``, ``damping
  coeff_restitution`` and ``tangential mindlin k_t x_γt μ`` step by step: the damping
  prefactor η = β √(m_eff F_ne/δ) with β fixed by the restitution e (``HertzMindlin.kernel_damping``
  computes β as LAMMPS does), so that a head-on collision's restitution does not depend on its speed;
  the history is rotated onto the tangent plane at constant magnitude before its increment; the
  torque arm is R − δ/2 (LAMMPS' slip arm stays R). Its arithmetic is pair-antisymmetric as written.
"""

import math

import numba
import numpy as np

from ._jit import njit_variant

LEVER_SEED = 0  # |r_ij|/2 for both disks (exact angular momentum; the seed paper's τ_ij)
LEVER_LAMMPS = 1  # R_i and R_j
LEVER_CONTACT = 2  # R_i − δ/2 and R_j − δ/2 (LIGGGHTS)

DAMPING_VISCOELASTIC = 0  # gran/hertz/history: m_eff γ_n v_n √(δR*)
DAMPING_RESTITUTION = 1  # pair granular damping coeff_restitution + tangential mindlin
# pair granular's frame test: the history is rotated only where |ξ·n| k_t a > FRAME_EPSILON · μ F_n
FRAME_EPSILON = 1e-10


def hertz_mindlin_pair(dx, dy, dvx, dvy, wi, wj, ri, rj, mi, mj, sx, sy,
                       kn, kt, damp_n, damp_t, mu, lever, damping, dt, update_history):
    """Force and torques of one pair (i, j) and its new tangential spring.

    dx, dy    : x_i − x_j (minimum image);  dvx, dvy : v_i − v_j;  wi, wj : ω_z of i and j
    ri, rj    : radii;  mi, mj : masses;  sx, sy : spring ξ as seen from i (history)
    kn, kt, mu : LAMMPS meaning
    damp_n, damp_t : DAMPING_VISCOELASTIC: γ_n and γ_t (already 0 for dampflag 0);
                DAMPING_RESTITUTION: LAMMPS' β from e and x_γt (``HertzMindlin.kernel_damping``)
    lever     : LEVER_SEED | LEVER_LAMMPS | LEVER_CONTACT ("lammps" under DAMPING_RESTITUTION:
                slip arms R_i, R_j and torque arms R − δ/2, as pair granular)
    damping   : DAMPING_VISCOELASTIC | DAMPING_RESTITUTION
    dt        : time step (history increment ξ += v_slip dt)
    update_history : False for LAMMPS' setup call (no increment, no projection)

    Returns (touching, fx, fy, torque_i, torque_j, sx, sy) with (fx, fy) the force on i (the
    force on j is its negative) and (sx, sy) the new spring; a separated pair returns zeros.
    """
    rsq = dx * dx + dy * dy
    radsum = ri + rj
    if rsq >= radsum * radsum:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if damping == DAMPING_RESTITUTION:
        # pair granular: unit normal n, contact radius a = √(δR*), η = β √(m_eff F_ne/δ)
        r = math.sqrt(rsq)
        rinv = 1.0 / r
        delta = radsum - r
        reff = ri * rj / radsum
        nx = dx * rinv
        ny = dy * rinv
        vnnr = dvx * nx + dvy * ny
        vtx = dvx - vnnr * nx
        vty = dvy - vnnr * ny
        if lever == LEVER_SEED:
            slip_i = 0.5 * r
            slip_j = 0.5 * r
            arm_i = 0.5 * r
            arm_j = 0.5 * r
        elif lever == LEVER_LAMMPS:
            slip_i = ri
            slip_j = rj
            arm_i = ri - 0.5 * delta
            arm_j = rj - 0.5 * delta
        else:
            slip_i = ri - 0.5 * delta
            slip_j = rj - 0.5 * delta
            arm_i = slip_i
            arm_j = slip_j
        w = slip_i * wi + slip_j * wj
        vtrx = vtx + w * ny
        vtry = vty - w * nx
        a = math.sqrt(delta * reff)
        f_elastic = kn * a * delta
        meff = mi * mj / (mi + mj)
        eta = damp_n * math.sqrt(max(0.0, meff * f_elastic / delta))
        f_normal = f_elastic - eta * vnnr
        cap = abs(f_normal) * mu
        k_a = kt * a
        eta_t = damp_t * eta
        if update_history:
            rsht = sx * nx + sy * ny
            if abs(rsht) * k_a > FRAME_EPSILON * cap:  # onto the tangent plane at constant |ξ|
                shrmag = math.sqrt(sx * sx + sy * sy)
                sx -= rsht * nx
                sy -= rsht * ny
                prjmag = math.sqrt(sx * sx + sy * sy)
                scale = shrmag / prjmag if prjmag > 0.0 else 0.0
                sx *= scale
                sy *= scale
            sx += dt * vtrx
            sy += dt * vtry
        fdx = -eta_t * vtrx
        fdy = -eta_t * vtry
        fsx = -k_a * sx + fdx
        fsy = -k_a * sy + fdy
        fs = math.sqrt(fsx * fsx + fsy * fsy)
        if fs > cap:
            if math.sqrt(sx * sx + sy * sy) != 0.0:
                ratio = cap / fs
                fsx *= ratio
                fsy *= ratio
                sx = (fsx - fdx) * (-1.0 / k_a)
                sy = (fsy - fdy) * (-1.0 / k_a)
            else:
                fsx = 0.0
                fsy = 0.0
        tor = -(nx * fsy - ny * fsx)
        return True, f_normal * nx + fsx, f_normal * ny + fsy, tor * arm_i, tor * arm_j, sx, sy
    r = math.sqrt(rsq)
    rinv = 1.0 / r
    rsqinv = 1.0 / rsq
    delta = radsum - r

    # relative velocity, its normal and tangential parts
    vnnr = dvx * dx + dvy * dy
    vtx = dvx - dx * vnnr * rsqinv
    vty = dvy - dy * vnnr * rsqinv

    if lever == LEVER_SEED:
        arm_i = 0.5 * r
        arm_j = 0.5 * r
    elif lever == LEVER_LAMMPS:
        arm_i = ri
        arm_j = rj
    else:
        arm_i = ri - 0.5 * delta
        arm_j = rj - 0.5 * delta
    wr = (arm_i * wi + arm_j * wj) * rinv

    # normal force: Hertz contact + normal velocity damping, times √(δ R*)
    meff = mi * mj / (mi + mj)
    damp = meff * damp_n * vnnr * rsqinv
    ccel = kn * delta * rinv - damp
    polyhertz = math.sqrt(delta * (ri * rj) / radsum)
    ccel *= polyhertz

    # slip velocity at the contact: v_t − w_r ẑ × d
    vtrx = vtx + dy * wr
    vtry = vty - dx * wr

    if update_history:
        sx += vtrx * dt
        sy += vtry * dt
    shrmag = math.sqrt(sx * sx + sy * sy)
    rsht = (sx * dx + sy * dy) * rsqinv
    if update_history:
        sx -= rsht * dx
        sy -= rsht * dy

    # tangential trial force and Coulomb cap |F_t| <= mu |ccel r|
    fsx = -polyhertz * (kt * sx + meff * damp_t * vtrx)
    fsy = -polyhertz * (kt * sy + meff * damp_t * vtry)
    fs = math.sqrt(fsx * fsx + fsy * fsy)
    fn = mu * abs(ccel * r)
    if fs > fn:
        if shrmag != 0.0:
            sx = (fn / fs) * (sx + meff * damp_t * vtrx / kt) - meff * damp_t * vtrx / kt
            sy = (fn / fs) * (sy + meff * damp_t * vtry / kt) - meff * damp_t * vtry / kt
            fsx *= fn / fs
            fsy *= fn / fs
        else:
            fsx = 0.0
            fsy = 0.0

    fx = dx * ccel + fsx
    fy = dy * ccel + fsy
    tor = rinv * (dx * fsy - dy * fsx)
    return True, fx, fy, -(arm_i * tor), -(arm_j * tor), sx, sy


pair_law_cpu = numba.njit(cache=True)(hertz_mindlin_pair)


def hertz_mindlin_wall(dx, dy, vx, vy, w, r_i, m_i, sx, sy, kn, kt, damp_n, damp_t, mu, lever, dt, update_history):
    """Force and torque of a flat wall on disk i and its new tangential spring (DAMPING_VISCOELASTIC only).

    LAMMPS ``fix wall/gran hertz/history`` step by step: the wall is a disk of infinite radius and mass at
    rest, so R* = R_i and m_eff = m_i in the law of ``hertz_mindlin_pair``; the slip and torque arm is R_i
    under LEVER_LAMMPS and the centre–wall distance r otherwise (the contact point lies on the wall). A sliding
    contact's spring is rescaled as the pair law's, so that its trial force stays on the Coulomb cap. LAMMPS
    2025.7.22 (the PyPI build) rescales it as −(F_t + damping)/k_t, without the contact radius √(δR_i), which
    leaves the spring a factor √(δR_i) short (measured, tests/test_lammps_parity.py); its pair style and the
    later ``gran_tangential_classic`` divide by k_t √(δR_i), as here.

    dx, dy : x_i − its foot on the wall (the wall's outward normal times r);  vx, vy : v_i;  w : ω_z of i
    r_i, m_i : radius and mass of i;  sx, sy : the disk's spring with this wall;  the rest as the pair law.
    Returns (touching, fx, fy, torque, sx, sy), zeros when r ≥ R_i.
    """
    rsq = dx * dx + dy * dy
    if rsq >= r_i * r_i:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0
    r = math.sqrt(rsq)
    rinv = 1.0 / r
    rsqinv = 1.0 / rsq
    vnnr = vx * dx + vy * dy
    vtx = vx - dx * vnnr * rsqinv
    vty = vy - dy * vnnr * rsqinv
    arm = r_i if lever == LEVER_LAMMPS else r
    wr = arm * w * rinv
    damp = m_i * damp_n * vnnr * rsqinv
    ccel = kn * (r_i - r) * rinv - damp
    polyhertz = math.sqrt((r_i - r) * r_i)
    ccel *= polyhertz
    vtrx = vtx + dy * wr
    vtry = vty - dx * wr
    if update_history:
        sx += vtrx * dt
        sy += vtry * dt
    shrmag = math.sqrt(sx * sx + sy * sy)
    rsht = (sx * dx + sy * dy) * rsqinv
    if update_history:
        sx -= rsht * dx
        sy -= rsht * dy
    fsx = -polyhertz * (kt * sx + m_i * damp_t * vtrx)
    fsy = -polyhertz * (kt * sy + m_i * damp_t * vtry)
    fs = math.sqrt(fsx * fsx + fsy * fsy)
    fn = mu * abs(ccel * r)
    if fs > fn:
        if shrmag != 0.0:
            sx = (fn / fs) * (sx + m_i * damp_t * vtrx / kt) - m_i * damp_t * vtrx / kt
            sy = (fn / fs) * (sy + m_i * damp_t * vtry / kt) - m_i * damp_t * vtry / kt
            fsx *= fn / fs
            fsy *= fn / fs
        else:
            fsx = 0.0
            fsy = 0.0
    tor = rinv * (dx * fsy - dy * fsx)
    return True, dx * ccel + fsx, dy * ccel + fsy, -(arm * tor), sx, sy


wall_law_cpu = numba.njit(cache=True)(hertz_mindlin_wall)


def spring_from_force(d, dv, wi, wj, ri, rj, mi, mj, force, kn, kt, damp_n, damp_t, lever, damping):
    """The tangential spring ξ (seen from i) for which the law above gives ``force``: its inverse in ξ.

    d (M, 2) x_i − x_j (minimum image), dv (M, 2) v_i − v_j, wi, wj (M,) ω_z, ri, rj, mi, mj (M,)
    radii and masses, force (M, 2) the force on i; kn, kt, damp_n, damp_t, ``lever`` (LEVER_*) and
    ``damping`` (DAMPING_*) as in ``hertz_mindlin_pair``. With a = √(δR*) and the slip velocity v_tr
    of the lever arms (both families slip with the same arms), the tangential force is F_t = −a(k_t ξ + m_eff γ_t v_tr)
    (viscoelastic) or −k_t a ξ − x_γt η v_tr with η = β √(m_eff k_n a) (restitution), so ξ follows
    from F_t, projected on the tangent plane. Exact for sliding contacts too (the Coulomb cap
    rescales ξ and F_t together). a is taken as √((δ R_i) R_j/(R_i + R_j)), LAMMPS'
    gran/hertz/history rounding; pairs with δ ≤ 0 get ξ = 0. Needs kt > 0.
    """
    r = np.hypot(d[:, 0], d[:, 1])
    nrm = d / r[:, None]
    ft = force - np.sum(force * nrm, axis=1)[:, None] * nrm
    delta = np.maximum(ri + rj - r, 0.0)
    root = np.sqrt(delta * ri * rj / (ri + rj))
    vt = dv - (np.sum(dv * d, axis=1) / (r * r))[:, None] * d
    if lever == LEVER_SEED:
        arm_i = arm_j = 0.5 * r
    elif lever == LEVER_LAMMPS:
        arm_i, arm_j = ri, rj
    else:
        arm_i, arm_j = ri - 0.5 * delta, rj - 0.5 * delta
    wr = (arm_i * wi + arm_j * wj) / r
    vtr = np.stack([vt[:, 0] + d[:, 1] * wr, vt[:, 1] - d[:, 0] * wr], axis=1)
    meff = mi * mj / (mi + mj)
    with np.errstate(invalid="ignore", divide="ignore"):
        if damping == DAMPING_RESTITUTION:
            eta = damp_n * np.sqrt(meff * kn * root)
            xi = -(ft + (damp_t * eta)[:, None] * vtr) / (kt * root)[:, None]
        else:
            xi = -(ft / root[:, None] + meff[:, None] * damp_t * vtr) / kt
    xi[root == 0] = 0.0
    xi -= (np.sum(xi * d, axis=1) / (r * r))[:, None] * d
    return xi


# the same law inlined at numba-IR level into the CPU engine's vectorised dense kernel: with
# error_model="numpy" (a division by zero gives inf, as in C, instead of raising) its branches
# become selects and LLVM evaluates four pairs per AVX2 instruction; the same bits as pair_law_cpu
pair_law_inline = njit_variant(hertz_mindlin_pair, "pair_law_inline", inline="always", error_model="numpy")
