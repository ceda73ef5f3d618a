"""LAMMPS ``dump custom`` (atoms) and ``dump local`` (pairs) files: frames as columns, read lazily.

A frame is a ``DumpFrame``: its header (timestep, box, boundary), column names and rows. Every
requirement is checked; a violation is a one-line error naming the file and the line.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from ...errors import JamstressError
from .._files import existing_file, file_error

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
