"""Spring history files: the tangential springs keyed by particle ids in a small HDF5 file.

LAMMPS data files carry no tangential history; jamstress writes it beside them and reads it back
(``read_lammps(history=...)``), so springs survive a round trip through LAMMPS files exactly.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ...h5 import atomic_h5
from ...packing import Contacts, Packing
from .._files import existing_file, file_error

HISTORY_KIND = "spring_history"


def write_spring_history(packing: Packing, path) -> Path:
    """The tangential springs of ``packing.contacts`` keyed by particle ids, as a small HDF5 file.

    Datasets ``id1``, ``id2`` (int64 particle ids) and ``spring`` ((M, 2), ξ seen from id1);
    attributes ``format = "jamstress"``, ``kind = "spring_history"``. LAMMPS cannot read it
    (its data files carry no history); :func:`read_lammps` (``history=``) can.
    """
    c = packing.contacts
    with atomic_h5(path) as f:
        f.attrs["kind"] = HISTORY_KIND
        f.create_dataset("id1", data=packing.ids[c.i])
        f.create_dataset("id2", data=packing.ids[c.j])
        f.create_dataset("spring", data=c.spring)
    return Path(path)


def read_spring_history(path):
    """(id1, id2, spring) from a file written by :func:`write_spring_history`."""
    path = existing_file(path, "history file")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise file_error(path, None, "not a readable HDF5 file (truncated or damaged?)") from None
    with f:
        if f.attrs.get("kind") != HISTORY_KIND:
            raise file_error(path, None, f"not a spring history file (attribute 'kind' is {f.attrs.get('kind')!r})")
        try:
            id1, id2, spring = (np.asarray(f[n][()]) for n in ("id1", "id2", "spring"))
        except KeyError as exc:
            raise file_error(path, None, f"missing dataset {exc}") from None
    if id1.shape != id2.shape or spring.shape != (id1.shape[0], 2):
        raise file_error(path, None, f"inconsistent shapes id1 {id1.shape}, id2 {id2.shape}, spring {spring.shape}")
    return id1.astype(np.int64), id2.astype(np.int64), spring.astype(np.float64)


def _apply_history(path, packing: Packing, contacts: Contacts | None) -> Contacts:
    id1, id2, spring = read_spring_history(path)
    ids = packing.ids
    order = np.argsort(ids)
    def index(v, name):
        pos = np.minimum(np.searchsorted(ids[order], v), len(ids) - 1)
        bad = np.nonzero(ids[order][pos] != v)[0]
        if bad.size:
            raise file_error(path, None, f"{name}[{bad[0]}] = {v[bad[0]]}: no particle with this id")
        return order[pos]
    hi_, hj = index(id1, "id1"), index(id2, "id2")
    flip = hi_ > hj
    lo, hi = np.where(flip, hj, hi_), np.where(flip, hi_, hj)
    spring = np.where(flip[:, None], -spring, spring)
    n = len(ids)
    if contacts is None:
        order2 = np.argsort(lo * n + hi)
        return Contacts(i=lo[order2], j=hi[order2], spring=spring[order2])
    key_c = np.minimum(contacts.i, contacts.j) * n + np.maximum(contacts.i, contacts.j)
    sign_c = np.where(contacts.i < contacts.j, 1.0, -1.0)
    pos_of = {int(k): m for m, k in enumerate(key_c)}
    new = np.zeros_like(contacts.spring)
    for m, k in enumerate(lo * n + hi):
        slot = pos_of.get(int(k))
        if slot is None:
            if np.any(spring[m] != 0):
                raise file_error(path, None, f"spring of pair {id1[m]}-{id2[m]}: the pair is not a contact of the pairs file")
            continue
        new[slot] = sign_c[slot] * spring[m]
    return Contacts(i=contacts.i, j=contacts.j, force=contacts.force, spring=new)
