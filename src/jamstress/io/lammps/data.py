"""LAMMPS data files (``read_data`` format, ``atom_style sphere``) and per-atom mass files: ``LammpsData``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._files import existing_file, file_error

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
