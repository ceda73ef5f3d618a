"""What ``protocols.Compressor`` drives: the protocol engine interface, and its implementation over ``Simulation``.

The protocol machinery (cycles, the log, checkpoint timing, interruption) is written once, in
``protocol_run.CycleProtocol`` (``protocols.Compressor``, ``shearing.Shearer``); an engine does the MD and reports the state, as LAMMPS separates a fix from
the integrator. Two engines implement it: ``SimulationEngine`` here (the numba CPU engine, or any
backend that steps a ``Simulation``, such as "cuda" driven from the host) and
``jamstress.lammps_backend.driver.LammpsEngine`` (LAMMPS on K MPI ranks). An engine provides:

- ``n``: the number of particles;
- ``step_and_deform(factor_x, factor_y=None)``: one MD step, after which the box lengths are scaled by
  ``factor_x`` and ``factor_y`` (default: ``factor_x``; affine, as LAMMPS ``fix deform … remap x`` at the
  end of a step);
- ``relax(cap, force_tol, between_chunks) -> (steps, converged)``: MD until every |F_i| and |τ_i| is
  below ``force_tol`` or ``cap`` steps; an engine that relaxes in chunks calls ``between_chunks()``
  between them (it raises to stop the cycle: ``interruptible`` engines only);
- ``observe() -> dict``: the measured fields of a log row: packing_fraction, pressure, z, z_mechanical,
  rattler_fraction, sliding_fraction, kinetic_energy, max_force, max_torque;
- ``add_to_velocities(dv)``: dv (n, 2) in the packing's order (the agitation kicks);
- ``switch_friction_on(model)``: the target model, every tangential spring zero;
- ``set_viscous_damping(rate)``: where the backend has the capability "viscous_damping";
- ``quench()``: every velocity and spin set to zero (LAMMPS ``velocity all set 0 0 0`` and ``set group all omega
  0 0 0``), where the backend has the capability "quench";
- ``agree(due, stop) -> (due, stop)``: the checkpoint-due and stop flags every process acts on (one
  process: as given; K MPI ranks: rank 0's clock, a signal on any rank);
- ``mark()`` / ``restore_mark()``: the state at a cycle's end, in memory (``interruptible`` engines, whose
  relaxation a signal can stop midway; the others are always at a cycle's end when a stop is acted on);
- ``save_state()`` / ``restore_state(saved)``: the overshoot that settling may have to go back to;
- ``save_checkpoint(path, write_protocol)``: the engine's state and the protocol's group (``write_protocol(f)``
  on the open HDF5 file) in one atomic file of kind ``checkpoint_kind``; ``load(checkpoint)`` (a classmethod)
  the engine back from it;
- ``final_packing()``, ``summary_extra()``: the result's packing and the summary's engine-specific keys;
- ``reports``: whether this process passes rows to ``progress`` (rank 0 only); ``close()``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import backends
from .model import HertzMindlin
from .packing import Packing
from .simulation import Simulation

# a relaxation runs in chunks of about this many particle-steps (≈ 0.2 s at 2e7 particle-steps/s), so that a
# SIGINT or SIGTERM is honoured within a chunk; chunking keeps every bit (the kernels carry their whole state)
RELAX_CHUNK_PARTICLE_STEPS = 4_000_000


class SimulationEngine:
    """The protocol engine over one ``Simulation`` (``sim``; module docstring); interruptible between chunks."""

    checkpoint_kind = "checkpoint"
    interruptible = True
    reports = True

    def __init__(self, sim: Simulation):
        self.sim = sim

    @classmethod
    def open(cls, packing: Packing, model: HertzMindlin, settings, *, threads: int | None = None,
             backend: str = "numba") -> "SimulationEngine":
        """A Simulation of ``packing`` with ``model`` at the settings' dt, skin and viscous damping."""
        return cls(Simulation(packing, model, settings.dt, skin=settings.skin, threads=threads,
                              viscous_damping=settings.viscous_damping, backend=backend))

    @classmethod
    def load(cls, checkpoint, *, threads: int | None = None, backend: str = "numba") -> "SimulationEngine":
        sim = Simulation.load(checkpoint, threads=threads)
        backends.get(backend).require_lever_arm(sim.model.lever_arm)
        if sim.walled:
            backends.get(backend).require("walls", "packing.periodic", False)
        sim.backend = backend
        return cls(sim)

    @property
    def n(self) -> int:
        return len(self.sim.engine_state.radii)

    def step_and_deform(self, factor_x: float, factor_y: float | None = None) -> None:
        self.sim.run(1)
        self.sim.deform(factor_x, factor_y)

    def relax(self, cap: int, force_tol: float, between_chunks) -> tuple[int, bool]:
        """Chunks of RELAX_CHUNK_PARTICLE_STEPS: the same bits as one call."""
        left = cap
        chunk = max(1000, RELAX_CHUNK_PARTICLE_STEPS // self.n)
        steps = 0
        while True:
            done = self.sim.run(min(left, chunk), force_tol=force_tol)
            steps += done
            left -= done
            converged = bool(np.abs(self.sim.torques).max() < force_tol and
                             np.sum(self.sim.forces**2, axis=1).max() < force_tol * force_tol)
            if converged or left == 0:
                return steps, converged
            between_chunks()

    def observe(self) -> dict:
        sim = self.sim
        c = sim.contact_summary()
        return {"packing_fraction": sim.packing_fraction, "pressure": c["pressure"], "z": c["z"],
                "z_mechanical": c["z_mechanical"], "rattler_fraction": c["rattler_fraction"],
                "sliding_fraction": c["sliding_fraction"], "kinetic_energy": sim.kinetic_energy(),
                "max_force": sim.max_force, "max_torque": sim.max_torque}

    def add_to_velocities(self, dv: np.ndarray) -> None:
        self.sim.velocities = self.sim.velocities + dv

    def quench(self) -> None:
        self.sim.velocities = np.zeros((self.n, 2))
        self.sim.omegas = np.zeros(self.n)

    def switch_friction_on(self, model: HertzMindlin) -> None:
        self.sim.set_model(model, reset_springs=True)

    def set_viscous_damping(self, rate: float) -> None:
        self.sim.set_viscous_damping(rate)

    def agree(self, due: bool, stop: bool) -> tuple[bool, bool]:
        return due, stop

    def mark(self) -> None:
        sim = self.sim
        self._marked = ({k: np.array(v, copy=True) for k, v in sim.checkpoint_arrays().items()},
                        dict(sim.checkpoint_attributes()), sim.sparse_steps, sim.model, sim.viscous_damping)

    def restore_mark(self) -> None:
        arrays, attributes, sparse_steps, model, damping = self._marked
        self.sim.set_model(model)
        self.sim.set_viscous_damping(damping)
        self.sim.restore_checkpoint(arrays, attributes)
        self.sim.sparse_steps = sparse_steps

    def save_state(self):
        return self.sim.copy_engine_state()

    def restore_state(self, saved) -> None:
        self.sim.write_engine_state(saved)

    def save_checkpoint(self, path: Path, write_protocol) -> Path:
        return self.sim.save(path, extra=write_protocol)

    def final_packing(self) -> Packing:
        return self.sim.packing

    def summary_extra(self) -> dict:
        return {}

    def close(self) -> None:
        """Nothing to release."""
