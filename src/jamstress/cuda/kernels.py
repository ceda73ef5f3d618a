"""Device code of the CUDA engine: one cooperative kernel that advances a batch of systems by a chunk of steps.

Layout (struct of arrays, DESIGN.md §2.11): the particles of B systems are concatenated, each
system padded to a multiple of ``BLOCK`` slots so that every thread block holds particles of one
system only (padding slots have ``system = -1``). Per particle p: fixed neighbor slots
``nbr[p, :nbr_count[p]]`` listing *all* partners within R_p + R_j + skin in ascending index
order, and per slot the tangential spring seen from p and the pair force on p.

Forces: thread p evaluates each pair of its slots as the CPU engine's half list does,
``hertz_mindlin_pair(min(p, j), max(p, j))``, negated where p is the higher index, over its slots
in ascending j, and sums: the CPU engine's gather terms in the CPU engine's order, the same bits,
without atomics. On a GPU, NVVM contracts a·b + c into FMA (one rounding instead of two), so the
last bits differ from the CPU's; both threads of a pair still get the same term, exactly negated
(evaluating the pair as (p, j) from both sides would not: w_r = arm_i·w_i + arm_j·w_j contracts
into an FMA that is not symmetric in i, j).

One step of ``advance``, phases separated by grid-wide barriers: first half kick, drift and the
skin test; neighbor rebuild of the systems that need it (wrap, cell binning, sorted rows, springs
carried over by merging old and new sorted rows); pair forces; second half kick and the
per-system control (step count, convergence, the protocol's strain step); after a relaxation the
contact statistics (virial, contacts, sliding contacts, rattlers by iterative removal, kinetic
energy, max |F|, max |τ|: block-tree reductions of fixed shape, independent of the grid size) and
the protocol decision (jamming, friction switch, agitation kicks, target pressure, the final
relaxation with its own cap, settle; a snapshot of the overshoot, restored when settling fails).
The host launches chunks of steps, reads the small ``status`` array, and draws the agitation kicks
(numpy's generator, the CPU engine's numbers) a ring of ``kick_noise.shape[1]`` kicks ahead.
"""

import math

from numba import config, cuda, float64

from ..contact_law import hertz_mindlin_pair
from ..geometry import min_image as _min_image
from ..neighbors import rebuild_threshold, wrap_coordinate
from .compat import prepare_numba_cuda

prepare_numba_cuda()  # before anything compiles: numba-cuda's first compile fails under numpy >= 2.5 otherwise

# threads per block; every block holds particles of one system. The simulator runs each thread
# as a Python thread, so it gets small blocks (results do not depend on the block size except
# the last bits of the logged virial and kinetic energy, which are tree sums).
BLOCK = 16 if config.ENABLE_CUDASIM else 64

pair_law = cuda.jit(device=True)(hertz_mindlin_pair)
min_image = cuda.jit(device=True)(_min_image.py_func)
skin_threshold = cuda.jit(device=True)(rebuild_threshold.py_func)
wrap = cuda.jit(device=True)(wrap_coordinate.py_func)

# per-system phases (sys_int[b, I_PHASE])
PH_DONE = 0
PH_MD = 1          # plain MD: I_TARGET steps, stop early at convergence if R_FORCE_TOL > 0
PH_CYCLE_STEP = 2  # the one MD step of a cycle, then the affine strain step by R_FACTOR
PH_RELAX = 3       # NVE until |F|, |τ| < R_FORCE_TOL or I_TARGET steps, then statistics + decision
                   # (I_TARGET: I_RELAX_CAP in a compression cycle, I_FINAL_CAP for the final state and settling)
PH_FAILED = 4

FAIL_BOX = 1          # the strain step would make the box smaller than two interaction ranges
FAIL_MAX_CYCLES = 2   # max_cycles reached before the target pressure

PROTOCOL_FRICTIONAL = 0
PROTOCOL_FRICTIONLESS_UNTIL_JAMMING = 1
PROTOCOL_AGITATED = 2
SETTLE_MAX_ITERATIONS = 20  # as protocols.Compressor._settle

# sys_int[b, I_SETTLE_MODE]
MODE_COMPRESS = 0  # compression cycles
MODE_SETTLE = 1    # settling tries
MODE_RESTORED = 2  # the tries failed; the relaxed overshoot was restored and is measured once more
MODE_FINAL = 3     # the overshoot of an unconverged cycle relaxes on with the final cap (final_relax_steps)

# sys_int columns (int64)
(I_PHASE, I_STEPPING, I_STEPS, I_TARGET, I_CYCLE, I_MAX_CYCLES, I_JAMMED, I_SETTLE_MODE, I_SETTLE_ITER,
 I_SETTLE_ENABLED, I_PROTOCOL, I_LEVER, I_NEED_REBUILD, I_MEASURE, I_DEFORM, I_RESET, I_CONVERGED,
 I_VIOLATION, I_REBUILDS, I_MD_STEPS, I_FAIL, I_NCX, I_NCY, I_CELL_ALLOC_X, I_CELL_ALLOC_Y,
 I_CELL_OFFSET, I_FIRST, I_COUNT, I_LOG_COUNT, I_KICK_DUE, I_KICKS, I_KICKS_READY, I_KICK_EVERY, I_SNAPSHOT,
 I_RESTORE, I_SNAP_CONVERGED, I_RELAX_CAP, I_FINAL_CAP, I_JAM_NEEDS_RELAXED, I_DAMPING) = range(40)
N_INT = 40

# sys_real columns (float64)
(R_BOX_X, R_BOX_Y, R_BUILD_X, R_BUILD_Y, R_SKIN, R_RMAX, R_DT, R_KN, R_KT, R_DAMP_N, R_DAMP_T, R_MU,
 R_MU_TARGET, R_FORCE_TOL, R_TARGET_P, R_STRAIN_STEP, R_JAM_P, R_P_TOL, R_FACTOR, R_DEFORM, R_STRAIN,
 R_E1, R_P1, R_E0, R_P0, R_BELOW_P, R_KICK_AMP, R_SNAP_BOX_X, R_SNAP_BOX_Y, R_SNAP_BUILD_X, R_SNAP_BUILD_Y) = range(31)
N_REAL = 31

# columns of the per-particle snapshot ``snap_particle`` (the relaxed overshoot before settling)
SN_POS, SN_VEL, SN_OMEGA, SN_FORCE, SN_TORQUE, SN_BUILD, SN_COUNT = 0, 2, 4, 5, 7, 8, 10
N_SNAP = 11

# per-particle statistics columns of ``part`` / ``partial``: sums, except the two maxima
Q_VIRIAL, Q_KE, Q_CONTACTS, Q_SLIDING, Q_ALIVE, Q_LINKS, Q_F2, Q_T = range(8)
N_Q = 8
Q_FIRST_MAX = Q_F2

# log row columns
(L_CYCLE, L_MD_STEPS, L_BOX_X, L_BOX_Y, L_VIRIAL, L_CONTACTS, L_SLIDING, L_KEPT, L_LINKS, L_KE, L_MAXF2,
 L_MAXT, L_CONVERGED, L_JAMMED) = range(14)
N_LOG = 14

# status entries (int64)
(S_ACTIVE, S_ANY_REBUILD, S_ANY_DEFORM, S_ANY_MEASURE, S_ANY_RESET, S_OVERFLOW, S_NEED_SLOTS, S_NEED_CELL,
 S_LOG_FULL, S_NEED_KICKS, S_ANY_SNAPSHOT, S_ANY_RESTORE, S_PEEL) = range(13)
N_STATUS = S_PEEL + 3  # three rotating "a rattler was removed" flags


@cuda.jit(device=True)
def _is_running(sys_int, b):
    ph = sys_int[b, I_PHASE]
    return ph == PH_MD or ph == PH_CYCLE_STEP or ph == PH_RELAX


@cuda.jit(device=True)
def _finish(status, sys_int, b, phase, fail_code):
    sys_int[b, I_PHASE] = phase
    sys_int[b, I_FAIL] = fail_code
    cuda.atomic.add(status, S_ACTIVE, -1)


# ---------------------------------------------------------------------------------------- step phases
@cuda.jit(device=True)
def _kick_drift(status, sys_int, sys_real, system, pos, vel, omega, force, torque, kick_v, kick_w, pos_build,
                kick_noise):
    """Agitation kick (protocol "agitated", velocities += amplitude · the host's normal numbers), first
    half kick, drift, and the skin test (neighbors.rebuild_threshold) → I_NEED_REBUILD."""
    tid = cuda.grid(1)
    tx = cuda.threadIdx.x
    if tid == 0:
        status[S_ANY_DEFORM] = 0
        status[S_ANY_MEASURE] = 0
    for b in range(tid, sys_int.shape[0], cuda.gridsize(1)):
        sys_int[b, I_STEPPING] = 1 if _is_running(sys_int, b) else 0
        sys_int[b, I_VIOLATION] = 0
        sys_int[b, I_DEFORM] = 0
        sys_int[b, I_MEASURE] = 0
        sys_int[b, I_RESET] = 0
        sys_int[b, I_SNAPSHOT] = 0
        sys_int[b, I_RESTORE] = 0
    for base in range(cuda.blockIdx.x * BLOCK, system.shape[0], cuda.gridDim.x * BLOCK):
        p = base + tx
        b = system[p]
        needs = 0
        if b >= 0 and _is_running(sys_int, b):
            dt = sys_real[b, R_DT]
            if sys_int[b, I_KICK_DUE]:
                slot = sys_int[b, I_KICKS] % kick_noise.shape[1]
                amplitude = sys_real[b, R_KICK_AMP]
                vel[p, 0] += amplitude * kick_noise[p, slot, 0]
                vel[p, 1] += amplitude * kick_noise[p, slot, 1]
            vel[p, 0] += kick_v[p] * force[p, 0]
            vel[p, 1] += kick_v[p] * force[p, 1]
            pos[p, 0] += dt * vel[p, 0]
            pos[p, 1] += dt * vel[p, 1]
            omega[p] += kick_w[p] * torque[p]
            scale_x, scale_y, threshold = skin_threshold(sys_real[b, R_BOX_X:R_BOX_X + 2],
                                                         sys_real[b, R_BUILD_X:R_BUILD_X + 2],
                                                         sys_real[b, R_SKIN], sys_real[b, R_RMAX])
            ux = pos[p, 0] - scale_x * pos_build[p, 0]
            uy = pos[p, 1] - scale_y * pos_build[p, 1]
            if threshold <= 0.0 or 4.0 * (ux * ux + uy * uy) > threshold * threshold:
                needs = 1
        if cuda.syncthreads_or(needs) and tx == 0:
            sys_int[system[base], I_NEED_REBUILD] = 1
            status[S_ANY_REBUILD] = 1


@cuda.jit(device=True)
def _rebuild_prepare(sys_int, sys_real, system, pos, cell_count, cell_system):
    """Cell grid of each rebuilding system (as neighbors.build_pairs), empty cells, wrapped positions."""
    tid = cuda.grid(1)
    nthreads = cuda.gridsize(1)
    for b in range(tid, sys_int.shape[0], nthreads):
        if sys_int[b, I_NEED_REBUILD]:
            cut = 2.0 * sys_real[b, R_RMAX] + sys_real[b, R_SKIN]
            ncx = min(int(sys_real[b, R_BOX_X] / cut), sys_int[b, I_CELL_ALLOC_X])
            ncy = min(int(sys_real[b, R_BOX_Y] / cut), sys_int[b, I_CELL_ALLOC_Y])
            if ncx < 3 or ncy < 3:  # brute force: one cell holding every particle
                ncx = 1
                ncy = 1
            sys_int[b, I_NCX] = ncx
            sys_int[b, I_NCY] = ncy
    for c in range(tid, cell_count.shape[0], nthreads):
        if sys_int[cell_system[c], I_NEED_REBUILD]:
            cell_count[c] = 0
    for p in range(tid, system.shape[0], nthreads):
        b = system[p]
        if b >= 0 and sys_int[b, I_NEED_REBUILD]:
            pos[p, 0] = wrap(pos[p, 0], sys_real[b, R_BOX_X])
            pos[p, 1] = wrap(pos[p, 1], sys_real[b, R_BOX_Y])


@cuda.jit(device=True)
def _cell_of(sys_int, sys_real, b, x, y):
    ncx = sys_int[b, I_NCX]
    ncy = sys_int[b, I_NCY]
    cx = min(int(x / sys_real[b, R_BOX_X] * ncx), ncx - 1)
    cy = min(int(y / sys_real[b, R_BOX_Y] * ncy), ncy - 1)
    return cx, cy


@cuda.jit(device=True)
def _rebuild_bin(status, sys_int, sys_real, system, pos, cell_count, cell_members):
    """Each particle of a rebuilding system into its cell (member order is irrelevant: rows are sorted)."""
    for p in range(cuda.grid(1), system.shape[0], cuda.gridsize(1)):
        b = system[p]
        if b >= 0 and sys_int[b, I_NEED_REBUILD]:
            cx, cy = _cell_of(sys_int, sys_real, b, pos[p, 0], pos[p, 1])
            c = sys_int[b, I_CELL_OFFSET] + cx + sys_int[b, I_NCX] * cy
            slot = cuda.atomic.add(cell_count, c, 1)
            if slot < cell_members.shape[1]:
                cell_members[c, slot] = p
            else:
                status[S_OVERFLOW] = 1
                cuda.atomic.max(status, S_NEED_CELL, slot + 1)


@cuda.jit(device=True)
def _rebuild_rows(status, sys_int, sys_real, system, pos, radius, pos_build, nbr, nbr_count, spring, new_nbr,
                  new_spring, cell_count, cell_members):
    """Sorted row of all partners within R_p + R_j + skin, springs merged from the old sorted row, in place."""
    capacity = nbr.shape[1]
    for p in range(cuda.grid(1), system.shape[0], cuda.gridsize(1)):
        b = system[p]
        if b < 0 or not sys_int[b, I_NEED_REBUILD]:
            continue
        ncx = sys_int[b, I_NCX]
        ncy = sys_int[b, I_NCY]
        reach = 1 if ncx > 1 else 0
        cx, cy = _cell_of(sys_int, sys_real, b, pos[p, 0], pos[p, 1])
        skin = sys_real[b, R_SKIN]
        m = 0
        for oy in range(-reach, reach + 1):
            for ox in range(-reach, reach + 1):
                c = sys_int[b, I_CELL_OFFSET] + (cx + ox) % ncx + ncx * ((cy + oy) % ncy)
                for q in range(cell_count[c]):
                    j = cell_members[c, q]
                    if j == p:
                        continue
                    dx = min_image(pos[p, 0] - pos[j, 0], sys_real[b, R_BOX_X])
                    dy = min_image(pos[p, 1] - pos[j, 1], sys_real[b, R_BOX_Y])
                    cut = radius[p] + radius[j] + skin
                    if dx * dx + dy * dy < cut * cut:
                        if m < capacity:  # insertion into the ascending row
                            k = m
                            while k > 0 and new_nbr[p, k - 1] > j:
                                new_nbr[p, k] = new_nbr[p, k - 1]
                                k -= 1
                            new_nbr[p, k] = j
                        m += 1
        if m > capacity:
            status[S_OVERFLOW] = 1
            cuda.atomic.max(status, S_NEED_SLOTS, m)
            continue
        a = 0
        a_end = nbr_count[p]
        for k in range(m):
            j = new_nbr[p, k]
            while a < a_end and nbr[p, a] < j:
                a += 1
            if a < a_end and nbr[p, a] == j:
                new_spring[p, k, 0] = spring[p, a, 0]
                new_spring[p, k, 1] = spring[p, a, 1]
            else:
                new_spring[p, k, 0] = 0.0
                new_spring[p, k, 1] = 0.0
        for k in range(m):
            nbr[p, k] = new_nbr[p, k]
            spring[p, k, 0] = new_spring[p, k, 0]
            spring[p, k, 1] = new_spring[p, k, 1]
        nbr_count[p] = m
        pos_build[p, 0] = pos[p, 0]
        pos_build[p, 1] = pos[p, 1]


@cuda.jit(device=True)
def _forces(status, sys_int, sys_real, system, pos, vel, omega, force, torque, radius, mass, nbr, nbr_count,
            spring, pair_force):
    """Pair forces over each row in ascending partner order, summed per particle; convergence test."""
    tid = cuda.grid(1)
    tx = cuda.threadIdx.x
    if tid == 0:
        status[S_ANY_REBUILD] = 0
    for b in range(tid, sys_int.shape[0], cuda.gridsize(1)):
        if sys_int[b, I_NEED_REBUILD]:
            sys_real[b, R_BUILD_X] = sys_real[b, R_BOX_X]
            sys_real[b, R_BUILD_Y] = sys_real[b, R_BOX_Y]
            sys_int[b, I_REBUILDS] += 1
            sys_int[b, I_NEED_REBUILD] = 0
    for base in range(cuda.blockIdx.x * BLOCK, system.shape[0], cuda.gridDim.x * BLOCK):
        p = base + tx
        b = system[p]
        violation = 0
        if b >= 0 and sys_int[b, I_STEPPING]:
            kn = sys_real[b, R_KN]
            kt = sys_real[b, R_KT]
            damp_n = sys_real[b, R_DAMP_N]
            damp_t = sys_real[b, R_DAMP_T]
            mu = sys_real[b, R_MU]
            dt = sys_real[b, R_DT]
            lever = sys_int[b, I_LEVER]
            damping = sys_int[b, I_DAMPING]
            box_x = sys_real[b, R_BOX_X]
            box_y = sys_real[b, R_BOX_Y]
            fx = 0.0
            fy = 0.0
            tq = 0.0
            for s in range(nbr_count[p]):
                j = nbr[p, s]
                # the pair as the CPU's half list evaluates it, lower index first, negated for the higher
                # one: both threads of a pair get the same bits whatever the compiler contracts into FMA
                lo = min(p, j)
                hi = max(p, j)
                sign = 1.0 if p < j else -1.0
                dx = min_image(pos[lo, 0] - pos[hi, 0], box_x)
                dy = min_image(pos[lo, 1] - pos[hi, 1], box_y)
                touching, f_x, f_y, t_lo, t_hi, s_x, s_y = pair_law(
                    dx, dy, vel[lo, 0] - vel[hi, 0], vel[lo, 1] - vel[hi, 1], omega[lo], omega[hi],
                    radius[lo], radius[hi], mass[lo], mass[hi], sign * spring[p, s, 0], sign * spring[p, s, 1],
                    kn, kt, damp_n, damp_t, mu, lever, damping, dt, True)
                spring[p, s, 0] = sign * s_x
                spring[p, s, 1] = sign * s_y
                pair_force[p, s, 0] = sign * f_x
                pair_force[p, s, 1] = sign * f_y
                fx += sign * f_x
                fy += sign * f_y
                tq += t_lo if p < j else t_hi
            force[p, 0] = fx
            force[p, 1] = fy
            torque[p] = tq
            tol = sys_real[b, R_FORCE_TOL]
            if fx * fx + fy * fy >= tol * tol or abs(tq) >= tol:
                violation = 1
        if cuda.syncthreads_or(violation) and tx == 0:
            sys_int[system[base], I_VIOLATION] = 1


@cuda.jit(device=True)
def _kick(sys_int, system, vel, omega, force, torque, kick_v, kick_w):
    """Second half kick."""
    for p in range(cuda.grid(1), system.shape[0], cuda.gridsize(1)):
        b = system[p]
        if b >= 0 and sys_int[b, I_STEPPING]:
            vel[p, 0] += kick_v[p] * force[p, 0]
            vel[p, 1] += kick_v[p] * force[p, 1]
            omega[p] += kick_w[p] * torque[p]


@cuda.jit(device=True)
def _control_after_step(status, sys_int, sys_real):
    """Per system: count the step; MD: stop at the step target or convergence; cycle step: apply the
    strain step to the box (positions follow in ``_deform_and_measure``); relaxation: at its end, measure."""
    for b in range(cuda.grid(1), sys_int.shape[0], cuda.gridsize(1)):
        if not sys_int[b, I_STEPPING]:
            continue
        sys_int[b, I_MD_STEPS] += 1
        converged = sys_int[b, I_VIOLATION] == 0 and sys_real[b, R_FORCE_TOL] > 0.0
        phase = sys_int[b, I_PHASE]
        if phase == PH_MD:
            sys_int[b, I_STEPS] += 1
            if converged or sys_int[b, I_STEPS] >= sys_int[b, I_TARGET]:
                _finish(status, sys_int, b, PH_DONE, 0)
        elif phase == PH_CYCLE_STEP:
            if sys_int[b, I_KICK_DUE]:
                sys_int[b, I_KICKS] += 1
                sys_int[b, I_KICK_DUE] = 0
            factor = sys_real[b, R_FACTOR]
            new_x = sys_real[b, R_BOX_X] * factor
            new_y = sys_real[b, R_BOX_Y] * factor
            limit = 2.0 * (2.0 * sys_real[b, R_RMAX] + sys_real[b, R_SKIN])
            if new_x < limit or new_y < limit:
                _finish(status, sys_int, b, PH_FAILED, FAIL_BOX)
            else:
                sys_real[b, R_BOX_X] = new_x
                sys_real[b, R_BOX_Y] = new_y
                sys_real[b, R_DEFORM] = factor
                sys_int[b, I_DEFORM] = 1
                status[S_ANY_DEFORM] = 1
                sys_int[b, I_PHASE] = PH_RELAX
                sys_int[b, I_STEPS] = 0
                settling = sys_int[b, I_SETTLE_MODE] == MODE_SETTLE
                sys_int[b, I_TARGET] = sys_int[b, I_FINAL_CAP] if settling else sys_int[b, I_RELAX_CAP]
        elif phase == PH_RELAX:
            sys_int[b, I_STEPS] += 1
            if converged or sys_int[b, I_STEPS] >= sys_int[b, I_TARGET]:
                sys_int[b, I_MEASURE] = 1
                sys_int[b, I_CONVERGED] = 1 if converged else 0
                status[S_ANY_MEASURE] = 1


@cuda.jit(device=True)
def _deform_and_measure(status, sys_int, sys_real, system, pos, vel, omega, force, torque, radius, mass,
                        inertia, nbr, nbr_count, pair_force, touching, part):
    """Affine remap of positions (Simulation.deform); per-particle contact statistics of measured systems
    (the terms of engine.contact_statistics, pairs j > p in ascending j)."""
    tid = cuda.grid(1)
    if tid == 0:
        status[S_ANY_RESET] = 0
        status[S_ANY_SNAPSHOT] = 0
        status[S_ANY_RESTORE] = 0
        status[S_PEEL] = 0
        status[S_PEEL + 1] = 0
        status[S_PEEL + 2] = 0
    for p in range(tid, system.shape[0], cuda.gridsize(1)):
        b = system[p]
        if b < 0:
            continue
        if sys_int[b, I_DEFORM]:
            factor = sys_real[b, R_DEFORM]
            pos[p, 0] *= factor
            pos[p, 1] *= factor
        if sys_int[b, I_MEASURE]:
            mu = sys_real[b, R_MU]
            virial = 0.0
            contacts_all = 0
            contacts_up = 0
            sliding = 0
            for s in range(nbr_count[p]):
                j = nbr[p, s]
                dx = min_image(pos[p, 0] - pos[j, 0], sys_real[b, R_BOX_X])
                dy = min_image(pos[p, 1] - pos[j, 1], sys_real[b, R_BOX_Y])
                radsum = radius[p] + radius[j]
                r2 = dx * dx + dy * dy
                touches = r2 < radsum * radsum
                touching[p, s] = 1 if touches else 0
                if not touches:
                    continue
                contacts_all += 1
                if j > p:
                    fx = pair_force[p, s, 0]
                    fy = pair_force[p, s, 1]
                    virial += fx * dx + fy * dy
                    contacts_up += 1
                    if mu > 0.0:
                        fn = (fx * dx + fy * dy) / math.sqrt(r2)
                        ft2 = fx * fx + fy * fy - fn * fn
                        cap = mu * abs(fn) * (1.0 - 1e-9)
                        if ft2 >= cap * cap:
                            sliding += 1
            part[p, Q_VIRIAL] = virial
            part[p, Q_KE] = 0.5 * mass[p] * (vel[p, 0] * vel[p, 0] + vel[p, 1] * vel[p, 1]) + \
                0.5 * inertia[p] * omega[p] * omega[p]
            part[p, Q_CONTACTS] = contacts_up
            part[p, Q_SLIDING] = sliding
            part[p, Q_ALIVE] = 1.0
            part[p, Q_LINKS] = contacts_all
            part[p, Q_F2] = force[p, 0] * force[p, 0] + force[p, 1] * force[p, 1]
            part[p, Q_T] = abs(torque[p])


@cuda.jit(device=True)
def _remove_rattlers(status, sys_int, sys_real, system, nbr, nbr_count, touching, part, flag):
    """One sweep of rattler removal: an alive particle with fewer than 3 (μ = 0) or 2 (μ > 0) touching
    alive partners dies. Repeated until a sweep removes none, this gives the unique maximal set where
    every member has enough partners in the set (what engine.contact_statistics computes serially)."""
    for p in range(cuda.grid(1), system.shape[0], cuda.gridsize(1)):
        b = system[p]
        if b < 0 or not sys_int[b, I_MEASURE] or part[p, Q_ALIVE] == 0.0:
            continue
        links = 0
        for s in range(nbr_count[p]):
            if touching[p, s] and part[nbr[p, s], Q_ALIVE] != 0.0:
                links += 1
        part[p, Q_LINKS] = links
        if links < (3 if sys_real[b, R_MU] == 0.0 else 2):
            part[p, Q_ALIVE] = 0.0
            part[p, Q_LINKS] = 0.0
            status[flag] = 1


@cuda.jit(device=True)
def _tree_combine(shared, tx):
    """In-block tree over shared[:, q] (sum, or max for q >= Q_FIRST_MAX); result in shared[0]."""
    stride = BLOCK // 2
    while stride > 0:
        if tx < stride:
            for q in range(N_Q):
                if q < Q_FIRST_MAX:
                    shared[tx, q] += shared[tx + stride, q]
                else:
                    shared[tx, q] = max(shared[tx, q], shared[tx + stride, q])
        cuda.syncthreads()
        stride //= 2


@cuda.jit(device=True)
def _block_partials(sys_int, system, part, partial, shared):
    """Level 1 of the statistics sums: one tree per block of BLOCK particle slots."""
    tx = cuda.threadIdx.x
    for base in range(cuda.blockIdx.x * BLOCK, system.shape[0], cuda.gridDim.x * BLOCK):
        if not sys_int[system[base], I_MEASURE]:
            continue  # uniform over the block: all its particles belong to system[base]
        p = base + tx
        for q in range(N_Q):
            shared[tx, q] = part[p, q] if system[p] >= 0 else 0.0
        cuda.syncthreads()
        _tree_combine(shared, tx)
        if tx == 0:
            for q in range(N_Q):
                partial[base // BLOCK, q] = shared[0, q]
        cuda.syncthreads()


@cuda.jit(device=True)
def _settle_next(status, sys_int, sys_real, b):
    """Next settling try (protocols.Compressor._settle): the secant point of the bracket
    (E0, P0) below / (E1, P1) above the target, or its midpoint when the secant leaves it."""
    e1 = sys_real[b, R_E1]
    e0 = sys_real[b, R_E0]
    p1 = sys_real[b, R_P1]
    p0 = sys_real[b, R_P0]
    target_strain = 0.5 * (e0 + e1)
    if p1 > p0:
        secant = e1 - (p1 - sys_real[b, R_TARGET_P]) * (e1 - e0) / (p1 - p0)
        if e0 < secant < e1:
            target_strain = secant
    sys_real[b, R_FACTOR] = math.exp(-(target_strain - sys_real[b, R_STRAIN]))
    sys_real[b, R_STRAIN] = target_strain
    sys_int[b, I_SETTLE_MODE] = MODE_SETTLE
    sys_int[b, I_PHASE] = PH_CYCLE_STEP


@cuda.jit(device=True)
def _check_jamming(status, sys_int, sys_real, b, pressure, kept):
    """protocols.Compressor._check_jamming: the first state above the jamming pressure that relaxed, or (with
    jamming_requires_relaxed off) that stopped at its cap with a rigid backbone (fewer than half of its
    particles rattlers; ``kept``: the non-rattlers); the friction switch of "frictionless-until-jamming"."""
    if sys_int[b, I_JAMMED] or pressure <= sys_real[b, R_JAM_P]:
        return
    if not sys_int[b, I_CONVERGED] and (sys_int[b, I_JAM_NEEDS_RELAXED] or 1.0 - kept / sys_int[b, I_COUNT] >= 0.5):
        return
    sys_int[b, I_JAMMED] = 1
    if sys_int[b, I_PROTOCOL] == PROTOCOL_FRICTIONLESS_UNTIL_JAMMING:
        sys_real[b, R_MU] = sys_real[b, R_MU_TARGET]
        sys_int[b, I_RESET] = 1
        status[S_ANY_RESET] = 1


@cuda.jit(device=True)
def _decide(status, sys_int, sys_real, log, b, virial, pressure, kept):
    """End of a relaxation: log row, jamming and friction switch, next cycle (with its agitation kick) /
    the final relaxation of an unconverged overshoot / settle (snapshot of the overshoot first) / restore
    the overshoot after failed settling / done (protocols.Compressor.run)."""
    mode = sys_int[b, I_SETTLE_MODE]
    if mode == MODE_COMPRESS:
        sys_int[b, I_CYCLE] += 1
    if mode == MODE_COMPRESS or mode == MODE_FINAL:
        _check_jamming(status, sys_int, sys_real, b, pressure, kept)
    row = sys_int[b, I_LOG_COUNT]
    log[b, row, L_CYCLE] = sys_int[b, I_CYCLE]
    # a cycle's row counts its strain step's MD step; the final relaxation has none, the restored state no steps
    steps = sys_int[b, I_STEPS]
    log[b, row, L_MD_STEPS] = 0 if mode == MODE_RESTORED else steps if mode == MODE_FINAL else 1 + steps
    log[b, row, L_BOX_X] = sys_real[b, R_BOX_X]
    log[b, row, L_BOX_Y] = sys_real[b, R_BOX_Y]
    log[b, row, L_VIRIAL] = virial
    log[b, row, L_CONVERGED] = sys_int[b, I_CONVERGED]
    log[b, row, L_JAMMED] = sys_int[b, I_JAMMED]
    sys_int[b, I_LOG_COUNT] = row + 1
    if row + 3 > log.shape[1]:  # a step writes up to two rows (a restored overshoot is measured again)
        status[S_LOG_FULL] = 1
    target = sys_real[b, R_TARGET_P]
    close = abs(pressure - target) <= sys_real[b, R_P_TOL] * target
    if mode == MODE_RESTORED:
        _finish(status, sys_int, b, PH_DONE, 0)
    elif mode == MODE_SETTLE:
        sys_int[b, I_SETTLE_ITER] += 1
        if close:
            _finish(status, sys_int, b, PH_DONE, 0)
        elif sys_int[b, I_SETTLE_ITER] >= SETTLE_MAX_ITERATIONS:
            # small packings can unjam when strain is given back: keep the relaxed overshoot (as the CPU)
            sys_real[b, R_BOX_X] = sys_real[b, R_SNAP_BOX_X]
            sys_real[b, R_BOX_Y] = sys_real[b, R_SNAP_BOX_Y]
            sys_real[b, R_BUILD_X] = sys_real[b, R_SNAP_BUILD_X]
            sys_real[b, R_BUILD_Y] = sys_real[b, R_SNAP_BUILD_Y]
            sys_int[b, I_CONVERGED] = sys_int[b, I_SNAP_CONVERGED]
            sys_int[b, I_SETTLE_MODE] = MODE_RESTORED
            sys_int[b, I_RESTORE] = 1
            status[S_ANY_RESTORE] = 1
        else:
            if pressure > target:
                sys_real[b, R_E1] = sys_real[b, R_STRAIN]
                sys_real[b, R_P1] = pressure
            else:
                sys_real[b, R_E0] = sys_real[b, R_STRAIN]
                sys_real[b, R_P0] = pressure
            _settle_next(status, sys_int, sys_real, b)
    elif (mode == MODE_COMPRESS and pressure >= target and not sys_int[b, I_CONVERGED]
          and sys_int[b, I_FINAL_CAP] > sys_int[b, I_RELAX_CAP]):
        sys_int[b, I_SETTLE_MODE] = MODE_FINAL  # relax on with the final cap before judging the overshoot
        sys_int[b, I_PHASE] = PH_RELAX
        sys_int[b, I_STEPS] = 0
        sys_int[b, I_TARGET] = sys_int[b, I_FINAL_CAP]
    elif pressure >= (target if mode == MODE_COMPRESS else (1.0 - sys_real[b, R_P_TOL]) * target):
        if not sys_int[b, I_SETTLE_ENABLED] or close:
            _finish(status, sys_int, b, PH_DONE, 0)
        else:
            sys_real[b, R_SNAP_BOX_X] = sys_real[b, R_BOX_X]
            sys_real[b, R_SNAP_BOX_Y] = sys_real[b, R_BOX_Y]
            sys_real[b, R_SNAP_BUILD_X] = sys_real[b, R_BUILD_X]
            sys_real[b, R_SNAP_BUILD_Y] = sys_real[b, R_BUILD_Y]
            sys_int[b, I_SNAP_CONVERGED] = sys_int[b, I_CONVERGED]
            sys_int[b, I_SNAPSHOT] = 1
            status[S_ANY_SNAPSHOT] = 1
            sys_real[b, R_E1] = 0.0
            sys_real[b, R_P1] = pressure
            sys_real[b, R_E0] = -sys_real[b, R_STRAIN_STEP]
            sys_real[b, R_P0] = sys_real[b, R_BELOW_P]
            sys_real[b, R_STRAIN] = 0.0
            _settle_next(status, sys_int, sys_real, b)
    elif sys_int[b, I_CYCLE] >= sys_int[b, I_MAX_CYCLES]:
        _finish(status, sys_int, b, PH_FAILED, FAIL_MAX_CYCLES)
    else:  # the next cycle (also after a final relaxation that fell below the band)
        sys_int[b, I_SETTLE_MODE] = MODE_COMPRESS
        sys_real[b, R_FACTOR] = 1.0 - sys_real[b, R_STRAIN_STEP]
        sys_int[b, I_PHASE] = PH_CYCLE_STEP
        if (sys_int[b, I_PROTOCOL] == PROTOCOL_AGITATED and not sys_int[b, I_JAMMED]
                and sys_int[b, I_CYCLE] % sys_int[b, I_KICK_EVERY] == 0):
            sys_int[b, I_KICK_DUE] = 1
            if sys_int[b, I_KICKS] >= sys_int[b, I_KICKS_READY]:
                status[S_NEED_KICKS] = 1  # the host draws the next kicks before the next step
    if pressure < target:  # the settling bracket's lower end: the last state below the target
        sys_real[b, R_BELOW_P] = pressure


@cuda.jit(device=True)
def _system_totals_and_decide(status, sys_int, sys_real, partial, log, shared):
    """Level 2 of the sums (one block per system, fixed strides), then the protocol decision."""
    tx = cuda.threadIdx.x
    for b in range(cuda.blockIdx.x, sys_int.shape[0], cuda.gridDim.x):
        if not sys_int[b, I_MEASURE]:
            continue
        first = sys_int[b, I_FIRST] // BLOCK
        last = first + (sys_int[b, I_COUNT] + BLOCK - 1) // BLOCK
        for q in range(N_Q):
            acc = 0.0
            for g in range(first + tx, last, BLOCK):
                if q < Q_FIRST_MAX:
                    acc += partial[g, q]
                else:
                    acc = max(acc, partial[g, q])
            shared[tx, q] = acc
        cuda.syncthreads()
        _tree_combine(shared, tx)
        if tx == 0:
            virial = shared[0, Q_VIRIAL]
            pressure = virial / (2.0 * sys_real[b, R_BOX_X] * sys_real[b, R_BOX_Y])
            row = sys_int[b, I_LOG_COUNT]
            log[b, row, L_CONTACTS] = shared[0, Q_CONTACTS]
            log[b, row, L_SLIDING] = shared[0, Q_SLIDING]
            log[b, row, L_KEPT] = shared[0, Q_ALIVE]
            log[b, row, L_LINKS] = shared[0, Q_LINKS]
            log[b, row, L_KE] = shared[0, Q_KE]
            log[b, row, L_MAXF2] = shared[0, Q_F2]
            log[b, row, L_MAXT] = shared[0, Q_T]
            _decide(status, sys_int, sys_real, log, b, virial, pressure, shared[0, Q_ALIVE])
        cuda.syncthreads()


@cuda.jit(device=True)
def _reset_springs(sys_int, system, nbr_count, spring):
    """Friction switched on at jamming: every spring of the system to zero (Simulation.set_model)."""
    for p in range(cuda.grid(1), system.shape[0], cuda.gridsize(1)):
        b = system[p]
        if b >= 0 and sys_int[b, I_RESET]:
            for s in range(nbr_count[p]):
                spring[p, s, 0] = 0.0
                spring[p, s, 1] = 0.0


@cuda.jit(device=True)
def _snapshot_or_restore(sys_int, system, pos, vel, omega, force, torque, pos_build, nbr, nbr_count, spring,
                         pair_force, snap_particle, snap_nbr, snap_pair):
    """Settling starts: copy the relaxed overshoot (Simulation.copy_engine_state); settling failed: copy it back."""
    for p in range(cuda.grid(1), system.shape[0], cuda.gridsize(1)):
        b = system[p]
        if b < 0:
            continue
        if sys_int[b, I_SNAPSHOT]:
            for d in range(2):
                snap_particle[p, SN_POS + d] = pos[p, d]
                snap_particle[p, SN_VEL + d] = vel[p, d]
                snap_particle[p, SN_FORCE + d] = force[p, d]
                snap_particle[p, SN_BUILD + d] = pos_build[p, d]
            snap_particle[p, SN_OMEGA] = omega[p]
            snap_particle[p, SN_TORQUE] = torque[p]
            snap_particle[p, SN_COUNT] = nbr_count[p]
            for s in range(nbr_count[p]):
                snap_nbr[p, s] = nbr[p, s]
                for d in range(2):
                    snap_pair[p, s, d] = spring[p, s, d]
                    snap_pair[p, s, 2 + d] = pair_force[p, s, d]
        elif sys_int[b, I_RESTORE]:
            for d in range(2):
                pos[p, d] = snap_particle[p, SN_POS + d]
                vel[p, d] = snap_particle[p, SN_VEL + d]
                force[p, d] = snap_particle[p, SN_FORCE + d]
                pos_build[p, d] = snap_particle[p, SN_BUILD + d]
            omega[p] = snap_particle[p, SN_OMEGA]
            torque[p] = snap_particle[p, SN_TORQUE]
            nbr_count[p] = int(snap_particle[p, SN_COUNT])
            for s in range(nbr_count[p]):
                nbr[p, s] = snap_nbr[p, s]
                for d in range(2):
                    spring[p, s, d] = snap_pair[p, s, d]
                    pair_force[p, s, d] = snap_pair[p, s, 2 + d]


@cuda.jit(device=True)
def _prepare_remeasure(sys_int):
    """After a snapshot / restore: only the restored systems are measured again (no second deformation)."""
    for b in range(cuda.grid(1), sys_int.shape[0], cuda.gridsize(1)):
        sys_int[b, I_DEFORM] = 0
        sys_int[b, I_MEASURE] = sys_int[b, I_RESTORE]
        sys_int[b, I_RESTORE] = 0
        sys_int[b, I_SNAPSHOT] = 0
        sys_int[b, I_RESET] = 0


# ---------------------------------------------------------------------------------------- the kernel
# the arguments of ``advance`` in order, as (name, dtype, ndim): batch.py passes its device arrays by
# these names, ptx.py compiles the kernel from these types without a GPU
ADVANCE_ARGS = (
    ("n_steps", "int64", 0), ("resume_at_rebuild", "int64", 0), ("status", "int64", 1), ("sys_int", "int64", 2),
    ("sys_real", "float64", 2), ("system", "int32", 1), ("pos", "float64", 2), ("vel", "float64", 2),
    ("omega", "float64", 1), ("force", "float64", 2), ("torque", "float64", 1), ("radius", "float64", 1),
    ("mass", "float64", 1), ("inertia", "float64", 1), ("kick_v", "float64", 1), ("kick_w", "float64", 1),
    ("pos_build", "float64", 2), ("nbr", "int32", 2), ("nbr_count", "int32", 1), ("spring", "float64", 3),
    ("pair_force", "float64", 3), ("new_nbr", "int32", 2), ("new_spring", "float64", 3), ("touching", "int8", 2),
    ("cell_count", "int32", 1), ("cell_members", "int32", 2), ("cell_system", "int32", 1), ("part", "float64", 2),
    ("partial", "float64", 2), ("log", "float64", 3), ("kick_noise", "float64", 3), ("snap_particle", "float64", 2),
    ("snap_nbr", "int32", 2), ("snap_pair", "float64", 3))


@cuda.jit
def advance(n_steps, resume_at_rebuild, status, sys_int, sys_real, system, pos, vel, omega, force, torque,
            radius, mass, inertia, kick_v, kick_w, pos_build, nbr, nbr_count, spring, pair_force, new_nbr,
            new_spring, touching, cell_count, cell_members, cell_system, part, partial, log, kick_noise,
            snap_particle, snap_nbr, snap_pair):
    """Advance every running system by up to ``n_steps`` steps (cooperative launch, BLOCK threads per block).

    Stops early when no system runs, a log is full, an agitated system needs new kicks from the
    host (status[S_NEED_KICKS]; checked between steps), or a capacity overflowed (status[S_OVERFLOW]:
    the host grows the arrays and relaunches with ``resume_at_rebuild = 1``, which redoes the
    interrupted rebuild; nothing before it is repeated).
    """
    grid = cuda.cg.this_grid()
    shared = cuda.shared.array((BLOCK, N_Q), float64)
    for step in range(n_steps):
        if status[S_ACTIVE] == 0 or status[S_LOG_FULL] != 0 or status[S_NEED_KICKS] != 0:
            break
        if step > 0 or resume_at_rebuild == 0:
            _kick_drift(status, sys_int, sys_real, system, pos, vel, omega, force, torque, kick_v, kick_w,
                        pos_build, kick_noise)
            grid.sync()
        if status[S_ANY_REBUILD] != 0:
            _rebuild_prepare(sys_int, sys_real, system, pos, cell_count, cell_system)
            grid.sync()
            _rebuild_bin(status, sys_int, sys_real, system, pos, cell_count, cell_members)
            grid.sync()
            # S_NEED_CELL, not S_OVERFLOW: _rebuild_rows below may set S_OVERFLOW before a slower block
            # reads it here; that block would leave while the others wait at the next grid.sync (a hang)
            if status[S_NEED_CELL] != 0:
                break
            _rebuild_rows(status, sys_int, sys_real, system, pos, radius, pos_build, nbr, nbr_count, spring,
                          new_nbr, new_spring, cell_count, cell_members)
            grid.sync()
            if status[S_OVERFLOW] != 0:
                break
        _forces(status, sys_int, sys_real, system, pos, vel, omega, force, torque, radius, mass, nbr, nbr_count,
                spring, pair_force)
        grid.sync()
        _kick(sys_int, system, vel, omega, force, torque, kick_v, kick_w)
        _control_after_step(status, sys_int, sys_real)
        grid.sync()
        if status[S_ANY_DEFORM] != 0 or status[S_ANY_MEASURE] != 0:
            _deform_and_measure(status, sys_int, sys_real, system, pos, vel, omega, force, torque, radius, mass,
                                inertia, nbr, nbr_count, pair_force, touching, part)
            grid.sync()
            while status[S_ANY_MEASURE] != 0:  # a second pass measures the states restored after failed settling
                sweep = 0
                while True:
                    flag = S_PEEL + sweep % 3
                    if cuda.grid(1) == 0:
                        status[S_PEEL + (sweep + 1) % 3] = 0
                    _remove_rattlers(status, sys_int, sys_real, system, nbr, nbr_count, touching, part, flag)
                    grid.sync()
                    if status[flag] == 0:
                        break
                    sweep += 1
                _block_partials(sys_int, system, part, partial, shared)
                grid.sync()
                _system_totals_and_decide(status, sys_int, sys_real, partial, log, shared)
                grid.sync()
                if status[S_ANY_RESET] != 0:
                    _reset_springs(sys_int, system, nbr_count, spring)
                    grid.sync()
                if status[S_ANY_SNAPSHOT] == 0 and status[S_ANY_RESTORE] == 0:
                    break
                _snapshot_or_restore(sys_int, system, pos, vel, omega, force, torque, pos_build, nbr, nbr_count,
                                     spring, pair_force, snap_particle, snap_nbr, snap_pair)
                grid.sync()
                restored = status[S_ANY_RESTORE] != 0
                _prepare_remeasure(sys_int)
                grid.sync()
                if not restored:
                    break
                _deform_and_measure(status, sys_int, sys_real, system, pos, vel, omega, force, torque, radius,
                                    mass, inertia, nbr, nbr_count, pair_force, touching, part)
                grid.sync()
