"""Quasi-static pure shear of a relaxed packing, at constant area, on the cycle machinery of the compression.

One cycle: (i) one MD step after which L_x is multiplied by (1 + ε) and L_y divided by (1 + ε), ε =
``strain_step`` (affine, as LAMMPS ``fix deform 1 x scale … y scale … remap x`` at the end of a step; the
area is kept to rounding); (ii) NVE until every |F_i| and |τ_i| is below ``force_tol``, for at most
``max_relax_steps``; (iii) with ``hold_pressure``, isotropic rescales of the area, each relaxed, until P is within
``pressure_tolerance`` of it (``Shearer._hold_pressure``). Cycles repeat until the strain
γ = ½ ln[(L_x/L_y)/(L_x,0/L_y,0)] = n ln(1 + ε) (= ln(L_x/L_x,0) at constant area) reaches ``max_strain``.

Conventions: x is the stretched axis, y the compressed one, and ε > 0. The stress is the contact stress
σ̄ = −(1/A) Σ_c F_c ⊗ r_c of ``stress.box_stress`` (DESIGN §2.5, tension positive, kinetic part excluded);
the log reports P = −½ tr σ̄ (> 0 in compression), the deviatoric stress (σ̄_xx − σ̄_yy)/2 (> 0 when the
stretched axis carries less compression, as pure shear with ε > 0 makes it) and σ̄_xy. The elastic energy is
Σ_c (2/5) k_n √R* δ^{5/2} + ½ k_t √(R*δ) |ξ|² (the stored energy of both damping families' springs);
``energy_drop`` of a cycle is the elastic energy just after its affine step minus that after its
relaxation, the energy the relaxation released (a plastic event where it is large); with ``hold_pressure``, summed
over the cycle's relaxations (each after its own affine rescale).

A walled frame (``Packing(periodic=False)``) shears by its walls, at constant area: the walls and the positions
deform with the frame about its corner (``Simulation.deform``); σ̄ adds the walls' part (``stress.wall_stress``)
and the elastic energy the walls' overlaps (docs/shear.md, "Walled frames").
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from . import protocol_run
from .errors import JamstressError, fail, one_line
from .geometry import minimum_image
from .model import HertzMindlin
from .packing import Packing

MAX_PRESSURE_TRIES = 20  # area rescales per cycle when holding the pressure
MAX_PRESSURE_STRAIN = 1e-3  # the largest isotropic strain of one rescale (lengths × e^{∓ε})
SHEAR_LOG_FIELDS = ("cycle", "strain", "md_steps", "packing_fraction", "pressure", "deviatoric_stress",
                    "shear_stress", "z", "sliding_fraction", "elastic_energy", "energy_drop", "kinetic_energy",
                    "max_force", "max_torque", "converged")


class ShearSettings(BaseModel):
    """Parameters of ``shear``; the relaxation's defaults are the compression's (the paper's)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    strain_step: float = Field(1e-4, gt=0, lt=0.01, description="ε: L_x × (1 + ε), L_y / (1 + ε) per cycle")
    max_strain: float = Field(0.1, gt=0, le=2, description="stop at γ = ½ ln[(L_x/L_y)/(L_x0/L_y0)] ≥ this")
    force_tol: float = Field(1e-7, gt=0, description="paper: every |F|, |τ| < 1e-7")
    dt: float = Field(2e-4, gt=0)
    max_relax_steps: int = Field(2_000_000, gt=0, description="cap on MD steps of one relaxation")
    skin: float | None = Field(None, gt=0)
    viscous_damping: float = Field(0.0, ge=0, description="velocity damping rate γ (1/time); 0 = pure NVE")
    hold_pressure: float | None = Field(None, gt=0, description="hold P at this value instead of the area: "
                                        "rescale the area after each cycle's relaxation (None: constant area)")
    pressure_tolerance: float = Field(0.01, gt=0, lt=1, description="hold_pressure: |P − target| / target")


def shear_settings_from(**kwargs) -> ShearSettings:
    """Validate keyword settings; a bad value is a one-line JamstressError naming the key."""
    try:
        return ShearSettings(**kwargs)
    except ValidationError as exc:
        raise one_line(exc, default_key="settings") from None


def _contact_overlaps(packing: Packing) -> tuple:
    """(centre distances d, overlaps δ ≥ 0, √(R* δ)) of ``packing.contacts``, from the positions (n_contacts,)."""
    c = packing.contacts
    d = minimum_image(packing.positions[c.i] - packing.positions[c.j], np.asarray(packing.box))
    ri, rj = packing.radii[c.i], packing.radii[c.j]
    distance = np.hypot(d[:, 0], d[:, 1])
    delta = np.maximum(ri + rj - distance, 0.0)
    return distance, delta, np.sqrt(ri * rj / (ri + rj) * delta)


def elastic_energy(packing: Packing, model: HertzMindlin) -> float:
    """Σ over ``packing.contacts`` of (2/5) k_n √R* δ^{5/2} + ½ k_t √(R*δ) |ξ|² (module docstring); the overlaps
    from the packing's positions, the springs as stored. A walled frame adds the normal energy of every disk's
    overlap with the nearer wall of each axis, from the positions (R* = R_i; a Packing keeps no wall springs)."""
    energy = 0.0
    if not packing.periodic:
        x, r = packing.positions, packing.radii[:, None]
        delta = np.maximum(r - np.minimum(x, np.asarray(packing.box) - x), 0.0)
        energy = float(np.sum(0.4 * model.kn * np.sqrt(r * delta) * delta * delta))
    if len(packing.contacts) == 0:
        return energy
    _, delta, root = _contact_overlaps(packing)
    return energy + float(np.sum(0.4 * model.kn * root * delta * delta +
                                 0.5 * model.effective_kt * root * np.sum(packing.contacts.spring**2, axis=1)))


def affine_bulk_modulus(packing: Packing, model: HertzMindlin, pressure: float) -> float:
    """dP/dε of an affine isotropic compression (every length × (1 − ε)) of ``packing`` at contact pressure
    ``pressure``: (1/2A) Σ_c (3/2) k_n √(R*δ) d² + P (normal springs only; the area term 2P less the branch
    shortening P). An upper bound of the relaxed modulus, so that a step sized by it does not overshoot."""
    if len(packing.contacts) == 0:
        return 0.0
    distance, _, root = _contact_overlaps(packing)
    area = float(np.prod(packing.box))
    return float(np.sum(1.5 * model.kn * root * distance**2)) / (2.0 * area) + pressure


class ShearResult(protocol_run.ProtocolResult):
    """What ``shear`` returns: the final packing, the per-cycle log and a summary (``save``: metadata "shear" and
    "shear_settings", group /shear_log)."""

    summary_key = "shear"
    settings_key = "shear_settings"
    log_fields = SHEAR_LOG_FIELDS
    log_group = "shear_log"


def read_shear_log(path) -> dict:
    """The per-cycle log of a sheared packing file or checkpoint, as arrays."""
    return protocol_run.read_log(path, SHEAR_LOG_FIELDS, "shear_log")


class Shearer(protocol_run.CycleProtocol):
    """Runs the shear cycle by cycle, with checkpoints; ``shear`` is the one-call form (module docstring).
    The numba backend only: the stress and energy are read from the Simulation's packing."""

    run_name = "shear"
    settings_type = ShearSettings
    log_fields = SHEAR_LOG_FIELDS
    log_group = "shear_log"

    def __init__(self, packing: Packing | None, model: HertzMindlin, settings: ShearSettings, *,
                 checkpoint: str | Path | None = None, checkpoint_interval: float = 300.0,
                 progress: Callable[[dict], None] | None = None, threads: int | None = None,
                 backend: str = "numba", engine=None):
        if backend != "numba":
            raise fail("backend", backend, "shear runs on the numba backend only")
        if engine is None and packing is not None:
            engine = protocol_run.open_engine(backend, packing, model, settings, threads=threads)
        super().__init__(model, settings, checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
                         progress=progress, backend=backend, engine=engine)
        if settings.hold_pressure is not None and self.sim.walled:
            raise fail("hold_pressure", settings.hold_pressure, "a walled frame shears at constant area only")
        self.strain = 0.0
        self.pressure_tries = 0

    @property
    def cycles(self) -> int:
        """Cycles of the whole run: the first n with n ln(1 + ε) ≥ max_strain (to rounding)."""
        s = self.settings
        return max(1, math.ceil(s.max_strain / math.log1p(s.strain_step) - 1e-9))

    def _state(self) -> dict:
        return {"cycle": self.cycle, "strain": self.strain, "pressure_tries": self.pressure_tries}

    def _set_state(self, state: dict) -> None:
        self.cycle, self.strain = state["cycle"], state["strain"]
        self.pressure_tries = state.get("pressure_tries", 0)  # checkpoints of constant-area runs before the option

    def _progress_extra(self) -> dict:
        return {"max_strain": self.settings.max_strain, "strain_step": self.settings.strain_step,
                "cycles": self.cycles}

    def _relax_released(self) -> tuple[int, bool, float]:
        """Relax after an affine deformation: (MD steps, converged, the elastic energy the relaxation released)."""
        before = elastic_energy(self.sim.packing, self.model)
        steps, converged = self._relax()
        return steps, converged, before - elastic_energy(self.sim.packing, self.model)

    def _hold_pressure(self, converged: bool) -> tuple[int, bool, float]:
        """Rescale the area isotropically, relaxing after each rescale, until |P − hold_pressure| ≤
        pressure_tolerance · hold_pressure (at most MAX_PRESSURE_TRIES): the first rescale is sized by the affine
        bulk modulus (an upper bound of the relaxed one, so it undershoots), later ones by the secant of the
        relaxed responses. ``converged``: the shear step's relaxation's. Returns (MD steps, whether the last
        relaxation converged, energy released), summed over the rescales."""
        s = self.settings
        target, steps, released = s.hold_pressure, 0, 0.0
        pressure = self.engine.observe()["pressure"]
        modulus = None
        for _ in range(MAX_PRESSURE_TRIES):
            if abs(pressure - target) <= s.pressure_tolerance * target:
                break
            if modulus is None or not modulus > 0:
                modulus = affine_bulk_modulus(self.sim.packing, self.model, pressure)
            strain = float(np.clip((target - pressure) / modulus, -MAX_PRESSURE_STRAIN, MAX_PRESSURE_STRAIN)
                           if modulus > 0 else MAX_PRESSURE_STRAIN)  # no contacts: compress by the largest step
            self.engine.step_and_deform(math.exp(-strain))
            more, converged, more_released = self._relax_released()
            steps, released = steps + 1 + more, released + more_released
            self.pressure_tries += 1
            previous, pressure = pressure, self.engine.observe()["pressure"]
            modulus = (pressure - previous) / strain
        return steps, converged, released

    def _observe(self, steps: int, converged: bool, released: float) -> dict:
        """Log the relaxed state; ``released``: the elastic energy the cycle's relaxations released."""
        from .stress import box_stress, wall_stress  # here: ``import jamstress`` loads the stress package on first use

        packing = self.sim.packing
        sigma = (box_stress(packing) if len(packing.contacts) else np.zeros((2, 2))) + wall_stress(packing)
        energy = elastic_energy(packing, self.model)
        seen = self.engine.observe()
        return self._append({"cycle": self.cycle, "strain": self.strain, "md_steps": steps,
                             "packing_fraction": seen["packing_fraction"], "pressure": seen["pressure"],
                             "deviatoric_stress": 0.5 * float(sigma[0, 0] - sigma[1, 1]),
                             "shear_stress": float(sigma[0, 1]), "z": seen["z"],
                             "sliding_fraction": seen["sliding_fraction"], "elastic_energy": energy,
                             "energy_drop": released,
                             "kinetic_energy": seen["kinetic_energy"],
                             "max_force": seen["max_force"], "max_torque": seen["max_torque"],
                             "converged": converged})

    def _run(self, stop_after_cycles: int | None) -> ShearResult | None:
        s = self.settings
        if self.cycle == 0 and not self.log["cycle"]:  # the start: cycle 0, strain 0
            tol = s.force_tol
            self._observe(0, self.sim.max_force < tol and self.sim.max_torque < tol, 0.0)
        done_here = 0
        while self.cycle < self.cycles:
            self.engine.step_and_deform(1.0 + s.strain_step, 1.0 / (1.0 + s.strain_step))
            steps, converged, released = self._relax_released()
            if s.hold_pressure is not None:
                more, converged, more_released = self._hold_pressure(converged)
                steps, released = steps + more, released + more_released
            self.cycle += 1
            self.strain = self.cycle * math.log1p(s.strain_step)
            row = self._observe(1 + steps, converged, released)
            done_here += 1
            stop = stop_after_cycles is not None and done_here >= stop_after_cycles and self.cycle < self.cycles
            if self._end_of_cycle(row, stop):
                return None
        self._account_time()
        if self.checkpoint is not None:
            self.save_checkpoint()
        result = self._result()
        if not result.summary["relaxed"]:
            warnings.warn(f"final state not relaxed: max |F| = {result.summary['max_force']:.3g}, force_tol = "
                          f"{s.force_tol:g} (raise max_relax_steps)", RuntimeWarning, stacklevel=2)
        return result

    def _result(self) -> ShearResult:
        log = {name: np.asarray(values) for name, values in self.log.items()}
        packing = self.engine.final_packing()
        drops = log["energy_drop"][1:]
        summary = {"n_particles": int(packing.n), "cycles": int(self.cycle), "strain": float(self.strain),
                   "md_steps": int(log["md_steps"].sum()), "wall_time_s": float(self.elapsed),
                   "box": [float(b) for b in packing.box], "packing_fraction": float(log["packing_fraction"][-1]),
                   "pressure": float(log["pressure"][-1]), "deviatoric_stress": float(log["deviatoric_stress"][-1]),
                   "z": float(log["z"][-1]), "max_force": float(log["max_force"][-1]),
                   "max_torque": float(log["max_torque"][-1]), "relaxed": bool(log["converged"][-1]),
                   "unconverged_cycles": int(np.sum(~log["converged"].astype(bool))),
                   "hold_pressure": self.settings.hold_pressure, "pressure_tries": int(self.pressure_tries),
                   "largest_energy_drop": float(drops.max()) if drops.size else 0.0}
        packing = packing.replace(metadata={**packing.metadata, "shear": summary})
        return ShearResult(packing=packing, model=self.model, settings=self.settings, log=log, summary=summary)


def shear(packing: Packing, model: HertzMindlin, *, checkpoint=None, checkpoint_interval: float = 300.0,
          progress=None, threads: int | None = None, **settings) -> ShearResult:
    """Shear ``packing`` (relaxed, e.g. a compression's result, springs included) quasi-statically at constant
    area, or at constant pressure with ``hold_pressure=P``, until ``max_strain`` (module docstring). Keyword
    settings are those of ``ShearSettings`` (strain_step=1e-4, max_strain=0.1, force_tol=1e-7, dt=2e-4, ...).
    Returns a ShearResult."""
    if not isinstance(packing, Packing):
        raise fail("packing", type(packing).__name__, "expected a jamstress.Packing")
    if not isinstance(model, HertzMindlin):
        raise fail("model", type(model).__name__, "expected a jamstress.HertzMindlin")
    s = shear_settings_from(**settings)
    return Shearer(packing, model, s, checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
                   progress=progress, threads=threads).run()


def resume_shear(checkpoint, *, checkpoint_interval: float = 300.0, progress=None,
                 threads: int | None = None) -> ShearResult:
    """Continue the shear of ``checkpoint`` to its end (bitwise the uninterrupted run)."""
    checkpoint = Path(checkpoint)
    if not checkpoint.exists():
        raise JamstressError(f"{checkpoint}: no checkpoint to resume from")
    return Shearer.resume(checkpoint, checkpoint_interval=checkpoint_interval, progress=progress,
                          threads=threads).run()
