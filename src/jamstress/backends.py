"""Backend registry: each engine backend's name, the module that implements it and what it can do.

``Simulation(backend=…)``, ``compress(backend=…)`` and the ensembles go through this module: one
check (``get``), one capability table (``Backend.require``, the only "not on this backend"
refusal), one lazy load (``load``, so ``numba.cuda`` or LAMMPS are imported only when asked for).

The CPU engine ("numba") is the one built into ``Simulation``; its ``module`` is None. Every
protocol but a device one is ``protocols.Compressor`` driving a protocol engine (protocol_engine.py).
Every other backend names a module, imported by name, that sits above ``simulation`` and
``protocols`` (it may import them; nothing below imports it) and provides

- ``run_simulation(sim, n_steps, force_tol) -> int``, where it steps a ``Simulation`` ("cuda"):
  ``Simulation.run`` there (state in and out of the given ``Simulation``), returning the steps done;
  ``Compressor`` then drives that Simulation cycle by cycle on the host;
- ``open_engine(packing, model, settings)`` and ``load_engine(checkpoint)``, where it has a protocol
  engine of its own ("lammps": ``LammpsEngine``);
- ``compress_batch(packings, models, settings_list, *, progress=None) -> list[CompressionResult]``
  where the backend has the capability "device_protocol": the protocol of ``protocols.Compressor``
  run by the backend itself, for one or more packings;
- ``compress_on_ranks(packing, model, settings, *, ranks, checkpoint, checkpoint_interval, progress,
  resume) -> CompressionResult`` and ``world_rank()`` where it has "mpi_ranks": ``Compressor`` on each
  of K MPI ranks, launched by the backend.

Capabilities (``CAPABILITIES``); a backend refuses, in one line naming the field and the value,
whatever needs one it lacks:

- ``checkpoints``: compression checkpoints and resume;
- ``bitwise_resume``: a resumed compression is bit for bit the uninterrupted one (the ensembles' workers
  need it: a sample's result must not depend on where it was interrupted);
- ``viscous_damping``: the background velocity damping (``viscous_damping`` > 0);
- ``quench``: every velocity and spin zeroed after each relaxation until jamming (``quench_until_jamming``);
- ``walls``: walled frames (``Packing(periodic=False)``: flat walls as LAMMPS ``fix wall/gran``);
- ``capped_final_relax``: ``final_relax_steps`` (a longer cap for the final state and settling);
- ``unrelaxed_jamming``: ``jamming_requires_relaxed=False`` (capped states count as jammed);
- ``device_protocol``: the protocol runs on the device (``module.compress_batch``);
- ``batching``: many systems in one call; an ensemble then runs every pending sample as one
  batch in the calling process instead of a pool of CPU workers;
- ``mpi_ranks``: one system on K MPI ranks (``compress(..., ranks=K)``, ``module.compress_on_ranks``).

Lever arms are listed apart (``Backend.lever_arms``). Another backend joins with ``register``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from .errors import fail
from .model import LEVER_ARMS

CAPABILITIES = ("checkpoints", "bitwise_resume", "viscous_damping", "quench", "walls", "capped_final_relax",
                "unrelaxed_jamming", "device_protocol", "batching", "mpi_ranks")


@dataclass(frozen=True)
class Backend:
    """One backend: ``name``, its implementing ``module`` (None: the CPU engine of Simulation itself),
    its ``capabilities`` (a subset of CAPABILITIES), the ``lever_arms`` it implements and a one-line ``summary``."""

    name: str
    module: str | None
    capabilities: frozenset
    lever_arms: tuple = LEVER_ARMS
    summary: str = ""

    def __post_init__(self):
        unknown = set(self.capabilities) - set(CAPABILITIES)
        if unknown:
            raise fail("capabilities", sorted(unknown), f"expected a subset of {CAPABILITIES}")
        object.__setattr__(self, "capabilities", frozenset(self.capabilities))

    def supports(self, capability: str) -> bool:
        if capability not in CAPABILITIES:
            raise ValueError(f"unknown capability {capability!r}")
        return capability in self.capabilities

    def require(self, capability: str, field: str, value) -> None:
        """Refuse ``field = value`` in one line when this backend lacks ``capability``."""
        if not self.supports(capability):
            having = ", ".join(b.name for b in _REGISTRY.values() if capability in b.capabilities) or "none"
            raise fail(field, value, f"needs {capability.replace('_', ' ')}, which the {self.name} backend does "
                       f"not have (backends with it: {having})")

    def require_lever_arm(self, lever_arm: str, field: str = "model.lever_arm") -> None:
        if lever_arm not in self.lever_arms:
            raise fail(field, lever_arm, f"the {self.name} backend implements lever arms {', '.join(self.lever_arms)}")


_REGISTRY: dict[str, Backend] = {}


def register(backend: Backend) -> Backend:
    """Add (or replace) a backend; returns it."""
    if not isinstance(backend, Backend):
        raise fail("backend", type(backend).__name__, "expected a jamstress.backends.Backend")
    _REGISTRY[backend.name] = backend
    return backend


def names() -> tuple:
    """The registered backend names, in registration order."""
    return tuple(_REGISTRY)


def get(name: str) -> Backend:
    """The backend called ``name``; an unknown name is a one-line JamstressError."""
    backend = _REGISTRY.get(name) if isinstance(name, str) else None
    if backend is None:
        raise fail("backend", name, f"expected one of {', '.join(_REGISTRY)}")
    return backend


def load(name: str):
    """The implementing module of backend ``name``, imported on first use (None for the CPU engine)."""
    backend = get(name)
    return None if backend.module is None else importlib.import_module(backend.module)


register(Backend("numba", None, frozenset({"checkpoints", "bitwise_resume", "viscous_damping", "quench", "walls",
                                           "capped_final_relax", "unrelaxed_jamming"}),
                 summary="CPU kernels (numba), threaded or serial, bitwise reproducible"))
register(Backend("cuda", "jamstress.cuda.batch", frozenset({"capped_final_relax", "unrelaxed_jamming",
                                                          "device_protocol", "batching"}),
                 summary="GPU engine (numba-cuda, FP64): B systems per launch, protocol decisions on the device"))
register(Backend("lammps", "jamstress.lammps_backend",
                 frozenset({"checkpoints", "quench", "capped_final_relax", "unrelaxed_jamming", "mpi_ranks"}),
                 lever_arms=("lammps",),
                 summary="LAMMPS does the MD on K MPI ranks (pip wheels lammps + mpich) under the one Compressor; its "
                 "restart-file checkpoints do not resume bitwise"))
