"""The CPU engine's numba kernels: pair forces, gather, velocity Verlet (LAMMPS ``nve/sphere``).

Every kernel sees only arrays and scalars. One MD step, in LAMMPS' order (DESIGN.md §2.4):
half kick of v and ω with the old forces, drift of x, neighbor check (rebuild with history
transfer if needed), forces at the new positions with the half-step velocities (history
incremented), second half kick. Each pair is evaluated once (as i < j) into per-pair slots,
then every particle gathers its pairs in ascending partner order, so the result does not depend
on the number of threads. The serial engine steps sparsely where it can: in a dilute or cold gas
only the pairs of particles that may touch soon are evaluated (``_select_active``), with the same
bits as evaluating every pair.
"""

from typing import NamedTuple

import numba
import numpy as np
from numba import prange

from ._jit import njit_variant
from .contact_law import pair_law_cpu, pair_law_inline, wall_law_cpu
from .geometry import min_image as _min_image
from .neighbors import (build_pairs, build_pairs_serial, rebuild_threshold,  # noqa: F401
                        transfer_history, transfer_history_serial, transpose_pairs, wrap_positions)


class PairList(NamedTuple):
    """The half pair list in CSR form and its per-pair state, in engine indices.

    Pair k is (i, partner[k]) with i < partner[k]; row i is partner[row_start[i]:row_start[i+1]],
    ascending. The transpose lists, for each p, the pairs (i, p) with i < p, ascending in i.
    """
    row_start: np.ndarray    # (N+1,) int64
    partner: np.ndarray      # (P,) int64
    col_start: np.ndarray    # (N+1,) int64
    col_pair: np.ndarray     # (P,) int64: pair index k of the transpose's entries
    spring: np.ndarray       # (P, 2) tangential history ξ seen from i (length)
    pair_force: np.ndarray   # (P, 2) force on i at the last evaluation
    pair_torque: np.ndarray  # (P, 2) torques on (i, j) at the last threaded evaluation (its gather's scratch)
    touch: np.ndarray        # (P,) bool: touching at the last evaluation


class Walls(NamedTuple):
    """Flat walls x = x_lo, x_hi and y = y_lo, y_hi inside the periodic box (engine coordinates) and each disk's
    state with them, as LAMMPS ``fix wall/gran … xplane lo hi`` and ``… yplane``:
    a disk meets the nearer wall of each axis, one tangential history per disk and axis. ``planes`` of
    shape (0,): no walls (every kernel then runs as it always did: ``no_walls``)."""
    planes: np.ndarray  # (4,) x_lo, x_hi, y_lo, y_hi
    frame: np.ndarray   # (2,) the frame's lengths, x_hi − x_lo and y_hi − y_lo as given (the planes round them)
    spring: np.ndarray  # (N, 2, 2) tangential history of each disk with its x wall and with its y wall
    force: np.ndarray   # (N, 2, 2) force of the x wall and of the y wall on each disk at the last evaluation


def no_walls() -> Walls:
    """The Walls of a periodic system: none."""
    return Walls(np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros((0, 2, 2)))


class EngineState(NamedTuple):
    """Every array the next step reads, per particle in engine order (N,) or (N, 2); kernels take it whole."""
    pos: np.ndarray        # (N, 2) positions, wrapped into [0, L)
    vel: np.ndarray        # (N, 2) velocities (half-step values between the two kicks)
    omega: np.ndarray      # (N,) ω_z
    force: np.ndarray      # (N, 2) contact force of the last evaluation
    torque: np.ndarray     # (N,) torque of the last evaluation
    radii: np.ndarray      # (N,)
    mass: np.ndarray       # (N,)
    kick_v: np.ndarray     # (N,) dt / 2m
    kick_w: np.ndarray     # (N,) dt / 2I
    box: np.ndarray        # (2,) L_x, L_y
    pos_build: np.ndarray  # (N, 2) positions at the last pair-list build
    box_build: np.ndarray  # (2,) box at the last pair-list build
    pairs: PairList
    walls: Walls


class LawParameters(NamedTuple):
    """The scalars of the pair law (``contact_law.hertz_mindlin_pair``) and the time step.

    ``damp_n``, ``damp_t`` and ``damping`` are ``HertzMindlin.kernel_damping()``: γ_n, γ_t under
    DAMPING_VISCOELASTIC; LAMMPS' β from the restitution and x_γt under DAMPING_RESTITUTION.
    """
    kn: float
    kt: float
    damp_n: float
    damp_t: float
    mu: float
    lever: int
    damping: int
    dt: float


def _pair_forces_impl(pos, vel, omega, radii, mass, box, row_start, partner, spring,
                kn, kt, damp_n, damp_t, mu, lever, damping, dt, update_history,
                pair_force, pair_torque, touch):
    """Evaluate every listed pair; write force on i (P,2), torques on (i, j) (P,2), touch (P,), spring."""
    n = pos.shape[0]
    for i in prange(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = partner[k]
            dx = _min_image(pos[i, 0] - pos[j, 0], box[0])
            dy = _min_image(pos[i, 1] - pos[j, 1], box[1])
            radsum = radii[i] + radii[j]
            if dx * dx + dy * dy >= radsum * radsum:  # apart: what the pair law returns, without the call
                touch[k] = False
                pair_force[k, 0] = 0.0
                pair_force[k, 1] = 0.0
                spring[k, 0] = 0.0
                spring[k, 1] = 0.0
                pair_torque[k, 0] = 0.0
                pair_torque[k, 1] = 0.0
                continue
            t, fx, fy, ti, tj, sx, sy = pair_law_cpu(
                dx, dy, vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1], omega[i], omega[j],
                radii[i], radii[j], mass[i], mass[j], spring[k, 0], spring[k, 1],
                kn, kt, damp_n, damp_t, mu, lever, damping, dt, update_history)
            touch[k] = t
            pair_force[k, 0] = fx
            pair_force[k, 1] = fy
            pair_torque[k, 0] = ti
            pair_torque[k, 1] = tj
            spring[k, 0] = sx
            spring[k, 1] = sy


def _gather_impl(row_start, col_start, col_pair, pair_force, pair_torque, force, torque):
    """Per-particle sums over partners in ascending index order: force (N,2), torque (N,)."""
    n = force.shape[0]
    for p in prange(n):
        fx = 0.0
        fy = 0.0
        tq = 0.0
        for q in range(col_start[p], col_start[p + 1]):  # partners i < p
            k = col_pair[q]
            fx -= pair_force[k, 0]
            fy -= pair_force[k, 1]
            tq += pair_torque[k, 1]
        for k in range(row_start[p], row_start[p + 1]):  # partners j > p
            fx += pair_force[k, 0]
            fy += pair_force[k, 1]
            tq += pair_torque[k, 0]
        force[p, 0] = fx
        force[p, 1] = fy
        torque[p] = tq


def _kick_drift_impl(pos, vel, omega, force, torque, kick_v, kick_w, dt, pos_build, scale_x, scale_y,
                     keep, damped, deferred, active):
    """First half kick and drift; returns max |u|² of the non-affine displacement since the list build.

    With ``deferred``, the particles not ``active`` first get the second half kick (and damping) of
    the previous step, which sparse stepping postpones to here to save a pass over all particles."""
    worst = 0.0
    for p in prange(pos.shape[0]):
        if deferred and not active[p]:
            vel[p, 0] += kick_v[p] * force[p, 0]
            vel[p, 1] += kick_v[p] * force[p, 1]
            omega[p] += kick_w[p] * torque[p]
            if damped:
                vel[p, 0] *= keep
                vel[p, 1] *= keep
                omega[p] *= keep
        vel[p, 0] += kick_v[p] * force[p, 0]
        vel[p, 1] += kick_v[p] * force[p, 1]
        pos[p, 0] += dt * vel[p, 0]
        pos[p, 1] += dt * vel[p, 1]
        omega[p] += kick_w[p] * torque[p]
        ux = pos[p, 0] - scale_x * pos_build[p, 0]
        uy = pos[p, 1] - scale_y * pos_build[p, 1]
        worst = max(worst, ux * ux + uy * uy)
    return worst


def _walls_and_kick_impl(pos, vel, omega, radii, mass, planes, wall_spring, wall_force, force, torque, kick_v,
                         kick_w, kn, kt, damp_n, damp_t, mu, lever, dt, update_history, kick, keep, damped):
    """Add each wall's force and torque to ``force``, ``torque`` (the pair sums), x wall before y wall, as LAMMPS'
    fixes add theirs after the pair style; store them and the springs in ``wall_force``, ``wall_spring``; then,
    with ``kick``, the second half kick (and damping) of every particle. Returns (max |F|², max |τ|)."""
    f2 = 0.0
    t1 = 0.0
    for p in prange(pos.shape[0]):
        for axis in range(2):
            below = pos[p, axis] - planes[2 * axis]
            above = planes[2 * axis + 1] - pos[p, axis]
            d = below if below < above else -above
            dx = d if axis == 0 else 0.0
            dy = 0.0 if axis == 0 else d
            _, fx, fy, tq, sx, sy = wall_law_cpu(dx, dy, vel[p, 0], vel[p, 1], omega[p], radii[p], mass[p],
                                                 wall_spring[p, axis, 0], wall_spring[p, axis, 1], kn, kt, damp_n,
                                                 damp_t, mu, lever, dt, update_history)
            force[p, 0] += fx
            force[p, 1] += fy
            torque[p] += tq
            wall_force[p, axis, 0] = fx
            wall_force[p, axis, 1] = fy
            wall_spring[p, axis, 0] = sx
            wall_spring[p, axis, 1] = sy
        if kick:
            vel[p, 0] += kick_v[p] * force[p, 0]
            vel[p, 1] += kick_v[p] * force[p, 1]
            omega[p] += kick_w[p] * torque[p]
            if damped:
                vel[p, 0] *= keep
                vel[p, 1] *= keep
                omega[p] *= keep
        f2 = max(f2, force[p, 0] * force[p, 0] + force[p, 1] * force[p, 1])
        t1 = max(t1, abs(torque[p]))
    return f2, t1


PAIR_BLOCK = 128  # listed pairs per vectorised block of the dense kernels (the scratch stays in L1; measured)
_U = np.uint64  # index type of the dense kernels (see ``_law_on_block``)


@numba.njit(cache=True)
def pair_rows(row_start):
    """Each listed pair's row i (P,) of the pair list ``row_start`` (the dense kernels' pair order)."""
    n = row_start.shape[0] - 1
    pair_row = np.empty(row_start[n], np.int64)
    for i in range(n):
        pair_row[row_start[i]:row_start[i + 1]] = i
    return pair_row


@numba.njit(cache=True, error_model="numpy")
def _law_on_block(x, v, omega, radii, mass, lx, ly, pair_row, partner, xi, touch, first, last,
                  kn, kt, damp_n, damp_t, mu, lever, damping, dt, val, slot):
    """The contact law over the listed pairs first..last-1 (≤ PAIR_BLOCK of them), history updated.

    x, v (2N,) and xi (2P,) are flat views of positions, velocities and springs; ``val`` (18 C,)
    and ``slot`` (4 C,) flat scratch with C = PAIR_BLOCK, used as rows of C columns. Stages:
    (a) every pair is tested for contact without a branch: its (dx, dy) go to rows 0–1 of ``val``
    and its (k, i, j) to rows 0–2 of ``slot`` at the next free column, which only a touching pair
    keeps, while an apart pair's k goes to ``slot`` row 3 and ``touch[k]`` is set either way;
    (a') the touching pairs' other inputs fill rows 2–11 (apart pairs cost no stores: a gas is
    cheap); (b) the law runs over the packed columns (inlined, branch-free: LLVM vectorises it)
    and writes (fx, fy, τ_i, τ_j, ξx, ξy) to rows 12–17. Returns (touching m, apart).

    Arrays are indexed through flat views with unsigned indices: numba then emits no
    negative-index wraparound and no shape or stride loads, and the loops keep their state in
    registers instead of on the stack (the dense pass ran 30 % faster at N = 16000; same bits).
    """
    one = _U(1)
    two = _U(2)
    c = _U(PAIR_BLOCK)
    m = _U(0)
    apart = _U(0)
    for pair in range(first, last):  # (a) m advances only for a touching pair
        k = _U(pair)
        i = _U(pair_row[k])
        j = _U(partner[k])
        dx = _min_image(x[two * i] - x[two * j], lx)
        dy = _min_image(x[two * i + one] - x[two * j + one], ly)
        radsum = radii[i] + radii[j]
        touching = dx * dx + dy * dy < radsum * radsum
        touch[k] = touching
        val[m] = dx
        val[c + m] = dy
        slot[m] = pair
        slot[c + m] = i
        slot[two * c + m] = j
        slot[_U(3) * c + apart] = pair
        kept = _U(touching)
        m += kept
        apart += one - kept
    for column in range(np.int64(m)):  # (a') the other inputs of the touching pairs
        q = _U(column)
        k = _U(slot[q])
        i = _U(slot[c + q])
        j = _U(slot[two * c + q])
        val[_U(2) * c + q] = v[two * i] - v[two * j]
        val[_U(3) * c + q] = v[two * i + one] - v[two * j + one]
        val[_U(4) * c + q] = omega[i]
        val[_U(5) * c + q] = omega[j]
        val[_U(6) * c + q] = radii[i]
        val[_U(7) * c + q] = radii[j]
        val[_U(8) * c + q] = mass[i]
        val[_U(9) * c + q] = mass[j]
        val[_U(10) * c + q] = xi[two * k]
        val[_U(11) * c + q] = xi[two * k + one]
    for column in range(np.int64(m)):  # (b) the law over the packed columns
        q = _U(column)
        _, fx, fy, ti, tj, sx, sy = pair_law_inline(
            val[q], val[c + q], val[_U(2) * c + q], val[_U(3) * c + q], val[_U(4) * c + q],
            val[_U(5) * c + q], val[_U(6) * c + q], val[_U(7) * c + q], val[_U(8) * c + q],
            val[_U(9) * c + q], val[_U(10) * c + q], val[_U(11) * c + q],
            kn, kt, damp_n, damp_t, mu, lever, damping, dt, True)
        val[_U(12) * c + q] = fx
        val[_U(13) * c + q] = fy
        val[_U(14) * c + q] = ti
        val[_U(15) * c + q] = tj
        val[_U(16) * c + q] = sx
        val[_U(17) * c + q] = sy
    return m, apart


@numba.njit(parallel=True, cache=True)
def _gather_and_kick(row_start, col_start, col_pair, pair_force, pair_torque, force, torque, vel, omega, kick_v,
                     kick_w, keep, damped):
    """``gather``, then each particle's second half kick (and, with ``damped``, v and ω times ``keep``),
    in one threaded pass over the particles (flat views, unsigned indices: see ``_law_on_block``);
    returns (max |F|², max |τ|)."""
    fp = pair_force.reshape(-1)
    tp = pair_torque.reshape(-1)
    f = force.reshape(-1)
    v = vel.reshape(-1)
    one = _U(1)
    two = _U(2)
    f2 = 0.0
    t1 = 0.0
    for particle in prange(force.shape[0]):
        p = _U(particle)
        fx = 0.0
        fy = 0.0
        tq = 0.0
        for entry in range(col_start[p], col_start[p + one]):  # partners i < p
            k = _U(col_pair[_U(entry)])
            fx -= fp[two * k]
            fy -= fp[two * k + one]
            tq += tp[two * k + one]
        for pair in range(row_start[p], row_start[p + one]):  # partners j > p
            k = _U(pair)
            fx += fp[two * k]
            fy += fp[two * k + one]
            tq += tp[two * k]
        f[two * p] = fx
        f[two * p + one] = fy
        torque[p] = tq
        v[two * p] += kick_v[p] * fx
        v[two * p + one] += kick_v[p] * fy
        omega[p] += kick_w[p] * tq
        if damped:
            v[two * p] *= keep
            v[two * p + one] *= keep
            omega[p] *= keep
        f2 = max(f2, fx * fx + fy * fy)
        t1 = max(t1, abs(tq))
    return f2, t1


@numba.njit(parallel=True, cache=True, error_model="numpy")
def pair_forces_blocked(pos, vel, omega, radii, mass, box, pair_row, partner, spring, kn, kt, damp_n, damp_t, mu,
                        lever, damping, dt, pair_force, pair_torque, touch):
    """``pair_forces`` of a step (history updated), threaded over blocks of PAIR_BLOCK listed pairs, each
    through ``_law_on_block``: the same values in the same slots, so the same bits as ``pair_forces``."""
    x = pos.reshape(-1)
    v = vel.reshape(-1)
    xi = spring.reshape(-1)
    fp = pair_force.reshape(-1)
    tp = pair_torque.reshape(-1)
    one = _U(1)
    two = _U(2)
    c = _U(PAIR_BLOCK)
    n_pairs = partner.shape[0]
    for block in prange((n_pairs + PAIR_BLOCK - 1) // PAIR_BLOCK):
        val = np.empty(18 * PAIR_BLOCK)
        slot = np.empty(4 * PAIR_BLOCK, np.int64)
        first = block * PAIR_BLOCK
        m, apart = _law_on_block(x, v, omega, radii, mass, box[0], box[1], pair_row, partner, xi, touch, first,
                                 min(first + PAIR_BLOCK, n_pairs), kn, kt, damp_n, damp_t, mu, lever, damping, dt,
                                 val, slot)
        for column in range(np.int64(m)):
            q = _U(column)
            k = _U(slot[q])
            fp[two * k] = val[_U(12) * c + q]
            fp[two * k + one] = val[_U(13) * c + q]
            tp[two * k] = val[_U(14) * c + q]
            tp[two * k + one] = val[_U(15) * c + q]
            xi[two * k] = val[_U(16) * c + q]
            xi[two * k + one] = val[_U(17) * c + q]
        for column in range(np.int64(apart)):
            k = _U(slot[_U(3) * c + _U(column)])
            fp[two * k] = 0.0
            fp[two * k + one] = 0.0
            tp[two * k] = 0.0
            tp[two * k + one] = 0.0
            xi[two * k] = 0.0
            xi[two * k + one] = 0.0


@numba.njit(cache=True, error_model="numpy")
def _forces_and_kick_serial(pos, vel, omega, radii, mass, box, pair_row, partner, spring, kn, kt, damp_n,
                            damp_t, mu, lever, damping, dt, pair_force, touch, force, torque, kick_v, kick_w,
                            keep, damped, val, slot):
    """Serial dense pass: pair forces scattered to both particles, then every particle's second half kick.

    The listed pairs k = (pair_row[k], partner[k]) run in ascending k, in blocks of PAIR_BLOCK
    through ``_law_on_block`` (``val``, ``slot`` its scratch); each block's results are
    scattered in pair order, and its apart pairs get the zeros the law would return. Particle p
    receives its pairs (i, p), i < p, in ascending i before its own row adds (p, j), j > p, in
    ascending j: the same sums, bit for bit, as ``gather``. Per-pair torques are not stored (only
    the threaded gather reads them). With ``damped``, each kicked v and ω is multiplied by
    ``keep`` = e^{−γ dt}. Returns (max |F|², max |τ|).
    """
    n = pos.shape[0]
    n_pairs = partner.shape[0]
    x = pos.reshape(-1)
    v = vel.reshape(-1)
    f = force.reshape(-1)
    xi = spring.reshape(-1)
    fp = pair_force.reshape(-1)
    one = _U(1)
    two = _U(2)
    c = _U(PAIR_BLOCK)
    f[:] = 0.0
    torque[:] = 0.0
    for first in range(0, n_pairs, PAIR_BLOCK):
        m, apart = _law_on_block(x, v, omega, radii, mass, box[0], box[1], pair_row, partner, xi, touch, first,
                                 min(first + PAIR_BLOCK, n_pairs), kn, kt, damp_n, damp_t, mu, lever, damping, dt,
                                 val, slot)
        for column in range(np.int64(m)):  # (c) scatter in pair order
            q = _U(column)
            k = _U(slot[q])
            a = _U(slot[c + q])
            b = _U(slot[two * c + q])
            fx = val[_U(12) * c + q]
            fy = val[_U(13) * c + q]
            fp[two * k] = fx
            fp[two * k + one] = fy
            xi[two * k] = val[_U(16) * c + q]
            xi[two * k + one] = val[_U(17) * c + q]
            f[two * a] += fx
            f[two * a + one] += fy
            torque[a] += val[_U(14) * c + q]
            f[two * b] -= fx
            f[two * b + one] -= fy
            torque[b] += val[_U(15) * c + q]
        for column in range(np.int64(apart)):
            k = _U(slot[_U(3) * c + _U(column)])
            fp[two * k] = 0.0
            fp[two * k + one] = 0.0
            xi[two * k] = 0.0
            xi[two * k + one] = 0.0
    f2 = 0.0
    t1 = 0.0
    for particle in range(n):
        p = _U(particle)
        v[two * p] += kick_v[p] * f[two * p]
        v[two * p + one] += kick_v[p] * f[two * p + one]
        omega[p] += kick_w[p] * torque[p]
        if damped:
            v[two * p] *= keep
            v[two * p + one] *= keep
            omega[p] *= keep
        f2 = max(f2, f[two * p] * f[two * p] + f[two * p + one] * f[two * p + one])
        t1 = max(t1, abs(torque[p]))
    return f2, t1


# each kernel twice: threaded (prange over the numba thread pool) and serial (no parallel-region
# overhead, the better choice for small systems or one thread); both give the same bits
pair_forces = njit_variant(_pair_forces_impl, "pair_forces", parallel=True)
pair_forces_serial = njit_variant(_pair_forces_impl, "pair_forces_serial")
gather = njit_variant(_gather_impl, "gather", parallel=True)
gather_serial = njit_variant(_gather_impl, "gather_serial")
_kick_drift = njit_variant(_kick_drift_impl, "_kick_drift", parallel=True)
_kick_drift_serial = njit_variant(_kick_drift_impl, "_kick_drift_serial")
_walls_and_kick = njit_variant(_walls_and_kick_impl, "_walls_and_kick", parallel=True)
_walls_and_kick_serial = njit_variant(_walls_and_kick_impl, "_walls_and_kick_serial")


@numba.njit(cache=True)
def _kick_some(vel, omega, force, torque, kick_v, kick_w, keep, damped, members, count):
    """The second half kick (and damping) of the particles members[:count] only; returns (max |F|², max |τ|, max |v + dt/2m F|²)
    over them, the last the squared speed of their next drift."""
    f2 = 0.0
    t1 = 0.0
    fastest = 0.0
    for a in range(count):
        p = members[a]
        vel[p, 0] += kick_v[p] * force[p, 0]
        vel[p, 1] += kick_v[p] * force[p, 1]
        omega[p] += kick_w[p] * torque[p]
        if damped:
            vel[p, 0] *= keep
            vel[p, 1] *= keep
            omega[p] *= keep
        f2 = max(f2, force[p, 0] * force[p, 0] + force[p, 1] * force[p, 1])
        t1 = max(t1, abs(torque[p]))
        wx = vel[p, 0] + kick_v[p] * force[p, 0]
        wy = vel[p, 1] + kick_v[p] * force[p, 1]
        fastest = max(fastest, wx * wx + wy * wy)
    return f2, t1, fastest


@numba.njit(cache=True)
def _select_active(pos, vel, force, kick_v, radii, box, row_start, partner, touch, dt, window, active, members):
    """Mark the particles that may touch a neighbor within the next ``window`` steps.

    Sparse stepping (``run_steps`` with ``window`` > 0) evaluates only pairs of active particles;
    every other particle has zero force and moves ballistically, exactly as the plain step would
    move it. A pair makes both its particles active if it touches now or if its gap could close
    within ``window`` steps when no particle drifts faster than v_bound = 2 × the fastest drift
    speed now (|v + dt/2m F|, the velocity of the next drift), allowing for one rounding of every
    coordinate per step. ``run_steps`` reselects as soon as some drift speed exceeds v_bound.
    Returns (number of active particles, v_bound); ``members`` holds the active particles in
    ascending order, then the others.
    """
    n = pos.shape[0]
    fastest = 0.0
    largest = 0.0
    for p in range(n):
        wx = vel[p, 0] + kick_v[p] * force[p, 0]
        wy = vel[p, 1] + kick_v[p] * force[p, 1]
        fastest = max(fastest, wx * wx + wy * wy)
        largest = max(largest, abs(pos[p, 0]), abs(pos[p, 1]))
        active[p] = False
    v_bound = 2.0 * np.sqrt(fastest)
    rounding = 4.0 * np.finfo(np.float64).eps * (largest + max(box[0], box[1]))
    reach = window * (2.0 * v_bound * dt * (1.0 + 1e-12) + rounding) + 1e-12
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = partner[k]
            if touch[k]:
                active[i] = True
                active[j] = True
                continue
            dx = _min_image(pos[i, 0] - pos[j, 0], box[0])
            dy = _min_image(pos[i, 1] - pos[j, 1], box[1])
            if np.sqrt(dx * dx + dy * dy) - (radii[i] + radii[j]) < reach:
                active[i] = True
                active[j] = True
    count = 0
    for p in range(n):
        if active[p]:
            members[count] = p
            count += 1
    rest = count
    for p in range(n):
        if not active[p]:
            members[rest] = p
            rest += 1
    return count, v_bound


@numba.njit(cache=True)
def _forces_and_kick_active(pos, vel, omega, radii, mass, box, row_start, partner, spring, kn, kt, damp_n,
                            damp_t, mu, lever, damping, dt, pair_force, touch, force, torque, kick_v, kick_w,
                            keep, damped, active, members, n_active):
    """``_forces_and_kick_serial`` restricted to pairs of active particles (see ``_select_active``).

    The skipped pairs are apart, so the plain step would add exact zeros for them; the active
    particles' sums see the same nonzero terms in the same order, hence the same bits. Only the
    active particles get their second half kick here (the others' is deferred to the next drift,
    see ``_kick_drift``); returns ``_kick_some``'s maxima over them. The others' are known: zero
    force and torque, and a drift speed that cannot grow (at most v_bound / 2).
    The pair body repeats the serial kernel's on purpose: as a shared njit helper (even with
    ``inline="always"``) both kernels ran 3–4× slower (measured, N = 2000).
    """
    for a in range(n_active):
        p = members[a]
        force[p, 0] = 0.0
        force[p, 1] = 0.0
        torque[p] = 0.0
    for a in range(n_active):
        i = members[a]
        for k in range(row_start[i], row_start[i + 1]):
            j = partner[k]
            if not active[j]:
                continue
            dx = _min_image(pos[i, 0] - pos[j, 0], box[0])
            dy = _min_image(pos[i, 1] - pos[j, 1], box[1])
            radsum = radii[i] + radii[j]
            if dx * dx + dy * dy >= radsum * radsum:  # apart: what the pair law returns, without the call
                touch[k] = False
                pair_force[k, 0] = 0.0
                pair_force[k, 1] = 0.0
                spring[k, 0] = 0.0
                spring[k, 1] = 0.0
                continue
            t, fx, fy, ti, tj, sx, sy = pair_law_cpu(
                dx, dy, vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1], omega[i], omega[j],
                radii[i], radii[j], mass[i], mass[j], spring[k, 0], spring[k, 1],
                kn, kt, damp_n, damp_t, mu, lever, damping, dt, True)
            touch[k] = t
            pair_force[k, 0] = fx
            pair_force[k, 1] = fy
            spring[k, 0] = sx
            spring[k, 1] = sy
            force[i, 0] += fx
            force[i, 1] += fy
            torque[i] += ti
            force[j, 0] -= fx
            force[j, 1] -= fy
            torque[j] += tj
    return _kick_some(vel, omega, force, torque, kick_v, kick_w, keep, damped, members, n_active)


@numba.njit(cache=True)
def new_pair_list(pos, radii, box, skin, spring_of, parallel):
    """The pair list of the current positions (wrapped in place first); springs carried over from the
    pair list ``spring_of`` (by pair identity), new pairs at zero; forces and flags unset."""
    wrap_positions(pos, box)
    if parallel:
        row_start, partner = build_pairs(pos, radii, box, skin)
        spring = transfer_history(spring_of.row_start, spring_of.partner, spring_of.spring, row_start, partner)
    else:
        row_start, partner = build_pairs_serial(pos, radii, box, skin)
        spring = transfer_history_serial(spring_of.row_start, spring_of.partner, spring_of.spring, row_start, partner)
    col_start, col_pair = transpose_pairs(row_start, partner)
    npair = partner.shape[0]
    return PairList(row_start, partner, col_start, col_pair, spring, np.empty((npair, 2)), np.empty((npair, 2)),
                    np.empty(npair, np.bool_))


@numba.njit(cache=True)
def empty_pair_list(n):
    """A pair list of n particles with no pairs (what ``new_pair_list`` carries springs from at setup)."""
    none = np.zeros(0, np.int64)
    return PairList(np.zeros(n + 1, np.int64), none, np.zeros(n + 1, np.int64), none, np.zeros((0, 2)),
                    np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, np.bool_))


@numba.njit(cache=True)
def renumber_pairs(pairs, rank):
    """The same pairs and per-pair state after particle i became particle rank[i]: rows re-formed,
    partners ascending; a pair whose two particles swap places is seen from the other one (its
    spring and force on the first particle negated, its two torques swapped)."""
    n = rank.shape[0]
    npair = pairs.partner.shape[0]
    first = np.empty(npair, np.int64)
    second = np.empty(npair, np.int64)
    flip = np.empty(npair, np.bool_)
    row_start = np.zeros(n + 1, np.int64)
    for i in range(n):
        for k in range(pairs.row_start[i], pairs.row_start[i + 1]):
            a = rank[i]
            b = rank[pairs.partner[k]]
            flip[k] = a > b
            first[k] = min(a, b)
            second[k] = max(a, b)
            row_start[first[k] + 1] += 1
    for i in range(n):
        row_start[i + 1] += row_start[i]
    fill = row_start[:-1].copy()
    new_slot = np.empty(npair, np.int64)
    for k in range(npair):
        new_slot[k] = fill[first[k]]
        fill[first[k]] += 1
    partner = np.empty(npair, np.int64)
    source = np.empty(npair, np.int64)  # old pair of each new slot
    for k in range(npair):
        partner[new_slot[k]] = second[k]
        source[new_slot[k]] = k
    for i in range(n):  # partners ascending within each row (rows are short: insertion sort)
        for q in range(row_start[i] + 1, row_start[i + 1]):
            p = partner[q]
            src = source[q]
            r = q - 1
            while r >= row_start[i] and partner[r] > p:
                partner[r + 1] = partner[r]
                source[r + 1] = source[r]
                r -= 1
            partner[r + 1] = p
            source[r + 1] = src
    spring = np.empty((npair, 2))
    pair_force = np.empty((npair, 2))
    pair_torque = np.empty((npair, 2))
    touch = np.empty(npair, np.bool_)
    for q in range(npair):
        k = source[q]
        sign = -1.0 if flip[k] else 1.0
        spring[q, 0] = sign * pairs.spring[k, 0]
        spring[q, 1] = sign * pairs.spring[k, 1]
        pair_force[q, 0] = sign * pairs.pair_force[k, 0]
        pair_force[q, 1] = sign * pairs.pair_force[k, 1]
        pair_torque[q, 0] = pairs.pair_torque[k, 1] if flip[k] else pairs.pair_torque[k, 0]
        pair_torque[q, 1] = pairs.pair_torque[k, 0] if flip[k] else pairs.pair_torque[k, 1]
        touch[q] = pairs.touch[k]
    col_start, col_pair = transpose_pairs(row_start, partner)
    return PairList(row_start, partner, col_start, col_pair, spring, pair_force, pair_torque, touch)


@numba.njit(cache=True)
def evaluate(state, law, update_history, parallel):
    """Pair forces and their per-particle sums, plus the forces of the state's walls, at the current state,
    without moving anything (``update_history`` False: LAMMPS' setup force call, which neither increments nor
    projects ξ)."""
    s = state
    _pair_sums(s, s.pairs, law, update_history, parallel)
    if s.walls.planes.shape[0]:
        _wall_pass(s, law, update_history, False, 1.0, False, parallel)


@numba.njit(cache=True)
def _wall_pass(state, law, update_history, kick, keep, damped, parallel):
    """``_walls_and_kick`` (threaded) or its serial variant on the state's walls; returns (max |F|², max |τ|)."""
    s = state
    w = s.walls
    if parallel:
        return _walls_and_kick(s.pos, s.vel, s.omega, s.radii, s.mass, w.planes, w.spring, w.force, s.force, s.torque,
                               s.kick_v, s.kick_w, law.kn, law.kt, law.damp_n, law.damp_t, law.mu, law.lever, law.dt,
                               update_history, kick, keep, damped)
    return _walls_and_kick_serial(s.pos, s.vel, s.omega, s.radii, s.mass, w.planes, w.spring, w.force, s.force,
                                  s.torque, s.kick_v, s.kick_w, law.kn, law.kt, law.damp_n, law.damp_t, law.mu,
                                  law.lever, law.dt, update_history, kick, keep, damped)


@numba.njit(cache=True)
def _pair_sums(state, pairs, law, update_history, parallel):
    """Every pair of ``pairs`` (the state's pair list, or one rebuilt since) into its slot, then the
    per-particle sums into the state's force and torque (the unfused kernels)."""
    s = state
    q = pairs
    if parallel:
        pair_forces(s.pos, s.vel, s.omega, s.radii, s.mass, s.box, q.row_start, q.partner, q.spring, law.kn,
                    law.kt, law.damp_n, law.damp_t, law.mu, law.lever, law.damping, law.dt, update_history,
                    q.pair_force, q.pair_torque, q.touch)
        gather(q.row_start, q.col_start, q.col_pair, q.pair_force, q.pair_torque, s.force, s.torque)
    else:
        pair_forces_serial(s.pos, s.vel, s.omega, s.radii, s.mass, s.box, q.row_start, q.partner, q.spring,
                           law.kn, law.kt, law.damp_n, law.damp_t, law.mu, law.lever, law.damping, law.dt,
                           update_history, q.pair_force, q.pair_torque, q.touch)
        gather_serial(q.row_start, q.col_start, q.col_pair, q.pair_force, q.pair_torque, s.force, s.torque)


@numba.njit(cache=True)
def run_steps(state, law, n_steps, force_tol, skin, r_max, parallel, keep, damped, window):
    """Run up to n_steps velocity-Verlet steps of ``state`` (EngineState, updated in place) with the pair
    law ``law`` (LawParameters); stop early once max|F| < force_tol and max|τ| < force_tol
    (force_tol <= 0: never). Returns (steps done, rebuilds, sparse steps, the pair list now: the
    state's own or a rebuilt one). ``parallel`` selects the threaded or the serial kernels;
    ``damped`` multiplies v and ω by ``keep`` at the end of every step (velocity damping).
    ``window`` > 0 (serial only) steps sparsely: every ``window`` steps, after a rebuild and
    whenever a drift speed exceeds the bound, ``_select_active`` picks the particles that may
    touch; while fewer than half are active only their pairs are evaluated. Same bits as 0.
    With walls (``state.walls``), each step evaluates the pairs, then the walls, then kicks (unfused, dense).
    """
    pos = state.pos
    vel = state.vel
    omega = state.omega
    force = state.force
    torque = state.torque
    radii = state.radii
    mass = state.mass
    kick_v = state.kick_v
    kick_w = state.kick_w
    box = state.box
    pos_build = state.pos_build
    box_build = state.box_build
    pairs = state.pairs
    kn, kt, damp_n, damp_t, mu, lever, damping, dt = law
    rebuilds = 0
    done = 0
    sparse_steps = 0
    tol2 = force_tol * force_tol
    n = pos.shape[0]
    walls = state.walls
    walled = walls.planes.shape[0] > 0
    sparse = window > 0 and not parallel and not walled
    active = np.zeros(n, np.bool_)
    members = np.empty(n if sparse else 0, np.int64)
    n_active = n
    v_bound2 = 0.0
    left = 0
    deferred = False  # the inactive particles still owe the second half kick of the last step
    val = np.empty(18 * PAIR_BLOCK)  # the serial dense pass's scratch (see _law_on_block)
    slot = np.empty(4 * PAIR_BLOCK, np.int64)
    pair_row = pair_rows(pairs.row_start)
    for _ in range(n_steps):
        row_start, partner, col_start, col_pair, spring, pair_force, pair_torque, touch = pairs
        if sparse and left == 0:
            if deferred:
                _kick_some(vel, omega, force, torque, kick_v, kick_w, keep, damped, members[n_active:], n - n_active)
                deferred = False
            n_active, v_bound = _select_active(pos, vel, force, kick_v, radii, box, row_start, partner, touch, dt,
                                               window, active, members)
            v_bound2 = v_bound * v_bound
            left = window
        scale_x, scale_y, threshold = rebuild_threshold(box, box_build, skin, r_max)
        if parallel:
            worst = _kick_drift(pos, vel, omega, force, torque, kick_v, kick_w, dt, pos_build, scale_x, scale_y,
                                keep, damped, False, active)
        else:
            worst = _kick_drift_serial(pos, vel, omega, force, torque, kick_v, kick_w, dt, pos_build, scale_x,
                                       scale_y, keep, damped, deferred, active)
        deferred = False
        if threshold <= 0.0 or 4.0 * worst > threshold * threshold:
            pairs = new_pair_list(pos, radii, box, skin, pairs, parallel)
            row_start, partner, col_start, col_pair, spring, pair_force, pair_torque, touch = pairs
            pos_build[:, :] = pos
            box_build[:] = box
            rebuilds += 1
            pair_row = pair_rows(row_start)
            n_active = n  # the new pair slots are all evaluated once, then the active set is reselected
            left = 1
        if walled:
            _pair_sums(state, pairs, law, True, parallel)
            f2, t1 = _wall_pass(state, law, True, True, keep, damped, parallel)
        elif sparse and 2 * n_active < n:
            f2, t1, fastest = _forces_and_kick_active(pos, vel, omega, radii, mass, box, row_start, partner, spring,
                                                      kn, kt, damp_n, damp_t, mu, lever, damping, dt, pair_force, touch,
                                                      force, torque, kick_v, kick_w, keep, damped, active,
                                                      members, n_active)
            deferred = True
            sparse_steps += 1
            if fastest > v_bound2:
                left = 1
        elif parallel:
            pair_forces_blocked(pos, vel, omega, radii, mass, box, pair_row, partner, spring,
                                kn, kt, damp_n, damp_t, mu, lever, damping, dt, pair_force, pair_torque, touch)
            f2, t1 = _gather_and_kick(row_start, col_start, col_pair, pair_force, pair_torque, force, torque, vel,
                                      omega, kick_v, kick_w, keep, damped)
        else:
            f2, t1 = _forces_and_kick_serial(pos, vel, omega, radii, mass, box, pair_row, partner, spring, kn, kt,
                                             damp_n, damp_t, mu, lever, damping, dt, pair_force, touch,
                                             force, torque, kick_v, kick_w, keep, damped, val, slot)
        done += 1
        left -= 1
        if force_tol > 0.0 and f2 < tol2 and t1 < force_tol:
            break
    if deferred:
        _kick_some(vel, omega, force, torque, kick_v, kick_w, keep, damped, members[n_active:], n - n_active)
    return done, rebuilds, sparse_steps, pairs


@numba.njit(cache=True)
def contact_statistics(state, mu, min_contacts):
    """Contact-network summary of the current state.

    Returns (virial Σ_c F_c·r_c, contacts, sliding contacts (|F_t| ≥ μ|F_n|(1−1e-9), μ > 0),
    non-rattler particles, contacts between non-rattlers, wall contacts of non-rattlers), pairs only in the
    first three. Rattlers are removed iteratively: particles with fewer than ``min_contacts`` contacts among
    the remaining ones, a wall contact (walls: the nearer wall of each axis) counting one for its disk.
    """
    pos = state.pos
    box = state.box
    row_start, partner, col_start, col_pair, _, pair_force, _, touch = state.pairs
    n = pos.shape[0]
    count = np.zeros(n, np.int64)
    virial = 0.0
    contacts = 0
    sliding = 0
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            if not touch[k]:
                continue
            j = partner[k]
            dx = _min_image(pos[i, 0] - pos[j, 0], box[0])
            dy = _min_image(pos[i, 1] - pos[j, 1], box[1])
            fx = pair_force[k, 0]
            fy = pair_force[k, 1]
            virial += fx * dx + fy * dy
            contacts += 1
            count[i] += 1
            count[j] += 1
            if mu > 0.0:
                r2 = dx * dx + dy * dy
                fn = (fx * dx + fy * dy) / np.sqrt(r2)
                ft2 = fx * fx + fy * fy - fn * fn
                cap = mu * abs(fn) * (1.0 - 1e-9)
                if ft2 >= cap * cap:
                    sliding += 1
    walls = state.walls.force
    wall_count = np.zeros(n, np.int64)
    for i in range(walls.shape[0]):
        for axis in range(2):
            if walls[i, axis, 0] != 0.0 or walls[i, axis, 1] != 0.0:
                wall_count[i] += 1
    count += wall_count
    alive = np.ones(n, np.bool_)
    changed = True
    while changed:
        changed = False
        for p in range(n):
            if alive[p] and count[p] < min_contacts:
                alive[p] = False
                changed = True
                for k in range(row_start[p], row_start[p + 1]):
                    if touch[k] and alive[partner[k]]:
                        count[partner[k]] -= 1
                for q in range(col_start[p], col_start[p + 1]):  # partners below p
                    k = col_pair[q]
                    if touch[k]:
                        i = np.searchsorted(row_start, k, side="right") - 1
                        if alive[i]:
                            count[i] -= 1
    kept = 0
    kept_contacts = 0
    kept_walls = 0
    for p in range(n):
        if alive[p]:
            kept += 1
            kept_contacts += count[p] - wall_count[p]
            kept_walls += wall_count[p]
    return virial, contacts, sliding, kept, kept_contacts // 2, kept_walls
