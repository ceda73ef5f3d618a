"""The protocol cycle of ``protocols.Compressor`` with LAMMPS doing the MD (one copy per MPI rank).

Every rank runs this same Python code on its own LAMMPS instance (``MPI_COMM_WORLD``); the
library calls it uses are collective and return the same numbers on every rank (``gather_atoms``,
global computes), so every rank takes the same decisions without mpi4py. Rank 0 writes the files.

One cycle, as in protocols.py: ``run 1 pre no post no`` with ``fix deform … variable … remap x``
(the strain step at the end of that step), then ``run max_relax_steps pre no post no`` ended by
``fix halt`` on the first step after which every |F_i|² < force_tol² and |τ_i| < force_tol (a
per-atom variable reduced by ``compute reduce max``). ``pre no`` keeps one continuous trajectory
(forces and tangential history carried over, tests/lammps_runner.py). After each relaxation the
state is gathered: max |F|, |τ|, kinetic energy from LAMMPS' arrays; pressure, Z, Z_mech and
rattlers by jamstress from the positions and the half-step velocities that LAMMPS' last force
evaluation used (v − dt/2 F/m), so the same contact virial as the numba engine's; the sliding
fraction from LAMMPS' own tangential forces (``compute pair/local``; none under pair granular, whose
``single()`` would rewrite the history it reads: ``_sliding_and_due``).

Hand-overs (LAMMPS needs a setup after each: a force evaluation with full-step velocities and no
history increment). Checkpoints (at cycle ends, every ``checkpoint_interval`` seconds by rank 0's
clock, agreed by all ranks) hold LAMMPS restart files, which keep the tangential history; writing
one does not change the trajectory (measured). Resuming reads it and needs a setup, so a resumed run
is not bitwise the uninterrupted one; moreover, LAMMPS 2025.7.22 read back from the same restart file
gave one of two different force sets at the second step after the next box change in fresh
instances (measured, 3 of 8; cause not found), so resumed runs agree with the uninterrupted one
statistically, not step for step (tests/test_lammps_backend.py states the tolerance). The friction
switch (frictionless-until-jamming) replaces the pair style (``pair_style none``, then μ): LAMMPS
starts a new, zero history. The final state is handed to jamstress with its springs: after a setup
(``run 0``, every velocity full-step), the springs are solved from LAMMPS' tangential forces
(``compute pair/local p1 p2``, inverted by ``contact_law.spring_from_force`` for either damping family),
and the final packing's contact forces are recomputed from them by jamstress (equal to LAMMPS' to rounding).
"""

from __future__ import annotations

import ctypes
import json
import signal
import math
import time
import warnings
from pathlib import Path

import numpy as np

from .. import backends, interrupts
from ..contact_law import LEVER_LAMMPS, spring_from_force
from ..errors import JamstressError, fail
from ..h5 import atomic_h5, open_jamstress
from ..model import HertzMindlin
from ..packing import Contacts, Packing
from ..io.lammps import read_dump_frames, write_lammps_data
from ..protocols import LOG_FIELDS, CompressionResult, CompressSettings, check_settings_on, progress_row, write_log
from ..simulation import Simulation
from .library import open_lammps

CHECKPOINT_KIND = "lammps_checkpoint"


# defined after the pair style: LAMMPS wants the history fix of a pair style before fix deform
FIXES_AFTER_PAIR = ("fix deform all deform 1 x variable v_dlx v_zero y variable v_dly v_zero remap x",
                    "fix halt all halt 1 v_relaxed > 0.5 error continue")


def check_inputs(packing: Packing, model: HertzMindlin, settings: CompressSettings) -> None:
    """One-line errors for what the LAMMPS backend cannot run: the registry's (lever arms, capabilities),
    then the packing's."""
    lammps = backends.get("lammps")
    lammps.require_lever_arm(model.lever_arm)
    check_settings_on("lammps", settings)
    if packing is None:
        return
    if not packing.periodic:
        raise fail("packing.periodic", False, "the lammps backend simulates periodic packings only")
    if packing.convention != "disk":
        raise fail("packing.convention", packing.convention, 'the lammps backend runs fix nve/sphere disc: "disk" only')
    expected = packing.density * np.pi * packing.radii**2
    if not np.allclose(packing.masses, expected, rtol=1e-14, atol=0):
        raise fail("packing.masses", packing.masses[:3], "the lammps backend needs m = density π r² (set density/disc)")
    if len(packing.contacts) and np.any(packing.contacts.spring != 0.0):
        raise fail("packing.contacts.spring", "non-zero", "LAMMPS reads tangential history only from its own restart "
                   "files: start from zero springs, or resume a lammps checkpoint")


def _r(x: float) -> str:
    return repr(float(x))


class LammpsCompressor:
    """``protocols.Compressor`` on LAMMPS (module docstring); run the same way on every MPI rank."""

    def __init__(self, packing: Packing | None, model: HertzMindlin, settings: CompressSettings, *, workdir,
                 checkpoint=None, checkpoint_interval: float = 300.0, progress=None):
        check_inputs(packing, model, settings)
        self.model, self.settings = model, settings
        self.workdir = Path(workdir)
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.checkpoint_interval = float(checkpoint_interval)
        self.progress = progress
        self.rng = np.random.default_rng(settings.seed)
        self.jammed, self.jamming = False, {}
        self.cycle, self.phase, self.settle_iterations, self.elapsed = 0, "compress", 0, 0.0
        self.log = {name: [] for name in LOG_FIELDS}
        self.mu = 0.0 if settings.protocol == "frictionless-until-jamming" else model.mu
        self.lmp = open_lammps()
        self.rank = self.lmp.extract_setting("world_rank")
        self._t_saved = time.perf_counter()
        if packing is not None:
            self.ids = packing.ids.copy()
            self.radii = packing.radii.copy()
            self.meta = dict(density=packing.density, metadata=dict(packing.metadata))
            self.skin = settings.skin or 0.3 * float(self.radii.min())
            self.box = np.array(packing.box, dtype=np.float64)  # jamstress' box lengths (the same products as numba)
            self._start(packing)

    # ------------------------------------------------------------------ LAMMPS set-up
    def _path(self, name: str) -> str:
        return str(self.workdir / name)

    def _start(self, packing: Packing) -> None:
        data = self._path("start.data")
        if self.rank == 0:  # LAMMPS ids 1..N in packing order: the gathered arrays come back in that order
            write_lammps_data(packing.replace(ids=np.arange(1, packing.n + 1)), data)
        self.lmp.commands_list(["units lj", "atom_style sphere", "dimension 2", "boundary p p p",
                                "comm_modify vel yes", f"read_data {data}",
                                f"set type * density/disc {_r(packing.density)}",
                                "fix js all property/atom d_jsa d_jsb ghost no"])
        self._pair()
        self._define()
        self.lmp.command("run 0 post no")
        self._after_init()
        self.masses = self._gather("rmass")

    def _pair(self) -> None:
        m = self.model.with_mu(self.mu)
        self.lmp.commands_list(m.lammps_pair_commands())

    def _define(self) -> None:
        """Everything a restart file does not keep: integrator, deform, halt, computes, neighbor settings."""
        tol = self.settings.force_tol
        self.l0 = self._lammps_box()
        self.lmp.commands_list([
            f"neighbor {_r(self.skin)} bin", "neigh_modify delay 0 every 1 check yes", f"timestep {_r(self.settings.dt)}",
            "fix nve all nve/sphere disc", "fix 2d all enforce2d",
            "variable dlx internal 0.0", "variable dly internal 0.0", "variable zero equal 0.0",
            "variable f2 atom fx*fx+fy*fy", "compute tq all property/atom tqz", "variable t1 atom abs(c_tq)",
            "compute fmax all reduce max v_f2 v_t1",
            f"variable relaxed equal (c_fmax[1]<{_r(tol * tol)})&&(c_fmax[2]<{_r(tol)})", *FIXES_AFTER_PAIR,
            "compute pl all pair/local dist force p1 p2 p4", "compute pp all property/local patom1 patom2",
            "variable jsa atom d_jsa", "variable jsb atom d_jsb", "compute jsred all reduce sum v_jsa v_jsb",
            "thermo 0"])
        self._set_deform()

    def _lammps_box(self) -> np.ndarray:
        lo, hi = self.lmp.extract_box()[:2]
        return np.array([hi[0] - lo[0], hi[1] - lo[1]])

    def _after_init(self) -> None:
        """LAMMPS' init (run 0, write_restart) makes fix deform take the box of that moment as its start."""
        self.l0 = self._lammps_box()
        self._set_deform()

    def _set_deform(self) -> None:
        """fix deform's box lengths are its start lengths plus v_dlx, v_dly: make them jamstress' box."""
        self.lmp.set_internal_variable("dlx", float(self.box[0] - self.l0[0]))
        self.lmp.set_internal_variable("dly", float(self.box[1] - self.l0[1]))

    def _gather(self, name: str, columns: int | None = None) -> np.ndarray:
        """A per-atom array in id order (collective; the same on every rank)."""
        ncol = {"x": 3, "v": 3, "f": 3, "omega": 3, "torque": 3}.get(name, 1)
        flat = np.array(self.lmp.gather_atoms(name, 1, ncol), dtype=np.float64)
        arr = flat.reshape(-1, ncol) if ncol > 1 else flat
        return arr if columns is None else arr[:, columns]

    def _allreduce_sum(self, a: float, b: float) -> tuple[float, float]:
        """Σ over ranks of (a, b), through a per-atom property and compute reduce (any MPI, no mpi4py)."""
        from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR

        nlocal = self.lmp.extract_global("nlocal")
        for name, value in (("d_jsa", a), ("d_jsb", b)):
            arr = self.lmp.numpy.extract_atom(name)
            if arr is not None and nlocal:
                arr[:nlocal] = 0.0
                arr[0] = value
        out = self.lmp.numpy.extract_compute("jsred", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)
        return float(out[0]), float(out[1])

    def _run(self, n: int) -> int:
        step0 = self.lmp.extract_global("ntimestep")
        self.lmp.command(f"run {int(n)} pre no post no")
        return int(self.lmp.extract_global("ntimestep") - step0)

    # ------------------------------------------------------------------ hand-overs
    def _write_restart(self, name: str) -> Path:
        path = self.workdir / name
        self.lmp.command(f"write_restart {path}")
        self._after_init()
        return path

    def _read_restart(self, path) -> None:
        """A new LAMMPS instance from a restart file (history included), then a setup (``run 0``)."""
        self.lmp.close()
        self.lmp = open_lammps()
        self.lmp.commands_list([f"read_restart {path}", "comm_modify vel yes",
                                "fix js all property/atom d_jsa d_jsb ghost no"])
        self._define()
        self.lmp.command("run 0 post no")
        self._after_init()

    def _switch_friction(self) -> None:
        """μ restored with every spring zero: a new pair style has a new, empty history."""
        self.mu = self.model.mu
        self.lmp.commands_list(["pair_style none", "unfix deform", "unfix halt"])
        self._pair()
        self.lmp.commands_list([*FIXES_AFTER_PAIR, "run 0 post no"])
        self._after_init()

    # ------------------------------------------------------------------ checkpoints
    def _state(self) -> dict:
        return {"cycle": self.cycle, "phase": self.phase, "jammed": self.jammed, "jamming": self.jamming,
                "settle_iterations": self.settle_iterations, "elapsed": self.elapsed, "mu": self.mu,
                "rng": self.rng.bit_generator.state, "box": self.box.tolist(), "skin": self.skin,
                "ids": self.ids.tolist(), "radii": self.radii.tolist(), "masses": self.masses.tolist(),
                "meta": self.meta}

    def save_checkpoint(self, restart: Path) -> None:
        """Protocol state, log and the LAMMPS restart file's bytes in one HDF5 file (atomic; rank 0)."""
        now = time.perf_counter()
        self.elapsed += now - self._t_saved
        self._t_saved = now
        if self.rank != 0:
            return
        with atomic_h5(self.checkpoint) as f:
            f.attrs["kind"] = CHECKPOINT_KIND
            g = f.create_group("protocol")
            g.attrs["settings"] = self.settings.model_dump_json()
            g.attrs["target_model"] = json.dumps(self.model.to_dict())
            g.attrs["state"] = json.dumps(self._state())
            write_log(f, self.log)
            f.create_dataset("lammps_restart", data=np.frombuffer(Path(restart).read_bytes(), dtype=np.uint8))

    @classmethod
    def resume(cls, checkpoint, *, workdir, checkpoint_interval: float = 300.0, progress=None) -> "LammpsCompressor":
        checkpoint = Path(checkpoint)
        with open_jamstress(checkpoint, CHECKPOINT_KIND) as f:
            g = f["protocol"]
            settings = CompressSettings.model_validate_json(g.attrs["settings"])
            model = HertzMindlin.from_dict(json.loads(g.attrs["target_model"]))
            state = json.loads(g.attrs["state"])
            log = {name: list(f["compression_log"][name][()]) for name in LOG_FIELDS}
            restart = f["lammps_restart"][()].tobytes()
        self = cls(None, model, settings, workdir=workdir, checkpoint=checkpoint,
                   checkpoint_interval=checkpoint_interval, progress=progress)
        self.cycle, self.phase, self.jammed, self.jamming = state["cycle"], state["phase"], state["jammed"], state["jamming"]
        self.settle_iterations, self.elapsed, self.mu = state["settle_iterations"], state["elapsed"], state["mu"]
        self.rng.bit_generator.state = state["rng"]
        self.box, self.skin = np.array(state["box"]), state["skin"]
        self.ids, self.radii, self.masses = np.array(state["ids"]), np.array(state["radii"]), np.array(state["masses"])
        self.meta, self.log = state["meta"], log
        path = self.workdir / "resume.restart"
        if self.rank == 0:  # read_restart reads on rank 0 only
            path.write_bytes(restart)
        self._read_restart(path)
        return self

    # ------------------------------------------------------------------ the cycles (protocols.Compressor's)
    def _relax(self, cap: int | None = None) -> tuple[int, bool]:
        steps = self._run(cap or self.settings.max_relax_steps)
        f, t = self._gather("f", slice(0, 2)), self._gather("torque", 2)
        tol = self.settings.force_tol
        return steps, bool(np.abs(t).max() < tol and np.sum(f**2, axis=1).max() < tol**2)

    def _snapshot(self) -> dict:
        lo = np.array(self.lmp.extract_box()[0][:2])
        box = self._lammps_box()
        x = self._gather("x", slice(0, 2)) - lo
        return {"box": box, "x": np.mod(x, box), "v": self._gather("v", slice(0, 2)), "w": self._gather("omega", 2),
                "f": self._gather("f", slice(0, 2)), "t": self._gather("torque", 2)}

    def _packing(self, s: dict, velocities, omegas, contacts=None) -> Packing:
        return Packing(box=tuple(s["box"]), positions=s["x"], radii=self.radii, velocities=velocities, omegas=omegas,
                       masses=self.masses, ids=self.ids, contacts=contacts, density=self.meta["density"],
                       metadata=dict(self.meta["metadata"]))

    def _sliding_and_due(self) -> tuple[int | None, bool]:
        """Contacts whose tangential force is at the Coulomb bound (|F_t| ≥ μ|F_n|(1 − 1e-9)), summed over
        ranks, and whether rank 0's clock says a checkpoint is due (one reduction: every rank agrees).

        None under pair granular: its ``single()``, which ``compute pair/local`` calls, rewrites the history of
        every sliding contact from the current (full-step) velocities (measured with LAMMPS 2025.7.22: the
        trajectory left the numba engine's at 2e-6 in the cycle after the first count), so LAMMPS' own
        diagnostic would change the run it measures."""
        from lammps import LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

        count = 0
        if self.model.damping != "viscoelastic":
            count = None
        elif self.mu > 0.0 and self.lmp.extract_compute("pl", LMP_STYLE_LOCAL, LMP_SIZE_ROWS):
            a = np.asarray(self.lmp.numpy.extract_compute("pl", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY))
            fn = np.abs(a[:, 1] * a[:, 0])
            count = int(np.sum((fn > 0) & (a[:, 4] >= self.mu * fn * (1 - 1e-9))))
        due = (self.rank == 0 and self.checkpoint is not None and
               time.perf_counter() - self._t_saved >= self.checkpoint_interval)
        # one reduction (compute reduce gives its first value again within a timestep): the due flag (rank 0
        # only) in the parity of the second sum, the ranks with a pending signal in twice their count
        total, flags = self._allreduce_sum(float(count or 0), float(due) + 2.0 * (interrupts.pending() is not None))
        self._stop_asked = flags >= 2  # a signal on any rank: every rank checkpoints and stops after this cycle
        return (None if count is None else int(round(total))), int(round(flags)) % 2 == 1

    def _record(self, steps: int, converged: bool) -> dict:
        s = self._snapshot()
        dtf = 0.5 * self.settings.dt
        inertia = 0.5 * self.masses * self.radii**2
        v_half = s["v"] - (dtf / self.masses)[:, None] * s["f"]
        w_half = s["w"] - (dtf / 0.5 / (self.radii**2 * self.masses)) * s["t"]
        model = self.model.with_mu(self.mu)
        sim = Simulation(self._packing(s, v_half, w_half), model, self.settings.dt, skin=self.skin, threads=1,
                         check_dt=False, active_window=0)
        c = sim.contact_summary()
        sliding, self._due = self._sliding_and_due()
        row = {"cycle": self.cycle, "md_steps": steps, "packing_fraction": float(np.pi * np.sum(self.radii**2) /
                                                                               (s["box"][0] * s["box"][1])),
               "pressure": c["pressure"], "z": c["z"], "z_mechanical": c["z_mechanical"],
               "rattler_fraction": c["rattler_fraction"],
               "sliding_fraction": (math.nan if sliding is None else sliding / c["contacts"] if c["contacts"] else 0.0),
               "kinetic_energy": float(0.5 * np.sum(self.masses * np.sum(s["v"]**2, axis=1)) +
                                       0.5 * np.sum(inertia * s["w"]**2)),
               "max_force": float(np.sqrt(np.sum(s["f"]**2, axis=1).max())), "max_torque": float(np.abs(s["t"]).max()),
               "converged": converged, "jammed": self.jammed}
        for name in LOG_FIELDS:
            self.log[name].append(row[name])
        return row

    def _check_jamming(self, row: dict) -> None:
        s = self.settings
        if self.jammed or row["pressure"] <= s.jamming_pressure:
            return
        if not row["converged"] and (s.jamming_requires_relaxed or row["rattler_fraction"] >= 0.5):
            return
        self.jammed = True
        self.log["jammed"][-1] = True
        self.jamming = {"packing_fraction": row["packing_fraction"], "cycle": row["cycle"],
                        "pressure": row["pressure"], "z_mechanical": row["z_mechanical"]}
        if s.protocol == "frictionless-until-jamming":
            self._switch_friction()

    def _kick(self) -> None:
        v = self._gather("v")
        v[:, :2] += self.settings.agitation_amplitude * self.rng.standard_normal((v.shape[0], 2))
        flat = np.ascontiguousarray(v.ravel())
        self.lmp.scatter_atoms("v", 1, 3, flat.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def _step_and_deform(self, factor: float) -> None:
        self.box = self.box * np.array([factor, factor])
        self._set_deform()
        self._run(1)

    def _cycle(self) -> dict:
        s = self.settings
        if s.protocol == "agitated" and not self.jammed and self.cycle % s.agitation_every == 0:
            self._kick()
        self._step_and_deform(1.0 - s.strain_step)
        steps, converged = self._relax()
        self.cycle += 1
        row = self._record(1 + steps, converged)
        self._check_jamming(row)
        return row

    @property
    def _final_cap(self) -> int:
        return self.settings.final_relax_steps or self.settings.max_relax_steps

    def _on_target(self, row: dict) -> bool:
        s = self.settings
        return abs(row["pressure"] - s.target_pressure) <= s.pressure_tolerance * s.target_pressure

    def _report(self, row: dict) -> None:
        """protocols.Compressor._report: a log row to ``progress`` (rank 0), after cycles and settling relaxations."""
        if self.progress is not None and self.rank == 0:
            self.progress(progress_row(self, row, self.elapsed + time.perf_counter() - self._t_saved))

    def _settle(self, row: dict) -> dict:
        """protocols.Compressor._settle: secant/bisection on the strain of the last step (20 tries at most)."""
        s = self.settings
        below = next((p for p in reversed(self.log["pressure"][:-1]) if p < s.target_pressure), 0.0)
        lo, hi = (-s.strain_step, below), (0.0, row["pressure"])
        strain = 0.0
        for _ in range(20):
            (e_lo, p_lo), (e_hi, p_hi) = lo, hi
            target_strain = 0.5 * (e_lo + e_hi)
            if p_hi > p_lo:
                secant = e_hi - (p_hi - s.target_pressure) * (e_hi - e_lo) / (p_hi - p_lo)
                if e_lo < secant < e_hi:
                    target_strain = secant
            self._step_and_deform(math.exp(-(target_strain - strain)))
            strain = target_strain
            steps, converged = self._relax(self._final_cap)
            self.settle_iterations += 1
            row = self._record(1 + steps, converged)
            self._report(row)
            if self._on_target(row):
                break
            if row["pressure"] > s.target_pressure:
                hi = (strain, row["pressure"])
            else:
                lo = (strain, row["pressure"])
        return row

    def run(self, stop_after_cycles: int | None = None) -> CompressionResult | None:
        """Cycle until the target pressure, then settle (protocols.Compressor.run); the result on every rank.

        SIGINT or SIGTERM on any rank (interrupts.py) ends the cycle in progress (its relaxation is one LAMMPS
        run), then every rank writes the checkpoint (if one is set) and raises ``interrupts.Interrupted``; a
        signal while settling is acted on when the run ends."""
        with interrupts.deferred():
            return self._cycles(stop_after_cycles)

    def _cycles(self, stop_after_cycles: int | None) -> CompressionResult | None:
        s = self.settings
        done_here = 0
        while self.phase != "done":
            while self.phase == "compress":
                if self.cycle >= s.max_cycles:
                    raise JamstressError(f"max_cycles = {s.max_cycles}: reached before the target pressure "
                                         f"(P = {self.log['pressure'][-1]:.4g}); raise max_cycles or check the model")
                row = self._cycle()
                done_here += 1
                if row["pressure"] >= s.target_pressure:
                    self.phase = "settle"
                self._report(row)
                stop = stop_after_cycles is not None and done_here >= stop_after_cycles and self.phase == "compress"
                asked = self._stop_asked and self.phase == "compress"
                if self.checkpoint is not None and (self._due or stop or asked):
                    self.save_checkpoint(self._write_restart("checkpoint.restart"))
                if asked:
                    signum = interrupts.consume() or signal.SIGTERM  # SIGTERM: the signal reached another rank
                    raise interrupts.Interrupted(signum, self.checkpoint)
                if stop:
                    return None
            if self.phase == "settle":
                last = {name: self.log[name][-1] for name in LOG_FIELDS}
                if not last["converged"] and self._final_cap > s.max_relax_steps:
                    steps, converged = self._relax(self._final_cap)
                    last = self._record(steps, converged)
                    self._check_jamming(last)
                    self._report(last)
                if last["pressure"] < (1 - s.pressure_tolerance) * s.target_pressure:
                    self.phase = "compress"
                    continue
                if s.settle and not self._on_target(last):
                    overshoot = self._write_restart("overshoot.restart")
                    box = self.box.copy()
                    if not self._on_target(self._settle(last)):
                        self.box = box
                        self._read_restart(overshoot)  # keep the relaxed overshoot (as protocols.py)
                        self._record(0, last["converged"])
                self.phase = "done"
        self.elapsed += time.perf_counter() - self._t_saved
        self._t_saved = time.perf_counter()
        result = self._result()
        if not result.summary["relaxed"]:
            warnings.warn(f"final state not relaxed: max |F| = {result.summary['max_force']:.3g}, max |τ| = "
                          f"{result.summary['max_torque']:.3g}, force_tol = {s.force_tol:g} (raise final_relax_steps, "
                          "or lower dt if the damping is strong)", RuntimeWarning, stacklevel=2)
        return result

    # ------------------------------------------------------------------ the final hand-over to jamstress
    def final_packing(self) -> Packing:
        """The current state with its contacts and springs, after a setup (module docstring)."""
        self.lmp.command("run 0 post no")
        self._after_init()
        s = self._snapshot()
        dump = self._path("pairs.txt")
        self.lmp.command(f"write_dump all local {dump} c_pp[1] c_pp[2] c_pl[3] c_pl[4] "
                         "modify format float %.17g")
        self.lmp.gather_atoms("rmass", 1, 1)  # an MPI_Allreduce: rank 0 has written the file when it returns
        frame = next(read_dump_frames(dump))  # one frame: patom1 patom2 and LAMMPS' tangential force (fx, fy)
        pairs = (np.stack([frame.column(c) for c in frame.columns], axis=1) if frame.count else np.zeros((0, 4)))
        model = self.model.with_mu(self.mu)
        contacts = self._springs(pairs, s, model)
        sim = Simulation(self._packing(s, s["v"], s["w"], contacts), model, self.settings.dt, skin=self.skin,
                         threads=1, check_dt=False)
        return sim.packing

    def _springs(self, pairs: np.ndarray, s: dict, model: HertzMindlin) -> Contacts:
        """The spring ξ of each touching pair from its tangential force (``contact_law.spring_from_force``), seen
        from the lower index."""
        a, b = pairs[:, 0].astype(np.int64) - 1, pairs[:, 1].astype(np.int64) - 1
        ft = pairs[:, 2:4]
        x, v, w, r, m = s["x"], s["v"], s["w"], self.radii, self.masses
        d = x[a] - x[b]
        d -= s["box"] * np.round(d / s["box"])
        dist = np.hypot(d[:, 0], d[:, 1])
        touch = dist < r[a] + r[b]
        a, b, ft, d = a[touch], b[touch], ft[touch], d[touch]
        damp_n, damp_t, damping = model.kernel_damping()
        if model.mu == 0.0:
            xi = np.zeros((len(a), 2))
        else:
            xi = spring_from_force(d, v[a] - v[b], w[a], w[b], r[a], r[b], m[a], m[b], ft, model.kn,
                                   model.effective_kt, damp_n, damp_t, LEVER_LAMMPS, damping)
        sign = np.where(a < b, 1.0, -1.0)[:, None]
        i, j = np.minimum(a, b), np.maximum(a, b)
        order = np.lexsort((j, i))
        return Contacts(i=i[order], j=j[order], force=np.zeros((len(i), 2)), spring=(sign * xi)[order])

    def _result(self) -> CompressionResult:
        packing = self.final_packing()
        log = {name: np.asarray(values) for name, values in self.log.items()}
        last = {name: log[name][-1] for name in LOG_FIELDS}
        summary = {
            "protocol": self.settings.protocol, "n_particles": int(packing.n), "backend": "lammps",
            "ranks": int(self.lmp.extract_setting("world_size")),
            "cycles": int(self.cycle), "settle_iterations": int(self.settle_iterations),
            "md_steps": int(log["md_steps"].sum()), "wall_time_s": float(self.elapsed),
            "packing_fraction": float(last["packing_fraction"]), "pressure": float(last["pressure"]),
            "z": float(last["z"]), "z_mechanical": float(last["z_mechanical"]),
            "rattler_fraction": float(last["rattler_fraction"]), "sliding_fraction": float(last["sliding_fraction"]),
            "max_force": float(last["max_force"]), "max_torque": float(last["max_torque"]),
            "max_velocity": float(np.sqrt(np.sum(packing.velocities**2, axis=1)).max()),
            "max_omega": float(np.abs(packing.omegas).max()),
            "unconverged_cycles": int(np.sum(~log["converged"].astype(bool))),
            "on_target": bool(self._on_target(last)), "relaxed": bool(last["converged"]), "jamming": self.jamming,
        }
        packing = packing.replace(metadata={**packing.metadata, "compression": summary})
        return CompressionResult(packing=packing, model=self.model, settings=self.settings, log=log, summary=summary)

    def close(self) -> None:
        self.lmp.close()
