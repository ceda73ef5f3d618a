"""Backend registry: each engine backend's name, the module that implements it and what it can do.

``Simulation(backend=…)``, ``compress(backend=…)`` and the ensembles go through this module: one
check (``get``), one capability table (``Backend.require``, the only "not on this backend"
refusal), one lazy load (``load``, so ``numba.cuda`` or LAMMPS are imported only when asked for).

The CPU engine ("numba") is the one built into ``Simulation`` and ``protocols.Compressor``; its
``module`` is None. Every other backend names a module, imported by name, that sits above
``simulation`` and ``protocols`` (it may import them; nothing below imports it) and provides

- ``run_simulation(sim, n_steps, force_tol) -> int``: ``Simulation.run`` there (state in and out
  of the given ``Simulation``), returning the steps done;
- ``compress_batch(packings, models, settings_list, *, progress=None) -> list[CompressionResult]``
  where the backend has the capability "device_protocol": the whole protocol of
  ``protocols.Compressor`` run by the backend itself, for one or more packings. Without it,
  ``compress`` drives the backend's ``Simulation.run`` cycle by cycle on the host.

Capabilities (``CAPABILITIES``); a backend refuses, in one line naming the field and the value,
whatever needs one it lacks:

- ``checkpoints``: compression checkpoints and bitwise resume;
- ``viscous_damping``: the background velocity damping (``viscous_damping`` > 0);
- ``capped_final_relax``: ``final_relax_steps`` (a longer cap for the final state and settling);
- ``unrelaxed_jamming``: ``jamming_requires_relaxed=False`` (capped states count as jammed);
- ``device_protocol``: the protocol runs on the backend (``module.compress_batch``);
- ``batching``: many systems in one call; an ensemble then runs every pending sample as one
  batch in the calling process instead of a pool of CPU workers;
- ``mpi_ranks``: one system on K MPI ranks (``compress(..., ranks=K)``; ``compress_batch`` then also
  takes ``ranks``, ``checkpoint`` and ``checkpoint_interval``).

Lever arms are listed apart (``Backend.lever_arms``). Another backend joins with ``register``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from .errors import fail
from .model import LEVER_ARMS

CAPABILITIES = ("checkpoints", "viscous_damping", "capped_final_relax", "unrelaxed_jamming", "device_protocol",
                "batching", "mpi_ranks")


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


register(Backend("numba", None, frozenset({"checkpoints", "viscous_damping", "capped_final_relax", "unrelaxed_jamming"}),
                 summary="CPU kernels (numba), threaded or serial, bitwise reproducible"))
register(Backend("cuda", "jamstress.cuda.batch", frozenset({"capped_final_relax", "unrelaxed_jamming",
                                                          "device_protocol", "batching"}),
                 summary="GPU engine (numba-cuda, FP64): B systems per launch, protocol decisions on the device"))
register(Backend("lammps", "jamstress.lammps_backend",
                 frozenset({"capped_final_relax", "unrelaxed_jamming", "device_protocol", "mpi_ranks"}),
                 lever_arms=("lammps",),
                 summary="LAMMPS does the MD on K MPI ranks (pip wheels lammps + mpich), the protocol driven per cycle; "
                 "its restart-file checkpoints (jamstress.lammps_backend.compress_lammps, the CLI) do not resume bitwise"))
