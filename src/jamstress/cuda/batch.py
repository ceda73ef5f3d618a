"""Host side of the CUDA engine: ``DeviceBatch`` (B systems on one GPU) and ``compress_batch``.

Each system starts as a CPU ``Simulation`` (the LAMMPS-like setup: list build and a force call
without history increment, so the first neighbor list is the host's), is uploaded in the layout of
``kernels.py``, advanced on the device in chunks of steps (every later list is built on the device),
and downloaded back into the same ``Simulation`` (positions, velocities, forces,
the half pair list with its springs), so every CPU view (``packing``, ``contacts``,
``contact_summary``, ``save``) works on the result.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numba import config, cuda

from .. import backends, engine
from ..errors import JamstressError, fail
from ..geometry import minimum_image
from ..model import HertzMindlin
from ..packing import Packing
from ..protocols import (LOG_FIELDS, CompressSettings, CompressionResult, check_settings_on, compression_result,
                         jamming_record, protocol_summary, settings_from)
from ..simulation import Simulation
from . import kernels as K

PROTOCOL_CODE = {"frictional": K.PROTOCOL_FRICTIONAL,
                 "frictionless-until-jamming": K.PROTOCOL_FRICTIONLESS_UNTIL_JAMMING,
                 "agitated": K.PROTOCOL_AGITATED}
DEFAULT_CHUNK_STEPS = 2000
DEFAULT_KICK_CAPACITY = 16  # agitation kicks drawn ahead per system (one host round trip per 16 kicks)
DEFAULT_MARGIN = 4  # extra neighbor slots / cell slots on top of the measured need


def _full_rows(sim: Simulation):
    """The CPU half list as full sorted rows: counts (n,), partners (n, C), springs and pair forces seen from each row."""
    q = sim.engine_state.pairs
    n = q.row_start.shape[0] - 1
    rows = engine.pair_rows(q.row_start)
    src = np.concatenate([rows, q.partner])
    dst = np.concatenate([q.partner, rows])
    spring = np.concatenate([q.spring, -q.spring])
    pair_force = np.concatenate([q.pair_force, -q.pair_force])
    order = np.lexsort((dst, src))
    src, dst, spring, pair_force = src[order], dst[order], spring[order], pair_force[order]
    counts = np.bincount(src, minlength=n)
    slot = np.arange(src.shape[0]) - np.repeat(np.cumsum(counts) - counts, counts)
    return counts, src, dst, slot, spring, pair_force


def _cell_grid(box, cut):
    """Cells per axis for the initial box (the device uses at most these, fewer as the box shrinks)."""
    return max(1, int(box[0] / cut)), max(1, int(box[1] / cut))


def _cell_need(sim: Simulation, ncx: int, ncy: int) -> int:
    """Most particles in one cell for the current positions (neighbors._cells' formula)."""
    s = sim.engine_state
    if ncx < 3 or ncy < 3:
        return s.pos.shape[0]
    cx = np.minimum((s.pos[:, 0] / s.box[0] * ncx).astype(np.int64), ncx - 1)
    cy = np.minimum((s.pos[:, 1] / s.box[1] * ncy).astype(np.int64), ncy - 1)
    return int(np.bincount(cx + ncx * cy, minlength=ncx * ncy).max())


def _checked_list(items, name: str, cls, noun: str) -> list:
    """``items`` as a non-empty list of ``cls``; else a one-line error naming the entry."""
    items = list(items)
    if not items:
        raise fail(name, "empty list", f"a batch needs at least one {noun}")
    for k, item in enumerate(items):
        if not isinstance(item, cls):
            raise fail(f"{name}[{k}]", type(item).__name__, f"expected a jamstress.{cls.__name__}")
    return items


def _cooperative_blocks(args, wanted: int) -> int:
    """Blocks of the cooperative launch: the wanted number, capped by what fits on the device at once."""
    if config.ENABLE_CUDASIM:
        return 1  # the simulator runs cooperative grids of one block
    kernel = K.advance.compile(tuple(numba.typeof(a) for a in args))
    return max(1, min(wanted, kernel.max_cooperative_grid_blocks(K.BLOCK)))


class DeviceBatch:
    """B independent periodic systems advanced together on the GPU (FP64), one cooperative kernel per chunk.

    simulations   : CPU ``Simulation`` objects (their current state is uploaded; ``download`` writes back)
    slot_capacity : neighbor slots per particle to start with (at least the current need);
                    grown on overflow to the need + ``growth_margin``
    cell_capacity : particles per cell to start with (default: the current need + margin)
    log_capacity  : protocol log rows per system between two host reads
    kick_capacity : agitation kicks per system drawn ahead on the host (protocol "agitated")
    """

    def __init__(self, simulations, *, slot_capacity: int | None = None, cell_capacity: int | None = None,
                 growth_margin: int = DEFAULT_MARGIN, log_capacity: int = 256,
                 kick_capacity: int = DEFAULT_KICK_CAPACITY):
        sims = _checked_list(simulations, "simulations", Simulation, "system")
        for k, sim in enumerate(sims):
            if sim.walled:
                backends.get("cuda").require("walls", f"simulations[{k}].walled", True)
        for name, value in (("slot_capacity", slot_capacity), ("cell_capacity", cell_capacity)):
            if value is not None and not (isinstance(value, int) and value >= 1):
                raise fail(name, value, "must be a positive integer or None")
        if not (isinstance(growth_margin, int) and growth_margin >= 0):
            raise fail("growth_margin", growth_margin, "must be a non-negative integer")
        if not (isinstance(log_capacity, int) and log_capacity >= 2):
            raise fail("log_capacity", log_capacity, "must be an integer >= 2")
        if not (isinstance(kick_capacity, int) and kick_capacity >= 1):
            raise fail("kick_capacity", kick_capacity, "must be a positive integer")
        self.sims = sims
        self.kick_capacity = kick_capacity
        self._kick_rngs = {}  # system -> numpy Generator of its agitation kicks (protocol "agitated")
        self.growth_margin = growth_margin
        self.regrowths = 0
        self.logs = [[] for _ in sims]
        # for the logged packing fraction, summed in engine order as Simulation.packing_fraction sums
        self._disk_area = [np.pi * np.sum(sim.engine_state.radii**2) for sim in sims]
        counts = [sim.engine_state.pos.shape[0] for sim in sims]
        padded = [-(-n // K.BLOCK) * K.BLOCK for n in counts]
        self.first = np.concatenate([[0], np.cumsum(padded)]).astype(np.int64)
        self.counts = np.array(counts, np.int64)
        rows = [_full_rows(sim) for sim in sims]
        need_slots = max(1, max(int(r[0].max()) if r[0].size else 0 for r in rows))
        slots = max(need_slots + growth_margin if slot_capacity is None else slot_capacity, need_slots)
        grids = [_cell_grid(sim.box, 2.0 * sim.r_max + sim.skin) for sim in sims]
        need_cell = max(_cell_need(sim, *g) for sim, g in zip(sims, grids))
        cell_slots = need_cell + growth_margin if cell_capacity is None else cell_capacity
        self._upload(rows, slots, grids, cell_slots, log_capacity)

    # ------------------------------------------------------------------ layout
    def _upload(self, rows, slots, grids, cell_slots, log_capacity):
        npad = int(self.first[-1])
        nsys = len(self.sims)
        h = {
            "system": np.full(npad, -1, np.int32), "pos": np.zeros((npad, 2)), "vel": np.zeros((npad, 2)),
            "omega": np.zeros(npad), "force": np.zeros((npad, 2)), "torque": np.zeros(npad),
            "radius": np.ones(npad), "mass": np.ones(npad), "inertia": np.ones(npad), "kick_v": np.zeros(npad),
            "kick_w": np.zeros(npad), "pos_build": np.zeros((npad, 2)), "nbr": np.zeros((npad, slots), np.int32),
            "nbr_count": np.zeros(npad, np.int32), "spring": np.zeros((npad, slots, 2)),
            "pair_force": np.zeros((npad, slots, 2)),
        }
        sys_int = np.zeros((nsys, K.N_INT), np.int64)
        sys_real = np.zeros((nsys, K.N_REAL))
        cell_offset = np.concatenate([[0], np.cumsum([gx * gy for gx, gy in grids])]).astype(np.int64)
        for b, (sim, (count, src, dst, slot, spring, pair_force), (gx, gy)) in enumerate(zip(self.sims, rows, grids)):
            s = sim.engine_state  # engine order: the device sums in the CPU engine's order
            f, n = int(self.first[b]), s.pos.shape[0]
            sl = slice(f, f + n)
            h["system"][sl] = b
            for name, value in (("pos", s.pos), ("vel", s.vel), ("omega", s.omega), ("force", s.force),
                                ("torque", s.torque), ("radius", s.radii), ("mass", s.mass),
                                ("inertia", sim.engine_inertia), ("kick_v", s.kick_v), ("kick_w", s.kick_w),
                                ("pos_build", s.pos_build)):
                h[name][sl] = value
            h["nbr_count"][sl] = count
            h["nbr"][f + src, slot] = f + dst
            h["spring"][f + src, slot] = spring
            h["pair_force"][f + src, slot] = pair_force
            sys_int[b, [K.I_FIRST, K.I_COUNT, K.I_CELL_ALLOC_X, K.I_CELL_ALLOC_Y, K.I_CELL_OFFSET, K.I_LEVER,
                        K.I_DAMPING]] = f, n, gx, gy, cell_offset[b], sim.model.lever_arm_code, sim.model.kernel_damping()[2]
            self._set_model(sys_real, b, sim.model, sim.dt)
            sys_real[b, [K.R_BOX_X, K.R_BOX_Y]] = s.box
            sys_real[b, [K.R_BUILD_X, K.R_BUILD_Y]] = s.box_build
            sys_real[b, K.R_SKIN] = sim.skin
            sys_real[b, K.R_RMAX] = sim.r_max
        self._start = [(sim.step, sim.rebuilds) for sim in self.sims]
        cell_system = np.repeat(np.arange(nsys, dtype=np.int32), np.diff(cell_offset))
        self.d = {name: cuda.to_device(value) for name, value in h.items()}
        self.d["new_nbr"] = cuda.device_array((npad, slots), np.int32)
        self.d["new_spring"] = cuda.device_array((npad, slots, 2))
        self.d["touching"] = cuda.to_device(np.zeros((npad, slots), np.int8))
        self.d["cell_count"] = cuda.to_device(np.zeros(int(cell_offset[-1]), np.int32))
        self.d["cell_members"] = cuda.device_array((int(cell_offset[-1]), cell_slots), np.int32)
        self.d["cell_system"] = cuda.to_device(cell_system)
        self.d["part"] = cuda.to_device(np.zeros((npad, K.N_Q)))
        self.d["partial"] = cuda.to_device(np.zeros((npad // K.BLOCK, K.N_Q)))
        self.d["log"] = cuda.to_device(np.zeros((nsys, log_capacity, K.N_LOG)))
        self.d["status"] = cuda.to_device(np.zeros(K.N_STATUS, np.int64))
        self.d["sys_int"] = cuda.to_device(sys_int)
        self.d["sys_real"] = cuda.to_device(sys_real)
        self._allocate_protocol_arrays(agitated=False, settling=False)

    def _allocate_protocol_arrays(self, agitated: bool, settling: bool) -> None:
        """The agitation kick ring and the overshoot snapshot, full size only when some system needs them."""
        npad, slots = self.d["nbr"].shape
        self.d["kick_noise"] = cuda.to_device(np.zeros((npad, self.kick_capacity, 2) if agitated else (1, 1, 2)))
        shape = (npad, slots) if settling else (1, 1)
        self.d["snap_particle"] = cuda.device_array((shape[0], K.N_SNAP))
        self.d["snap_nbr"] = cuda.device_array(shape, np.int32)
        self.d["snap_pair"] = cuda.device_array(shape + (4,))

    @staticmethod
    def _set_model(sys_real, b, model: HertzMindlin, dt: float):
        damp_n, damp_t, _ = model.kernel_damping()
        sys_real[b, [K.R_KN, K.R_KT, K.R_DAMP_N, K.R_DAMP_T, K.R_MU, K.R_DT]] = \
            model.kn, model.effective_kt, damp_n, damp_t, model.mu, dt

    @property
    def slot_capacity(self) -> int:
        """Neighbor slots per particle now allocated."""
        return int(self.d["nbr"].shape[1])

    @property
    def cell_capacity(self) -> int:
        return int(self.d["cell_members"].shape[1])

    def _kernel_args(self):
        """The device arrays of ``advance`` after its two scalars, in the order of kernels.ADVANCE_ARGS."""
        return [self.d[name] for name, _, _ in K.ADVANCE_ARGS[2:]]

    def _grow(self, need_slots: int, need_cell: int) -> None:
        """Reallocate neighbor slots (keeping the rows) and/or cell slots after an overflow flagged on the device."""
        if need_slots > self.slot_capacity:
            slots = need_slots + self.growth_margin
            grown = [("nbr", np.int32), ("spring", np.float64), ("pair_force", np.float64), ("touching", np.int8)]
            if self.d["snap_nbr"].shape[0] > 1:  # the overshoot snapshot of settling systems grows with them
                grown += [("snap_nbr", np.int32), ("snap_pair", np.float64)]
            for name, dtype in grown:
                old = self.d[name].copy_to_host()
                new = np.zeros((old.shape[0], slots) + old.shape[2:], dtype)
                new[:, :old.shape[1]] = old
                self.d[name] = cuda.to_device(new)
            npad = self.d["nbr"].shape[0]
            self.d["new_nbr"] = cuda.device_array((npad, slots), np.int32)
            self.d["new_spring"] = cuda.device_array((npad, slots, 2))
        if need_cell > self.cell_capacity:
            self.d["cell_members"] = cuda.device_array((self.d["cell_count"].shape[0], need_cell + self.growth_margin),
                                                       np.int32)
        self.regrowths += 1

    # ------------------------------------------------------------------ running
    def _advance(self, chunk_steps: int, progress=None, max_seconds: float | None = None) -> None:
        """Launch chunks until no system runs (or ``max_seconds`` have passed: then the systems stay mid-run);
        drain logs, grow on overflow (then redo the interrupted rebuild)."""
        if not (isinstance(chunk_steps, int) and chunk_steps >= 1):
            raise fail("chunk_steps", chunk_steps, "must be a positive integer")
        t0 = time.perf_counter()
        args = self._kernel_args()
        blocks = _cooperative_blocks([np.int64(0), np.int64(0)] + args, self.d["system"].shape[0] // K.BLOCK)
        resume = 0
        while True:
            K.advance[blocks, K.BLOCK](chunk_steps, resume, *args)
            status = self.d["status"].copy_to_host()
            self._drain_logs(progress)
            resume = 0
            if status[K.S_OVERFLOW]:
                self._grow(int(status[K.S_NEED_SLOTS]), int(status[K.S_NEED_CELL]))
                args = self._kernel_args()
                resume = 1
            if status[K.S_NEED_KICKS]:
                sys_int = self.d["sys_int"].copy_to_host()
                self._draw_kicks(sys_int)
                self.d["sys_int"].copy_to_device(sys_int)
            if status[K.S_OVERFLOW] or status[K.S_LOG_FULL] or status[K.S_NEED_KICKS]:
                status[[K.S_OVERFLOW, K.S_NEED_SLOTS, K.S_NEED_CELL, K.S_LOG_FULL, K.S_NEED_KICKS]] = 0
                self.d["status"].copy_to_device(status)
            if resume:  # the interrupted rebuild is redone before anything else
                continue
            # the time is checked after every launch, also those that ended because a log was full
            if status[K.S_ACTIVE] == 0 or (max_seconds is not None and time.perf_counter() - t0 >= max_seconds):
                return

    def _draw_kicks(self, sys_int) -> None:
        """Refill the kick ring of every agitated system that has used all its kicks: the next
        ``kick_capacity`` kicks, each ``rng.standard_normal((n, 2))`` as protocols.Compressor draws them (one row per
        particle of the packing given), put in the engine's order of the device arrays."""
        for b, rng in self._kick_rngs.items():
            first, ready = int(sys_int[b, K.I_KICKS]), int(sys_int[b, K.I_KICKS_READY])
            if first < ready:
                continue
            f, n = int(self.first[b]), int(self.counts[b])
            order = self.sims[b].engine_order
            ring = np.zeros((n, self.kick_capacity, 2))
            for k in range(first, first + self.kick_capacity):
                ring[:, k % self.kick_capacity] = rng.standard_normal((n, 2))[order]
            self.d["kick_noise"][f:f + n].copy_to_device(ring)
            sys_int[b, K.I_KICKS_READY] = first + self.kick_capacity

    def _drain_logs(self, progress) -> None:
        """The rows logged since the last drain, all systems in one copy, into ``self.logs``; counts reset."""
        sys_int = self.d["sys_int"].copy_to_host()
        filled = sys_int[:, K.I_LOG_COUNT]
        if not filled.any():
            return
        log = self.d["log"][:, :int(filled.max())].copy_to_host()
        for b in np.nonzero(filled)[0]:
            for row in log[b, :filled[b]]:
                entry = self._log_entry(b, row)
                self.logs[b].append(entry)
                if progress is not None:
                    progress(int(b), entry)
        sys_int[:, K.I_LOG_COUNT] = 0
        self.d["sys_int"].copy_to_device(sys_int)

    def _log_entry(self, b: int, row: np.ndarray) -> dict:
        """One protocols.LOG_FIELDS row from the device's raw numbers (the CPU formulas of Simulation.contact_summary)."""
        n = self.sims[b].engine_state.pos.shape[0]
        bx, by = float(row[K.L_BOX_X]), float(row[K.L_BOX_Y])
        contacts, kept = int(row[K.L_CONTACTS]), int(row[K.L_KEPT])
        kept_contacts = int(row[K.L_LINKS]) // 2
        return {"cycle": int(row[K.L_CYCLE]), "md_steps": int(row[K.L_MD_STEPS]),
                "packing_fraction": float(self._disk_area[b] / (bx * by)),
                "pressure": float(row[K.L_VIRIAL] / (2.0 * bx * by)), "z": 2.0 * contacts / n,
                "z_mechanical": 2.0 * kept_contacts / kept if kept else 0.0, "rattler_fraction": 1.0 - kept / n,
                "sliding_fraction": int(row[K.L_SLIDING]) / contacts if contacts else 0.0,
                "kinetic_energy": float(row[K.L_KE]), "max_force": float(np.sqrt(row[K.L_MAXF2])),
                "max_torque": float(row[K.L_MAXT]), "converged": bool(row[K.L_CONVERGED]),
                "jammed": bool(row[K.L_JAMMED])}

    def _start_phase(self, setup) -> None:
        """Set every system's phase and parameters on the host copy of the per-system tables (``setup(b, sys_int, sys_real)``)."""
        sys_int = self.d["sys_int"].copy_to_host()
        sys_real = self.d["sys_real"].copy_to_host()
        for b in range(len(self.sims)):
            sys_int[b, [K.I_STEPS, K.I_CYCLE, K.I_JAMMED, K.I_SETTLE_MODE, K.I_SETTLE_ITER, K.I_FAIL, K.I_KICK_DUE,
                        K.I_KICKS, K.I_KICKS_READY]] = 0
            setup(b, sys_int, sys_real)
        self.d["sys_int"].copy_to_device(sys_int)
        self.d["sys_real"].copy_to_device(sys_real)
        status = np.zeros(K.N_STATUS, np.int64)
        status[K.S_ACTIVE] = len(self.sims)
        self.d["status"].copy_to_device(status)

    def run(self, n_steps: int, *, force_tol: float | None = None, chunk_steps: int = DEFAULT_CHUNK_STEPS) -> list[int]:
        """``Simulation.run`` for every system: n_steps MD steps, or fewer once max|F|, max|τ| < force_tol.
        Returns the steps done per system (call ``download`` to see the state on the host)."""
        if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 1):
            raise fail("n_steps", n_steps, "must be a positive integer")
        tol = 0.0 if force_tol is None else float(force_tol)
        if not (math.isfinite(tol) and tol >= 0):
            raise fail("force_tol", force_tol, "must be a non-negative number")

        def setup(b, sys_int, sys_real):
            sys_int[b, K.I_PHASE] = K.PH_MD
            sys_int[b, K.I_TARGET] = int(n_steps)
            sys_real[b, K.R_FORCE_TOL] = tol

        self._start_phase(setup)
        self._advance(chunk_steps)
        return [int(s) for s in self.d["sys_int"].copy_to_host()[:, K.I_STEPS]]

    def compress(self, settings: list[CompressSettings], models: list[HertzMindlin], *,
                 chunk_steps: int = DEFAULT_CHUNK_STEPS, progress=None, max_seconds: float | None = None) -> None:
        """The protocol of protocols.Compressor for every system (its own settings and target model) until done
        (or until ``max_seconds``, for timing). Per-cycle logs land in ``self.logs``; ``progress(system, row)``
        is called for each row."""
        if max_seconds is not None and not (isinstance(max_seconds, (int, float)) and max_seconds >= 0):
            raise fail("max_seconds", max_seconds, "must be a non-negative number of seconds or None")
        self._allocate_protocol_arrays(agitated=any(s.protocol == "agitated" for s in settings),
                                       settling=any(s.settle for s in settings))
        self._kick_rngs = {b: np.random.default_rng(s.seed) for b, s in enumerate(settings) if s.protocol == "agitated"}

        def setup(b, sys_int, sys_real):
            s, model = settings[b], models[b]
            sys_int[b, K.I_PHASE] = K.PH_CYCLE_STEP
            sys_int[b, [K.I_RELAX_CAP, K.I_FINAL_CAP]] = s.max_relax_steps, s.final_relax_steps or s.max_relax_steps
            sys_int[b, K.I_JAM_NEEDS_RELAXED] = int(s.jamming_requires_relaxed)
            sys_int[b, K.I_MAX_CYCLES] = s.max_cycles
            sys_int[b, K.I_SETTLE_ENABLED] = int(s.settle)
            sys_int[b, K.I_PROTOCOL] = PROTOCOL_CODE[s.protocol]
            sys_real[b, [K.R_FORCE_TOL, K.R_TARGET_P, K.R_STRAIN_STEP, K.R_JAM_P, K.R_P_TOL, K.R_MU_TARGET,
                         K.R_FACTOR, K.R_BELOW_P]] = (s.force_tol, s.target_pressure, s.strain_step, s.jamming_pressure,
                                                     s.pressure_tolerance, model.mu, 1.0 - s.strain_step,
                                                     0.0)  # the start counts as unstressed (protocols.Compressor._settle)
            sys_int[b, K.I_KICK_EVERY] = s.agitation_every
            sys_int[b, K.I_KICK_DUE] = int(s.protocol == "agitated")  # cycle 0 starts with a kick
            sys_real[b, K.R_KICK_AMP] = s.agitation_amplitude

        self._start_phase(setup)
        sys_int = self.d["sys_int"].copy_to_host()
        self._draw_kicks(sys_int)
        self.d["sys_int"].copy_to_device(sys_int)
        self._advance(chunk_steps, progress, max_seconds)

    def failures(self) -> list[tuple[int, int]]:
        """(system, fail code) of every system that stopped with an error (kernels.FAIL_*)."""
        sys_int = self.d["sys_int"].copy_to_host()
        return [(b, int(sys_int[b, K.I_FAIL])) for b in range(len(self.sims)) if sys_int[b, K.I_PHASE] == K.PH_FAILED]

    def download(self) -> None:
        """Write every system's device state back into its Simulation (the CPU half list rebuilt from the rows)."""
        h = {name: self.d[name].copy_to_host() for name in
             ("pos", "vel", "omega", "force", "torque", "pos_build", "nbr", "nbr_count", "spring", "pair_force",
              "sys_int", "sys_real")}
        sys_int, sys_real = h["sys_int"], h["sys_real"]
        for b, sim in enumerate(self.sims):
            old = sim.engine_state
            f, n = int(self.first[b]), old.pos.shape[0]
            sl = slice(f, f + n)
            arrays = {name: np.ascontiguousarray(h[name][sl]) for name in ("pos", "vel", "omega", "force", "torque",
                                                                          "pos_build")}
            box = sys_real[b, [K.R_BOX_X, K.R_BOX_Y]].copy()
            partners = h["nbr"][sl].astype(np.int64) - f
            filled = np.arange(partners.shape[1])[None, :] < h["nbr_count"][sl][:, None]
            upper = filled & (partners > np.arange(n)[:, None])
            row_start = np.concatenate([[0], np.cumsum(upper.sum(axis=1))]).astype(np.int64)
            partner = np.ascontiguousarray(partners[upper])
            pair_force = np.ascontiguousarray(h["pair_force"][sl][upper])
            col_start, col_pair = engine.transpose_pairs(row_start, partner)
            touch = _touching(arrays["pos"], old.radii, box, row_start, partner)
            pairs = engine.PairList(row_start, partner, col_start, col_pair, np.ascontiguousarray(h["spring"][sl][upper]),
                                    pair_force, np.zeros_like(pair_force),  # the threaded CPU gather's scratch
                                    touch)
            mu = float(sys_real[b, K.R_MU])
            if mu != sim.model.mu:
                sim.model = sim.model.with_mu(mu)
            step0, rebuilds0 = self._start[b]
            sim.write_engine_state(old._replace(**arrays, box=box, box_build=sys_real[b, [K.R_BUILD_X, K.R_BUILD_Y]].copy(),
                                                pairs=pairs),
                                   steps=step0 + int(sys_int[b, K.I_MD_STEPS]) - sim.step,
                                   rebuilds=rebuilds0 + int(sys_int[b, K.I_REBUILDS]) - sim.rebuilds)


def _touching(pos, radii, box, row_start, partner) -> np.ndarray:
    """Touch flag of each listed pair at the positions ``pos`` (the contact law's own test)."""
    rows = engine.pair_rows(row_start)
    d = minimum_image(pos[rows] - pos[partner], box)
    radsum = radii[rows] + radii[partner]
    return d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] < radsum * radsum


def run_simulation(sim: Simulation, n_steps: int, force_tol: float) -> int:
    """``Simulation.run`` on the device (backend "cuda"): upload, run, download. Returns the steps done."""
    batch = DeviceBatch([sim])
    done = batch.run(n_steps, force_tol=force_tol if force_tol > 0 else None)[0]
    batch.download()
    return done


FAIL_TEXT = {K.FAIL_BOX: "the strain step makes the box smaller than two interaction ranges of the neighbor list",
             K.FAIL_MAX_CYCLES: "max_cycles reached before the target pressure; raise max_cycles or check the model"}


def compress_batch(packings, model, settings_list, *, chunk_steps: int = DEFAULT_CHUNK_STEPS, progress=None,
                   max_seconds: float | None = None, **batch_options) -> list[CompressionResult | None]:
    """``protocols.compress`` for B packings at once on the GPU, each with its own settings.

    packings      : list of periodic Packing
    model         : one HertzMindlin for all, or a list (one per packing): the target model
    settings_list : list of CompressSettings or dicts of compress settings, one per packing
    progress      : optional ``progress(system, row)`` with each per-cycle log row
    max_seconds   : stop launching after this long (checked after each chunk); no checkpoints on this backend,
                    so the systems still running then are given up
    batch_options : DeviceBatch's slot_capacity, cell_capacity, growth_margin, log_capacity, kick_capacity
    Returns one CompressionResult per packing (same log fields and summary as the CPU engine); None for a
    system that ``max_seconds`` stopped before the end.
    """
    packings = _checked_list(packings, "packings", Packing, "packing")
    models = list(model) if isinstance(model, (list, tuple)) else [model] * len(packings)
    if len(models) != len(packings):
        raise fail("model", f"{len(models)} models", f"expected one per packing ({len(packings)})")
    models = _checked_list(models, "model", HertzMindlin, "model")
    settings = [s if isinstance(s, CompressSettings) else settings_from(**dict(s)) for s in settings_list]
    if len(settings) != len(packings):
        raise fail("settings_list", f"{len(settings)} entries", f"expected one per packing ({len(packings)})")
    t0 = time.perf_counter()
    sims = []
    for k, s in enumerate(settings):
        check_settings_on("cuda", s, f"settings_list[{k}]")
    for k, p in enumerate(packings):
        if not p.periodic:  # before any Simulation is built
            backends.get("cuda").require("walls", f"packings[{k}].periodic", False)
    for p, m, s in zip(packings, models, settings):
        start = m.with_mu(0.0) if s.protocol == "frictionless-until-jamming" else m
        sims.append(Simulation(p, start, s.dt, skin=s.skin))
    batch = DeviceBatch(sims, **batch_options)
    batch.compress(settings, models, chunk_steps=chunk_steps, progress=progress, max_seconds=max_seconds)
    batch.download()
    for b, code in batch.failures():
        raise JamstressError(f"system {b}: {FAIL_TEXT[code]}")
    elapsed = time.perf_counter() - t0
    sys_int = batch.d["sys_int"].copy_to_host()
    return [_result(batch, b, models[b], settings[b], sys_int[b], elapsed) if sys_int[b, K.I_PHASE] == K.PH_DONE
            else None for b in range(len(sims))]


def _result(batch: DeviceBatch, b: int, model: HertzMindlin, settings: CompressSettings, state, elapsed: float):
    """A CompressionResult from the device log, with the CPU's summary function (protocols.protocol_summary)."""
    sim = batch.sims[b]
    log = {name: [row[name] for row in batch.logs[b]] for name in LOG_FIELDS}
    jam_rows = [row for row in batch.logs[b] if row["jammed"]]
    summary = protocol_summary(settings, log, cycles=int(state[K.I_CYCLE]), settle_iterations=int(state[K.I_SETTLE_ITER]),
                               wall_time_s=elapsed, jamming=jamming_record(jam_rows[0]) if jam_rows else {},
                               velocities=sim.velocities, omegas=sim.omegas)
    return compression_result(sim.packing, model, settings, log, summary)
