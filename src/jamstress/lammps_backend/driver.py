"""The protocol engine on LAMMPS (``LammpsEngine``, protocol_engine.py): ``protocols.Compressor`` runs the protocol,
the same on every MPI rank, and LAMMPS does the MD.

Every rank runs the same Python code on its own LAMMPS instance (``MPI_COMM_WORLD``); the
library calls it uses are collective and return the same numbers on every rank (``gather_atoms``,
global computes), so every rank takes the same decisions without mpi4py. Rank 0 writes the files.

A step and deform is ``run 1 pre no post no`` with ``fix deform … variable … remap x`` (the strain
step at the end of that step); a relaxation is ``run cap pre no post no`` ended by ``fix halt`` on the
first step after which every |F_i|² < force_tol² and |τ_i| < force_tol (a per-atom variable reduced by
``compute reduce max``). ``pre no`` keeps one continuous trajectory (forces and tangential history
carried over, tests/lammps_runner.py). A relaxation is one LAMMPS run, which no signal interrupts: the
engine is not ``interruptible``, and ``agree`` tells every rank of a signal on any rank at the cycle's
end. The observed state is gathered: max |F|, |τ|, kinetic energy from LAMMPS' arrays; pressure, Z,
Z_mech and rattlers by jamstress from the positions and the half-step velocities that LAMMPS' last
force evaluation used (v − dt/2 F/m), so the same contact virial as the numba engine's; the sliding
fraction from LAMMPS' own tangential forces (``compute pair/local``; none under pair granular, whose
``single()`` would rewrite the history it reads: ``_sliding_count``).

Hand-overs (LAMMPS needs a setup after each: a force evaluation with full-step velocities and no
history increment). Checkpoints hold LAMMPS restart files, which keep the tangential history; writing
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
import math
import tempfile
from pathlib import Path

import numpy as np

from .. import backends
from ..contact_law import LEVER_LAMMPS, spring_from_force
from ..errors import fail
from ..h5 import atomic_h5, open_jamstress
from ..model import HertzMindlin
from ..packing import Contacts, Packing
from ..io.lammps import read_dump_frames, write_lammps_data
from ..protocols import CompressSettings
from ..simulation import Simulation
from .library import open_lammps

CHECKPOINT_KIND = "lammps_checkpoint"


# defined after the pair style: LAMMPS wants the history fix of a pair style before fix deform
FIXES_AFTER_PAIR = ("fix deform all deform 1 x variable v_dlx v_zero y variable v_dly v_zero remap x",
                    "fix halt all halt 1 v_relaxed > 0.5 error continue")


def check_inputs(packing: Packing | None, model: HertzMindlin) -> None:
    """One-line errors for what the LAMMPS backend cannot run: the registry's lever arms, then the packing's
    (the protocol settings: ``protocols.check_settings_on``)."""
    backends.get("lammps").require_lever_arm(model.lever_arm)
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


class LammpsEngine:
    """The protocol engine on LAMMPS (module docstring), one per MPI rank, opened the same way on every rank.

    ``model``: the start model (μ = 0 before jamming in "frictionless-until-jamming"); ``settings``: the
    protocol's (dt, skin, force_tol); ``workdir``: a directory every rank sees (None: a temporary one of this
    process, for one rank)."""

    checkpoint_kind = CHECKPOINT_KIND
    interruptible = False

    def __init__(self, packing: Packing | None, model: HertzMindlin, settings, *, workdir=None):
        check_inputs(packing, model)
        self.model, self.settings = model, settings
        self._own_workdir = tempfile.TemporaryDirectory(prefix="jamstress_lammps_") if workdir is None else None
        self.workdir = Path(workdir or self._own_workdir.name)
        self.lmp = open_lammps()
        self.rank = self.lmp.extract_setting("world_rank")
        self.reports = self.rank == 0
        if packing is not None:
            self.ids = packing.ids.copy()
            self.radii = packing.radii.copy()
            self.meta = dict(density=packing.density, metadata=dict(packing.metadata))
            self.skin = settings.skin or 0.3 * float(self.radii.min())
            self.box = np.array(packing.box, dtype=np.float64)  # jamstress' box lengths (the same products as numba)
            self._start(packing)

    @property
    def n(self) -> int:
        return len(self.radii)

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
        self.lmp.commands_list(self.model.lammps_pair_commands())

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
            # two sums over ranks, each asked at most once per timestep (compute reduce keeps its first value)
            "variable jsa atom d_jsa", "variable jsb atom d_jsb", "compute jssliding all reduce sum v_jsa",
            "compute jsflags all reduce sum v_jsa v_jsb", "thermo 0"])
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

    def _allreduce_sum(self, compute: str, *values: float) -> np.ndarray:
        """Σ over ranks of ``values`` (one or two), through per-atom properties and ``compute`` (a compute
        reduce sum; any MPI, no mpi4py)."""
        from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR, LMP_TYPE_VECTOR

        nlocal = self.lmp.extract_global("nlocal")
        for name, value in zip(("d_jsa", "d_jsb"), values):
            arr = self.lmp.numpy.extract_atom(name)
            if arr is not None and nlocal:
                arr[:nlocal] = 0.0
                arr[0] = value
        if len(values) == 1:
            return np.array([self.lmp.numpy.extract_compute(compute, LMP_STYLE_GLOBAL, LMP_TYPE_SCALAR)])
        return np.array(self.lmp.numpy.extract_compute(compute, LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR), dtype=float)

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

    # ------------------------------------------------------------------ the engine interface (protocol_engine.py)
    def step_and_deform(self, factor_x: float, factor_y: float | None = None) -> None:
        self.box = self.box * np.array([factor_x, factor_x if factor_y is None else factor_y])
        self._set_deform()
        self._run(1)

    def relax(self, cap: int, force_tol: float, between_chunks) -> tuple[int, bool]:
        """One LAMMPS run (no chunks: ``between_chunks`` is not called)."""
        steps = self._run(cap)
        f, t = self._gather("f", slice(0, 2)), self._gather("torque", 2)
        return steps, bool(np.abs(t).max() < force_tol and np.sum(f**2, axis=1).max() < force_tol**2)

    def observe(self) -> dict:
        s = self._gathered()
        dtf = 0.5 * self.settings.dt
        inertia = 0.5 * self.masses * self.radii**2
        v_half = s["v"] - (dtf / self.masses)[:, None] * s["f"]
        w_half = s["w"] - (dtf / 0.5 / (self.radii**2 * self.masses)) * s["t"]
        sim = Simulation(self._packing(s, v_half, w_half), self.model, self.settings.dt, skin=self.skin, threads=1,
                         check_dt=False, active_window=0)
        c = sim.contact_summary()
        sliding = self._sliding_count()
        return {"packing_fraction": float(np.pi * np.sum(self.radii**2) / (s["box"][0] * s["box"][1])),
                "pressure": c["pressure"], "z": c["z"], "z_mechanical": c["z_mechanical"],
                "rattler_fraction": c["rattler_fraction"],
                "sliding_fraction": (math.nan if sliding is None else sliding / c["contacts"] if c["contacts"] else 0.0),
                "kinetic_energy": float(0.5 * np.sum(self.masses * np.sum(s["v"]**2, axis=1)) +
                                        0.5 * np.sum(inertia * s["w"]**2)),
                "max_force": float(np.sqrt(np.sum(s["f"]**2, axis=1).max())), "max_torque": float(np.abs(s["t"]).max())}

    def add_to_velocities(self, dv: np.ndarray) -> None:
        v = self._gather("v")
        v[:, :2] += dv
        flat = np.ascontiguousarray(v.ravel())
        self.lmp.scatter_atoms("v", 1, 3, flat.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def quench(self) -> None:
        """Every velocity and spin zero (LAMMPS ``velocity all set 0 0 0`` and ``set group all omega 0 0 0``)."""
        self.lmp.commands_list(["velocity all set 0.0 0.0 0.0", "set group all omega 0.0 0.0 0.0"])

    def switch_friction_on(self, model: HertzMindlin) -> None:
        """μ restored with every spring zero: a new pair style has a new, empty history."""
        self.model = model
        self.lmp.commands_list(["pair_style none", "unfix deform", "unfix halt"])
        self._pair()
        self.lmp.commands_list([*FIXES_AFTER_PAIR, "run 0 post no"])
        self._after_init()

    def agree(self, due: bool, stop: bool) -> tuple[bool, bool]:
        """Rank 0's ``due``; ``stop`` if any rank has a signal pending (one collective reduction)."""
        due_sum, stop_sum = self._allreduce_sum("jsflags", float(due and self.rank == 0), float(stop))
        return due_sum > 0.5, stop_sum > 0.5

    def save_state(self):
        return self._write_restart("overshoot.restart"), self.box.copy()

    def restore_state(self, saved) -> None:
        restart, self.box = saved
        self._read_restart(restart)

    def summary_extra(self) -> dict:
        return {"backend": "lammps", "ranks": int(self.lmp.extract_setting("world_size"))}

    def close(self) -> None:
        self.lmp.close()
        if self._own_workdir is not None:
            self._own_workdir.cleanup()

    # ------------------------------------------------------------------ checkpoints
    def _state(self) -> dict:
        return {"model": self.model.to_dict(), "box": self.box.tolist(), "skin": self.skin, "ids": self.ids.tolist(),
                "radii": self.radii.tolist(), "masses": self.masses.tolist(), "meta": self.meta}

    def save_checkpoint(self, path: Path, write_protocol) -> Path:
        """The LAMMPS restart file's bytes, this engine's state and the protocol's group in one HDF5 file
        (atomic; rank 0)."""
        restart = self._write_restart("checkpoint.restart")
        if self.rank == 0:
            with atomic_h5(path) as f:
                f.attrs["kind"] = CHECKPOINT_KIND
                write_protocol(f)
                f.create_group("lammps").attrs["state"] = json.dumps(self._state())
                f.create_dataset("lammps_restart", data=np.frombuffer(Path(restart).read_bytes(), dtype=np.uint8))
        return Path(path)

    @classmethod
    def load(cls, checkpoint, *, workdir=None) -> "LammpsEngine":
        checkpoint = Path(checkpoint)
        with open_jamstress(checkpoint, CHECKPOINT_KIND) as f:
            settings = CompressSettings.model_validate_json(f["protocol"].attrs["settings"])
            state = json.loads(f["lammps"].attrs["state"])
            restart = f["lammps_restart"][()].tobytes()
        self = cls(None, HertzMindlin.from_dict(state["model"]), settings, workdir=workdir)
        self.box, self.skin = np.array(state["box"]), state["skin"]
        self.ids, self.radii, self.masses = np.array(state["ids"]), np.array(state["radii"]), np.array(state["masses"])
        self.meta = state["meta"]
        path = self.workdir / "resume.restart"
        if self.rank == 0:  # read_restart reads on rank 0 only
            path.write_bytes(restart)
        self._read_restart(path)
        return self

    # ------------------------------------------------------------------ gathered state
    def _gathered(self) -> dict:
        lo = np.array(self.lmp.extract_box()[0][:2])
        box = self._lammps_box()
        x = self._gather("x", slice(0, 2)) - lo
        return {"box": box, "x": np.mod(x, box), "v": self._gather("v", slice(0, 2)), "w": self._gather("omega", 2),
                "f": self._gather("f", slice(0, 2)), "t": self._gather("torque", 2)}

    def _packing(self, s: dict, velocities, omegas, contacts=None) -> Packing:
        return Packing(box=tuple(s["box"]), positions=s["x"], radii=self.radii, velocities=velocities, omegas=omegas,
                       masses=self.masses, ids=self.ids, contacts=contacts, density=self.meta["density"],
                       metadata=dict(self.meta["metadata"]))

    def _sliding_count(self) -> int | None:
        """Contacts whose tangential force is at the Coulomb bound (|F_t| ≥ μ|F_n|(1 − 1e-9)), summed over ranks.

        None under pair granular: its ``single()``, which ``compute pair/local`` calls, rewrites the history of
        every sliding contact from the current (full-step) velocities (measured with LAMMPS 2025.7.22: the
        trajectory left the numba engine's at 2e-6 in the cycle after the first count), so LAMMPS' own
        diagnostic would change the run it measures."""
        from lammps import LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

        if self.model.damping != "viscoelastic":
            return None
        mu, count = self.model.mu, 0
        if mu > 0.0 and self.lmp.extract_compute("pl", LMP_STYLE_LOCAL, LMP_SIZE_ROWS):
            a = np.asarray(self.lmp.numpy.extract_compute("pl", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY))
            fn = np.abs(a[:, 1] * a[:, 0])
            count = int(np.sum((fn > 0) & (a[:, 4] >= mu * fn * (1 - 1e-9))))
        return int(round(self._allreduce_sum("jssliding", float(count))[0]))

    # ------------------------------------------------------------------ the final hand-over to jamstress
    def final_packing(self) -> Packing:
        """The current state with its contacts and springs, after a setup (module docstring)."""
        self.lmp.command("run 0 post no")
        self._after_init()
        s = self._gathered()
        dump = self._path("pairs.txt")
        self.lmp.command(f"write_dump all local {dump} c_pp[1] c_pp[2] c_pl[3] c_pl[4] "
                         "modify format float %.17g")
        self.lmp.gather_atoms("rmass", 1, 1)  # an MPI_Allreduce: rank 0 has written the file when it returns
        frame = next(read_dump_frames(dump))  # one frame: patom1 patom2 and LAMMPS' tangential force (fx, fy)
        pairs = (np.stack([frame.column(c) for c in frame.columns], axis=1) if frame.count else np.zeros((0, 4)))
        contacts = self._springs(pairs, s)
        sim = Simulation(self._packing(s, s["v"], s["w"], contacts), self.model, self.settings.dt, skin=self.skin,
                         threads=1, check_dt=False)
        return sim.packing

    def _springs(self, pairs: np.ndarray, s: dict) -> Contacts:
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
        model = self.model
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
