"""LAMMPS files in and out: data files, ``dump custom`` atoms, ``dump local`` contacts.

What is read (every requirement is checked; a violation is a one-line error naming the file
and line):

* **data file** (``read_data`` format, ``atom_style sphere``): header counts and box, the
  ``Atoms`` section ``id type diameter density x y z [ix iy iz]`` and optionally the
  ``Velocities`` section ``id vx vy vz wx wy wz``. Other sections are skipped.
* **atoms dump** (``dump custom``): any column order; ``id`` and a position pair (``x y``,
  ``xu yu``, ``xs ys`` or ``xsu ysu``) are required; ``radius`` (or ``diameter``) unless a data
  file gives the radii; optional ``mass``, ``vx vy``, ``omegaz``. Other columns (``fx fy tqz``,
  ``type``, …) are allowed and ignored by the packing; :func:`read_dump_frames` gives them.
* **pairs dump** (``dump local`` of ``compute property/local patom1 patom2`` and
  ``compute pair/local`` for a ``gran/*`` pair style). Needed columns: ``patom1 patom2``, the
  normal force ``fx fy`` (or ``force``), and the tangential force ``p1 p2``. LAMMPS facts
  (measured with LAMMPS 2025.7.22, ``gran/hertz/history``; see docs/experimental_schema.md):
  ``fx fy fz`` = ccel·(x₁ − x₂) is the *normal* force on patom1 only, ``force`` = ccel·r its
  signed magnitude, ``p1 p2 p3`` the tangential force on patom1, ``p4`` its magnitude,
  ``p5..p7`` the normal and ``p8..p10`` the tangential relative velocity (without the
  rotational part). The contact force on patom1 is (fx + p1, fy + p2). pair/local lists every
  pair of the neighbor list within the cutoff, touching or not (zeros); only touching pairs
  become contacts. Column names come from the header (``dump_modify colname``) or from
  ``pair_columns``.

Written: :func:`write_lammps_data` (data file + per-atom mass file for an ``atomfile``
variable, so masses survive bit for bit) and :func:`lammps_input_snippet`. LAMMPS data files do
not carry the tangential spring history; it goes to a separate small HDF5 file
(:func:`write_spring_history`), which jamstress (not LAMMPS) reads back.
"""

from __future__ import annotations

import gzip
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import h5py
import numpy as np

from ..errors import JamstressError
from ..geometry import minimum_image
from ..model import HertzMindlin
from ..packing import Contacts, Packing, default_masses
from ._files import atomic_texts, existing_file, file_error

__all__ = [
    "DumpFrame", "LammpsData", "read_dump_frames", "read_lammps_data", "read_lammps", "iter_lammps_dump",
    "write_lammps_data", "lammps_input_snippet", "write_spring_history", "read_spring_history",
    "PAIR_COLUMN_NAMES",
]

# names understood in a pairs dump header or in ``pair_columns`` (aliases map to the canonical name)
PAIR_COLUMN_NAMES = {
    "patom1": "patom1", "patom2": "patom2", "id1": "patom1", "id2": "patom2",
    "dist": "dist", "eng": "eng", "force": "force", "fx": "fx", "fy": "fy", "fz": "fz",
    **{f"p{k}": f"p{k}" for k in range(1, 11)},
    "fs1": "p1", "fs2": "p2", "fs3": "p3", "fs": "p4",
    "vn1": "p5", "vn2": "p6", "vn3": "p7", "vt1": "p8", "vt2": "p9", "vt3": "p10",
    "-": None, "_": None,
}
_POSITION_KEYS = (("x", "y", False, False), ("xu", "yu", False, True), ("xs", "ys", True, False),
                  ("xsu", "ysu", True, True))


# ---------------------------------------------------------------------------------------------
# dump files
# ---------------------------------------------------------------------------------------------


@dataclass
class DumpFrame:
    """One frame of a LAMMPS dump (``dump custom`` atoms or ``dump local`` entries).

    ``column(name)`` returns a float64 column (checked numeric and finite), ``ids()`` the ``id``
    column as int64; ``line_of(k)`` the file line of row k; ``sorted_by_id()`` a dict of all
    numeric columns in ascending-id order.
    """

    path: Path
    timestep: int
    count: int
    box_lo: np.ndarray
    box_hi: np.ndarray
    boundary: tuple
    columns: tuple
    kind: str  # "atoms" or "entries"
    header_line: int
    rows: np.ndarray = field(repr=False)

    def has(self, name: str) -> bool:
        return name in self.columns

    def line_of(self, row: int) -> int:
        return self.header_line + 1 + int(row)

    def column(self, name: str) -> np.ndarray:
        if name not in self.columns:
            raise file_error(self.path, self.header_line,
                             f"missing column {name!r} (columns: {' '.join(self.columns)})")
        k = self.columns.index(name)
        raw = self.rows[:, k] if self.count else np.zeros(0, dtype=str)
        try:
            values = raw.astype(np.float64)
        except ValueError:
            for row, text in enumerate(raw):
                try:
                    float(text)
                except ValueError:
                    raise file_error(self.path, self.line_of(row),
                                     f"column {name!r}: {str(text)!r} is not a number") from None
            raise  # pragma: no cover
        bad = np.nonzero(~np.isfinite(values))[0]
        if bad.size:
            raise file_error(self.path, self.line_of(bad[0]), f"column {name!r}: {str(raw[bad[0]])!r} is not finite")
        return values

    def int_column(self, name: str) -> np.ndarray:
        values = self.column(name)
        bad = np.nonzero(values != np.round(values))[0]
        if bad.size:
            raise file_error(self.path, self.line_of(bad[0]),
                             f"column {name!r}: {str(self.rows[bad[0], self.columns.index(name)])!r} is not an integer")
        return values.astype(np.int64)

    def ids(self) -> np.ndarray:
        ids = self.int_column("id")
        order = np.argsort(ids, kind="stable")
        dup = np.nonzero(np.diff(ids[order]) == 0)[0]
        if dup.size:
            row = order[dup[0] + 1]
            raise file_error(self.path, self.line_of(row), f"atom id {ids[row]} appears twice in the frame at timestep {self.timestep}")
        return ids

    def sorted_by_id(self) -> dict:
        """Every numeric column, rows in ascending id order (non-numeric columns are left out)."""
        order = np.argsort(self.ids(), kind="stable")
        out = {}
        for name in self.columns:
            try:
                out[name] = self.column(name)[order]
            except JamstressError:
                continue
        return out


def _open_text(path: Path):
    if path.suffix == ".gz":
        return gzip.open(path, "rt")
    return open(path, "r")


class _Lines:
    """Line iterator with line numbers and a truncation error at EOF."""

    def __init__(self, fh, path):
        self._it = enumerate(fh, start=1)
        self.path = path
        self.lineno = 0

    def next_or_none(self):
        for self.lineno, line in self._it:
            return line
        return None

    def need(self, what: str) -> str:
        line = self.next_or_none()
        if line is None:
            raise file_error(self.path, self.lineno, f"truncated: end of file while reading {what}")
        return line


def _int_of(lines: _Lines, text: str, what: str) -> int:
    try:
        return int(text.split()[0])
    except (ValueError, IndexError):
        raise file_error(lines.path, lines.lineno, f"{what}: {text.strip()!r} is not an integer") from None


def _iter_raw(path: Path):
    """Yield (header dict, list of row strings) per frame; rows are not split yet."""
    try:
        fh = _open_text(path)
    except OSError as exc:
        raise file_error(path, None, f"cannot open: {exc.strerror}") from None
    with fh:
        lines = _Lines(fh, path)
        while True:
            head: dict = {}
            while True:
                line = lines.next_or_none()
                if line is None:
                    if head:
                        raise file_error(path, lines.lineno, "truncated: end of file inside a frame header")
                    return
                s = line.strip()
                if not s:
                    continue
                if not s.startswith("ITEM:"):
                    raise file_error(path, lines.lineno, f"expected an 'ITEM:' line, found {s[:40]!r} "
                                     "(wrong number of rows in the previous frame?)")
                item = s[5:].strip()
                if item == "TIMESTEP":
                    head["timestep"] = _int_of(lines, lines.need("the timestep"), "timestep")
                elif item in ("NUMBER OF ATOMS", "NUMBER OF ENTRIES"):
                    head["count"] = _int_of(lines, lines.need("the number of rows"), item.lower())
                    if head["count"] < 0:
                        raise file_error(path, lines.lineno, f"{item.lower()} is negative")
                elif item.startswith("BOX BOUNDS"):
                    words = item.split()[2:]
                    if any(w in ("xy", "xz", "yz") for w in words):
                        raise file_error(path, lines.lineno, "triclinic boxes are not supported (the packing box is rectangular)")
                    bounds = []
                    for axis in "xyz":
                        text = lines.need(f"the {axis} box bounds")
                        try:
                            lo, hi = (float(v) for v in text.split()[:2])
                        except ValueError:
                            raise file_error(path, lines.lineno, f"{axis} box bounds: {text.strip()!r} are not two numbers") from None
                        bounds.append((lo, hi))
                    head["box"] = np.array(bounds)
                    head["boundary"] = tuple(words[:3]) if len(words) >= 3 else ("pp", "pp", "pp")
                elif item in ("UNITS", "TIME"):
                    lines.need(item.lower())
                elif item.startswith("ATOMS") or item.startswith("ENTRIES"):
                    kind = "atoms" if item.startswith("ATOMS") else "entries"
                    head["columns"] = tuple(item.split()[1:])
                    head["kind"] = kind
                    head["header_line"] = lines.lineno
                    for key in ("timestep", "count", "box"):
                        if key not in head:
                            raise file_error(path, lines.lineno, f"frame without ITEM: {key.upper() if key != 'count' else 'NUMBER OF'}")
                    if not head["columns"]:
                        raise file_error(path, lines.lineno, "no column names after ITEM: " + item.split()[0])
                    rows = []
                    for k in range(head["count"]):
                        line = lines.next_or_none()
                        if line is None:
                            raise file_error(path, lines.lineno, f"truncated: the frame at timestep {head['timestep']} has "
                                             f"{k} of {head['count']} rows")
                        rows.append(line)
                    yield head, rows
                    break
                else:
                    raise file_error(path, lines.lineno, f"unknown dump item {s[:40]!r}")


def _parse(path: Path, head: dict, rows: list) -> DumpFrame:
    ncol = len(head["columns"])
    split = [r.split() for r in rows]
    bad = next((k for k, r in enumerate(split) if len(r) != ncol), None)
    if bad is not None:
        raise file_error(path, head["header_line"] + 1 + bad,
                         f"expected {ncol} values ({' '.join(head['columns'])}), found {len(split[bad])}")
    table = np.array(split, dtype=str).reshape(len(rows), ncol)
    box = head["box"]
    return DumpFrame(path=path, timestep=head["timestep"], count=head["count"], box_lo=box[:, 0].copy(),
                     box_hi=box[:, 1].copy(), boundary=head["boundary"], columns=head["columns"], kind=head["kind"],
                     header_line=head["header_line"], rows=table)


def read_dump_frames(path) -> Iterator[DumpFrame]:
    """Every frame of a LAMMPS dump file (``dump custom`` or ``dump local``; ``.gz`` allowed), in file order."""
    path = existing_file(path, "dump file")
    for head, rows in _iter_raw(path):
        yield _parse(path, head, rows)


def _select_frame(path, frame: int | None, timestep: int | None) -> DumpFrame:
    """One frame by index (negative from the end) or by timestep; only that frame is parsed."""
    path = existing_file(path, "dump file")
    if timestep is not None:
        for head, rows in _iter_raw(path):
            if head["timestep"] == timestep:
                return _parse(path, head, rows)
        raise file_error(path, None, f"no frame at timestep {timestep}")
    frame = -1 if frame is None else int(frame)
    if frame >= 0:
        count = 0
        for head, rows in _iter_raw(path):
            if count == frame:
                return _parse(path, head, rows)
            count += 1
        raise file_error(path, None, f"frame {frame} requested, the file has {count} frames")
    keep: list = []
    for item in _iter_raw(path):
        keep.append(item)
        if len(keep) > -frame:
            keep.pop(0)
    if len(keep) < -frame:
        raise file_error(path, None, f"frame {frame} requested, the file has {len(keep)} frames")
    head, rows = keep[0]
    return _parse(path, head, rows)


# ---------------------------------------------------------------------------------------------
# data files
# ---------------------------------------------------------------------------------------------


@dataclass
class LammpsData:
    """The parts of a LAMMPS data file (atom_style sphere) that a packing needs, rows sorted by id."""

    path: Path
    ids: np.ndarray
    types: np.ndarray
    diameters: np.ndarray
    densities: np.ndarray
    positions: np.ndarray  # (N, 3)
    velocities: np.ndarray | None  # (N, 3)
    omegas: np.ndarray | None  # (N, 3)
    box_lo: np.ndarray
    box_hi: np.ndarray
    timestep: int | None


_DATA_SECTIONS = {"Atoms", "Velocities", "Masses", "Ellipsoids", "Lines", "Triangles", "Bodies", "Bonds", "Angles",
                  "Dihedrals", "Impropers", "Pair Coeffs", "PairIJ Coeffs", "Bond Coeffs", "Angle Coeffs",
                  "Dihedral Coeffs", "Improper Coeffs", "BondBond Coeffs", "BondAngle Coeffs",
                  "MiddleBondTorsion Coeffs", "EndBondTorsion Coeffs", "AngleTorsion Coeffs",
                  "AngleAngleTorsion Coeffs", "BondBond13 Coeffs", "AngleAngle Coeffs", "Atom Type Labels",
                  "Bond Type Labels", "Angle Type Labels", "Dihedral Type Labels", "Improper Type Labels"}


def _numbers(path, lineno, words, what):
    try:
        return [float(w) for w in words]
    except ValueError:
        bad = next(w for w in words if not _is_float(w))
        raise file_error(path, lineno, f"{what}: {bad!r} is not a number") from None


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def read_lammps_data(path) -> LammpsData:
    """Parse a LAMMPS data file with ``atom_style sphere`` (2D or 3D; z is kept but unused)."""
    path = existing_file(path, "data file")
    try:
        raw = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise file_error(path, None, f"cannot read as text: {exc}") from None
    timestep = None
    if raw and "timestep =" in raw[0]:
        try:
            timestep = int(raw[0].split("timestep =")[1].split(",")[0])
        except ValueError:
            timestep = None
    natoms = None
    bounds = {"x": (0.0, 1.0), "y": (0.0, 1.0), "z": (-0.5, 0.5)}
    k = 1
    sections: dict = {}
    # header: until the first section keyword
    while k < len(raw):
        text = raw[k].split("#")[0].strip()
        if text in _DATA_SECTIONS or text.split("#")[0].strip() in _DATA_SECTIONS:
            break
        words = text.split()
        if len(words) >= 2 and words[-1] == "atoms" and len(words) == 2:
            natoms = int(_numbers(path, k + 1, words[:1], "number of atoms")[0])
        elif len(words) == 4 and words[2:] in (["xlo", "xhi"], ["ylo", "yhi"], ["zlo", "zhi"]):
            lo, hi = _numbers(path, k + 1, words[:2], f"{words[2]} {words[3]}")
            bounds[words[2][0]] = (lo, hi)
        elif len(words) == 6 and words[3:] == ["xy", "xz", "yz"]:
            if any(v != 0 for v in _numbers(path, k + 1, words[:3], "tilt factors")):
                raise file_error(path, k + 1, "triclinic boxes are not supported (the packing box is rectangular)")
        k += 1
    if natoms is None:
        raise file_error(path, None, "no 'N atoms' line in the header")
    # sections
    while k < len(raw):
        line = raw[k]
        name = line.split("#")[0].strip()
        style = line.split("#")[1].strip() if "#" in line else ""
        if not name:
            k += 1
            continue
        if name not in _DATA_SECTIONS:
            raise file_error(path, k + 1, f"unexpected line {line.strip()[:40]!r} (expected a section keyword)")
        start = k + 1
        k += 1
        while k < len(raw) and not raw[k].strip():
            k += 1
        body = []
        while k < len(raw) and raw[k].split("#")[0].strip() and raw[k].split("#")[0].strip() not in _DATA_SECTIONS:
            body.append((k + 1, raw[k].split("#")[0].split()))
            k += 1
        sections[name] = (start, style, body)
    if "Atoms" not in sections:
        raise file_error(path, None, "no Atoms section")
    start, style, body = sections["Atoms"]
    if style and style.split()[0] != "sphere":
        raise file_error(path, start, f"Atoms section is '# {style}': jamstress reads atom_style sphere "
                         "(id type diameter density x y z)")
    if len(body) != natoms:
        raise file_error(path, body[-1][0] if body else start,
                         f"truncated: Atoms section has {len(body)} lines, the header says {natoms} atoms")
    rows = []
    for lineno, words in body:
        if len(words) not in (7, 10):
            raise file_error(path, lineno, f"expected 7 or 10 values (id type diameter density x y z [ix iy iz]), found {len(words)}")
        rows.append(_numbers(path, lineno, words, "Atoms"))
    atoms = np.array(rows)
    ids = atoms[:, 0].astype(np.int64)
    if np.any(atoms[:, 0] != ids):
        bad = int(np.nonzero(atoms[:, 0] != ids)[0][0])
        raise file_error(path, body[bad][0], f"atom id {atoms[bad, 0]!r} is not an integer")
    order = np.argsort(ids, kind="stable")
    dup = np.nonzero(np.diff(ids[order]) == 0)[0]
    if dup.size:
        raise file_error(path, body[order[dup[0] + 1]][0], f"atom id {ids[order[dup[0] + 1]]} appears twice")
    nonpositive = np.nonzero(atoms[:, 2] <= 0)[0]
    if nonpositive.size:
        raise file_error(path, body[nonpositive[0]][0], f"diameter {atoms[nonpositive[0], 2]!r}: must be positive (disks)")
    image = np.zeros((natoms, 3))
    if atoms.shape[1] == 10:
        image = atoms[:, 7:10]
    lo = np.array([bounds[a][0] for a in "xyz"])
    hi = np.array([bounds[a][1] for a in "xyz"])
    pos = atoms[:, 4:7] + image * (hi - lo)
    velocities = omegas = None
    if "Velocities" in sections:
        vstart, _, vbody = sections["Velocities"]
        if len(vbody) != natoms:
            raise file_error(path, vbody[-1][0] if vbody else vstart,
                             f"truncated: Velocities section has {len(vbody)} lines, the header says {natoms} atoms")
        vrows = []
        for lineno, words in vbody:
            if len(words) != 7:
                raise file_error(path, lineno, f"expected 7 values (id vx vy vz wx wy wz), found {len(words)}")
            vrows.append(_numbers(path, lineno, words, "Velocities"))
        vel = np.array(vrows)
        vid = vel[:, 0].astype(np.int64)
        vorder = np.argsort(vid, kind="stable")
        if not np.array_equal(vid[vorder], ids[order]):
            missing = np.setxor1d(vid, ids)
            raise file_error(path, vstart, f"Velocities ids do not match the Atoms ids (e.g. id {int(missing[0])})")
        velocities = vel[vorder, 1:4]
        omegas = vel[vorder, 4:7]
    atoms = atoms[order]
    return LammpsData(path=path, ids=ids[order], types=atoms[:, 1].astype(np.int64), diameters=atoms[:, 2],
                      densities=atoms[:, 3], positions=pos[order], velocities=velocities, omegas=omegas,
                      box_lo=lo, box_hi=hi, timestep=timestep)


def _read_mass_file(path, ids: np.ndarray) -> np.ndarray:
    """An ``atomfile`` variable file of per-atom masses (as written by :func:`write_lammps_data`)."""
    path = existing_file(path, "mass file")
    values = {}
    count = None
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        words = line.split("#")[0].split()
        if not words:
            continue
        if count is None and len(words) == 1:
            count = int(_numbers(path, lineno, words, "count")[0])
            continue
        if len(words) != 2:
            raise file_error(path, lineno, f"expected 2 values (id mass), found {len(words)}")
        i, m = _numbers(path, lineno, words, "mass")
        values[int(i)] = m
    missing = [int(i) for i in ids if int(i) not in values]
    if missing:
        raise file_error(path, None, f"no mass for atom id {missing[0]}")
    return np.array([values[int(i)] for i in ids])


# ---------------------------------------------------------------------------------------------
# building a packing
# ---------------------------------------------------------------------------------------------


def _pair_names(frame: DumpFrame, pair_columns) -> list:
    if pair_columns is not None:
        names = pair_columns.split() if isinstance(pair_columns, str) else list(pair_columns)
        if len(names) != len(frame.columns):
            raise file_error(frame.path, frame.header_line,
                             f"pair_columns names {len(names)} columns ({' '.join(names)}), the file has {len(frame.columns)}")
        for n in names:
            if n not in PAIR_COLUMN_NAMES:
                raise JamstressError(f"pair_columns: unknown name {n!r} (known: patom1 patom2 dist force fx fy fz "
                                     "p1..p10, aliases id1 id2 fs1 fs2 fs3 fs vn1..vt3, '-' to skip)")
        return [PAIR_COLUMN_NAMES[n] for n in names]
    names = [PAIR_COLUMN_NAMES.get(c) for c in frame.columns]
    if "patom1" not in names or "patom2" not in names:
        raise file_error(frame.path, frame.header_line,
                         f"cannot tell what the columns {' '.join(frame.columns)} are: name them with dump_modify colname "
                         "or pass pair_columns, e.g. 'patom1 patom2 fx fy fz p1 p2 p3' (the property/local and "
                         "pair/local keywords in dump order)")
    return names


def _pair_column(frame, names, want):
    return frame.column(frame.columns[names.index(want)]) if want in names else None


def _contacts_from_pairs(frame: DumpFrame, pair_columns, ids, positions, radii, box, periodic, atoms_name):
    names = _pair_names(frame, pair_columns)
    missing = [n for n in ("patom1", "patom2", "p1", "p2") if n not in names]
    if "fx" not in names or "fy" not in names:
        if "force" not in names:
            missing.append("fx fy (or force)")
    if missing:
        raise file_error(frame.path, frame.header_line,
                         f"missing pair column(s) {', '.join(missing)}: needed are patom1 patom2, the normal force fx fy "
                         "(or force) and the tangential force p1 p2 of compute pair/local")

    def id_col(name):
        col = frame.columns[names.index(name)]
        v = frame.column(col)
        bad = np.nonzero(v != np.round(v))[0]
        if bad.size:
            raise file_error(frame.path, frame.line_of(bad[0]), f"{name} {v[bad[0]]!r} is not an atom id")
        v = v.astype(np.int64)
        idx = np.searchsorted(ids, v)
        idx = np.minimum(idx, len(ids) - 1)
        unknown = np.nonzero(ids[idx] != v)[0]
        if unknown.size:
            raise file_error(frame.path, frame.line_of(unknown[0]),
                             f"{name} = {v[unknown[0]]}: no atom with this id in {atoms_name}")
        return idx

    i = id_col("patom1")
    j = id_col("patom2")
    same = np.nonzero(i == j)[0]
    if same.size:
        raise file_error(frame.path, frame.line_of(same[0]), "patom1 equals patom2")
    d = positions[i] - positions[j]
    if periodic:
        d = minimum_image(d, box)
    r = np.hypot(d[:, 0], d[:, 1])
    fx, fy = _pair_column(frame, names, "fx"), _pair_column(frame, names, "fy")
    if fx is None:
        force = _pair_column(frame, names, "force")
        with np.errstate(invalid="ignore", divide="ignore"):
            fn = np.where(r > 0, force / r, 0.0)[:, None] * d
    else:
        fn = np.stack([fx, fy], axis=1)
    ft = np.stack([_pair_column(frame, names, "p1"), _pair_column(frame, names, "p2")], axis=1)
    dist = _pair_column(frame, names, "dist")
    if dist is not None and len(dist):
        off = np.abs(dist - r) > 1e-4 * (radii[i] + radii[j])
        if off.any():
            k = int(np.nonzero(off)[0][0])
            raise file_error(frame.path, frame.line_of(k),
                             f"dist = {dist[k]!r} but atoms {ids[i[k]]} and {ids[j[k]]} are {r[k]!r} apart in {atoms_name}: "
                             "pairs and atoms are not from the same frame?")
    total = fn + ft
    touching = (r * r < (radii[i] + radii[j]) ** 2) | np.any(total != 0.0, axis=1)
    rows = np.nonzero(touching)[0]
    i, j, total = i[rows], j[rows], total[rows]
    # one contact per pair, oriented i < j (force on i); merge duplicates (newton off / several procs)
    flip = i > j
    lo, hi = np.where(flip, j, i), np.where(flip, i, j)
    total = np.where(flip[:, None], -total, total)
    key = lo * len(ids) + hi
    order = np.argsort(key, kind="stable")
    key, lo, hi, total, rows = key[order], lo[order], hi[order], total[order], rows[order]
    first = np.ones(len(key), bool)
    first[1:] = key[1:] != key[:-1]
    if not first.all():
        dup = np.nonzero(~first)[0]
        prev = dup - 1
        scale = np.maximum(np.abs(total[dup]).max(axis=1), np.abs(total[prev]).max(axis=1))
        bad = np.nonzero(np.abs(total[dup] - total[prev]).max(axis=1) > 1e-9 * np.maximum(scale, 1e-300))[0]
        if bad.size:
            k = dup[bad[0]]
            raise file_error(frame.path, frame.line_of(rows[k]),
                             f"pair {ids[lo[k]]}-{ids[hi[k]]} is listed twice with different forces")
    return lo[first], hi[first], total[first]


def _reconstruct_springs(model: HertzMindlin, i, j, force, positions, velocities, omegas, radii, masses, box, periodic):
    """Spring ξ (seen from i) from the tangential force: ξ = −(F_t/√(δR*) + m_eff γ_t v_tr)/k_t (LAMMPS lever arms)."""
    kt = model.effective_kt
    if model.mu == 0 or kt == 0 or len(i) == 0:
        return np.zeros((len(i), 2))
    d = positions[i] - positions[j]
    if periodic:
        d = minimum_image(d, box)
    r = np.hypot(d[:, 0], d[:, 1])
    nrm = d / r[:, None]
    fnorm = np.sum(force * nrm, axis=1)
    ft = force - fnorm[:, None] * nrm
    delta = np.maximum(radii[i] + radii[j] - r, 0.0)
    root = np.sqrt(delta * radii[i] * radii[j] / (radii[i] + radii[j]))
    vr = velocities[i] - velocities[j]
    vn = (np.sum(vr * d, axis=1) / (r * r))[:, None] * d
    vt = vr - vn
    wr = (radii[i] * omegas[i] + radii[j] * omegas[j]) / r
    vtr = np.stack([vt[:, 0] + d[:, 1] * wr, vt[:, 1] - d[:, 0] * wr], axis=1)
    meff = masses[i] * masses[j] / (masses[i] + masses[j])
    with np.errstate(invalid="ignore", divide="ignore"):
        xi = -(ft / root[:, None] + meff[:, None] * model.effective_gamma_t * vtr) / kt
    xi[root == 0] = 0.0
    xi -= (np.sum(xi * d, axis=1) / (r * r))[:, None] * d
    return xi


def _atoms_state(frame: DumpFrame):
    """ids (sorted), positions relative to box lo, and optional columns from an atoms dump frame."""
    ids = frame.ids()
    order = np.argsort(ids, kind="stable")
    lo, hi = frame.box_lo[:2], frame.box_hi[:2]
    for kx, ky, scaled, _unwrapped in _POSITION_KEYS:
        if frame.has(kx) and frame.has(ky):
            pos = np.stack([frame.column(kx), frame.column(ky)], axis=1)[order]
            pos = pos * (hi - lo) if scaled else pos - lo
            break
    else:
        raise file_error(frame.path, frame.header_line,
                         f"missing position columns: need x y (or xu yu, xs ys, xsu ysu); columns: {' '.join(frame.columns)}")
    col = lambda name: frame.column(name)[order] if frame.has(name) else None  # noqa: E731
    radius = col("radius")
    if radius is None and frame.has("diameter"):
        radius = 0.5 * col("diameter")
    vel = None
    if frame.has("vx") or frame.has("vy"):
        vel = np.stack([frame.column("vx"), frame.column("vy")], axis=1)[order]
    return dict(ids=ids[order], positions=pos, radius=radius, mass=col("mass"), velocities=vel, omegas=col("omegaz"))


def _build(atoms: DumpFrame | None, data: LammpsData | None, pairs: DumpFrame | None, *, history, model, convention,
           density, pair_columns, periodic, masses_file) -> Packing:
    meta: dict = {"source": "lammps"}
    if atoms is not None:
        st = _atoms_state(atoms)
        ids = st["ids"]
        box = atoms.box_hi[:2] - atoms.box_lo[:2]
        lo = atoms.box_lo[:2]
        boundary = atoms.boundary
        meta.update(dump=str(atoms.path), timestep=int(atoms.timestep))
        where = f"{atoms.path.name} (timestep {atoms.timestep})"
    else:
        st = None
        ids = data.ids
        box = data.box_hi[:2] - data.box_lo[:2]
        lo = data.box_lo[:2]
        boundary = None
        where = data.path.name
        if data.timestep is not None:
            meta["timestep"] = int(data.timestep)
    if data is not None:
        meta["data"] = str(data.path)
        if atoms is not None and not np.array_equal(data.ids, ids):
            extra = np.setdiff1d(ids, data.ids)
            lack = np.setdiff1d(data.ids, ids)
            which = (f"id {int(extra[0])} of {atoms.path.name} is not in the data file" if extra.size
                     else f"data file id {int(lack[0])} is not in {atoms.path.name}")
            raise file_error(data.path, None, f"atom ids do not match the dump ({len(data.ids)} vs {len(ids)} atoms; {which})")
    if np.any(lo != 0):
        meta["box_lo"] = [float(v) for v in lo]
    # positions, radii, masses, velocities
    if st is not None:
        positions = st["positions"]
        radii = st["radius"]
        if radii is None:
            if data is None:
                raise file_error(atoms.path, atoms.header_line,
                                 f"missing column 'radius' (or 'diameter'), and no data file to take radii from; columns: "
                                 f"{' '.join(atoms.columns)}")
            radii = 0.5 * data.diameters
        velocities = st["velocities"] if st["velocities"] is not None else np.zeros((len(ids), 2))
        omegas = st["omegas"] if st["omegas"] is not None else np.zeros(len(ids))
        mass = st["mass"]
        missing = [n for n, v in (("vx vy", st["velocities"]), ("omegaz", st["omegas"])) if v is None]
        if missing:
            meta["zero_fields"] = missing
    else:
        positions = data.positions[:, :2] - lo
        radii = 0.5 * data.diameters
        velocities = data.velocities[:, :2] if data.velocities is not None else np.zeros((len(ids), 2))
        omegas = data.omegas[:, 2] if data.omegas is not None else np.zeros(len(ids))
        mass = None
    if mass is None and masses_file is not None:
        mass = _read_mass_file(masses_file, ids)
        meta["masses"] = str(masses_file)
    if mass is None and data is not None:
        rho = data.densities if density is None else np.full(len(ids), float(density))
        mass = default_masses(radii, convention, 1.0) * rho
        meta["masses"] = f"{convention} convention with the data file densities" if density is None else f"{convention}, density {density}"
    if boundary is not None and periodic is None:
        xy = boundary[:2]
        if all(b == "pp" for b in xy):
            periodic = True
        elif not any("p" in b for b in xy):
            periodic = False
        else:
            raise file_error(atoms.path, None, f"boundary {' '.join(boundary)}: periodic in one direction only is not supported")
    periodic = True if periodic is None else bool(periodic)
    rho = 1.0 if density is None else float(density)
    try:
        base = Packing(box=tuple(box), positions=positions, radii=radii, velocities=velocities, omegas=omegas,
                       masses=mass, ids=ids, convention=convention, density=rho, periodic=periodic)
    except JamstressError as exc:
        raise JamstressError(f"{where}: {exc}") from None
    contacts = None
    if pairs is not None:
        meta["pairs"] = str(pairs.path)
        i, j, force = _contacts_from_pairs(pairs, pair_columns, base.ids, base.positions, base.radii,
                                           np.array(base.box), periodic, where)
        spring = np.zeros((len(i), 2))
        meta["springs"] = "zero (unknown)"
        if model is not None:
            if not isinstance(model, HertzMindlin):
                raise JamstressError(f"model = {type(model).__name__}: expected a jamstress.HertzMindlin")
            spring = _reconstruct_springs(model, i, j, force, base.positions, base.velocities, base.omegas, base.radii,
                                          base.masses, np.array(base.box), periodic)
            meta["springs"] = "reconstructed from the tangential forces with the given model"
        contacts = Contacts(i=i, j=j, force=force, spring=spring)
    if history is not None:
        contacts = _apply_history(history, base, contacts)
        meta["springs"] = f"history file {history}"
    meta["convention"] = convention
    return base.replace(contacts=contacts, metadata=meta)


def _check_convention(convention):
    if convention not in ("disk", "sphere"):
        raise JamstressError(f"convention = {convention!r}: expected 'disk' (set density/disc, nve/sphere disc) or 'sphere'")


def read_lammps(data=None, dump=None, pairs=None, frame: int = -1, *, timestep: int | None = None, history=None,
                model: HertzMindlin | None = None, convention: str = "disk", density: float | None = None,
                pair_columns=None, periodic: bool | None = None, masses=None) -> Packing:
    """A Packing (with Contacts when ``pairs`` is given) from LAMMPS files.

    data     : data file (atom_style sphere); alone, or to supply radii/masses missing in the dump
    dump     : ``dump custom`` atoms file; ``frame`` picks a frame (index, default the last) or
               ``timestep`` one by timestep
    pairs    : ``dump local`` file of property/local patom1 patom2 + pair/local; the frame with the
               atoms frame's timestep is used (checked; with a data file only, the timestep in its
               header or ``frame``)
    history  : spring history file written by :func:`write_spring_history` (exact springs)
    model    : HertzMindlin: without a history file, reconstruct the springs from the tangential
               forces, ξ = −(F_t/√(δR*) + m_eff γ_t v_tr)/k_t (exact at rest or with γ_t = 0;
               otherwise as good as the dumped velocities are those LAMMPS used)
    convention : "disk" (masses ρπr², inertia ½mr²: set density/disc + nve/sphere disc) or "sphere"
    density  : ρ for the masses when the dump has no ``mass`` column (default: the data file's
               density column, else 1)
    masses   : per-atom mass file (atomfile format) written by :func:`write_lammps_data`
    periodic : override the dump's boundary (``pp pp`` → periodic, ``ff``/``ss``/``fm`` → walled)

    Positions are shifted by the box lo corner (recorded in metadata ``box_lo`` if not 0).
    Particle ids are the LAMMPS ids; contacts are oriented i < j (index), force on i.
    """
    _check_convention(convention)
    if data is None and dump is None:
        raise JamstressError("read_lammps: give a data file, a dump file, or both")
    d = read_lammps_data(data) if data is not None else None
    atoms = _select_frame(dump, frame, timestep) if dump is not None else None
    if atoms is not None and atoms.kind != "atoms":
        raise file_error(atoms.path, atoms.header_line, "this is a dump local (ENTRIES) file; pass it as pairs=, atoms as dump=")
    pf = None
    if pairs is not None:
        if atoms is not None:
            want = atoms.timestep
        else:
            want = d.timestep
        pf = _select_frame(pairs, frame if want is None else None, want)
        if pf.kind != "entries":
            raise file_error(pf.path, pf.header_line, "this is an atoms dump; pairs= needs a dump local file")
    return _build(atoms, d, pf, history=history, model=model, convention=convention, density=density,
                  pair_columns=pair_columns, periodic=periodic, masses_file=masses)


def iter_lammps_dump(dump, pairs=None, data=None, *, history=None, model=None, convention: str = "disk",
                     density: float | None = None, pair_columns=None, periodic: bool | None = None,
                     masses=None) -> Iterator[Packing]:
    """One Packing per frame of an atoms dump (same options as :func:`read_lammps`).

    With ``pairs``, every atoms frame must have a pairs frame of the same timestep (pairs frames
    of other timesteps are skipped).
    """
    _check_convention(convention)
    d = read_lammps_data(data) if data is not None else None
    dump = existing_file(dump, "dump file")
    pair_iter = _iter_raw(existing_file(pairs, "dump file")) if pairs is not None else None
    pending = None
    for head, rows in _iter_raw(dump):
        atoms = _parse(dump, head, rows)
        pf = None
        if pair_iter is not None:
            while True:
                if pending is None:
                    pending = next(pair_iter, None)
                if pending is None:
                    raise file_error(pairs, None, f"no frame at timestep {atoms.timestep} (needed by {dump.name})")
                if pending[0]["timestep"] == atoms.timestep:
                    pf = _parse(Path(pairs), *pending)
                    pending = None
                    break
                if pending[0]["timestep"] > atoms.timestep:
                    raise file_error(pairs, None, f"no frame at timestep {atoms.timestep} (needed by {dump.name})")
                pending = None
        yield _build(atoms, d, pf, history=history, model=model, convention=convention, density=density,
                     pair_columns=pair_columns, periodic=periodic, masses_file=masses)


# ---------------------------------------------------------------------------------------------
# spring history files
# ---------------------------------------------------------------------------------------------

HISTORY_KIND = "spring_history"


def write_spring_history(packing: Packing, path) -> Path:
    """The tangential springs of ``packing.contacts`` keyed by particle ids, as a small HDF5 file.

    Datasets ``id1``, ``id2`` (int64 particle ids) and ``spring`` ((M, 2), ξ seen from id1);
    attributes ``format = "jamstress"``, ``kind = "spring_history"``. LAMMPS cannot read it
    (its data files carry no history); :func:`read_lammps` (``history=``) can.
    """
    from ..h5 import atomic_h5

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


# ---------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------


def _f(x) -> str:
    return repr(float(x))


def mass_file_for(path) -> Path:
    """Where :func:`write_lammps_data` puts the per-atom masses: ``<data>.mass`` beside the data file."""
    path = Path(path)
    return path.with_name(path.name + ".mass")


def write_lammps_data(packing: Packing, path, history_path=None, *, types=None, mass_path=None) -> Path:
    """Write ``packing`` as a LAMMPS data file (atom_style sphere, 2D) plus its per-atom mass file.

    Numbers are Python ``repr`` (shortest exact decimal), so LAMMPS reads the same doubles.
    Box ``[0, Lx] x [0, Ly] x [-0.5, 0.5]``; ``Atoms # sphere``: id type diameter density x y 0;
    ``Velocities``: id vx vy 0 0 0 ω. Ids are the packing ids (+1 for all if any id < 1, LAMMPS
    ids are positive). The density column is the 3D-equivalent m/(4/3 π r³), so a bare
    ``read_data`` gives the masses within an ulp; the mass file (``atomfile`` format,
    default ``<path>.mass``) restores them exactly with the commands of
    :func:`lammps_input_snippet`. ``types``: per-particle LAMMPS types (default all 1).
    The tangential springs are written to ``history_path`` (HDF5, :func:`write_spring_history`)
    when given; LAMMPS data files cannot hold them. All files appear together or not at all.
    Returns the data file path.
    """
    if not isinstance(packing, Packing):
        raise JamstressError(f"packing = {type(packing).__name__}: expected a jamstress.Packing")
    path = Path(path)
    mass_path = mass_file_for(path) if mass_path is None else Path(mass_path)
    n = packing.n
    typ = np.ones(n, np.int64) if types is None else np.asarray(types)
    if typ.shape != (n,) or not np.issubdtype(typ.dtype, np.integer) or typ.min() < 1:
        raise JamstressError(f"types = array of shape {typ.shape}: expected {n} positive integers")
    ids = packing.ids + (1 if packing.ids.min() < 1 else 0)
    r = packing.radii
    rho3 = packing.masses / (4.0 / 3.0 * math.pi * r ** 3)
    lx, ly = packing.box
    from .. import __version__

    head = [f"LAMMPS data file written by jamstress {__version__}: {n} disks, atom_style sphere, 2D, "
            f"masses in {mass_path.name}, timestep = {int(packing.metadata.get('timestep', 0))}",
            "", f"{n} atoms", f"{int(typ.max())} atom types", "",
            f"0.0 {_f(lx)} xlo xhi", f"0.0 {_f(ly)} ylo yhi", "-0.5 0.5 zlo zhi", "", "Atoms # sphere", ""]
    pos, vel, om = packing.positions, packing.velocities, packing.omegas
    atoms = [f"{ids[k]} {typ[k]} {_f(2.0 * r[k])} {_f(rho3[k])} {_f(pos[k, 0])} {_f(pos[k, 1])} 0.0" for k in range(n)]
    vels = [f"{ids[k]} {_f(vel[k, 0])} {_f(vel[k, 1])} 0.0 0.0 0.0 {_f(om[k])}" for k in range(n)]
    masses = [f"# per-atom masses for 'variable NAME atomfile {mass_path.name}' (written by jamstress)", str(n)]
    masses += [f"{ids[k]} {_f(packing.masses[k])}" for k in range(n)]
    targets = [path, mass_path]
    with atomic_texts(*targets) as (fd, fm):
        fd.write("\n".join(head + atoms + ["", "Velocities", ""] + vels) + "\n")
        fm.write("\n".join(masses) + "\n")
        if history_path is not None:
            write_spring_history(packing.replace(ids=ids), history_path)
    return path


def lammps_input_snippet(packing: Packing, model: HertzMindlin, dt: float, *, data_file="packing.data",
                         mass_file=None, skin: float | None = None) -> str:
    """LAMMPS commands that continue ``packing`` (written by :func:`write_lammps_data`) with ``model``.

    The same set-up as the jamstress engine: units lj, 2D, ``atom_style sphere``, exact
    per-atom masses from the mass file, ``gran/hertz/history`` with the model's parameters,
    ``fix nve/sphere disc`` (convention "disk") and ``enforce2d``. Springs start at zero in
    LAMMPS (data files carry no history).
    """
    if not isinstance(model, HertzMindlin):
        raise JamstressError(f"model = {type(model).__name__}: expected a jamstress.HertzMindlin")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise JamstressError(f"dt = {dt!r}: the time step must be a positive number")
    mass_file = str(mass_file_for(data_file)) if mass_file is None else mass_file
    skin = 0.3 * float(packing.radii.min()) if skin is None else float(skin)
    lines = ["# written by jamstress: continue this packing in LAMMPS (gran/hertz/history, 2D disks)",
             "units lj", "atom_style sphere", "dimension 2",
             "boundary p p p" if packing.periodic else "boundary f f p",
             "comm_modify vel yes", "atom_modify map yes  # needed by the atomfile variable",
             f"read_data {data_file}",
             f"variable jsmass atomfile {mass_file}", "set group all mass v_jsmass  # exact per-atom masses",
             f"neighbor {_f(skin)} bin", "neigh_modify delay 0 every 1 check yes",
             model.lammps_pair_style(), "pair_coeff * *"]
    if packing.convention == "disk":
        lines.append("fix 1 all nve/sphere disc  # I = 1/2 m r^2")
    else:
        lines.append("fix 1 all nve/sphere  # I = 0.4 m r^2")
    lines += ["fix 2 all enforce2d", f"timestep {_f(dt)}", "compute jsp all pressure NULL virial"]
    notes = ["# the tangential spring history is not in the data file: LAMMPS starts all springs at zero"]
    if model.lever_arm != "lammps":
        notes.append(f"# note: the model uses lever_arm={model.lever_arm!r}; LAMMPS uses the radii (jamstress 'lammps')")
    factor = 0.5 if packing.convention == "disk" else 0.4
    if not np.allclose(packing.inertia, factor * packing.masses * packing.radii ** 2, rtol=1e-14, atol=0):
        notes.append("# note: this packing has custom moments of inertia; LAMMPS uses "
                     f"{factor} m r^2 from mass and radius")
    if not packing.periodic:
        notes.append("# note: walled frame; the frame walls are not represented (add fix wall/gran)")
    return "\n".join(lines + notes) + "\n"
