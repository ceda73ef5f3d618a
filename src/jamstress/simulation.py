"""``Simulation``: NVE dynamics of a packing with the Hertz–Mindlin model (LAMMPS ``nve/sphere disc``)."""

from __future__ import annotations

import math

import numba
import numpy as np

from . import backends, engine, h5, interrupts
from .errors import JamstressError, fail
from .model import HertzMindlin
from .neighbors import spatial_order
from .packing import INERTIA_FACTOR, Contacts, Packing, WallContacts


ACTIVE_WINDOW = 64  # steps between selections of the active set (sparse serial stepping, exact)
SORTS = ("auto", "once", "off")
RESORT_SPREAD = 2.0  # "auto": re-sort once the mean index distance of listed pairs doubled since the last sort


def _nearer_wall(x: np.ndarray, length) -> np.ndarray:
    """Frame coordinate (0 or ``length``) of the wall of one axis that the engine meets at coordinate ``x``: the
    nearer one, the upper on a tie (``engine._walls_and_kick``)."""
    return np.where(x < length - x, 0.0, length)


def _check_wall_damping(model: HertzMindlin) -> None:
    if model.damping != "viscoelastic":
        raise fail("model.damping", model.damping, "walls follow fix wall/gran hertz/history: the viscoelastic "
                   "damping only")


class Simulation:
    """Velocity-Verlet dynamics of a periodic packing or a walled frame, step by step as LAMMPS
    ``fix nve/sphere disc`` (and ``fix wall/gran hertz/history`` for the walls).

    Construction does what a LAMMPS ``run`` does at setup: it builds the neighbor list and
    computes forces without incrementing the tangential history. ``run`` then continues one
    trajectory (two ``run(1000)`` equal one ``run(2000)`` bit for bit). ``deform`` rescales the
    box and the positions affinely (LAMMPS ``fix deform … remap x``), velocities untouched.

    The engine keeps the particles in its own spatial order (``neighbors.spatial_order``), as
    LAMMPS sorts its atoms; every view (``positions``, ``forces``, ``contacts``, ``packing``, …)
    is in the order and with the ids of the packing given. The order is a function of the
    positions only, so the bits of a trajectory depend on the initial state, the model, dt, skin,
    the thread count and ``sort``, never on how the input was numbered.

    packing : initial state; its ``contacts.spring`` (if any) seeds the tangential history
    model   : HertzMindlin;  dt : time step (warns above the documented stability bound)
    skin    : Verlet skin (default 0.3 × smallest radius)
    threads : numba threads (default 1, measured the faster on 2 cores: docs/benchmarks.md); 1 selects
              serial kernels without threading overhead; results do not depend on it
    viscous_damping : rate γ (1/time) of a background velocity damping: after every step
              v ← v e^{−γ dt}, ω ← ω e^{−γ dt} (a splitting of dv/dt = F/m − γ v); forces stay the
              contact forces, so relaxation criteria keep their meaning; 0 (default): pure NVE
    active_window : serial engine only (default ACTIVE_WINDOW): every this many steps, pick the
              particles that may touch a neighbor within the window; while fewer than half do,
              evaluate only their pairs and move the others ballistically (exact: the same bits as
              0, which evaluates every pair every step); faster in a cold gas (docs/benchmarks.md)
    sort    : "once" (default): sort at construction; "auto": also again at the start of a ``run``
              once the mean index distance of listed pairs has grown RESORT_SPREAD-fold since the
              last sort (disks have mixed; the GPU's device-side protocol never renumbers, so its
              bitwise parity is with "once"); "off": keep the input order
    backend : a name of ``jamstress.backends``: "numba" (CPU kernels) or another backend, whose
              ``run`` takes the state there, runs and writes it back; setup and views stay on the
              CPU ("cuda": the GPU engine of ``jamstress.cuda``); what a backend cannot do
              (viscous damping on "cuda") is refused at construction
    """

    def __init__(self, packing: Packing, model: HertzMindlin, dt: float, *, skin: float | None = None,
                 threads: int | None = None, check_dt: bool = True, viscous_damping: float = 0.0,
                 backend: str = "numba", active_window: int | None = None, sort: str = "once"):
        if not isinstance(packing, Packing):
            raise fail("packing", type(packing).__name__, "expected a jamstress.Packing")
        if not isinstance(model, HertzMindlin):
            raise fail("model", type(model).__name__, "expected a jamstress.HertzMindlin")
        self.backend = backends.get(backend).name
        if not packing.periodic:
            backends.get(backend).require("walls", "packing.periodic", False)
            _check_wall_damping(model)
            if min(packing.box) <= 2.0 * float(packing.radii.max()):
                raise fail("packing.box", tuple(float(b) for b in packing.box),
                           f"a walled frame must be wider than the largest diameter ({2.0 * packing.radii.max():g})")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise fail("dt", dt, "the time step must be a positive number")
        r_min = float(packing.radii.min())
        self.skin = 0.3 * r_min if skin is None else float(skin)
        if not (math.isfinite(self.skin) and self.skin > 0):
            raise fail("skin", skin, "the Verlet skin must be positive")
        cut = 2.0 * float(packing.radii.max()) + self.skin
        # a walled frame [0, Lx] x [0, Ly] runs inside a periodic box wider by ``cut`` on each side: no pair
        # reaches across the periodic boundary, and the walls stand at cut and cut + L
        self._margin = 0.0 if packing.periodic else cut
        frame = np.array(packing.box, dtype=np.float64)
        if min(packing.box) + 2.0 * self._margin <= 2.0 * cut:
            # keep the minimum image unique for every listed pair
            self.skin = 0.99 * (0.5 * min(packing.box) - 2.0 * float(packing.radii.max()))
        if threads is None:
            threads = 1
        if not (isinstance(threads, int) and 1 <= threads <= numba.config.NUMBA_NUM_THREADS):
            raise fail("threads", threads, f"must be an integer in [1, {numba.config.NUMBA_NUM_THREADS}]")
        self.threads = threads
        self.model = model
        self.dt = float(dt)
        if check_dt:
            model.check_time_step(self.dt, packing.radii, packing.masses)
        if sort not in SORTS:
            raise fail("sort", sort, f"expected one of {', '.join(SORTS)}")
        self.sort = sort
        self._meta = dict(ids=packing.ids.copy(), convention=packing.convention, density=packing.density,
                          metadata=dict(packing.metadata))
        self.r_max = float(packing.radii.max())
        self.step = 0
        self.rebuilds = 0
        self.sparse_steps = 0  # steps that evaluated only the active particles' pairs (diagnostic)
        self.set_viscous_damping(viscous_damping)
        backends.get(backend).require_lever_arm(model.lever_arm)
        active_window = ACTIVE_WINDOW if active_window is None else active_window
        if not (isinstance(active_window, (int, np.integer)) and active_window >= 0):
            raise fail("active_window", active_window, "must be a non-negative integer (steps)")
        self.active_window = int(active_window)
        box = frame + 2.0 * self._margin
        positions = packing.positions + self._margin
        engine.wrap_positions(positions, box)
        n = packing.n
        self._order = (np.arange(n, dtype=np.int64) if sort == "off"
                       else spatial_order(positions, box, self._sort_cell()).astype(np.int64))
        self._rank = np.empty(n, np.int64)  # user index -> engine index
        self._rank[self._order] = np.arange(n)
        o = self._order
        kick_v, kick_w = self._kick_coefficients(packing)
        pos = np.ascontiguousarray(positions[o])
        self._state = engine.EngineState(
            pos=pos, vel=np.ascontiguousarray(packing.velocities[o]), omega=packing.omegas[o].copy(),
            force=np.zeros((n, 2)), torque=np.zeros(n), radii=packing.radii[o].copy(), mass=packing.masses[o].copy(),
            kick_v=kick_v[o].copy(), kick_w=kick_w[o].copy(), box=box, pos_build=pos.copy(), box_build=box.copy(),
            pairs=engine.empty_pair_list(n), walls=self._new_walls(frame, packing))
        self._inertia = packing.inertia[o].copy()
        self._with_threads(self._setup, packing.contacts)
        self._sorted_spread = self._pair_spread()
        self._rebuilds_seen = 0
        self.sorts = 0  # renumberings after construction (diagnostic)

    # ------------------------------------------------------------------ internals
    def _kick_coefficients(self, packing: Packing) -> tuple[np.ndarray, np.ndarray]:
        """Half-kick factors dt/2/m and dt/2/I (user order), rounded as LAMMPS rounds them for default disk inertia."""
        half = 0.5 * self.dt
        kick_v = half / packing.masses
        factor = INERTIA_FACTOR[packing.convention]
        r2m = packing.radii * packing.radii * packing.masses
        if np.array_equal(packing.inertia, factor * packing.masses * packing.radii * packing.radii):
            return kick_v, (half / factor) / r2m
        return kick_v, half / packing.inertia

    def _new_walls(self, frame: np.ndarray, packing: Packing) -> engine.Walls:
        """The frame's four walls at rest, each disk's wall springs those of its wall contacts (zero where the
        packing has none, an experiment's frame); none if periodic."""
        if not self._margin:
            return engine.no_walls()
        m = self._margin
        n = packing.n
        spring = np.zeros((n, 2, 2))
        w = packing.wall_contacts
        rows = np.arange(len(w))
        axis = np.argmax(np.abs(packing.positions[w.i] - w.point), axis=1)  # an x wall's contact: offset along x
        x = packing.positions[w.i, axis]
        nearer = _nearer_wall(x, frame[axis])
        kept = np.any(w.spring != 0.0, axis=1)
        wrong = kept & ((w.point[rows, axis] != nearer) | (np.abs(x - nearer) >= packing.radii[w.i] * (1.0 + 1e-12)))
        key = w.i * 2 + axis  # one history per disk and axis
        seen, count = np.unique(key[kept], return_counts=True)
        twice = kept & np.isin(key, seen[count > 1])
        for bad, why in ((wrong, "does not touch the nearer wall of that axis at {point}"),
                         (twice, "has two springs with the wall at {point}")):
            if np.any(bad):
                k = int(np.nonzero(bad)[0][0])
                raise fail(f"wall_contacts.spring[{k}]", tuple(w.spring[k].tolist()),
                           f"disk {w.i[k]} " + why.format(point=tuple(w.point[k].tolist()))
                           + "; its history cannot be kept")
        spring[self._rank[w.i[kept]], axis[kept]] = w.spring[kept]
        return engine.Walls(np.array([m, m + frame[0], m, m + frame[1]]), frame.copy(), spring, np.zeros((n, 2, 2)))

    @property
    def walled(self) -> bool:
        """True for a walled frame (a packing with ``periodic=False``): flat walls, as LAMMPS ``fix wall/gran``."""
        return self._margin > 0.0

    def _sort_cell(self) -> float:
        return 2.0 * self.r_max

    @property
    def _parallel(self) -> bool:
        return self.threads > 1

    @property
    def _law(self) -> engine.LawParameters:
        m = self.model
        damp_n, damp_t, damping = m.kernel_damping()
        return engine.LawParameters(m.kn, m.effective_kt, damp_n, damp_t, m.mu, m.lever_arm_code, damping, self.dt)

    def _with_threads(self, fn, *args):
        if not self._parallel:
            return fn(*args)
        previous = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        try:
            return fn(*args)
        finally:
            numba.set_num_threads(previous)

    def _setup(self, contacts: Contacts) -> None:
        s = self._state
        with interrupts.around_kernels():  # it returns a NamedTuple, as run_steps (interrupts.py)
            pairs = engine.new_pair_list(s.pos, s.radii, s.box, self.skin, s.pairs, self._parallel)
        self._state = s = s._replace(pairs=pairs)
        if len(contacts):
            self._seed_springs(contacts)
        engine.evaluate(s, self._law, False, self._parallel)

    def _pair_rows(self) -> np.ndarray:
        """The engine index of the first particle of every listed pair (P,)."""
        return engine.pair_rows(self._state.pairs.row_start)

    def _pair_spread(self) -> float:
        """Mean |i − j| (engine indices) over the listed pairs: small while neighbours have nearby indices."""
        q = self._state.pairs
        return float(np.mean(q.partner - self._pair_rows())) if q.partner.shape[0] else 0.0

    def _seed_springs(self, contacts: Contacts) -> None:
        """Put each given contact's spring (seen from i, user indices) into the pair slot of its engine pair."""
        q = self._state.pairs
        n = self._order.shape[0]
        ci, cj = self._rank[contacts.i], self._rank[contacts.j]
        lo = np.minimum(ci, cj)
        hi = np.maximum(ci, cj)
        sign = np.where(ci < cj, 1.0, -1.0)[:, None]
        key_list = self._pair_rows() * n + q.partner
        key_given = lo * n + hi
        slot = np.searchsorted(key_list, key_given)  # key_list is sorted: rows ascending, partners ascending
        found = slot < len(key_list)
        found[found] = key_list[slot[found]] == key_given[found]
        nonzero = np.any(contacts.spring != 0.0, axis=1)
        missing = np.nonzero(nonzero & ~found)[0]
        if missing.size:
            m = missing[0]
            raise fail(f"contacts.spring[{m}]", tuple(contacts.spring[m]),
                       f"pair ({contacts.i[m]}, {contacts.j[m]}) is not within reach of contact; its history cannot be kept")
        q.spring[slot[found]] = sign[found] * contacts.spring[found]

    def _resort_if_mixed(self) -> None:
        """``sort="auto"``: renumber the particles once listed pairs have spread far apart in index."""
        if self.sort != "auto" or self.rebuilds == self._rebuilds_seen:
            return
        self._rebuilds_seen = self.rebuilds
        if self._pair_spread() > RESORT_SPREAD * max(self._sorted_spread, 1.0):
            self.renumber()

    def renumber(self) -> None:
        """Renumber the engine's particles along ``neighbors.spatial_order`` now (what ``sort="auto"`` does once
        disks have mixed). Views, contacts and the physics are unchanged; later bits follow the new order."""
        s = self._state
        perm = spatial_order(s.pos, s.box, self._sort_cell()).astype(np.int64)  # new engine index -> old
        rank = np.empty_like(perm)
        rank[perm] = np.arange(perm.shape[0])
        with interrupts.around_kernels():
            pairs = engine.renumber_pairs(s.pairs, rank)
        self._state = engine.EngineState(
            pos=s.pos[perm], vel=s.vel[perm], omega=s.omega[perm], force=s.force[perm], torque=s.torque[perm],
            radii=s.radii[perm], mass=s.mass[perm], kick_v=s.kick_v[perm], kick_w=s.kick_w[perm], box=s.box,
            pos_build=s.pos_build[perm], box_build=s.box_build, pairs=pairs, walls=self._permuted_walls(perm))
        self._inertia = self._inertia[perm]
        self._order = self._order[perm]
        self._rank[self._order] = np.arange(perm.shape[0])
        self._sorted_spread = self._pair_spread()
        self.sorts += 1

    def _permuted_walls(self, perm: np.ndarray) -> engine.Walls:
        """The walls' per-disk state after engine index perm[k] became k."""
        w = self._state.walls
        return w if not self.walled else engine.Walls(w.planes, w.frame, w.spring[perm], w.force[perm])

    def _run(self, n_steps: int, force_tol: float) -> int:
        offload = backends.load(self.backend)  # None: the CPU engine below; else imported on first use
        if offload is not None:
            return offload.run_simulation(self, n_steps, force_tol)
        with interrupts.around_kernels():  # a signal now is handled after the kernel returned (interrupts.py)
            done, rebuilds, sparse, pairs = engine.run_steps(
                self._state, self._law, n_steps, force_tol, self.skin, self.r_max, self._parallel, self._keep,
                self.viscous_damping > 0, self.active_window)
        self._state = self._state._replace(pairs=pairs)
        self.step += done
        self.rebuilds += rebuilds
        self.sparse_steps += sparse
        return done

    def _user(self, engine_array: np.ndarray) -> np.ndarray:
        """A per-particle engine array in the user's order, as a read-only copy."""
        out = np.empty_like(engine_array)
        out[self._order] = engine_array
        out.flags.writeable = False
        return out

    def _set_user(self, name: str, value, shape: tuple) -> None:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != shape:
            raise fail(name, f"shape {arr.shape}", f"expected {shape}")
        getattr(self._state, {"positions": "pos", "velocities": "vel", "omegas": "omega"}[name])[...] = arr[self._order]

    # ------------------------------------------------------------------ public
    def run(self, n_steps: int, *, force_tol: float | None = None) -> int:
        """Advance ``n_steps`` MD steps; with ``force_tol``, stop at the first step after which every
        |F_i| < force_tol and every |τ_i| < force_tol. Returns the number of steps done."""
        if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 0):
            raise fail("n_steps", n_steps, "must be a non-negative integer")
        tol = 0.0 if force_tol is None else float(force_tol)
        if not (math.isfinite(tol) and tol >= 0):
            raise fail("force_tol", force_tol, "must be a non-negative number")
        if n_steps == 0:
            return 0
        self._resort_if_mixed()
        return self._with_threads(self._run, int(n_steps), tol)

    def deform(self, factor_x: float, factor_y: float | None = None) -> None:
        """Scale box and positions affinely by (factor_x, factor_y) about the origin (box lo = 0).

        Like LAMMPS ``fix deform … remap x`` at the end of a step: forces are not recomputed
        until the next step; velocities are not remapped. A walled frame scales with its walls
        about the frame's corner (0, 0), and its next step rebuilds the pair list (the same bits).
        """
        fy = factor_x if factor_y is None else factor_y
        for name, f in (("factor_x", factor_x), ("factor_y", fy)):
            if not (isinstance(f, (int, float)) and math.isfinite(f) and f > 0):
                raise fail(name, f, "the scale factor must be a positive number")
        s = self._state
        m = self._margin
        factors = np.array([factor_x, fy])
        frame = s.walls.frame * factors if self.walled else s.box * factors
        new_box = frame + 2.0 * m
        if self.walled and np.any(frame <= 2.0 * self.r_max):
            raise fail("frame", tuple(frame.tolist()), f"no wider than the largest diameter ({2.0 * self.r_max:g})")
        if np.any(new_box < 2.0 * (2.0 * self.r_max + self.skin)):
            raise fail("box", tuple(new_box), "too small for the neighbor list (two interaction ranges)")
        if not self.walled:
            s.pos[:, 0] *= factor_x
            s.pos[:, 1] *= fy
            s.box[:] = new_box
            return
        s.pos[:, 0] = m + factor_x * (s.pos[:, 0] - m)
        s.pos[:, 1] = m + fy * (s.pos[:, 1] - m)
        s.box[:] = new_box
        s.walls.frame[:] = frame
        s.walls.planes[1::2] = m + frame
        s.pos_build[:, :] = np.inf  # the next step rebuilds the pair list (the same bits); until then the views
        # keep the last evaluation's contacts, as a periodic deform does

    # per-particle views, in the order of the packing given (read-only copies; assign a whole array to change one)
    @property
    def positions(self) -> np.ndarray:
        """(N, 2) positions, wrapped into the box (a walled frame: in the frame's coordinates)."""
        return self._user(self._state.pos - self._margin if self.walled else self._state.pos)

    @positions.setter
    def positions(self, value) -> None:
        self._set_user("positions", np.asarray(value, dtype=np.float64) + self._margin, self._state.pos.shape)

    @property
    def velocities(self) -> np.ndarray:
        """(N, 2) velocities."""
        return self._user(self._state.vel)

    @velocities.setter
    def velocities(self, value) -> None:
        self._set_user("velocities", value, self._state.vel.shape)

    @property
    def omegas(self) -> np.ndarray:
        """(N,) angular velocities ω_z."""
        return self._user(self._state.omega)

    @omegas.setter
    def omegas(self, value) -> None:
        self._set_user("omegas", value, self._state.omega.shape)

    @property
    def forces(self) -> np.ndarray:
        """(N, 2) contact forces of the last evaluation (the walls' included)."""
        return self._user(self._state.force)

    @property
    def torques(self) -> np.ndarray:
        """(N,) torques of the last evaluation."""
        return self._user(self._state.torque)

    @property
    def radii(self) -> np.ndarray:
        return self._user(self._state.radii)

    @property
    def masses(self) -> np.ndarray:
        return self._user(self._state.mass)

    @property
    def inertia(self) -> np.ndarray:
        return self._user(self._inertia)

    @property
    def box(self) -> np.ndarray:
        """(2,) box lengths (a walled frame: the distances between its walls; a read-only copy)."""
        box = (self._state.walls.frame if self.walled else self._state.box).copy()
        box.flags.writeable = False
        return box

    @property
    def max_force(self) -> float:
        """max_i |F_i| of the last evaluation."""
        f = self._state.force
        return float(np.sqrt(np.max(f[:, 0] * f[:, 0] + f[:, 1] * f[:, 1]))) if f.shape[0] else 0.0

    @property
    def max_torque(self) -> float:
        """max_i |τ_i| of the last evaluation."""
        return float(np.abs(self._state.torque).max()) if self._state.torque.shape[0] else 0.0

    @property
    def contacts(self) -> Contacts:
        """Touching pairs (i < j, indices of the packing given) with the force on i and the spring seen from i."""
        q = self._state.pairs
        t = q.touch
        a = self._order[self._pair_rows()[t]]
        b = self._order[q.partner[t]]
        sign = np.where(a < b, 1.0, -1.0)[:, None]
        i, j = np.minimum(a, b), np.maximum(a, b)
        by_pair = np.lexsort((j, i))
        return Contacts(i=i[by_pair], j=j[by_pair], force=(sign * q.pair_force[t])[by_pair],
                        spring=(sign * q.spring[t])[by_pair])

    @property
    def wall_contacts(self) -> WallContacts:
        """Disks touching a wall (indices of the packing given, x walls before y walls, each by index) with
        the contact point on the wall (frame coordinates), the wall's force on the disk and the contact's spring."""
        if not self.walled:
            return WallContacts.empty()
        w = self._state.walls
        pos = self.positions
        force, spring = np.empty_like(w.force), np.empty_like(w.spring)
        force[self._order] = w.force
        spring[self._order] = w.spring
        i, point, f, s = [], [], [], []
        for axis in (0, 1):
            touching = np.nonzero(np.any(force[:, axis] != 0.0, axis=1))[0]
            foot = pos[touching].copy()
            foot[:, axis] = _nearer_wall(pos[touching, axis], w.frame[axis])
            i.append(touching)
            point.append(foot)
            f.append(force[touching, axis])
            s.append(spring[touching, axis])
        return WallContacts(i=np.concatenate(i), point=np.concatenate(point), force=np.concatenate(f),
                            spring=np.concatenate(s))

    @property
    def packing(self) -> Packing:
        """The current state as a Packing (copies), contacts included (a walled frame: ``periodic=False``,
        its wall contacts too)."""
        meta = self._meta
        return Packing(box=tuple(self.box), positions=self.positions.copy(), radii=self.radii.copy(),
                       velocities=self.velocities.copy(), omegas=self.omegas.copy(), masses=self.masses.copy(),
                       inertia=self.inertia.copy(), ids=meta["ids"].copy(), contacts=self.contacts,
                       convention=meta["convention"], density=meta["density"], metadata=dict(meta["metadata"]),
                       periodic=not self.walled, wall_contacts=self.wall_contacts if self.walled else None)

    @property
    def pair_count(self) -> int:
        """Pairs in the neighbor list (within contact + skin)."""
        return int(self._state.pairs.partner.shape[0])

    def contact_summary(self) -> dict:
        """Pressure (contact virial, DESIGN.md §2.5), contact numbers and sliding contacts of the current state.

        Z = 2·contacts/N; ``z_mechanical`` excludes rattlers, removed iteratively: particles with
        fewer than 3 contacts (μ = 0) or 2 contacts (μ > 0) among the remaining ones. A walled frame's
        pressure is that of the frame's area, its wall contacts in the virial (F_w · (x_i − foot)); Z and the
        sliding fraction count pairs only, ``wall_contacts`` counts the disks' wall contacts, and in
        ``z_mechanical`` and the rattler removal a wall contact counts one for its disk.
        """
        min_contacts = 3 if self.model.mu == 0.0 else 2
        virial, contacts, sliding, kept, kept_contacts, kept_walls = engine.contact_statistics(
            self._state, self.model.mu, min_contacts)
        n = self._order.shape[0]
        box = self.box
        walls = {}
        if self.walled:
            w = self.wall_contacts
            virial += float(np.sum(w.force * (self.positions[w.i] - w.point)))
            walls = {"wall_contacts": len(w)}
        return {**walls, "pressure": virial / (2.0 * box[0] * box[1]), "contacts": contacts,
                "z": 2.0 * contacts / n, "z_mechanical": (2.0 * kept_contacts + kept_walls) / kept if kept else 0.0,
                "rattler_fraction": 1.0 - kept / n, "sliding_fraction": sliding / contacts if contacts else 0.0}

    @property
    def packing_fraction(self) -> float:
        box = self.box
        return float(np.pi * np.sum(self._state.radii**2) / (box[0] * box[1]))

    def set_model(self, model: HertzMindlin, *, reset_springs: bool = False) -> None:
        """Switch the contact model between steps (e.g. friction on at jamming); optionally zero all springs."""
        if not isinstance(model, HertzMindlin):
            raise fail("model", type(model).__name__, "expected a jamstress.HertzMindlin")
        if self.walled:
            _check_wall_damping(model)
        self.model = model
        if reset_springs:
            self._state.pairs.spring[:] = 0.0
            self._state.walls.spring[:] = 0.0

    def set_viscous_damping(self, rate: float) -> None:
        """Change the background velocity damping rate γ (1/time) between steps (0: pure NVE)."""
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate >= 0):
            raise fail("viscous_damping", rate, "must be a non-negative rate (1/time)")
        if rate:
            backends.get(self.backend).require("viscous_damping", "viscous_damping", rate)
        self.viscous_damping = float(rate)
        self._keep = math.exp(-self.viscous_damping * self.dt)

    def kinetic_energy(self) -> float:
        """Σ ½ m v² + ½ I ω² (with this packing's inertia)."""
        s = self._state
        return float(0.5 * np.sum(s.mass * np.sum(s.vel**2, axis=1)) + 0.5 * np.sum(self._inertia * s.omega**2))

    # ------------------------------------------------------------------ engine state, for backends and checkpoints
    @property
    def engine_state(self) -> engine.EngineState:
        """The live engine state (engine order, not copies): what a backend uploads and a checkpoint stores."""
        return self._state

    @property
    def engine_order(self) -> np.ndarray:
        """(N,) for each engine index, the index of that particle in the packing given (a copy)."""
        return self._order.copy()

    @property
    def engine_inertia(self) -> np.ndarray:
        """(N,) moments of inertia in engine order (a copy)."""
        return self._inertia.copy()

    def copy_engine_state(self) -> engine.EngineState:
        """A deep copy of the engine state (to restore later with ``write_engine_state``)."""
        s = self._state
        return s._replace(**{name: getattr(s, name).copy() for name in s._fields if name not in ("pairs", "walls")},
                          pairs=engine.PairList(*(a.copy() for a in s.pairs)),
                          walls=engine.Walls(*(a.copy() for a in s.walls)))

    def write_engine_state(self, state: engine.EngineState, *, steps: int = 0, rebuilds: int = 0,
                           sparse_steps: int = 0) -> None:
        """Replace the engine state by ``state`` (same particles, engine order; what a backend computed or a
        copy taken earlier) and count ``steps``, ``rebuilds`` and ``sparse_steps`` done to reach it."""
        if not isinstance(state, engine.EngineState) or not isinstance(state.pairs, engine.PairList) or \
                not isinstance(state.walls, engine.Walls):
            raise fail("state", type(state).__name__, "expected a jamstress.engine.EngineState")
        for name in ("pos", "vel", "omega", "force", "torque", "radii", "mass", "kick_v", "kick_w", "pos_build",
                     "box", "box_build"):
            value, current = getattr(state, name), getattr(self._state, name)
            if value.shape != current.shape or value.dtype != current.dtype:
                raise fail(f"state.{name}", f"shape {value.shape} {value.dtype}", f"expected {current.shape} {current.dtype}")
        self._state = state
        self.step += int(steps)
        self.rebuilds += int(rebuilds)
        self.sparse_steps += int(sparse_steps)

    # ------------------------------------------------------------------ checkpoints
    def save(self, path, metadata: dict | None = None, extra=None):
        """Write a checkpoint (state, history, forces, model, dt, step) atomically; ``load`` resumes bit-exactly.
        ``extra(f)`` may write more groups into the open HDF5 file (a protocol's own state)."""
        return h5.save_checkpoint(path, self.packing.to_record(), self.model.to_dict(), self.checkpoint_arrays(),
                                  self.checkpoint_attributes(), metadata=metadata, extra=extra)

    @classmethod
    def load(cls, path, *, threads: int | None = None) -> "Simulation":
        """Resume from a checkpoint written by ``save``: the continued run equals an uninterrupted one bitwise."""
        record = h5.load_checkpoint(path)
        attributes = record["engine_attributes"]
        try:
            sim = cls(Packing.from_record(record["packing"]), HertzMindlin.from_dict(record["model"]),
                      float(attributes["dt"]), skin=float(attributes["skin"]), threads=threads, check_dt=False,
                      viscous_damping=float(attributes.get("viscous_damping", 0.0)))
            arrays = record["engine_arrays"]
            missing = [name for name in cls.CHECKPOINT_ARRAYS if name not in arrays]
            if missing:
                raise JamstressError(f"missing dataset /engine/{missing[0]}")
            sim.restore_checkpoint(arrays, attributes)
        except JamstressError as exc:
            raise JamstressError(f"{path}: {exc}") from None
        return sim

    # every array that the next step reads, by its name in a checkpoint (an EngineState field, or of its pairs)
    CHECKPOINT_ARRAYS = {"positions": "pos", "velocities": "vel", "omegas": "omega", "forces": "force",
                         "torques": "torque", "box": "box", "pos_build": "pos_build", "box_build": "box_build",
                         "row_start": "row_start", "partner": "partner", "col_start": "col_start",
                         "col_pair": "col_pair", "spring": "spring", "pair_force": "pair_force",
                         "pair_torque": "pair_torque", "touch": "touch"}

    # a walled frame's too: the walls' planes and each disk's spring and force with them
    WALL_ARRAYS = {"wall_planes": "planes", "wall_frame": "frame", "wall_spring": "spring", "wall_force": "force"}

    def checkpoint_arrays(self) -> dict:
        """Every engine array by its checkpoint name, plus ``order`` (engine index -> index in the packing)."""
        s = self._state
        arrays = {name: getattr(s.pairs if field in engine.PairList._fields else s, field)
                  for name, field in self.CHECKPOINT_ARRAYS.items()}
        if self.walled:
            arrays.update({name: getattr(s.walls, field) for name, field in self.WALL_ARRAYS.items()})
        arrays["order"] = self._order
        return arrays

    def checkpoint_attributes(self) -> dict:
        return {"dt": self.dt, "skin": self.skin, "viscous_damping": self.viscous_damping, "step": self.step,
                "rebuilds": self.rebuilds, "sort": self.sort, "sorted_spread": self._sorted_spread,
                "rebuilds_seen": self._rebuilds_seen, "sorts": self.sorts}

    def restore_checkpoint(self, arrays: dict, attributes: dict) -> None:
        """Continue from ``checkpoint_arrays``/``checkpoint_attributes`` of an earlier run of the same packing.
        A checkpoint without ``order`` (written before the engine sorted) keeps the packing's order."""
        n = self._order.shape[0]
        order = np.asarray(arrays.get("order", np.arange(n)), dtype=np.int64)
        if order.shape != (n,) or not np.array_equal(np.sort(order), np.arange(n)):
            raise fail("engine/order", f"shape {order.shape}", f"expected a permutation of {n} particles")
        perm = self._rank[order]  # the fresh state's engine index of each checkpointed engine index
        fresh = self._state
        per_particle = {"radii": fresh.radii[perm], "mass": fresh.mass[perm], "kick_v": fresh.kick_v[perm],
                        "kick_w": fresh.kick_w[perm]}
        fields = {}
        for name, field in self.CHECKPOINT_ARRAYS.items():
            current = getattr(fresh.pairs if field in engine.PairList._fields else fresh, field)
            value = np.ascontiguousarray(arrays[name], dtype=current.dtype)
            if field in ("pos", "vel", "omega", "force", "torque", "box", "pos_build", "box_build") and \
                    value.shape != current.shape:
                raise fail(f"engine/{name}", f"shape {value.shape}", f"expected {current.shape}")
            fields[field] = value
        pairs = engine.PairList(*(fields[f] for f in engine.PairList._fields))
        walls = fresh.walls
        if self.walled:
            missing = [name for name in self.WALL_ARRAYS if name not in arrays]
            if missing:
                raise JamstressError(f"missing dataset /engine/{missing[0]}")
            values = [np.ascontiguousarray(arrays[name], dtype=np.float64) for name in self.WALL_ARRAYS]
            for name, value, current in zip(self.WALL_ARRAYS, values, fresh.walls):
                if value.shape != current.shape:
                    raise fail(f"engine/{name}", f"shape {value.shape}", f"expected {current.shape}")
            walls = engine.Walls(*values)
        self._state = engine.EngineState(**{f: fields[f] for f in ("pos", "vel", "omega", "force", "torque", "box",
                                                                   "pos_build", "box_build")},
                                         **per_particle, pairs=pairs, walls=walls)
        self._inertia = self._inertia[perm]
        self._order = order
        self._rank[order] = np.arange(n)
        self.step = int(attributes["step"])
        self.rebuilds = int(attributes["rebuilds"])
        self.sort = str(attributes.get("sort", "off"))  # before sorting existed: the same bits as then
        self._sorted_spread = float(attributes.get("sorted_spread", self._pair_spread()))
        self._rebuilds_seen = int(attributes.get("rebuilds_seen", self.rebuilds))
        self.sorts = int(attributes.get("sorts", 0))
