"""``Simulation``: NVE dynamics of a packing with the Hertz–Mindlin model (LAMMPS ``nve/sphere disc``)."""

from __future__ import annotations

import math

import numba
import numpy as np

from . import backends, engine
from .errors import fail
from .model import HertzMindlin
from .packing import INERTIA_FACTOR, Contacts, Packing


ACTIVE_WINDOW = 64  # steps between selections of the active set (sparse serial stepping, exact)
PARALLEL_MIN_PARTICLES = 8000  # below this, threads cost more in synchronisation than they save (measured)


class Simulation:
    """Velocity-Verlet dynamics of a periodic packing, step by step as LAMMPS ``fix nve/sphere disc``.

    Construction does what a LAMMPS ``run`` does at setup: it builds the neighbor list and
    computes forces without incrementing the tangential history. ``run`` then continues one
    trajectory (two ``run(1000)`` equal one ``run(2000)`` bit for bit). ``deform`` rescales the
    box and the positions affinely (LAMMPS ``fix deform … remap x``), velocities untouched.

    packing : initial state; its ``contacts.spring`` (if any) seeds the tangential history
    model   : HertzMindlin;  dt : time step (warns above the documented stability bound)
    skin    : Verlet skin (default 0.3 × smallest radius)
    threads : numba threads (default: 1 below PARALLEL_MIN_PARTICLES particles, else all cores);
              1 selects serial kernels without threading overhead; results do not depend on it
    viscous_damping : rate γ (1/time) of a background velocity damping: after every step
              v ← v e^{−γ dt}, ω ← ω e^{−γ dt} (a splitting of dv/dt = F/m − γ v); forces stay the
              contact forces, so relaxation criteria keep their meaning; 0 (default): pure NVE
    active_window : serial engine only (default ACTIVE_WINDOW): every this many steps, pick the
              particles that may touch a neighbor within the window; while fewer than half do,
              evaluate only their pairs and move the others ballistically (exact: the same bits as
              0, which evaluates every pair every step); 4–7× faster in a cold gas (bench_gas.py)
    backend : a name of ``jamstress.backends``: "numba" (CPU kernels) or another backend, whose
              ``run`` takes the state there, runs and writes it back; setup and views stay on the
              CPU ("cuda": the GPU engine of ``jamstress.cuda``); what a backend cannot do
              (viscous damping on "cuda") is refused at construction
    """

    def __init__(self, packing: Packing, model: HertzMindlin, dt: float, *, skin: float | None = None,
                 threads: int | None = None, check_dt: bool = True, viscous_damping: float = 0.0,
                 backend: str = "numba", active_window: int | None = None):
        if not isinstance(packing, Packing):
            raise fail("packing", type(packing).__name__, "expected a jamstress.Packing")
        if not packing.periodic:
            raise fail("packing.periodic", False, "the engine simulates periodic packings only")
        if not isinstance(model, HertzMindlin):
            raise fail("model", type(model).__name__, "expected a jamstress.HertzMindlin")
        self.backend = backends.get(backend).name
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise fail("dt", dt, "the time step must be a positive number")
        r_min = float(packing.radii.min())
        self.skin = 0.3 * r_min if skin is None else float(skin)
        if not (math.isfinite(self.skin) and self.skin > 0):
            raise fail("skin", skin, "the Verlet skin must be positive")
        cut = 2.0 * float(packing.radii.max()) + self.skin
        if min(packing.box) <= 2.0 * cut:
            # keep the minimum image unique for every listed pair
            self.skin = 0.99 * (0.5 * min(packing.box) - 2.0 * float(packing.radii.max()))
        if threads is None:
            threads = 1 if packing.n < PARALLEL_MIN_PARTICLES else numba.config.NUMBA_NUM_THREADS
        if not (isinstance(threads, int) and 1 <= threads <= numba.config.NUMBA_NUM_THREADS):
            raise fail("threads", threads, f"must be an integer in [1, {numba.config.NUMBA_NUM_THREADS}]")
        self.threads = threads
        self.model = model
        self.dt = float(dt)
        if check_dt:
            model.check_time_step(self.dt, packing.radii, packing.masses)
        self._meta = dict(ids=packing.ids.copy(), convention=packing.convention, density=packing.density,
                          metadata=dict(packing.metadata))
        self.box = np.array(packing.box, dtype=np.float64)
        self.positions = packing.positions.copy()
        self.velocities = packing.velocities.copy()
        self.omegas = packing.omegas.copy()
        self.radii = packing.radii.copy()
        self.masses = packing.masses.copy()
        self.inertia = packing.inertia.copy()
        self.r_max = float(self.radii.max())
        self.step = 0
        self.rebuilds = 0
        self.sparse_steps = 0  # steps that evaluated only the active particles' pairs (diagnostic)
        self._kick_coefficients(packing)
        if not (isinstance(viscous_damping, (int, float)) and math.isfinite(viscous_damping) and viscous_damping >= 0):
            raise fail("viscous_damping", viscous_damping, "must be a non-negative rate (1/time)")
        if viscous_damping:
            backends.get(backend).require("viscous_damping", "viscous_damping", viscous_damping)
        backends.get(backend).require_lever_arm(model.lever_arm)
        self.viscous_damping = float(viscous_damping)
        active_window = ACTIVE_WINDOW if active_window is None else active_window
        if not (isinstance(active_window, (int, np.integer)) and active_window >= 0):
            raise fail("active_window", active_window, "must be a non-negative integer (steps)")
        self.active_window = int(active_window)
        self._keep = math.exp(-self.viscous_damping * self.dt)
        self.forces = np.zeros((packing.n, 2))
        self.torques = np.zeros(packing.n)
        self._with_threads(self._setup, packing.contacts)

    # ------------------------------------------------------------------ internals
    def _kick_coefficients(self, packing: Packing) -> None:
        """Half-kick factors dt/2/m and dt/2/I, rounded as LAMMPS rounds them for default disk inertia."""
        half = 0.5 * self.dt
        self._kick_v = half / self.masses
        factor = INERTIA_FACTOR[packing.convention]
        r2m = self.radii * self.radii * self.masses
        if np.array_equal(self.inertia, factor * self.masses * self.radii * self.radii):
            self._kick_w = (half / factor) / r2m
        else:
            self._kick_w = half / self.inertia

    @property
    def _parallel(self) -> bool:
        return self.threads > 1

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
        engine.wrap_positions(self.positions, self.box)
        build = engine.build_pairs if self._parallel else engine.build_pairs_serial
        self._row_start, self._partner = build(self.positions, self.radii, self.box, self.skin)
        self._col_start, self._col_pair = engine.transpose_pairs(self._row_start, self._partner)
        self._spring = np.zeros((self._partner.shape[0], 2))
        if len(contacts):
            self._seed_springs(contacts)
        self._pos_build = self.positions.copy()
        self._box_build = self.box.copy()
        npair = self._partner.shape[0]
        self._pair_force = np.empty((npair, 2))
        self._pair_torque = np.empty((npair, 2))
        self._touch = np.empty(npair, np.bool_)
        self._evaluate(update_history=False)

    def _seed_springs(self, contacts: Contacts) -> None:
        """Put each given contact's spring (seen from i) into the pair slot of (min, max)."""
        lo = np.minimum(contacts.i, contacts.j)
        hi = np.maximum(contacts.i, contacts.j)
        sign = np.where(contacts.i < contacts.j, 1.0, -1.0)[:, None]
        rows = np.repeat(np.arange(self.positions.shape[0]), np.diff(self._row_start))
        key_list = rows * self.positions.shape[0] + self._partner
        key_given = lo * self.positions.shape[0] + hi
        slot = np.searchsorted(key_list, key_given)  # key_list is sorted: rows ascending, partners ascending
        found = slot < len(key_list)
        found[found] = key_list[slot[found]] == key_given[found]
        nonzero = np.any(contacts.spring != 0.0, axis=1)
        missing = np.nonzero(nonzero & ~found)[0]
        if missing.size:
            m = missing[0]
            raise fail(f"contacts.spring[{m}]", tuple(contacts.spring[m]),
                       f"pair ({contacts.i[m]}, {contacts.j[m]}) is not within reach of contact; its history cannot be kept")
        self._spring[slot[found]] = sign[found] * contacts.spring[found]

    def _evaluate(self, update_history: bool) -> None:
        m = self.model
        pair_forces = engine.pair_forces if self._parallel else engine.pair_forces_serial
        gather = engine.gather if self._parallel else engine.gather_serial
        pair_forces(self.positions, self.velocities, self.omegas, self.radii, self.masses, self.box,
                           self._row_start, self._partner, self._spring, m.kn, m.effective_kt, m.gamma_n,
                           m.effective_gamma_t, m.mu, m.lever_arm_code, self.dt, update_history,
                           self._pair_force, self._pair_torque, self._touch)
        gather(self._row_start, self._col_start, self._col_pair, self._pair_force, self._pair_torque,
                      self.forces, self.torques)

    def _run(self, n_steps: int, force_tol: float) -> int:
        offload = backends.load(self.backend)  # None: the CPU engine below; else imported on first use
        if offload is not None:
            return offload.run_simulation(self, n_steps, force_tol)
        m = self.model
        out = engine.run_steps(
            n_steps, force_tol, self.positions, self.velocities, self.omegas, self.forces, self.torques,
            self.radii, self.masses, self._kick_v, self._kick_w, self.box, self.skin, self.r_max,
            self._pos_build, self._box_build, self._row_start, self._partner, self._col_start, self._col_pair,
            self._spring, self._pair_force, self._pair_torque, self._touch,
            m.kn, m.effective_kt, m.gamma_n, m.effective_gamma_t, m.mu, m.lever_arm_code, self.dt, self._parallel,
            self._keep, self.viscous_damping > 0, self.active_window)
        (done, rebuilds, sparse, self._row_start, self._partner, self._col_start, self._col_pair, self._spring,
         self._pair_force, self._pair_torque, self._touch) = out
        self.step += done
        self.rebuilds += rebuilds
        self.sparse_steps += sparse
        return done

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
        return self._with_threads(self._run, int(n_steps), tol)

    def deform(self, factor_x: float, factor_y: float | None = None) -> None:
        """Scale box and positions affinely by (factor_x, factor_y) about the origin (box lo = 0).

        Like LAMMPS ``fix deform … remap x`` at the end of a step: forces are not recomputed
        until the next step; velocities are not remapped.
        """
        fy = factor_x if factor_y is None else factor_y
        for name, f in (("factor_x", factor_x), ("factor_y", fy)):
            if not (isinstance(f, (int, float)) and math.isfinite(f) and f > 0):
                raise fail(name, f, "the scale factor must be a positive number")
        new_box = self.box * np.array([factor_x, fy])
        if np.any(new_box < 2.0 * (2.0 * self.r_max + self.skin)):
            raise fail("box", tuple(new_box), "too small for the neighbor list (two interaction ranges)")
        self.positions[:, 0] *= factor_x
        self.positions[:, 1] *= fy
        self.box[:] = new_box

    @property
    def contacts(self) -> Contacts:
        """Touching pairs (i < j) with the force on i and the spring seen from i."""
        rows = np.repeat(np.arange(self.positions.shape[0]), np.diff(self._row_start))
        t = self._touch
        return Contacts(i=rows[t], j=self._partner[t], force=self._pair_force[t].copy(), spring=self._spring[t].copy())

    @property
    def packing(self) -> Packing:
        """The current state as a Packing (copies), contacts included."""
        meta = self._meta
        return Packing(box=tuple(self.box), positions=self.positions.copy(), radii=self.radii.copy(),
                       velocities=self.velocities.copy(), omegas=self.omegas.copy(), masses=self.masses.copy(),
                       inertia=self.inertia.copy(), ids=meta["ids"].copy(), contacts=self.contacts,
                       convention=meta["convention"], density=meta["density"], metadata=dict(meta["metadata"]))

    @property
    def pair_count(self) -> int:
        """Pairs in the neighbor list (within contact + skin)."""
        return int(self._partner.shape[0])

    def contact_summary(self) -> dict:
        """Pressure (contact virial, DESIGN.md §2.5), contact numbers and sliding contacts of the current state.

        Z = 2·contacts/N; ``z_mechanical`` excludes rattlers, removed iteratively: particles with
        fewer than 3 contacts (μ = 0) or 2 contacts (μ > 0) among the remaining ones.
        """
        min_contacts = 3 if self.model.mu == 0.0 else 2
        virial, contacts, sliding, kept, kept_contacts = engine.contact_statistics(
            self.positions, self.box, self._row_start, self._partner, self._col_start, self._col_pair,
            self._pair_force, self._touch, self.model.mu, min_contacts)
        n = self.positions.shape[0]
        return {"pressure": virial / (2.0 * self.box[0] * self.box[1]), "contacts": contacts,
                "z": 2.0 * contacts / n, "z_mechanical": 2.0 * kept_contacts / kept if kept else 0.0,
                "rattler_fraction": 1.0 - kept / n, "sliding_fraction": sliding / contacts if contacts else 0.0}

    @property
    def packing_fraction(self) -> float:
        return float(np.pi * np.sum(self.radii**2) / (self.box[0] * self.box[1]))

    def set_model(self, model: HertzMindlin, *, reset_springs: bool = False) -> None:
        """Switch the contact model between steps (e.g. friction on at jamming); optionally zero all springs."""
        if not isinstance(model, HertzMindlin):
            raise fail("model", type(model).__name__, "expected a jamstress.HertzMindlin")
        self.model = model
        if reset_springs:
            self._spring[:] = 0.0

    def kinetic_energy(self) -> float:
        """Σ ½ m v² + ½ I ω² (with this packing's inertia)."""
        return float(0.5 * np.sum(self.masses * np.sum(self.velocities**2, axis=1)) +
                     0.5 * np.sum(self.inertia * self.omegas**2))

    # ------------------------------------------------------------------ checkpoints
    def save(self, path, metadata: dict | None = None):
        """Write a checkpoint (state, history, forces, model, dt, step) atomically; ``load`` resumes bit-exactly."""
        from .h5 import save_simulation

        return save_simulation(path, self, metadata=metadata)

    @classmethod
    def load(cls, path, *, threads: int | None = None) -> "Simulation":
        """Resume from a checkpoint written by ``save``: the continued run equals an uninterrupted one bitwise."""
        from .h5 import load_simulation

        return load_simulation(path, threads=threads)

    # every array that the next step reads: a checkpoint stores them all, so a resumed run is bitwise identical
    ENGINE_STATE = ("positions", "velocities", "omegas", "forces", "torques", "box", "_pos_build", "_box_build",
                    "_row_start", "_partner", "_col_start", "_col_pair", "_spring", "_pair_force", "_pair_torque",
                    "_touch")

    def _engine_state(self) -> dict:
        return {name: getattr(self, name) for name in self.ENGINE_STATE}

    def _restore_engine_state(self, arrays: dict, step: int, rebuilds: int) -> None:
        for name in self.ENGINE_STATE:
            current = getattr(self, name)
            value = np.ascontiguousarray(arrays[name], dtype=current.dtype)
            if name in ("positions", "velocities", "omegas", "forces", "torques", "box") and value.shape != current.shape:
                raise fail(f"engine/{name}", f"shape {value.shape}", f"expected {current.shape}")
            setattr(self, name, value)
        self.step = int(step)
        self.rebuilds = int(rebuilds)
