"""A ``Packing`` from LAMMPS files: atoms from a dump or a data file, contacts from a pairs dump,
springs from a history file or inverted from the tangential forces (``contact_law.spring_from_force``)."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from ...contact_law import spring_from_force
from ...errors import JamstressError
from ...geometry import minimum_image
from ...model import HertzMindlin
from ...packing import Contacts, Packing, default_masses
from .._files import existing_file, file_error
from .data import LammpsData, _read_mass_file, read_lammps_data
from .dump import _POSITION_KEYS, PAIR_COLUMN_NAMES, DumpFrame, _iter_raw, _parse, _select_frame
from .history import _apply_history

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
    """Springs ξ (seen from i) of the contacts (i, j) from their forces: ``contact_law.spring_from_force``
    with the model's stiffnesses, damping and lever arms; zeros without friction."""
    kt = model.effective_kt
    if model.mu == 0 or kt == 0 or len(i) == 0:
        return np.zeros((len(i), 2))
    d = positions[i] - positions[j]
    if periodic:
        d = minimum_image(d, box)
    damp_n, damp_t, damping = model.kernel_damping()
    return spring_from_force(d, velocities[i] - velocities[j], omegas[i], omegas[j], radii[i], radii[j], masses[i],
                             masses[j], force, model.kn, kt, damp_n, damp_t, model.lever_arm_code, damping)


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
