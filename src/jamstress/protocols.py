"""The paper's compression protocols (DESIGN.md §2.9): quasi-static compress/relax cycles to a target pressure.

One cycle: (i) one MD step after which L_x and L_y shrink by ``strain_step`` (affine, as LAMMPS
``fix deform … remap x`` at the end of a step); (ii) NVE until every |F_i| and every |τ_i| is
below ``force_tol``, for at most ``max_relax_steps`` (a short cap makes a finite-rate
compression; the final state then relaxes for up to ``final_relax_steps``, and compression goes
on if it falls short of the target). Cycles repeat until the pressure reaches the target.
Settling (``settle=True``) then gives back part of the last strain step until |P − target| ≤
``pressure_tolerance`` · target (also when the first cycle already passes the target: the start
then counts as unstressed); when that fails (a small packing can unjam on the way back)
the relaxed overshoot is kept, so the final P is never below the tolerance band (summary
``on_target`` says which). Summary ``relaxed`` says whether the final state met ``force_tol``;
it does not when its relaxation hit ``final_relax_steps`` or dt is too large for the damping, and
``run`` then warns. ``viscous_damping`` > 0 adds velocity damping (a parameter; the paper's protocol
is pure NVE); ``creep_damping`` replaces that rate from the first relaxation before jamming that reaches
``max_relax_steps`` (summary ``creep``: where); ``quench_until_jamming`` sets every velocity and spin to zero
after each relaxation before jamming (a departure too: a dilute phase that cannot heat).

Protocols:
- "frictional": μ throughout.
- "frictionless-until-jamming": μ = 0 until jamming, then μ restored with all springs zeroed.
- "agitated": random velocity kicks every ``agitation_every`` cycles until jamming, then plain cycles.

Jamming criterion (documented, tested): the first relaxed state whose contact pressure exceeds
``jamming_pressure`` (default 1e-4); with ``jamming_requires_relaxed=False`` a state stopped at
``max_relax_steps`` counts too if it has a rigid backbone: fewer than half of its particles are
rattlers (a hot gas near jamming has pressure from binary collisions, but no backbone). This is
for short caps, where states near jamming never fully relax. An unjammed state relaxed to
|F| < 1e-7 keeps a pressure of order the force tolerance (≲ 1e-6 here), while one strain step
past jamming already gives P ≈ k_n √R (R·strain)^{3/2} ≈ 1e-3 for the default k_n = 2e5, so the
threshold sits between.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from . import backends, protocol_run
from .errors import JamstressError, fail, one_line
from .model import HertzMindlin
from .packing import Packing
from .protocol_run import open_engine

PROTOCOLS = ("frictional", "frictionless-until-jamming", "agitated")
LOG_FIELDS = ("cycle", "md_steps", "packing_fraction", "pressure", "z", "z_mechanical", "rattler_fraction",
              "sliding_fraction", "kinetic_energy", "max_force", "max_torque", "converged", "jammed")


class CompressSettings(BaseModel):
    """Parameters of ``compress``; defaults from the paper (seed, "Materials and Methods") where it gives them."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    protocol: Literal["frictional", "frictionless-until-jamming", "agitated"] = "frictional"
    target_pressure: float = Field(72.0, gt=0, description="paper: 72 (reduced units)")
    strain_step: float = Field(2e-5, gt=0, lt=0.01, description="paper: 0.002% per cycle")
    force_tol: float = Field(1e-7, gt=0, description="paper: every |F|, |τ| < 1e-7")
    dt: float = Field(2e-4, gt=0)
    max_relax_steps: int = Field(2_000_000, gt=0, description="cap on MD steps of one relaxation")
    final_relax_steps: int | None = Field(None, gt=0, description="cap for the final state and the settling "
                                          "tries [max_relax_steps]")
    jamming_pressure: float = Field(1e-4, gt=0, description="relaxed P above this = jammed")
    jamming_requires_relaxed: bool = Field(True, description="False: a state stopped at max_relax_steps also "
                                           "counts (needed when the cap is short)")
    agitation_amplitude: float = Field(1e-3, ge=0, description="std of each velocity kick component")
    agitation_every: int = Field(10, gt=0, description="experiment: agitation every 10 compression steps")
    seed: int = Field(0, description="seed of the agitation kicks")
    pressure_tolerance: float = Field(0.01, gt=0, lt=1, description="final |P − target| / target")
    settle: bool = Field(True, description="undo part of the last strain step to land within the tolerance")
    max_cycles: int = Field(10_000_000, gt=0)
    skin: float | None = Field(None, gt=0)
    viscous_damping: float = Field(0.0, ge=0, description="velocity damping rate γ (1/time): v, ω × e^(−γ dt) after "
                                   "every MD step; paper: none stated, 0 = pure NVE")
    viscous_damping_until_jamming: bool = Field(False, description="switch viscous_damping off at jamming: a cold "
                                                "dilute phase, then the paper's NVE (a departure from the seed's "
                                                "protocol, which is NVE throughout)")
    creep_damping: float | None = Field(None, gt=0, description="from the first relaxation before jamming that "
                                        "stops at max_relax_steps, viscous_damping becomes this rate (1/time): a "
                                        "network formed in a strongly damped dilute phase then creeps faster to its "
                                        "relaxed states (issue 30; a departure from the seed's protocol)")
    quench_until_jamming: bool = Field(False, description="set every velocity and spin to zero after each cycle's "
                                       "relaxation until jamming (LAMMPS velocity all set 0 0 0 and set group all "
                                       "omega 0 0 0): each cycle starts at rest, as a minimiser's does, so the dilute "
                                       "phase cannot heat; then the paper's NVE (a departure from the seed's protocol)")

    @model_validator(mode="after")
    def _damping_to_switch_off(self):
        if self.viscous_damping_until_jamming and self.viscous_damping == 0.0:
            raise fail("viscous_damping_until_jamming", True, "needs a viscous_damping > 0 to switch off")
        if self.creep_damping is not None and self.viscous_damping == 0.0:
            raise fail("creep_damping", self.creep_damping, "needs a viscous_damping > 0 to replace")
        return self


def check_settings_on(backend: str, settings: CompressSettings, field: str = "") -> None:
    """Refuse, in one line, the settings that need a capability ``backend`` lacks (``field``: prefix of the name)."""
    b = backends.get(backend)
    prefix = f"{field}." if field else ""
    if settings.viscous_damping != 0.0:
        b.require("viscous_damping", f"{prefix}viscous_damping", settings.viscous_damping)
    if settings.creep_damping is not None:
        b.require("viscous_damping", f"{prefix}creep_damping", settings.creep_damping)
    if settings.quench_until_jamming:
        b.require("quench", f"{prefix}quench_until_jamming", settings.quench_until_jamming)
    if settings.final_relax_steps is not None:
        b.require("capped_final_relax", f"{prefix}final_relax_steps", settings.final_relax_steps)
    if not settings.jamming_requires_relaxed:
        b.require("unrelaxed_jamming", f"{prefix}jamming_requires_relaxed", settings.jamming_requires_relaxed)


def settings_from(**kwargs) -> CompressSettings:
    """Validate keyword settings; a bad value is a one-line JamstressError naming the key."""
    try:
        return CompressSettings(**kwargs)
    except ValidationError as exc:
        raise one_line(exc, default_key="settings") from None


class CompressionResult(protocol_run.ProtocolResult):
    """What ``compress`` returns: the final packing, the per-cycle log and a summary (``save``: metadata
    "compression" and "settings", group /compression_log)."""

    summary_key = "compression"
    settings_key = "settings"
    log_fields = LOG_FIELDS
    log_group = "compression_log"


def on_target(settings: CompressSettings, pressure: float) -> bool:
    """|P − target| ≤ pressure_tolerance · target."""
    return abs(pressure - settings.target_pressure) <= settings.pressure_tolerance * settings.target_pressure


def jamming_record(row: dict) -> dict:
    """What a summary keeps of the log row at jamming: packing_fraction, cycle, pressure, z_mechanical."""
    return {"packing_fraction": row["packing_fraction"], "cycle": row["cycle"], "pressure": row["pressure"],
            "z_mechanical": row["z_mechanical"]}


def protocol_summary(settings: CompressSettings, log: dict, *, cycles: int, settle_iterations: int,
                     wall_time_s: float, jamming: dict, velocities: np.ndarray, omegas: np.ndarray) -> dict:
    """The summary of a finished compression, from its per-cycle ``log`` (LOG_FIELDS → arrays or lists,
    the last row the final state), its counters, the ``jamming`` record ({} if it never jammed) and the
    final velocities (n, 2) and ω (n,). A pure function: every backend calls it on its own log."""
    log = {name: np.asarray(values) for name, values in log.items()}
    last = {name: log[name][-1] for name in LOG_FIELDS}
    s = settings
    return {
        "protocol": s.protocol, "n_particles": int(velocities.shape[0]),
        "cycles": int(cycles), "settle_iterations": int(settle_iterations),
        "md_steps": int(log["md_steps"].sum()), "wall_time_s": float(wall_time_s),
        "packing_fraction": float(last["packing_fraction"]), "pressure": float(last["pressure"]),
        "z": float(last["z"]), "z_mechanical": float(last["z_mechanical"]),
        "rattler_fraction": float(last["rattler_fraction"]), "sliding_fraction": float(last["sliding_fraction"]),
        "max_force": float(last["max_force"]), "max_torque": float(last["max_torque"]),
        "max_velocity": float(np.sqrt(np.sum(velocities**2, axis=1)).max()),
        "max_omega": float(np.abs(omegas).max()),
        "unconverged_cycles": int(np.sum(~log["converged"].astype(bool))),
        "on_target": bool(on_target(s, last["pressure"])),
        "relaxed": bool(last["converged"]),  # the final state met force_tol (the test of Compressor._relax)
        "jamming": jamming,
    }


def compression_result(packing: Packing, model: HertzMindlin, settings: CompressSettings, log: dict,
                       summary: dict) -> CompressionResult:
    """The CompressionResult of a finished compression: the final ``packing`` with the summary in its
    metadata ("compression"), the log as arrays."""
    log = {name: np.asarray(values) for name, values in log.items()}
    packing = packing.replace(metadata={**packing.metadata, "compression": summary})
    return CompressionResult(packing=packing, model=model, settings=settings, log=log, summary=summary)


def read_compression_log(path) -> dict:
    """The per-cycle log of a compressed packing file or checkpoint, as arrays."""
    return protocol_run.read_log(path, LOG_FIELDS, "compression_log")


def start_model(model: HertzMindlin, settings: CompressSettings) -> HertzMindlin:
    """The model a protocol starts with: μ = 0 for "frictionless-until-jamming", else ``model``."""
    return model.with_mu(0.0) if settings.protocol == "frictionless-until-jamming" else model


class Compressor(protocol_run.CycleProtocol):
    """Runs one protocol cycle by cycle on a protocol engine (protocol_engine.py), with checkpoints;
    ``compress`` is the one-call form.

    ``packing``: the start, on ``backend``'s engine (``open_engine``); or None with ``engine``, one already
    opened (the lammps backend's ranks open theirs on a shared work directory)."""

    run_name = "compress"
    settings_type = CompressSettings
    log_fields = LOG_FIELDS
    log_group = "compression_log"

    def __init__(self, packing: Packing | None, model: HertzMindlin, settings: CompressSettings, *,
                 checkpoint: str | Path | None = None, checkpoint_interval: float = 300.0,
                 progress: Callable[[dict], None] | None = None, threads: int | None = None,
                 backend: str = "numba", engine=None):
        check_settings_on(backend, settings)
        if engine is None and packing is not None:
            engine = open_engine(backend, packing, start_model(model, settings), settings, threads=threads)
        super().__init__(model, settings, checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
                         progress=progress, backend=backend, engine=engine)
        self.rng = np.random.default_rng(settings.seed)
        self.jammed = False
        self.jamming = {}  # packing_fraction, cycle, pressure at jamming
        self.phase = "compress"
        self.settle_iterations = 0
        self.creep = {}  # packing_fraction, cycle where creep_damping took over

    def _state(self) -> dict:
        return {"cycle": self.cycle, "phase": self.phase, "jammed": self.jammed, "jamming": dict(self.jamming),
                "settle_iterations": self.settle_iterations, "rng": self.rng.bit_generator.state,
                "creep": dict(self.creep)}

    def _set_state(self, state: dict) -> None:
        self.cycle, self.phase, self.jammed = state["cycle"], state["phase"], state["jammed"]
        self.jamming, self.settle_iterations = dict(state["jamming"]), state["settle_iterations"]
        self.rng.bit_generator.state = state["rng"]
        self.creep = dict(state.get("creep", {}))  # checkpoints from before creep_damping have none

    def _progress_extra(self) -> dict:
        """The target, the strain step, the phase and the settling tries."""
        s = self.settings
        return {"target_pressure": s.target_pressure, "strain_step": s.strain_step, "phase": self.phase,
                "settle_iterations": self.settle_iterations}

    def _record(self, steps: int, converged: bool) -> dict:
        return self._append({"cycle": self.cycle, "md_steps": steps, **self.engine.observe(), "converged": converged,
                             "jammed": self.jammed})

    def _check_jamming(self, row: dict) -> None:
        s = self.settings
        if self.jammed or row["pressure"] <= s.jamming_pressure:
            return
        if not row["converged"] and (s.jamming_requires_relaxed or row["rattler_fraction"] >= 0.5):
            return  # an unrelaxed state counts only with a rigid backbone, not a gas of collisions
        self.jammed = True
        self.log["jammed"][-1] = True
        self.jamming = jamming_record(row)
        if self.settings.protocol == "frictionless-until-jamming":
            self.engine.switch_friction_on(self.model)
        if self.settings.viscous_damping_until_jamming:
            self.engine.set_viscous_damping(0.0)

    def _cycle(self) -> dict:
        s = self.settings
        if s.protocol == "agitated" and not self.jammed and self.cycle % s.agitation_every == 0:
            self.engine.add_to_velocities(s.agitation_amplitude * self.rng.standard_normal((self.engine.n, 2)))
        self.engine.step_and_deform(1.0 - s.strain_step)
        steps, converged = self._relax()
        self.cycle += 1
        row = self._record(1 + steps, converged)
        self._check_jamming(row)
        if s.creep_damping is not None and not converged and not self.jammed and not self.creep:
            self.engine.set_viscous_damping(s.creep_damping)
            self.creep = {"packing_fraction": row["packing_fraction"], "cycle": self.cycle}
        if s.quench_until_jamming and not self.jammed:
            self.engine.quench()  # after the row: the log keeps the relaxed state's kinetic energy
        return row

    @property
    def _final_cap(self) -> int:
        return self.settings.final_relax_steps or self.settings.max_relax_steps

    def _on_target(self, row: dict) -> bool:
        return on_target(self.settings, row["pressure"])
    def _settle(self, row: dict) -> dict:
        """Undo part of the last strain step until |P − target| ≤ tol · target (20 tries at most;
        if they fail, ``run`` restores the overshooting state, so the final P is ≥ the target).

        The strain (relative to the overshooting state) is bracketed between the last cycle below
        the target (−strain_step) and the overshoot (0); each try is the secant point of the
        bracket, or its midpoint when the secant leaves it (pressure is history-dependent with
        friction, so tries never leave the last strain step). When the first cycle already passes
        the target there is no cycle below it: the start counts as unstressed, P = 0 at
        −strain_step (exact for a start without contacts, such as ``Packing.random``). Every
        backend follows this rule (tests/test_protocol_backends.py).
        """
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
            self.engine.step_and_deform(math.exp(-(target_strain - strain)))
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

    def _run(self, stop_after_cycles: int | None) -> CompressionResult | None:
        """Cycle until the target pressure (then settle); ``run`` (protocol_run.CycleProtocol) calls it."""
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
                stop = stop_after_cycles is not None and done_here >= stop_after_cycles and self.phase == "compress"
                if self._end_of_cycle(row, stop):
                    return None
            if self.phase == "settle":
                last = {name: self.log[name][-1] for name in LOG_FIELDS}
                if not last["converged"] and self._final_cap > s.max_relax_steps:
                    steps, converged = self._relax(self._final_cap)
                    last = self._record(steps, converged)
                    self._check_jamming(last)  # the first relaxed state may be this one
                    self._report(last)
                if last["pressure"] < (1 - s.pressure_tolerance) * s.target_pressure:
                    self.phase = "compress"  # the relaxed state fell short: compress on
                    continue
                if s.settle and not self._on_target(last):
                    overshoot = self.engine.save_state()
                    if not self._on_target(self._settle(last)):
                        # small packings can unjam when strain is given back: keep the relaxed overshoot, and its
                        # row (an engine that hands over through a setup, LAMMPS, would observe it a little changed)
                        self.engine.restore_state(overshoot)
                        self._append({**last, "md_steps": 0, "jammed": self.jammed})
                self.phase = "done"
        self._account_time()
        if self.checkpoint is not None:
            self.save_checkpoint()
        result = self._result()
        if not result.summary["relaxed"]:
            warnings.warn(f"final state not relaxed: max |F| = {result.summary['max_force']:.3g}, max |τ| = "
                          f"{result.summary['max_torque']:.3g}, force_tol = {s.force_tol:g} (raise final_relax_steps, "
                          "or lower dt if the damping is strong)", RuntimeWarning, stacklevel=2)
        return result

    def _result(self) -> CompressionResult:
        packing = self.engine.final_packing()
        summary = protocol_summary(self.settings, self.log, cycles=self.cycle, settle_iterations=self.settle_iterations,
                                   wall_time_s=self.elapsed, jamming=self.jamming, velocities=packing.velocities,
                                   omegas=packing.omegas)
        summary.update(self.engine.summary_extra())
        if self.settings.creep_damping is not None:
            summary["creep"] = dict(self.creep)
        return compression_result(packing, self.model, self.settings, self.log, summary)


def compress(packing: Packing, model: HertzMindlin, protocol: str = "frictional", *,
             checkpoint=None, checkpoint_interval: float = 300.0, progress=None, backend: str = "numba",
             ranks: int = 1, **settings) -> CompressionResult:
    """Compress ``packing`` quasi-statically with ``protocol`` until the target pressure (module docstring).

    Keyword settings are those of ``CompressSettings`` (target_pressure=72, strain_step=2e-5,
    force_tol=1e-7, dt=2e-4, ...). Returns a CompressionResult (final packing, per-cycle log, summary).
    ``backend``: a name of ``jamstress.backends``. One with the capability "device_protocol" runs the
    whole protocol itself ("cuda": on the GPU, ``jamstress.cuda.compress_batch``; ``progress`` gets each
    log row); one with "mpi_ranks" ("lammps") runs ``Compressor`` on each of its ``ranks`` MPI ranks
    (``jamstress.lammps_backend``); any other runs ``Compressor`` here. Settings a backend cannot honour
    (checkpoints on "cuda") are refused in one line. ``resume_compress`` continues from a checkpoint.
    """
    if not isinstance(packing, Packing):
        raise fail("packing", type(packing).__name__, "expected a jamstress.Packing")
    if not isinstance(model, HertzMindlin):
        raise fail("model", type(model).__name__, "expected a jamstress.HertzMindlin")
    s = settings_from(protocol=protocol, **settings)
    return _run_protocol(backend, ranks, (packing, model, s), None, checkpoint, checkpoint_interval, progress)


def resume_compress(checkpoint, *, checkpoint_interval: float = 300.0, progress=None, backend: str = "numba",
                    ranks: int = 1) -> CompressionResult:
    """Continue the compression of ``checkpoint`` (written by ``compress(..., checkpoint=…)`` on ``backend``) to
    its end, checkpointing into the same file."""
    checkpoint = Path(checkpoint)
    if not checkpoint.exists():
        raise JamstressError(f"{checkpoint}: no checkpoint to resume from")
    return _run_protocol(backend, ranks, None, checkpoint, checkpoint, checkpoint_interval, progress)


def branch_checkpoint(source, target, **changes) -> Path:
    """Copy the compress checkpoint ``source`` (state, cycle, RNG, log) to ``target`` with its settings changed by
    ``changes`` (CompressSettings fields, validated: a bad value is a one-line JamstressError) and the engine's
    global damping at the new ``viscous_damping``; ``resume_compress(target)`` runs the branch on. The source must
    be unjammed and its damping never changed by ``creep_damping``, so that its engine's rate is its settings' and
    the branch's is the new settings'. Written to a temp file, then renamed."""
    import json
    import os
    import shutil

    import h5py

    source, target = Path(source), Path(target)
    if not source.is_file():
        raise JamstressError(f"{source}: no checkpoint there")
    with h5py.File(source, "r") as f:
        if "protocol" not in f or f["protocol"].attrs.get("run") != "compress":
            raise JamstressError(f"{source}: not a compress checkpoint")
        state = json.loads(f["protocol"].attrs["state"])
        own = CompressSettings.model_validate_json(f["protocol"].attrs["settings"])
    if state["jammed"] or state.get("creep"):
        raise JamstressError(f"{source}: jammed or past its creep_damping switch already; branch it before")
    settings = settings_from(**{**own.model_dump(), **changes})
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    shutil.copyfile(source, tmp)
    with h5py.File(tmp, "r+") as f:
        f["protocol"].attrs["settings"] = settings.model_dump_json()
        f["engine"].attrs["viscous_damping"] = float(settings.viscous_damping)
    os.replace(tmp, target)
    return target


def _run_protocol(backend: str, ranks: int, start: tuple | None, resume: Path | None, checkpoint,
                  checkpoint_interval: float, progress) -> CompressionResult:
    """``start`` (packing, model, settings) or ``resume`` (a checkpoint) on ``backend`` (``compress``)."""
    b = backends.get(backend)
    if checkpoint is not None:
        b.require("checkpoints", "checkpoint", str(checkpoint))
    if start is not None:
        check_settings_on(backend, start[2])
        if not start[0].periodic:
            b.require("walls", "packing.periodic", False)
    if ranks != 1:
        b.require("mpi_ranks", "ranks", ranks)
    if b.supports("device_protocol"):  # no checkpoints there: a start
        packing, model, s = start
        report = None if progress is None else (lambda system, row: progress(row))
        return backends.load(backend).compress_batch([packing], model, [s], progress=report)[0]
    if b.supports("mpi_ranks"):
        packing, model, s = start or (None, None, None)
        return backends.load(backend).compress_on_ranks(packing, model, s, ranks=ranks, checkpoint=checkpoint,
                                                        checkpoint_interval=checkpoint_interval, progress=progress,
                                                        resume=resume)
    if resume is not None:
        runner = Compressor.resume(resume, checkpoint_interval=checkpoint_interval, progress=progress, backend=backend)
    else:
        packing, model, s = start
        runner = Compressor(packing, model, s, checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
                            progress=progress, backend=backend)
    return runner.run()
