"""Experimental packings: the CSV/HDF5 schema (docs/experimental_schema.md), PeGS .mat files, force balance.

An imported experiment is ``Packing(periodic=False, box=frame size, wall_contacts=...)`` with
positions shifted so that the frame's lower-left corner is the origin, the y axis pointing up,
and lengths in units of the small-disk diameter (or a given length). Forces keep the file's
unit (recorded in ``metadata["force_unit"]``).

Each contact's force is the force on particle ``i`` from ``j`` (on the particle from the wall
for wall contacts). When a file reports a contact from both sides (as PeGS does: each disk is
fitted on its own), the two measurements are averaged, F = ½(F_i←j − F_j←i), and the largest
action–reaction mismatch |F_i←j + F_j←i| / max(|F_i←j|, |F_j←i|) is kept in
``metadata["action_reaction_mismatch"]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..errors import JamstressError
from ..geometry import minimum_image
from ..h5 import atomic_h5
from ..packing import Contacts, Packing, WallContacts
from ._files import atomic_texts, existing_file, file_error

__all__ = ["read_experiment", "read_experiment_csv", "read_experiment_h5", "write_experiment_csv",
           "write_experiment_h5", "read_pegs", "SCHEMA_VERSION"]

SCHEMA_VERSION = 1
WALL = -1
_META_KEYS = ("length_unit", "force_unit", "frame", "y_axis", "small_diameter", "schema")


# ---------------------------------------------------------------------------------------------
# assembling a walled packing
# ---------------------------------------------------------------------------------------------


@dataclass
class _Raw:
    """An experiment in the file's own coordinates and units, rows in file order."""

    source: str
    ids: np.ndarray
    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    where: list  # per particle: "file:line" for errors
    c_id1: np.ndarray
    c_id2: np.ndarray
    c_force: np.ndarray  # (M, 2) force on id1, in file axes
    c_point: np.ndarray  # (M, 2) contact point in file axes (NaN when not given)
    c_where: list
    frame: tuple | None
    y_down: bool
    unit: float | None  # file lengths per packing length unit (None: small diameter)
    meta: dict


def _assemble(raw: _Raw) -> Packing:
    n = len(raw.ids)
    if n == 0:
        raise JamstressError(f"{raw.source}: no particles")
    order = np.argsort(raw.ids, kind="stable")
    sid = raw.ids[order]
    dup = np.nonzero(np.diff(sid) == 0)[0]
    if dup.size:
        k = order[dup[0] + 1]
        raise JamstressError(f"{raw.where[k]}: particle id {raw.ids[k]} appears twice")
    bad = np.nonzero(~(raw.r > 0))[0]
    if bad.size:
        raise JamstressError(f"{raw.where[bad[0]]}: radius {raw.r[bad[0]]!r} must be positive")
    if raw.frame is None:
        frame = (float(np.min(raw.x - raw.r)), float(np.min(raw.y - raw.r)),
                 float(np.max(raw.x + raw.r)), float(np.max(raw.y + raw.r)))
    else:
        frame = tuple(float(v) for v in raw.frame)
    x0, y0, x1, y1 = frame
    if not (x1 > x0 and y1 > y0):
        raise JamstressError(f"{raw.source}: frame = {frame}: expected xmin ymin xmax ymax with xmax > xmin, ymax > ymin")
    unit = 2.0 * float(np.min(raw.r)) if raw.unit is None else float(raw.unit)
    if not (math.isfinite(unit) and unit > 0):
        raise JamstressError(f"{raw.source}: length unit {unit!r} must be a positive length")
    # file axes -> physical (y up, origin lower-left corner), in units of `unit`
    sy = -1.0 if raw.y_down else 1.0

    def to_phys(x, y):
        py = (y1 - y) if raw.y_down else (y - y0)
        return np.stack([(x - x0) / unit, py / unit], axis=-1)

    pos = to_phys(raw.x, raw.y)
    radii = raw.r / unit
    box = ((x1 - x0) / unit, (y1 - y0) / unit)
    outside = np.nonzero(np.any((pos < 0) | (pos > np.array(box)), axis=1))[0]
    if outside.size:
        k = outside[0]
        raise JamstressError(f"{raw.where[k]}: particle {raw.ids[k]} centre ({raw.x[k]!r}, {raw.y[k]!r}) lies outside the frame "
                             f"{frame}")
    index = {int(v): k for k, v in enumerate(raw.ids)}
    force = raw.c_force * np.array([1.0, sy])
    # particle–particle and wall contacts
    pi, pj, pf, pw = [], [], [], []
    wi, wp, wf = [], [], []
    for m in range(len(raw.c_id1)):
        a = index.get(int(raw.c_id1[m]))
        if a is None:
            raise JamstressError(f"{raw.c_where[m]}: id1 = {raw.c_id1[m]}: no particle with this id")
        if raw.c_id2[m] == WALL:
            pt = raw.c_point[m]
            if not np.all(np.isfinite(pt)):
                raise JamstressError(f"{raw.c_where[m]}: wall contact of particle {raw.c_id1[m]} needs its contact point (cx, cy)")
            wi.append(a)
            wp.append(to_phys(pt[0], pt[1]))
            wf.append(force[m])
            continue
        b = index.get(int(raw.c_id2[m]))
        if b is None:
            raise JamstressError(f"{raw.c_where[m]}: id2 = {raw.c_id2[m]}: no particle with this id")
        if a == b:
            raise JamstressError(f"{raw.c_where[m]}: a particle cannot touch itself (id {raw.c_id1[m]})")
        pi.append(a)
        pj.append(b)
        pf.append(force[m])
        pw.append(raw.c_where[m])
    meta = dict(raw.meta)
    contacts = Contacts.empty()
    if pi:
        i, j, f = np.array(pi), np.array(pj), np.array(pf)
        flip = i > j
        lo, hi = np.where(flip, j, i), np.where(flip, i, j)
        key = lo * n + hi
        seen: dict = {}
        for m in range(len(key)):
            k = int(key[m])
            side = 1 if flip[m] else 0
            entry = seen.setdefault(k, [None, None])
            if entry[side] is not None:
                raise JamstressError(f"{pw[m]}: contact {raw.ids[i[m]]}-{raw.ids[j[m]]} is listed twice from the same side")
            entry[side] = f[m]
        keys = sorted(seen)
        ci = np.array([k // n for k in keys])
        cj = np.array([k % n for k in keys])
        cf = np.zeros((len(keys), 2))
        worst = 0.0
        for m, k in enumerate(keys):
            f_ij, f_ji = seen[k]
            if f_ij is not None and f_ji is not None:
                cf[m] = 0.5 * (f_ij - f_ji)
                scale = max(np.hypot(*f_ij), np.hypot(*f_ji))
                if scale > 0:
                    worst = max(worst, float(np.hypot(*(f_ij + f_ji)) / scale))
            else:
                cf[m] = f_ij if f_ij is not None else -f_ji
        meta["action_reaction_mismatch"] = worst
        contacts = Contacts(i=ci, j=cj, force=cf)
    walls = WallContacts.empty()
    if wi:
        walls = WallContacts(i=np.array(wi), point=np.array(wp), force=np.array(wf))
    meta.update(frame=[x0, y0, x1, y1], length_scale=unit, periodic=False)
    try:
        return Packing(box=box, positions=pos, radii=radii, ids=raw.ids, contacts=contacts, periodic=False,
                       wall_contacts=walls, metadata=meta)
    except JamstressError as exc:
        raise JamstressError(f"{raw.source}: {exc}") from None


def _normal_frame(raw_x, raw_y, ids, id1, id2, point, where):
    """Unit normal n̂ (from id1's centre towards the contact) per contact row, in file axes."""
    index = {int(v): k for k, v in enumerate(ids)}
    out = np.zeros((len(id1), 2))
    for m in range(len(id1)):
        a = index.get(int(id1[m]))
        if a is None:
            raise JamstressError(f"{where[m]}: id1 = {id1[m]}: no particle with this id")
        if id2[m] == WALL:
            if not np.all(np.isfinite(point[m])):
                raise JamstressError(f"{where[m]}: wall contact of particle {id1[m]} needs its contact point (cx, cy)")
            d = point[m] - np.array([raw_x[a], raw_y[a]])
        else:
            b = index.get(int(id2[m]))
            if b is None:
                raise JamstressError(f"{where[m]}: id2 = {id2[m]}: no particle with this id")
            d = np.array([raw_x[b] - raw_x[a], raw_y[b] - raw_y[a]])
        norm = math.hypot(d[0], d[1])
        if norm == 0:
            raise JamstressError(f"{where[m]}: contact {id1[m]}-{id2[m]} has no direction (coincident points)")
        out[m] = d / norm
    return out


# ---------------------------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------------------------


def _read_csv_table(path, required, optional):
    """Header comments (``# key = value``), column names and rows of a CSV file."""
    path = existing_file(path, "CSV file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise file_error(path, None, f"cannot read as text: {exc}") from None
    meta, header, rows = {}, None, []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if "=" in body and header is None:
                key, value = (t.strip() for t in body.split("=", 1))
                if key in _META_KEYS:
                    meta[key] = (value, lineno)
            continue
        cells = [c.strip() for c in s.split(",")]
        if header is None:
            header = (cells, lineno)
            continue
        rows.append((lineno, cells))
    if header is None:
        raise file_error(path, None, "no header line (column names)")
    names, hline = header
    missing = [c for c in required if c not in names]
    if missing:
        raise file_error(path, hline, f"missing column(s) {', '.join(missing)} (columns: {', '.join(names)})")
    unknown = [c for c in names if c not in required and c not in optional]
    if unknown:
        raise file_error(path, hline, f"unknown column {unknown[0]!r} (allowed: {', '.join(list(required) + list(optional))})")
    cols = {c: np.zeros(len(rows)) for c in names}
    for m, (lineno, cells) in enumerate(rows):
        if len(cells) != len(names):
            raise file_error(path, lineno, f"expected {len(names)} values ({', '.join(names)}), found {len(cells)}")
        for c, v in zip(names, cells):
            try:
                cols[c][m] = float(v)
            except ValueError:
                raise file_error(path, lineno, f"column {c!r}: {v!r} is not a number") from None
            if not math.isfinite(cols[c][m]) and not (c in ("cx", "cy") and v.lower() == "nan"):
                raise file_error(path, lineno, f"column {c!r}: {v!r} is not finite")
    return path, meta, names, cols, [f"{path}:{ln}" for ln, _ in rows], hline


def _int_ids(path, col, where, name):
    bad = np.nonzero(col != np.round(col))[0]
    if bad.size:
        raise JamstressError(f"{where[bad[0]]}: column {name!r}: {col[bad[0]]!r} is not an integer id")
    return col.astype(np.int64)


def _meta_value(path, meta, key, kind, default=None):
    if key not in meta:
        return default
    value, lineno = meta[key]
    try:
        if kind == "float":
            v = float(value)
            if not (math.isfinite(v) and v > 0):
                raise ValueError
            return v
        if kind == "frame":
            v = tuple(float(t) for t in value.replace(",", " ").split())
            if len(v) != 4 or not all(math.isfinite(t) for t in v):
                raise ValueError
            return v
        if kind == "axis":
            if value not in ("up", "down"):
                raise ValueError
            return value
    except ValueError:
        want = {"float": "a positive number", "frame": "four numbers xmin ymin xmax ymax", "axis": "'up' or 'down'"}[kind]
        raise file_error(path, lineno, f"{key} = {value!r}: expected {want}") from None
    return value


def _contact_forces(cpath, names, cols, where):
    if {"fx", "fy"} <= set(names):
        if {"fn", "ft"} & set(names):
            raise file_error(cpath, None, "give either fn, ft or fx, fy, not both")
        return np.stack([cols["fx"], cols["fy"]], axis=1), None
    if {"fn", "ft"} <= set(names):
        return None, np.stack([cols["fn"], cols["ft"]], axis=1)
    raise file_error(cpath, None, f"the contacts need force columns fn, ft or fx, fy (columns: {', '.join(names)})")


def _raw_from_tables(source, ids, x, y, r, pwhere, c, frame, y_down, unit, meta) -> _Raw:
    id1, id2, point, cwhere, fxy, fnt = c
    if fxy is None and len(id1):
        nrm = _normal_frame(x, y, ids, id1, id2, point, cwhere)
        tan = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
        fxy = -fnt[:, :1] * nrm + fnt[:, 1:] * tan
    elif fxy is None:
        fxy = np.zeros((0, 2))
    return _Raw(source=source, ids=ids, x=x, y=y, r=r, where=pwhere, c_id1=id1, c_id2=id2, c_force=fxy, c_point=point,
                c_where=cwhere, frame=frame, y_down=y_down, unit=unit, meta=meta)


def read_experiment_csv(particles, contacts=None, *, length_scale: float | None = None) -> Packing:
    """A walled Packing from the CSV schema (docs/experimental_schema.md).

    particles : CSV with columns ``id, x, y, r`` and ``# key = value`` header lines
                (``length_unit``, ``force_unit``, ``frame``, ``y_axis``, ``small_diameter``)
    contacts  : CSV with ``id1, id2`` (id2 = -1: wall), forces ``fn, ft`` or ``fx, fy``
                (force on id1), optional contact point ``cx, cy`` (required for walls)
    length_scale : packing length unit in file units (default: ``small_diameter`` from the header,
                else twice the smallest radius)
    """
    ppath, meta, _names, cols, pwhere, _ = _read_csv_table(particles, ("id", "x", "y", "r"), ())
    ids = _int_ids(ppath, cols["id"], pwhere, "id")
    frame = _meta_value(ppath, meta, "frame", "frame")
    axis = _meta_value(ppath, meta, "y_axis", "axis", "up")
    small = _meta_value(ppath, meta, "small_diameter", "float")
    unit = length_scale if length_scale is not None else small
    info = {"source": "csv", "particles_file": str(ppath), "length_unit": meta.get("length_unit", ("", 0))[0],
            "force_unit": meta.get("force_unit", ("", 0))[0]}
    c = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), [], None, np.zeros((0, 2)))
    if contacts is not None:
        cpath, _cmeta, cnames, ccols, cwhere, _ = _read_csv_table(contacts, ("id1", "id2"), ("fn", "ft", "fx", "fy", "cx", "cy"))
        fxy, fnt = _contact_forces(cpath, cnames, ccols, cwhere)
        m = len(cwhere)
        point = np.full((m, 2), np.nan)
        if "cx" in cnames and "cy" in cnames:
            point = np.stack([ccols["cx"], ccols["cy"]], axis=1)
        c = (_int_ids(cpath, ccols["id1"], cwhere, "id1"), _int_ids(cpath, ccols["id2"], cwhere, "id2"), point, cwhere,
             fxy, fnt)
        info["contacts_file"] = str(cpath)
    raw = _raw_from_tables(str(ppath), ids, cols["x"], cols["y"], cols["r"], pwhere, c, frame, axis == "down", unit, info)
    return _assemble(raw)


def _g(x) -> str:
    return repr(float(x))


def write_experiment_csv(packing: Packing, particles, contacts, *, length_unit: str = "small diameter",
                         force_unit: str = "", scale: float = 1.0, forces: str = "fn_ft") -> tuple:
    """Write a walled (or any) packing in the CSV schema: lengths × ``scale``, y up, frame = box.

    ``forces``: "fn_ft" (normal, tangential; n̂ from id1 towards the contact, t̂ = ẑ × n̂, fn > 0
    compressive) or "fx_fy". Each contact once (force on id1); wall contacts with id2 = -1 and
    their contact point. Both files are written atomically together. Returns the two paths.
    """
    if forces not in ("fn_ft", "fx_fy"):
        raise JamstressError(f"forces = {forces!r}: expected 'fn_ft' or 'fx_fy'")
    s = float(scale)
    lx, ly = packing.box
    head = [f"# jamstress experimental packing, schema {SCHEMA_VERSION}", f"# length_unit = {length_unit}",
            f"# force_unit = {force_unit}", f"# frame = 0.0 0.0 {_g(lx * s)} {_g(ly * s)}", "# y_axis = up",
            f"# small_diameter = {_g(s)}", "id,x,y,r"]
    prow = [f"{packing.ids[k]},{_g(packing.positions[k, 0] * s)},{_g(packing.positions[k, 1] * s)},{_g(packing.radii[k] * s)}"
            for k in range(packing.n)]
    c, w = packing.contacts, packing.wall_contacts
    d = packing.positions[c.j] - packing.positions[c.i]
    if packing.periodic:
        box = np.array(packing.box)
        d = minimum_image(d, box)
    crow = ["id1,id2," + ("fn,ft" if forces == "fn_ft" else "fx,fy") + ",cx,cy"]
    for m in range(len(c)):
        f = c.force[m]
        a, b = c.i[m], c.j[m]
        pt = packing.positions[a] + packing.radii[a] * d[m] / np.hypot(*d[m])
        crow.append(f"{packing.ids[a]},{packing.ids[b]},{_pair_values(f, d[m], forces)},{_g(pt[0] * s)},{_g(pt[1] * s)}")
    for m in range(len(w)):
        a = w.i[m]
        dn = w.point[m] - packing.positions[a]
        crow.append(f"{packing.ids[a]},{WALL},{_pair_values(w.force[m], dn, forces)},{_g(w.point[m, 0] * s)},"
                    f"{_g(w.point[m, 1] * s)}")
    with atomic_texts(particles, contacts) as (fp, fc):
        fp.write("\n".join(head + prow) + "\n")
        fc.write("\n".join(crow) + "\n")
    return Path(particles), Path(contacts)


def _pair_values(f, d, forces):
    if forces == "fx_fy":
        return f"{_g(f[0])},{_g(f[1])}"
    n = d / np.hypot(*d)
    t = np.array([-n[1], n[0]])
    return f"{_g(-np.dot(f, n))},{_g(np.dot(f, t))}"


# ---------------------------------------------------------------------------------------------
# HDF5
# ---------------------------------------------------------------------------------------------


def read_experiment_h5(path, *, length_scale: float | None = None) -> Packing:
    """A walled Packing from the HDF5 form of the schema: groups /particles (id x y r) and
    /contacts (id1 id2, fn ft or fx fy, optional cx cy); root attributes as the CSV header keys."""
    path = existing_file(path, "HDF5 file")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise file_error(path, None, "not a readable HDF5 file (truncated or damaged?)") from None

    def get(group, name, required=True):
        try:
            arr = np.asarray(f[group][name][()], dtype=np.float64)
        except KeyError:
            if required:
                raise file_error(path, None, f"missing dataset /{group}/{name}") from None
            return None
        except (TypeError, ValueError):
            raise file_error(path, None, f"dataset /{group}/{name} is not numeric") from None
        if arr.ndim != 1:
            raise file_error(path, None, f"dataset /{group}/{name} has shape {arr.shape}, expected 1D")
        bad = np.nonzero(~np.isfinite(arr))[0]
        if bad.size and name not in ("cx", "cy"):
            raise file_error(path, None, f"/{group}/{name}[{bad[0]}] = {arr[bad[0]]!r} is not finite")
        return arr

    with f:
        if "particles" not in f:
            raise file_error(path, None, "missing group /particles")
        cols = {c: get("particles", c) for c in ("id", "x", "y", "r")}
        n = len(cols["id"])
        for c, v in cols.items():
            if len(v) != n:
                raise file_error(path, None, f"/particles/{c} has {len(v)} entries, /particles/id has {n}")
        attrs = {k: f.attrs[k] for k in _META_KEYS if k in f.attrs}
        has_contacts = "contacts" in f
        cc = {}
        if has_contacts:
            for c in ("id1", "id2", "fn", "ft", "fx", "fy", "cx", "cy"):
                v = get("contacts", c, required=c in ("id1", "id2"))
                if v is not None:
                    cc[c] = v
    where = [f"{path}:/particles[{k}]" for k in range(n)]
    frame = attrs.get("frame")
    if frame is not None:
        frame = tuple(float(v) for v in np.asarray(frame).ravel())
        if len(frame) != 4:
            raise file_error(path, None, f"attribute frame = {frame}: expected xmin ymin xmax ymax")
    axis = str(attrs.get("y_axis", "up"))
    if axis not in ("up", "down"):
        raise file_error(path, None, f"attribute y_axis = {axis!r}: expected 'up' or 'down'")
    small = attrs.get("small_diameter")
    unit = length_scale if length_scale is not None else (None if small is None else float(small))
    info = {"source": "hdf5", "particles_file": str(path), "length_unit": str(attrs.get("length_unit", "")),
            "force_unit": str(attrs.get("force_unit", ""))}
    c = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), [], None, np.zeros((0, 2)))
    if has_contacts:
        m = len(cc["id1"])
        for k, v in cc.items():
            if len(v) != m:
                raise file_error(path, None, f"/contacts/{k} has {len(v)} entries, /contacts/id1 has {m}")
        cwhere = [f"{path}:/contacts[{k}]" for k in range(m)]
        fxy, fnt = _contact_forces(path, list(cc), cc, cwhere)
        point = np.stack([cc["cx"], cc["cy"]], axis=1) if "cx" in cc and "cy" in cc else np.full((m, 2), np.nan)
        c = (_int_ids(path, cc["id1"], cwhere, "id1"), _int_ids(path, cc["id2"], cwhere, "id2"), point, cwhere, fxy, fnt)
    ids = _int_ids(path, cols["id"], where, "id")
    raw = _raw_from_tables(str(path), ids, cols["x"], cols["y"], cols["r"], where, c, frame, axis == "down", unit, info)
    return _assemble(raw)


def write_experiment_h5(packing: Packing, path, *, length_unit: str = "small diameter", force_unit: str = "",
                        scale: float = 1.0) -> Path:
    """The HDF5 form of the schema (fx, fy forces and contact points), written atomically."""
    s = float(scale)
    c, w = packing.contacts, packing.wall_contacts
    d = packing.positions[c.j] - packing.positions[c.i]
    if packing.periodic:
        box = np.array(packing.box)
        d = minimum_image(d, box)
    pts = packing.positions[c.i] + packing.radii[c.i, None] * d / np.hypot(d[:, 0], d[:, 1])[:, None] if len(c) else np.zeros((0, 2))
    with atomic_h5(path) as f:
        f.attrs["kind"] = "experiment"
        f.attrs["schema"] = f"jamstress-experiment {SCHEMA_VERSION}"
        f.attrs["length_unit"] = length_unit
        f.attrs["force_unit"] = force_unit
        f.attrs["frame"] = np.array([0.0, 0.0, packing.box[0] * s, packing.box[1] * s])
        f.attrs["y_axis"] = "up"
        f.attrs["small_diameter"] = s
        g = f.create_group("particles")
        g["id"] = packing.ids
        g["x"] = packing.positions[:, 0] * s
        g["y"] = packing.positions[:, 1] * s
        g["r"] = packing.radii * s
        h = f.create_group("contacts")
        h["id1"] = np.concatenate([packing.ids[c.i], packing.ids[w.i]])
        h["id2"] = np.concatenate([packing.ids[c.j], np.full(len(w), WALL)])
        h["fx"] = np.concatenate([c.force[:, 0], w.force[:, 0]])
        h["fy"] = np.concatenate([c.force[:, 1], w.force[:, 1]])
        h["cx"] = np.concatenate([pts[:, 0], w.point[:, 0]]) * s
        h["cy"] = np.concatenate([pts[:, 1], w.point[:, 1]]) * s
    return Path(path)


def read_experiment(particles, contacts=None, *, length_scale: float | None = None) -> Packing:
    """CSV (two files) or HDF5 (one file) by extension."""
    suffix = Path(particles).suffix.lower()
    if suffix in (".h5", ".hdf5", ".hdf"):
        if contacts is not None:
            raise JamstressError(f"{particles}: an HDF5 experiment holds its contacts; do not pass a contacts file")
        return read_experiment_h5(particles, length_scale=length_scale)
    return read_experiment_csv(particles, contacts, length_scale=length_scale)


# ---------------------------------------------------------------------------------------------
# PeGS
# ---------------------------------------------------------------------------------------------


def _pegs_array(path, k, p, name, required=True):
    if name not in p:
        if required:
            raise file_error(path, None, f"particle({k + 1}).{name}: missing field")
        return None
    v = p[name]
    try:
        arr = np.atleast_1d(np.asarray(v, dtype=np.float64)).ravel()
    except (TypeError, ValueError):
        raise file_error(path, None, f"particle({k + 1}).{name}: not numeric") from None
    bad = np.nonzero(~np.isfinite(arr))[0]
    if bad.size:
        raise file_error(path, None, f"particle({k + 1}).{name}({bad[0] + 1}) = {arr[bad[0]]!r} is not finite")
    return arr


def read_pegs(path, *, variable: str = "particle", pixels_per_unit: float | None = None, frame=None,
              alpha_sign: float = 1.0, force_unit: str = "N") -> Packing:
    """A walled Packing from PeGS output (a ``*_solved.mat`` with the ``particle`` struct array).

    Fields used per particle: ``x``, ``y``, ``r`` (pixels, image axes: y points down), ``id``
    (default 1..N), ``neighbours`` (ids; -1 = wall), ``forces`` (magnitudes), ``alphas``,
    ``betas`` (radians), one entry per contact. Convention (docs/experimental_schema.md): β is
    the image-axes angle of the contact point seen from the centre, (x + r cos β, y + r sin β);
    α the angle between the force and the inward normal, so that in y-up axes the force on the
    particle is f·(cos θ, sin θ) with θ = π − β + α·alpha_sign (normal part f cos α, tangential
    f sin α). Wall contact points are centre + r·n̂.

    pixels_per_unit : the packing's length unit in pixels (default: small diameter = twice the
                      smallest r)
    frame : (xmin, ymin, xmax, ymax) in pixels (image axes); default: the disks' bounding box
    """
    from scipy.io import loadmat

    path = existing_file(path, ".mat file")
    try:
        mat = loadmat(path, simplify_cells=True)
    except Exception as exc:  # scipy raises several types for non-.mat input
        raise file_error(path, None, f"not a readable MATLAB .mat file ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if variable not in mat:
        found = ", ".join(k for k in mat if not k.startswith("__")) or "none"
        raise file_error(path, None, f"no variable {variable!r} (the PeGS particle struct); variables: {found}")
    parts = mat[variable]
    if isinstance(parts, dict):
        parts = [parts]
    elif isinstance(parts, np.ndarray) and parts.dtype == object:
        parts = list(parts.ravel())
    if not isinstance(parts, list) or not all(isinstance(p, dict) for p in parts):
        raise file_error(path, None, f"variable {variable!r} is not a struct array")
    n = len(parts)
    ids = np.zeros(n, np.int64)
    x, y, r = np.zeros(n), np.zeros(n), np.zeros(n)
    c_id1, c_id2, c_f, c_pt, c_where = [], [], [], [], []
    for k, p in enumerate(parts):
        for name in ("x", "y", "r"):
            v = _pegs_array(path, k, p, name)
            if v.size != 1:
                raise file_error(path, None, f"particle({k + 1}).{name}: expected one number, found {v.size}")
        x[k], y[k], r[k] = (float(_pegs_array(path, k, p, nm)[0]) for nm in ("x", "y", "r"))
        pid = _pegs_array(path, k, p, "id", required=False)
        ids[k] = k + 1 if pid is None or pid.size == 0 else int(pid[0])
        if pid is not None and pid.size and pid[0] != ids[k]:
            raise file_error(path, None, f"particle({k + 1}).id = {pid[0]!r} is not an integer")
        nb = _pegs_array(path, k, p, "neighbours", required=False)
        nb = np.zeros(0) if nb is None else nb
        if nb.size == 0:
            continue
        arrays = {name: _pegs_array(path, k, p, name) for name in ("forces", "alphas", "betas")}
        for name, v in arrays.items():
            if v.size != nb.size:
                raise file_error(path, None, f"particle({k + 1}).{name}: {v.size} entries for {nb.size} neighbours"
                                 + (" (not solved by diskSolve?)" if v.size == 0 else ""))
        for m in range(nb.size):
            f, a, b = arrays["forces"][m], arrays["alphas"][m], arrays["betas"][m]
            # image axes (y down): force angle π + β − α; converted to y-up by _assemble (fy -> -fy)
            theta = math.pi + b - alpha_sign * a
            c_id1.append(ids[k])
            c_id2.append(WALL if nb[m] < 0 else int(nb[m]))
            c_f.append((f * math.cos(theta), f * math.sin(theta)))
            c_pt.append((x[k] + r[k] * math.cos(b), y[k] + r[k] * math.sin(b)))
            c_where.append(f"{path}: particle({k + 1}).neighbours({m + 1})")
    if frame is not None:
        frame = tuple(float(v) for v in frame)
        if len(frame) != 4:
            raise JamstressError(f"frame = {frame}: expected (xmin, ymin, xmax, ymax) in pixels")
    raw = _Raw(source=str(path), ids=ids, x=x, y=y, r=r, where=[f"{path}: particle({k + 1})" for k in range(n)],
               c_id1=np.array(c_id1, np.int64), c_id2=np.array(c_id2, np.int64), c_force=np.array(c_f).reshape(-1, 2),
               c_point=np.array(c_pt).reshape(-1, 2), c_where=c_where, frame=frame, y_down=True, unit=pixels_per_unit,
               meta={"source": "pegs", "pegs_file": str(path), "length_unit": "px", "force_unit": force_unit,
                     "alpha_sign": float(alpha_sign)})
    return _assemble(raw)
