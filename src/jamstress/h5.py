"""HDF5 files of packings and simulation checkpoints (schema: docs/hdf5_schema.md).

This module knows files, groups and plain dicts of arrays and attributes, not the objects stored:
a packing is the dict of ``Packing.to_record``, a model the dict of ``HertzMindlin.to_dict``, a
checkpoint's engine the arrays and attributes of ``Simulation.checkpoint_arrays/attributes``; the
classes build themselves from what is read here. Writes are atomic: the file is written under a temporary name in the target directory and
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

FORMAT = "jamstress"
SCHEMA_VERSION = 1
PARTICLE_FIELDS = ("ids", "positions", "radii", "masses", "inertia", "velocities", "omegas")
CONTACT_FIELDS = ("i", "j", "force", "spring")
WALL_FIELDS = ("i", "point", "force", "spring")  # spring: absent in files written before it was kept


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


def write_packing_group(f, record: dict, model: dict | None, metadata: dict | None) -> None:
    """Group /packing from ``record`` (``Packing.to_record``); the model (a dict) and the packing's
    metadata updated with ``metadata`` as JSON attributes of the file."""
    g = f.create_group("packing")
    g.create_dataset("box", data=np.array(record["box"]))
    for name in PARTICLE_FIELDS:
        g.create_dataset(name, data=record[name])
    for name in ("convention", "density", "periodic"):
        g.attrs[name] = record[name]
    for group, fields in (("contacts", CONTACT_FIELDS), ("wall_contacts", WALL_FIELDS)):
        c = g.create_group(group)
        for name in fields:
            c.create_dataset(name, data=record[group][name])
    if model is not None:
        f.attrs["model"] = json.dumps(model)
    meta = dict(record["metadata"])
    meta.update(metadata or {})
    try:
        f.attrs["metadata"] = json.dumps(meta)
    except TypeError as exc:
        raise JamstressError(f"metadata: not JSON-serialisable ({exc})") from None


def read_packing_group(f, path) -> dict:
    """The record written by ``write_packing_group`` (the input of ``Packing.from_record``)."""
    record = {name: _read(f, f"packing/{name}", path) for name in PARTICLE_FIELDS}
    record["box"] = tuple(_read(f, "packing/box", path))
    record["contacts"] = {name: _read(f, f"packing/contacts/{name}", path) for name in CONTACT_FIELDS}
    g = f["packing"]
    record["wall_contacts"] = ({name: _read(f, f"packing/wall_contacts/{name}", path) for name in WALL_FIELDS
                                if name != "spring" or name in g["wall_contacts"]} if "wall_contacts" in g else None)
    try:
        record["metadata"] = json.loads(f.attrs.get("metadata", "{}"))
    except json.JSONDecodeError:
        raise JamstressError(f"{path}: attribute 'metadata' is not valid JSON") from None
    try:
        record["convention"] = str(g.attrs["convention"])
        record["density"] = float(g.attrs["density"])
    except KeyError as exc:
        raise JamstressError(f"{path}: missing attribute {exc} of /packing") from None
    record["periodic"] = bool(g.attrs.get("periodic", True))
    return record


def save_packing(path, record: dict, *, model: dict | None = None, metadata: dict | None = None) -> Path:
    """Write a packing record (and optionally a model dict and extra metadata) to ``path`` atomically."""
    with atomic_h5(path) as f:
        f.attrs["kind"] = "packing"
        write_packing_group(f, record, model, metadata)
    return Path(path)


def load_packing_record(path) -> dict:
    with open_jamstress(path, "packing") as f:
        return read_packing_group(f, path)


def load_model(path) -> dict | None:
    """The model dict stored with a packing or checkpoint (``HertzMindlin.from_dict`` reads it), or None."""
    with open_jamstress(path) as f:
        text = f.attrs.get("model")
        return None if text is None else json.loads(text)


def load_metadata(path) -> dict:
    with open_jamstress(path) as f:
        return json.loads(f.attrs.get("metadata", "{}"))


def save_checkpoint(path, record: dict, model: dict, engine_arrays: dict, engine_attributes: dict,
                    metadata: dict | None = None, extra=None) -> Path:
    """Checkpoint: the packing record, the model dict, and group /engine with ``engine_arrays`` as datasets
    and ``engine_attributes`` as attributes. ``extra(f)``, if given, writes more groups into the open
    file before it is renamed into place."""
    with atomic_h5(path) as f:
        f.attrs["kind"] = "checkpoint"
        if extra is not None:
            extra(f)
        write_packing_group(f, record, model, metadata)
        e = f.create_group("engine")
        for name, value in engine_attributes.items():
            e.attrs[name] = value
        for name, arr in engine_arrays.items():
            e.create_dataset(name, data=arr)
    return Path(path)


def load_checkpoint(path, required_attributes=("dt", "skin", "step", "rebuilds")) -> dict:
    """What ``save_checkpoint`` wrote: {"packing": record, "model": dict, "engine_arrays": {...},
    "engine_attributes": {...}}, or a one-line JamstressError naming what is missing."""
    with open_jamstress(path, "checkpoint") as f:
        record = read_packing_group(f, path)
        text = f.attrs.get("model")
        if text is None:
            raise JamstressError(f"{path}: checkpoint without a model (attribute 'model')")
        if "engine" not in f:
            raise JamstressError(f"{path}: missing group /engine")
        e = f["engine"]
        attributes = {name: value.item() if hasattr(value, "item") else value for name, value in e.attrs.items()}
        missing = [name for name in required_attributes if name not in attributes]
        if missing:
            raise JamstressError(f"{path}: missing attribute '{missing[0]}' of /engine")
        arrays = {name: _read(f, f"engine/{name}", path) for name in e}
    return {"packing": record, "model": json.loads(text), "engine_arrays": arrays, "engine_attributes": attributes}
