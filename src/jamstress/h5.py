"""HDF5 files of packings and simulation checkpoints (schema: docs/hdf5_schema.md).

Writes are atomic: the file is written under a temporary name in the target directory and
renamed over the target only when complete, so a failed save leaves any existing file intact.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

from ._umask import umask_file_mode
from ._version import __version__
from .errors import JamstressError
from .model import HertzMindlin
from .packing import Contacts, Packing, WallContacts

FORMAT = "jamstress"
SCHEMA_VERSION = 1
PARTICLE_FIELDS = ("ids", "positions", "radii", "masses", "inertia", "velocities", "omegas")
CONTACT_FIELDS = ("i", "j", "force", "spring")
WALL_FIELDS = ("i", "point", "force")


def _version() -> str:
    return __version__


@contextmanager
def atomic_h5(path):
    """Open a temporary HDF5 file beside ``path``; rename it onto ``path`` only if the block succeeds."""
    path = Path(path)
    if path.is_dir():
        raise JamstressError(f"{path}: is a directory, expected a file name")
    if not path.parent.exists():
        raise JamstressError(f"{path}: directory {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, umask_file_mode())  # mkstemp's 0600 would make results private to their owner
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["jamstress_version"] = _version()
            f.attrs["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
            yield f
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextmanager
def open_jamstress(path, kind: str | None = None):
    """Open a jamstress HDF5 file for reading, or raise a one-line JamstressError naming what is wrong."""
    path = Path(path)
    if not path.exists():
        raise JamstressError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise JamstressError(f"{path}: not a readable HDF5 file (truncated or damaged?): {str(exc).splitlines()[0]}") from None
    with f:
        if f.attrs.get("format") != FORMAT:
            raise JamstressError(f"{path}: not a jamstress file (attribute 'format' is {f.attrs.get('format')!r})")
        version = int(f.attrs.get("schema_version", -1))
        if version > SCHEMA_VERSION or version < 1:
            raise JamstressError(f"{path}: schema_version {version} is not supported (this jamstress reads 1..{SCHEMA_VERSION})")
        if kind is not None and f.attrs.get("kind") != kind and not (kind == "packing" and "packing" in f):
            raise JamstressError(f"{path}: holds a {f.attrs.get('kind')!r}, expected a {kind!r}")
        yield f


def _read(f, name, path):
    try:
        return f[name][()]
    except KeyError:
        raise JamstressError(f"{path}: missing dataset /{name}") from None
    except OSError as exc:
        raise JamstressError(f"{path}: dataset /{name} is damaged: {str(exc).splitlines()[0]}") from None


def _write_packing(f, packing: Packing, model: HertzMindlin | None, metadata: dict | None) -> None:
    g = f.create_group("packing")
    g.create_dataset("box", data=np.array(packing.box))
    for name in PARTICLE_FIELDS:
        g.create_dataset(name, data=getattr(packing, name))
    g.attrs["convention"] = packing.convention
    g.attrs["density"] = packing.density
    c = g.create_group("contacts")
    for name in CONTACT_FIELDS:
        c.create_dataset(name, data=getattr(packing.contacts, name))
    g.attrs["periodic"] = packing.periodic
    w = g.create_group("wall_contacts")
    for name in WALL_FIELDS:
        w.create_dataset(name, data=getattr(packing.wall_contacts, name))
    if model is not None:
        f.attrs["model"] = json.dumps(model.to_dict())
    meta = dict(packing.metadata)
    meta.update(metadata or {})
    try:
        f.attrs["metadata"] = json.dumps(meta)
    except TypeError as exc:
        raise JamstressError(f"metadata: not JSON-serialisable ({exc})") from None


def _read_packing(f, path) -> Packing:
    fields = {name: _read(f, f"packing/{name}", path) for name in PARTICLE_FIELDS}
    contacts = Contacts(**{name: _read(f, f"packing/contacts/{name}", path) for name in CONTACT_FIELDS})
    g = f["packing"]
    walls = None
    if "wall_contacts" in g:
        walls = WallContacts(**{name: _read(f, f"packing/wall_contacts/{name}", path) for name in WALL_FIELDS})
    try:
        meta = json.loads(f.attrs.get("metadata", "{}"))
    except json.JSONDecodeError:
        raise JamstressError(f"{path}: attribute 'metadata' is not valid JSON") from None
    try:
        return Packing(box=tuple(_read(f, "packing/box", path)), contacts=contacts, convention=str(g.attrs["convention"]),
                       density=float(g.attrs["density"]), metadata=meta,
                       periodic=bool(g.attrs.get("periodic", True)), wall_contacts=walls, **fields)
    except JamstressError as exc:
        raise JamstressError(f"{path}: {exc}") from None
    except KeyError as exc:
        raise JamstressError(f"{path}: missing attribute {exc} of /packing") from None


def save_packing(path, packing: Packing, *, model: HertzMindlin | None = None, metadata: dict | None = None) -> Path:
    """Write ``packing`` (and optionally its model and extra metadata) to ``path`` atomically."""
    with atomic_h5(path) as f:
        f.attrs["kind"] = "packing"
        _write_packing(f, packing, model, metadata)
    return Path(path)


def load_packing(path) -> Packing:
    with open_jamstress(path, "packing") as f:
        return _read_packing(f, path)


def load_model(path) -> HertzMindlin | None:
    """The model stored with a packing or checkpoint, or None."""
    with open_jamstress(path) as f:
        text = f.attrs.get("model")
        return None if text is None else HertzMindlin.from_dict(json.loads(text))


def load_metadata(path) -> dict:
    with open_jamstress(path) as f:
        return json.loads(f.attrs.get("metadata", "{}"))


def save_simulation(path, sim, metadata: dict | None = None, extra=None) -> Path:
    """Checkpoint: the packing, the model, and /engine with ``sim.checkpoint_arrays()`` as datasets and
    ``sim.checkpoint_attributes()`` (dt, skin, step, …) as attributes.

    ``extra(f)``, if given, writes more groups into the open file before it is renamed into place.
    """
    with atomic_h5(path) as f:
        f.attrs["kind"] = "checkpoint"
        if extra is not None:
            extra(f)
        _write_packing(f, sim.packing, sim.model, metadata)
        e = f.create_group("engine")
        for name, value in sim.checkpoint_attributes().items():
            e.attrs[name] = value
        for name, arr in sim.checkpoint_arrays().items():
            e.create_dataset(name, data=arr)
    return Path(path)


def load_simulation(path, *, threads: int | None = None):
    from .simulation import Simulation

    with open_jamstress(path, "checkpoint") as f:
        packing = _read_packing(f, path)
        text = f.attrs.get("model")
        if text is None:
            raise JamstressError(f"{path}: checkpoint without a model (attribute 'model')")
        model = HertzMindlin.from_dict(json.loads(text))
        if "engine" not in f:
            raise JamstressError(f"{path}: missing group /engine")
        e = f["engine"]
        attributes = {name: value.item() if hasattr(value, "item") else value for name, value in e.attrs.items()}
        missing = [name for name in ("dt", "skin", "step", "rebuilds") if name not in attributes]
        if missing:
            raise JamstressError(f"{path}: missing attribute '{missing[0]}' of /engine")
        names = list(Simulation.CHECKPOINT_ARRAYS) + (["order"] if "order" in e else [])
        arrays = {name: _read(f, f"engine/{name}", path) for name in names}
    sim = Simulation(packing, model, float(attributes["dt"]), skin=float(attributes["skin"]), threads=threads,
                     check_dt=False, viscous_damping=float(attributes.get("viscous_damping", 0.0)))
    try:
        sim.restore_checkpoint(arrays, attributes)
    except JamstressError as exc:
        raise JamstressError(f"{path}: {exc}") from None
    return sim
